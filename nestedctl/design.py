"""Design core: integral state-feedback tracking by pole placement (Vaccaro 2012).

Pure functions: plant numbers and settling times in, frozen dataclasses of gains and
reference models out. Equation numbers refer to the paper; the corrected forms of
eqs. (10), (12) and (13) are those of SPEC.md (``beta L1v``, ``beta L2v``, ``K co``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nestedctl.catalog import PAPER_ALPHA, PAPER_BETA, PAPER_TS, PAPER_TSO_RATIO, PAPER_TSV_RATIO
from nestedctl.controllers import controller_block
from nestedctl.errors import DesignError
from nestedctl.poles import PoleSource, bessel_poles, check_positive, check_settling_time

if TYPE_CHECKING:
    import control

#: Relative tolerance on achieved vs requested closed-loop poles.
POLE_RTOL = 1e-6
#: A controllability/observability matrix with reciprocal condition below this is singular
#: (after scaling its columns to unit length, so that fast loops are not mistaken for singular ones).
RANK_RCOND = 1e-10
#: The design's numerical range, where pole placement in double precision places every pole
#: to within POLE_RTOL (tests/test_cli_design.py::test_the_design_range_is_placed_accurately;
#: an inner loop at twice the limit already fails): the controller loops' fastest pole (standard s3/Ts,
#: inner s2/Tsv) at most MAX_LOOP_POLE 1/s, the observers' (s2/Tso, s1/Tso) at most
#: MAX_OBSERVER_POLE 1/s; Ts at most MAX_SETTLING_TIME s; the model's alpha (a pole at -alpha)
#: at most MAX_LOOP_POLE and at most MAX_ALPHA_TS / Ts (the plant's time constant 1/alpha no more
#: than that many times shorter than the settling time).
MAX_LOOP_POLE = 2e4
MAX_OBSERVER_POLE = 1e6
MAX_SETTLING_TIME = 1e5
MAX_ALPHA_TS = 1e3
#: The model's input gain beta within this range (the gains scale as 1/beta; tested to the ends).
BETA_RANGE = (1e-12, 1e12)


Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


def _frozen(a: ArrayLike, dtype: type = float) -> NDArray[np.float64]:
    out: NDArray[np.float64] = np.array(a, dtype=dtype)
    out.setflags(write=False)
    return out


def sorted_poles(p: ArrayLike) -> CArray:
    """Poles sorted by (real, imag) so two sets compare element by element."""
    arr = np.asarray(p, dtype=complex).ravel()
    return np.asarray(sorted(arr, key=lambda z: (round(z.real, 9), round(z.imag, 9))))


def _check_poles_achieved(name: str, requested: ArrayLike, achieved: ArrayLike) -> None:
    req, ach = sorted_poles(requested), sorted_poles(achieved)
    scale = max(1.0, float(np.max(np.abs(req))))
    err = float(np.max(np.abs(req - ach)))
    # a pole of multiplicity m is only determined to about eps**(1/m) by any eigen-solver
    m = max(int(np.sum(np.abs(req - z) <= 1e-9 * scale)) for z in req)
    tol = max(POLE_RTOL, 10.0 * float(np.finfo(float).eps) ** (1.0 / m)) * scale
    if err > tol:
        raise DesignError(
            f"{name}: pole placement failed, achieved poles {np.round(ach, 6)} differ from "
            f"requested {np.round(req, 6)} by {err:.3g}"
        )


def _is_full_rank(m: Array) -> bool:
    norms = np.linalg.norm(m, axis=0)
    if not np.all(np.isfinite(norms)) or np.any(norms == 0.0):
        return False
    s = np.linalg.svd(m / norms, compute_uv=False)
    return bool(s[-1] > RANK_RCOND * s[0])


def _fastest(order: int, settling_time: float, source: PoleSource) -> float:
    return _fastest_unit(order, source) / settling_time


@lru_cache(maxsize=64)
def _fastest_unit(order: int, source: PoleSource) -> float:
    """The largest |pole| of the Bessel set of ``order`` for a 1 s settling time."""
    return float(np.max(np.abs(bessel_poles(order, 1.0, source))))


def design_range_problems(alpha: float, ts: float, tsv: float | None = None, tso: float | None = None,
                          source: PoleSource = "table", beta: float | None = None) -> list[tuple[str, str]]:
    """Where a design leaves the range that pole placement handles in double precision:
    ``(quantity, what is wrong)`` pairs, quantity one of alpha, beta, ts, tsv, tso (empty if fine).
    The settling times must be positive and finite (see :func:`check_settling_time`)."""
    out: list[tuple[str, str]] = []
    if beta is not None and not BETA_RANGE[0] <= beta <= BETA_RANGE[1]:
        out.append(("beta", f"{beta:g} is beyond the design's range of input gains ({BETA_RANGE[0]:g} to "
                            f"{BETA_RANGE[1]:g} m/s^2 per V): the gains scale as 1/beta"))
    loops = [("ts", ts, 3, MAX_LOOP_POLE, "poles")] + ([("tsv", tsv, 2, MAX_LOOP_POLE, "inner-loop poles")]
                                                         if tsv is not None else [])
    if tso is not None:
        loops.append(("tso", tso, 2, MAX_OBSERVER_POLE, "observer poles"))
    for name, t, order, limit, what in loops:
        fastest = _fastest(order, t, source)
        if fastest > limit:
            need = _fastest(order, 1.0, source) / limit
            out.append((name, f"{t:g} s is too short: its {what} (up to {fastest:.3g} 1/s) are beyond the "
                              f"{limit:g} 1/s that pole placement handles accurately in double precision "
                              f"({name} >= {need:.2g} s)"))
    if ts > MAX_SETTLING_TIME:
        out.append(("ts", f"{ts:g} s is beyond the {MAX_SETTLING_TIME:g} s (about a day) the design handles in "
                          "double precision"))
    if alpha > MAX_LOOP_POLE:
        out.append(("alpha", f"{alpha:g} 1/s is beyond the design's range: the model's pole at -alpha is faster "
                             f"than the {MAX_LOOP_POLE:g} 1/s that pole placement handles accurately in double "
                             "precision"))
    elif alpha * ts > MAX_ALPHA_TS:
        out.append(("alpha", f"{alpha:g} 1/s is beyond the design's range: alpha * ts = {alpha * ts:.3g}, more "
                             f"than {MAX_ALPHA_TS:g} (the model's velocity time constant 1/alpha would be over "
                             f"{MAX_ALPHA_TS:g} times shorter than the settling time ts, a spread pole placement "
                             "cannot handle in double precision)"))
    return out


def range_suspects(alpha: ArrayLike, beta: ArrayLike, ts: ArrayLike, tsv: ArrayLike, tso: ArrayLike,
                   source: PoleSource = "table") -> NDArray[np.bool_]:
    """Which of many designs (arrays of alpha, beta, ts, tsv, tso) :func:`design_range_problems` may
    find a problem in: the same tests on arrays, so that only those need its messages (a superset:
    a value that is not a finite number is a suspect too)."""
    a, b, t, tv, to = (np.asarray(x, dtype=float) for x in (alpha, beta, ts, tsv, tso))
    with np.errstate(all="ignore"):
        fine = ((b >= BETA_RANGE[0]) & (b <= BETA_RANGE[1]) & (t <= MAX_SETTLING_TIME) & (a <= MAX_LOOP_POLE)
                & (a * t <= MAX_ALPHA_TS) & (_fastest_unit(3, source) / t <= MAX_LOOP_POLE)
                & (_fastest_unit(2, source) / tv <= MAX_LOOP_POLE)
                & (_fastest_unit(2, source) / to <= MAX_OBSERVER_POLE))
    return np.asarray(~fine)


def _check_range(alpha: float, ts: float, tsv: float | None = None, tso: float | None = None,
                 source: PoleSource = "table", beta: float | None = None) -> None:
    problems = design_range_problems(alpha, ts, tsv, tso, source, beta)
    if problems:
        name, what = problems[0]
        raise DesignError(f"{name}: {what}")


def ctrb(a: Array, b: Array) -> Array:
    """Controllability matrix ``[b, a b, ..., a^(n-1) b]``."""
    cols = [b.ravel()]
    for _ in range(a.shape[0] - 1):
        cols.append(a @ cols[-1])
    return np.column_stack(cols)


def _ackermann(a: Array, b: Array, poles: CArray) -> Array:
    """Ackermann's formula ``k = e_n^T C^-1 phi(a)``, phi the desired characteristic polynomial."""
    n = a.shape[0]
    coeffs = np.real(np.poly(poles))
    phi = np.zeros_like(a)
    for c in coeffs:  # Horner: phi(a) = a^n + c1 a^(n-1) + ... + cn I
        phi = phi @ a + c * np.eye(n)
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    return np.asarray(np.linalg.solve(ctrb(a, b).T, e_n) @ phi, dtype=float)


def place_siso(a: Array, b: Array, poles: CArray, name: str) -> Array:
    """State-feedback gain ``k`` (1-D) with ``eig(a - b k) = poles`` for a single input.

    Ackermann's formula first (exact for the small, well-conditioned loops of this method,
    and free of heavy imports); if the achieved poles miss the request, python-control's
    ``place`` (the robust Tits-Yang algorithm) for distinct poles. The result is always
    checked against the request.
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.asarray(b, dtype=float).reshape(-1, 1)
    n = a.shape[0]
    poles = np.asarray(poles, dtype=complex)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(np.isfinite(poles))):
        raise DesignError(f"{name}: the design's numbers overflow double precision (the settling time or "
                          "the model is out of range)")
    if poles.size != n:
        raise DesignError(f"{name}: {poles.size} poles requested for a system of order {n}")
    if not _is_full_rank(ctrb(a, b)):
        raise DesignError(f"{name}: the design model is not controllable, so its poles cannot be placed")
    k = _ackermann(a, b.ravel(), poles)
    try:
        _check_poles_achieved(name, poles, np.linalg.eigvals(a - b @ k.reshape(1, -1)))
    except DesignError:
        distinct = len({(round(z.real, 9), round(z.imag, 9)) for z in poles}) == poles.size
        if not distinct:
            raise
        import control  # noqa: PLC0415 - python-control costs more start-up than numpy, pandas and matplotlib together; a sweep needs no StateSpace

        k = np.asarray(control.place(a, b, poles), dtype=float).ravel()
        _check_poles_achieved(name, poles, np.linalg.eigvals(a - b @ k.reshape(1, -1)))
    return k


@dataclass(frozen=True)
class TrackingDesign:
    """An integral tracking design (eqs. 2-5) and its reference model (eq. 7).

    Attributes
    ----------
    A, b, c : plant (A n x n, b and c length n).
    poles : requested closed-loop poles (n + 1).
    L1 : state-feedback gain, length n.  L2 : integrator gain.
    Ar, br, cr : reference model, the linear closed loop from r to y (eq. 7).
    """

    A: Array
    b: Array
    c: Array
    poles: CArray
    L1: Array
    L2: float
    Ar: Array
    br: Array
    cr: Array

    @property
    def achieved_poles(self) -> CArray:
        """Eigenvalues of the reference model, ``eig(Ad - bd Ld)``."""
        return sorted_poles(np.linalg.eigvals(self.Ar))

    @property
    def reference_model(self) -> control.StateSpace:
        """The reference model (eq. 7) as a python-control ``StateSpace`` from r to y."""
        import control  # noqa: PLC0415 - python-control costs more start-up than numpy, pandas and matplotlib together; a sweep needs no StateSpace

        return control.ss(self.Ar, self.br.reshape(-1, 1), self.cr.reshape(1, -1), 0.0)

    @property
    def plant(self) -> control.StateSpace:
        """The design's plant (A, b, c) as a python-control ``StateSpace`` from u to y."""
        import control  # noqa: PLC0415 - python-control costs more start-up than numpy, pandas and matplotlib together; a sweep needs no StateSpace

        return control.ss(self.A, self.b.reshape(-1, 1), self.c.reshape(1, -1), 0.0)

    def controller(self) -> control.StateSpace:
        """The standard system's controller as a ``StateSpace`` from (r, y, v) to u (state: xa).

        See :func:`nestedctl.controllers.controller_block`; only for the position plant of eq. (6).
        """
        return controller_block("standard", self).statespace()


def integral_tracking(A: ArrayLike, b: ArrayLike, c: ArrayLike, poles: ArrayLike,
                      name: str = "tracking design") -> TrackingDesign:
    """Integral state-feedback tracking design for a SISO plant by pole placement.

    Parameters
    ----------
    A, b, c : array_like
        Plant ``x' = A x + b u``, ``y = c x`` of order n.
    poles : array_like
        The n + 1 closed-loop poles.
    name : str
        Used in error messages.

    Returns
    -------
    TrackingDesign
        Gains ``L1``, ``L2`` with ``eig(Ad - bd Ld) = poles`` and the reference model.

    Notes
    -----
    Step references, so the additional dynamics are ``Aa = 0``, ``ba = 1`` (eq. 3). The
    design model is ``Ad = [[A, 0], [c, 0]]``, ``bd = [b; 0]`` (eq. 4); ``Ld = [L1, -L2]``
    is what the sign convention ``u = -L1 x + L2 xa`` with ``xa' = r - y`` gives, since
    then ``xa' = -c x`` in the homogeneous loop (eq. 5: ``eig(Ad - bd Ld) = poles``).
    Raises :class:`DesignError` for an uncontrollable design model.

    Examples
    --------
    >>> d = integral_tracking([[0, 1], [0, -1.3]], [0, 1.3], [1, 0], bessel_poles(3))
    >>> np.allclose(d.achieved_poles, bessel_poles(3))
    True
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    if A.shape != (n, n):
        raise DesignError(f"{name}: A must be square, got shape {A.shape}")
    b = np.asarray(b, dtype=float).ravel()
    c = np.asarray(c, dtype=float).ravel()
    if b.size != n or c.size != n:
        raise DesignError(f"{name}: b and c must have length {n} (order of A), got {b.size} and {c.size}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b)) and np.all(np.isfinite(c))):
        raise DesignError(f"{name}: the plant matrices must be finite")
    # eq. (4), with the integrator state xa' = r - y written as -c x for the design
    Ad = np.zeros((n + 1, n + 1))
    Ad[:n, :n] = A
    Ad[n, :n] = -c
    bd = np.concatenate([b, [0.0]])
    Ld = place_siso(Ad, bd, np.asarray(poles, dtype=complex), name)  # eq. (5)
    L1, L2 = Ld[:n], -float(Ld[n])
    # eq. (7): reference model, the closed loop from r to y
    Ar = np.zeros((n + 1, n + 1))
    Ar[:n, :n] = A - np.outer(b, L1)
    Ar[:n, n] = b * L2
    Ar[n, :n] = -c
    br = np.zeros(n + 1)
    br[n] = 1.0
    cr = np.concatenate([c, [0.0]])
    return TrackingDesign(_frozen(A), _frozen(b), _frozen(c), sorted_poles(poles),
                          _frozen(L1), L2, _frozen(Ar), _frozen(br), _frozen(cr))


def plant_matrices(alpha: float, beta: float) -> tuple[Array, Array, Array]:
    """The linear cart model of eq. (6): ``x1' = x2``, ``x2' = -alpha x2 + beta u``, ``y = x1``."""
    alpha = check_positive("alpha", alpha)
    beta = check_positive("beta", beta)
    return np.array([[0.0, 1.0], [0.0, -alpha]]), np.array([0.0, beta]), np.array([1.0, 0.0])


def standard_design(alpha: float = PAPER_ALPHA, beta: float = PAPER_BETA, ts: float = PAPER_TS,
                    pole_source: PoleSource = "table") -> TrackingDesign:
    """The standard tracking system of Sec. II: plant (6), poles ``s3 / Ts``."""
    ts = check_settling_time("ts", ts)
    A, b, c = plant_matrices(alpha, beta)
    _check_range(float(alpha), ts, source=pole_source, beta=float(beta))
    return integral_tracking(A, b, c, bessel_poles(3, ts, pole_source), name="standard loop")


@dataclass(frozen=True)
class FullOrderObserver:
    """Observer of the inner loop's (x2, x3) from input vc and output x2 (eqs. 12-13).

    ``z' = (Ao - K co) z + bo vc + K x2`` and ``x3_fb = z[1]``.
    """

    Ao: Array
    bo: Array
    co: Array
    poles: CArray
    K: Array

    @property
    def achieved_poles(self) -> CArray:
        return sorted_poles(np.linalg.eigvals(self.Ao - np.outer(self.K, self.co)))


@dataclass(frozen=True)
class ReducedOrderObserver:
    """Reduced-order observer of x3 with x2 measured (first-order; pole ``s1 / Tso``).

    ``x3_fb = w + l x2``, ``w' = (a22 - l a12) x3_fb + (a21 - l a11) x2 + (b2o - l b1o) vc``.
    """

    Ao: Array
    bo: Array
    pole: float
    l: float

    @property
    def achieved_pole(self) -> float:
        a12, a22 = self.Ao[0, 1], self.Ao[1, 1]
        return float(a22 - self.l * a12)


def full_order_observer(Ao: ArrayLike, bo: ArrayLike, co: ArrayLike, poles: ArrayLike,
                        name: str = "observer") -> FullOrderObserver:
    """Full-order observer gain ``K`` with ``eig(Ao - K co) = poles`` (by duality).

    Raises :class:`DesignError` when ``(Ao, co)`` is not observable.
    """
    Ao = np.atleast_2d(np.asarray(Ao, dtype=float))
    co = np.asarray(co, dtype=float).ravel()
    if not _is_full_rank(ctrb(Ao.T, co).T):  # observability matrix
        raise DesignError(f"{name}: the inner loop is not observable from x2, so no observer exists")
    K = place_siso(Ao.T, co, np.asarray(poles, dtype=complex), name)
    return FullOrderObserver(_frozen(Ao), _frozen(np.asarray(bo, dtype=float).ravel()), _frozen(co),
                             sorted_poles(poles), _frozen(K))


def reduced_order_observer(Ao: ArrayLike, bo: ArrayLike, pole: float,
                           name: str = "reduced-order observer") -> ReducedOrderObserver:
    """Reduced-order observer of the second state of a 2-state system whose first state is measured.

    The observer pole is ``a22 - l a12``, so ``l = (a22 - pole) / a12``; it exists only when
    ``a12 != 0`` (the second state is observable through the first).
    """
    Ao = np.atleast_2d(np.asarray(Ao, dtype=float))
    if Ao.shape != (2, 2):
        raise DesignError(f"{name}: Ao must be 2 x 2, got shape {Ao.shape}")
    a12, a22 = float(Ao[0, 1]), float(Ao[1, 1])
    if abs(a12) <= RANK_RCOND * max(1.0, float(np.max(np.abs(Ao)))):
        raise DesignError(f"{name}: a12 = {a12:g}, so x3 is not observable from x2")
    p = float(np.real(pole))
    l_gain = (a22 - p) / a12
    return ReducedOrderObserver(_frozen(Ao), _frozen(np.asarray(bo, dtype=float).ravel()), p, l_gain)


class _NestedGains:
    """What a nested design (continuous, or discrete in nestedctl.discrete) reads off its two loops."""

    inner: Any
    outer: Any

    @property
    def L1v(self) -> float:
        return float(self.inner.L1[0])

    @property
    def L2v(self) -> float:
        return float(self.inner.L2)

    @property
    def reference_model(self) -> control.StateSpace:
        """The nested system's reference model from r to y: the outer loop's (eq. 11; for a discrete
        design, dt = T and the state [x1, x2, x3, xa])."""
        return self.outer.reference_model


@dataclass(frozen=True)
class NestedDesign(_NestedGains):
    """The nested tracking system of Sec. III.

    Attributes
    ----------
    alpha, beta, ts, tsv, tso : the design model and settling times (s).
    inner : velocity loop design (plant ``A = -alpha``, ``b = beta``, ``c = 1``): ``L1v``, ``L2v``.
    A1, b1, c1 : the inner loop as the outer loop's plant, state [x1, x2, x3] (eqs. 9-10).
    outer : position loop on (A1, b1, c1), poles ``[s2/Tsv, s2/Ts]``: ``L1`` (3), ``L2``;
        its reference model is eq. (11).
    observer : full-order observer, ``eig(Ao - K co) = s2/Tso`` (eqs. 12-13).
    reduced : reduced-order observer, pole ``s1/Tso``.
    """

    alpha: float
    beta: float
    ts: float
    tsv: float
    tso: float
    inner: TrackingDesign
    A1: Array
    b1: Array
    c1: Array
    outer: TrackingDesign
    observer: FullOrderObserver
    reduced: ReducedOrderObserver

    @property
    def plant(self) -> control.StateSpace:
        """The design model, the cart of eq. (6) with ``alpha`` and ``beta``, as a python-control
        ``StateSpace`` from u to y (state [x1, x2]): the plant the nested loops are designed for."""
        import control  # noqa: PLC0415 - python-control costs more start-up than numpy, pandas and matplotlib together; a sweep needs no StateSpace

        A, b, c = plant_matrices(self.alpha, self.beta)
        return control.ss(A, b.reshape(-1, 1), c.reshape(1, -1), 0.0)

    @property
    def inner_loop(self) -> control.StateSpace:
        """The closed inner velocity loop as a ``StateSpace`` from the commanded velocity vc to v."""
        return self.inner.reference_model

    def controller(self, system: str = "nested-reduced") -> control.StateSpace:
        """One nested architecture's controller as a ``StateSpace`` from (r, y, v) to u.

        ``system`` is nested-measured (state xa, x3), nested-observer (xa, x3 and the full-order
        observer's two states) or nested-reduced (xa, x3 and the reduced-order observer's w).
        See :func:`nestedctl.controllers.controller_block`.
        """
        return controller_block(system, self).statespace()


def nested_design(alpha: float = PAPER_ALPHA, beta: float = PAPER_BETA, ts: float = PAPER_TS,
                  tsv: float | None = None, tso: float | None = None,
                  pole_source: PoleSource = "table") -> NestedDesign:
    """Design the nested tracking system (inner loop, outer loop, both observers).

    Parameters
    ----------
    alpha, beta : float
        Linear design model of eq. (6) (viscous friction ``alpha``, input gain ``beta``).
    ts : float
        Outer-loop (position) settling time ``Ts`` in s.
    tsv : float, optional
        Inner-loop (velocity) settling time ``Tsv`` in s; default ``Ts / 4``. Must be < ``Ts``.
    tso : float, optional
        Observer settling time ``Tso`` in s; default ``Tsv / 3``. Must be < ``Tsv``.

    Examples
    --------
    >>> d = nested_design(tsv=0.25)
    >>> round(d.L1v, 4), round(d.L2v, 4)
    (23.9415, 269.5681)
    """
    _A, _, _ = plant_matrices(alpha, beta)
    alpha, beta = float(alpha), float(beta)
    ts = check_settling_time("ts", ts)
    tsv = ts * PAPER_TSV_RATIO if tsv is None else check_settling_time("tsv", tsv)
    if tsv >= ts:
        raise DesignError(f"tsv: {tsv:g} must be smaller than ts ({ts:g})")
    tso = tsv * PAPER_TSO_RATIO if tso is None else check_settling_time("tso", tso)
    if tso >= tsv:
        raise DesignError(f"tso: {tso:g} must be smaller than tsv ({tsv:g})")
    _check_range(alpha, ts, tsv, tso, pole_source, beta)

    s2v = bessel_poles(2, tsv, pole_source)
    inner = integral_tracking([[-alpha]], [beta], [1.0], s2v, name="inner velocity loop")
    L1v, L2v = float(inner.L1[0]), inner.L2
    # eq. (9)/(10) with the corrected -(alpha + beta L1v)
    A1 = np.array([[0.0, 1.0, 0.0],
                   [0.0, -(alpha + beta * L1v), beta * L2v],
                   [0.0, -1.0, 0.0]])
    b1 = np.array([0.0, 0.0, 1.0])
    c1 = np.array([1.0, 0.0, 0.0])
    outer_poles = np.concatenate([s2v, bessel_poles(2, ts, pole_source)])
    outer = integral_tracking(A1, b1, c1, outer_poles, name="outer position loop")  # eq. (11)
    # eq. (12) with the corrected beta L2v; eq. (13) with the corrected K co
    Ao = A1[1:, 1:]
    bo = np.array([0.0, 1.0])
    co = np.array([1.0, 0.0])
    observer = full_order_observer(Ao, bo, co, bessel_poles(2, tso, pole_source), name="full-order observer")
    reduced = reduced_order_observer(Ao, bo, float(np.real(bessel_poles(1, tso, pole_source)[0])))
    return NestedDesign(alpha, beta, ts, tsv, tso, inner, _frozen(A1), _frozen(b1), _frozen(c1),
                        outer, observer, reduced)


# --- many designs at once (Monte Carlo draws) -------------------------------------------------------
# standard_designs and nested_designs design many models (alpha, beta) for the same settling times in
# one pass of stacked numpy operations: the operations of the functions above, on stacks of matrices
# (matmul, solve and eigvals of a stack run the same BLAS/LAPACK routine on each matrix, so the gains
# agree with the one-at-a-time ones, to the last bit on numpy 2.4; tests/test_i21_mcdesign.py checks
# them to BATCH_RTOL and the placed eigenvalues to POLE_RTOL). A model that a check refuses, or whose
# poles the batch does not place, is designed on its own by the function above: the same result, or
# the same DesignError.

#: Relative agreement of a design of the batch with the one-at-a-time design (tests).
BATCH_RTOL = 1e-12

Result = Any  # a design, or the DesignError that its one-at-a-time design raises
Mask = NDArray[np.bool_]


def _sorted_rows(z: CArray) -> CArray:
    """:func:`sorted_poles` of each row of a stack of pole sets."""
    order = np.lexsort((np.round(z.imag, 9), np.round(z.real, 9)), axis=-1)
    return np.take_along_axis(z, order, axis=-1)


def _full_rank_rows(m: Array) -> Mask:
    """:func:`_is_full_rank` of each matrix of a stack."""
    norms = np.linalg.norm(m, axis=-2)
    ok = np.all(np.isfinite(norms), axis=-1) & np.all(norms != 0.0, axis=-1)
    out = np.zeros(len(m), dtype=bool)
    if np.any(ok):
        s = np.linalg.svd(m[ok] / norms[ok][:, None, :], compute_uv=False)
        out[ok] = s[:, -1] > RANK_RCOND * s[:, 0]
    return out


def _ctrb_rows(a: Array, b: Array) -> Array:
    """:func:`ctrb` of each (a, b) of a stack: (N, n, n)."""
    cols = [b]
    for _ in range(a.shape[-1] - 1):
        cols.append((a @ cols[-1][..., None])[..., 0])
    return np.stack(cols, axis=-1)


def _place_rows(a: Array, b: Array, poles: CArray) -> tuple[Array, Mask]:
    """:func:`place_siso` (Ackermann's formula and its checks) for a stack ``a`` (N, n, n), ``b`` (N, n)
    and one pole set: the gains (N, n) and which rows were placed (the others are left to place_siso)."""
    n_rows, n = b.shape
    k = np.zeros((n_rows, n))
    ok = np.all(np.isfinite(a), axis=(1, 2)) & np.all(np.isfinite(b), axis=1)
    if poles.size != n or not np.all(np.isfinite(poles)):
        return k, np.zeros(n_rows, dtype=bool)
    ok[ok] = _full_rank_rows(_ctrb_rows(a[ok], b[ok]))
    if not np.any(ok):
        return k, ok
    a_ok, b_ok = (a, b) if np.all(ok) else (a[ok], b[ok])
    phi = np.zeros_like(a_ok)
    for c in np.real(np.poly(poles)):  # _ackermann, on the stack
        phi = phi @ a_ok + c * np.eye(n)
    e_n = np.zeros((len(a_ok), n, 1))
    e_n[:, -1] = 1.0
    with np.errstate(all="ignore"):
        x = np.linalg.solve(_ctrb_rows(a_ok, b_ok).transpose(0, 2, 1), e_n)[..., 0]
        gains = (x[:, None, :] @ phi)[:, 0, :]
    placed = np.all(np.isfinite(gains), axis=1)
    if np.any(placed):  # _check_poles_achieved, on the stack
        req = sorted_poles(poles)
        scale = max(1.0, float(np.max(np.abs(req))))
        m = max(int(np.sum(np.abs(req - z) <= 1e-9 * scale)) for z in req)
        tol = max(POLE_RTOL, 10.0 * float(np.finfo(float).eps) ** (1.0 / m)) * scale
        closed = a_ok[placed] - b_ok[placed][:, :, None] * gains[placed][:, None, :]
        ach = _sorted_rows(np.linalg.eigvals(closed).astype(complex))
        placed[placed] = np.max(np.abs(ach - req), axis=1) <= tol
    k[ok] = gains
    ok[ok] = placed
    return k, ok


def _tracking_rows(A: Array, b: Array, c: Array, poles: CArray) -> tuple[dict[str, Array], Mask]:
    """:func:`integral_tracking` for a stack of plants ``A`` (N, n, n), ``b`` (N, n), one ``c`` and one
    pole set: the stacked L1, L2 and Ar, and which rows were placed."""
    n_rows, n = b.shape
    Ad = np.zeros((n_rows, n + 1, n + 1))
    Ad[:, :n, :n] = A
    Ad[:, n, :n] = -c
    bd = np.zeros((n_rows, n + 1))
    bd[:, :n] = b
    Ld, ok = _place_rows(Ad, bd, poles)
    L1, L2 = Ld[:, :n], -Ld[:, n]
    Ar = np.zeros((n_rows, n + 1, n + 1))
    Ar[:, :n, :n] = A - b[:, :, None] * L1[:, None, :]
    Ar[:, :n, n] = b * L2[:, None]
    Ar[:, n, :n] = -c
    return {"L1": L1, "L2": L2, "Ar": Ar}, ok


def _frozen_poles(p: ArrayLike) -> CArray:
    """:func:`sorted_poles`, read-only (one array shared by the designs of a batch)."""
    out = sorted_poles(p)
    out.setflags(write=False)
    return out


def _rows(stack: Array) -> list[Array]:
    """The rows of a stack as read-only arrays: one shared array if all rows are equal (the parts of a
    design that the drawn value does not enter), else views of one read-only copy (small per row)."""
    if len(stack) and np.array_equal(stack, np.broadcast_to(stack[:1], stack.shape)):
        return [_frozen(stack[0])] * len(stack)
    return list(_frozen(stack))


def _trackings(A: list[Array], b: list[Array], c: Array, poles: CArray, got: dict[str, Array],
               sel: Mask) -> list[TrackingDesign]:
    """The TrackingDesign of each selected row of :func:`_tracking_rows` (integral_tracking's fields)."""
    n = c.size
    br = np.zeros(n + 1)
    br[n] = 1.0
    cf, pf = _frozen(c), _frozen_poles(poles)
    brf, crf = _frozen(br), _frozen(np.concatenate([c, [0.0]]))
    rows = zip(A, b, _rows(got["L1"][sel]), got["L2"][sel].tolist(), _rows(got["Ar"][sel]), strict=True)
    return [TrackingDesign(a_, b_, cf, pf, l1, l2, ar, brf, crf) for a_, b_, l1, l2, ar in rows]


def _model_rows(alpha: ArrayLike, beta: ArrayLike, times: tuple[float, float | None, float | None],
                source: PoleSource) -> tuple[Array, Array, Mask, tuple[float, float, float]]:
    """The models as float arrays, which rows pass every check of the one-at-a-time design (the settling
    times' checks, common to all rows, are made once), and the times resolved as nested_design does."""
    try:
        a, b = np.asarray(alpha, dtype=float).ravel(), np.asarray(beta, dtype=float).ravel()
    except (TypeError, ValueError):  # not numbers: each one refused by the one-at-a-time design
        a, b = np.asarray(alpha, dtype=object).ravel(), np.asarray(beta, dtype=object).ravel()
        return a, b, np.zeros(a.size, dtype=bool), (0.0, 0.0, 0.0)
    ok = np.zeros(a.size, dtype=bool)
    try:
        ts = check_settling_time("ts", times[0])
        tsv = ts * PAPER_TSV_RATIO if times[1] is None else check_settling_time("tsv", times[1])
        tso = tsv * PAPER_TSO_RATIO if times[2] is None else check_settling_time("tso", times[2])
        if not tso < tsv < ts or design_range_problems(0.0, ts, tsv, tso, source):
            return a, b, ok, (ts, tsv, tso)
    except DesignError:
        return a, b, ok, (0.0, 0.0, 0.0)
    with np.errstate(all="ignore"):
        ok = (np.isfinite(a) & (a > 0) & np.isfinite(b) & (b >= BETA_RANGE[0]) & (b <= BETA_RANGE[1])
              & (a <= MAX_LOOP_POLE) & ~(a * ts > MAX_ALPHA_TS))
    return a, b, ok, (ts, tsv, tso)


def _given(x: ArrayLike) -> list[Any]:
    """The values as given (Python numbers, for the one-at-a-time design's messages)."""
    return np.asarray(x).ravel().tolist() if isinstance(x, np.ndarray) else list(np.ravel(np.asarray(x, dtype=object)))


def _fill(out: list[Result], ok: Mask, one: Callable[[int], Any]) -> list[Result]:
    """Design each row that the batch did not on its own: its design, or the DesignError it raises."""
    for i in np.flatnonzero(~ok).tolist():
        try:
            out[i] = one(i)
        except DesignError as exc:
            out[i] = exc
    return out


def standard_designs(alpha: ArrayLike, beta: ArrayLike, ts: float = PAPER_TS,
                     pole_source: PoleSource = "table") -> list[Result]:
    """:func:`standard_design` of each model (``alpha[i]``, ``beta[i]``) for one settling time, in one
    batch: each item the design standard_design gives, or the DesignError it raises."""
    a, b, ok, (ts_, _, _) = _model_rows(alpha, beta, (ts, None, None), pole_source)
    out: list[Result] = [None] * a.size
    idx = np.flatnonzero(ok)
    if idx.size:
        A = np.zeros((idx.size, 2, 2))
        A[:, 0, 1] = 1.0
        A[:, 1, 1] = -a[idx]
        bb = np.zeros((idx.size, 2))
        bb[:, 1] = b[idx]
        c = np.array([1.0, 0.0])
        poles = bessel_poles(3, ts_, pole_source)
        got, placed = _tracking_rows(A, bb, c, poles)
        for i, d in zip(idx[placed].tolist(), _trackings(_rows(A[placed]), _rows(bb[placed]), c, poles, got,
                                                          placed), strict=True):
            out[i] = d
        ok[idx[~placed]] = False
    ga, gb = _given(alpha), _given(beta)
    return _fill(out, ok, lambda i: standard_design(ga[i], gb[i], ts, pole_source))


def nested_designs(alpha: ArrayLike, beta: ArrayLike, ts: float = PAPER_TS, tsv: float | None = None,
                   tso: float | None = None, pole_source: PoleSource = "table") -> list[Result]:
    """:func:`nested_design` of each model (``alpha[i]``, ``beta[i]``) for one set of settling times, in
    one batch: each item the design nested_design gives, or the DesignError it raises."""
    a, b, ok, (ts_, tsv_, tso_) = _model_rows(alpha, beta, (ts, tsv, tso), pole_source)
    out: list[Result] = [None] * a.size
    idx = np.flatnonzero(ok)
    if idx.size:
        al, be, n = a[idx], b[idx], idx.size
        s2v = bessel_poles(2, tsv_, pole_source)
        A_in, b_in, c_in = -al[:, None, None], be[:, None], np.array([1.0])  # the inner velocity loop
        inner, ok_in = _tracking_rows(A_in, b_in, c_in, s2v)
        L1v, L2v = inner["L1"][:, 0], inner["L2"]
        A1 = np.zeros((n, 3, 3))  # eq. (9)/(10)
        A1[:, 0, 1] = 1.0
        A1[:, 1, 1] = -(al + be * L1v)
        A1[:, 1, 2] = be * L2v
        A1[:, 2, 1] = -1.0
        b1, c1 = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
        outer_poles = np.concatenate([s2v, bessel_poles(2, ts_, pole_source)])
        outer, ok_out = _tracking_rows(A1, np.broadcast_to(b1, (n, 3)), c1, outer_poles)
        Ao, bo, co = A1[:, 1:, 1:], np.array([0.0, 1.0]), np.array([1.0, 0.0])
        co_n = np.broadcast_to(co, (n, 2))
        observable = _full_rank_rows(_ctrb_rows(Ao.transpose(0, 2, 1), co_n).transpose(0, 2, 1))
        obs_poles = bessel_poles(2, tso_, pole_source)
        K, ok_obs = _place_rows(Ao.transpose(0, 2, 1), co_n, obs_poles)
        a12, a22 = Ao[:, 0, 1], Ao[:, 1, 1]
        p = float(np.real(bessel_poles(1, tso_, pole_source)[0]))
        with np.errstate(all="ignore"):
            ok_red = ~(np.abs(a12) <= RANK_RCOND * np.maximum(1.0, np.max(np.abs(Ao), axis=(1, 2))))
            l_gain = (a22 - p) / a12
        g = ok_in & ok_out & observable & ok_obs & ok_red
        ok[idx[~g]] = False
        m = int(np.sum(g))
        inners = _trackings(_rows(A_in[g]), _rows(b_in[g]), c_in, s2v, inner, g)
        A1s, b1f, c1f = _rows(A1[g]), _frozen(b1), _frozen(c1)
        outers = _trackings(A1s, [b1f] * m, c1, outer_poles, outer, g)
        Aos, bof, cof, obs_sorted = _rows(Ao[g]), _frozen(bo), _frozen(co), _frozen_poles(obs_poles)
        for j, (i, k, l_) in enumerate(zip(idx[g].tolist(), _rows(K[g]), l_gain[g].tolist(), strict=True)):
            out[i] = NestedDesign(float(a[i]), float(b[i]), ts_, tsv_, tso_, inners[j], A1s[j], b1f, c1f, outers[j],
                                  FullOrderObserver(Aos[j], bof, cof, obs_sorted, k),
                                  ReducedOrderObserver(Aos[j], bof, p, l_))
    ga, gb = _given(alpha), _given(beta)
    return _fill(out, ok, lambda i: nested_design(ga[i], gb[i], ts, tsv, tso, pole_source))
