"""Discrete-time design: the paper's designs for a controller sampled at period T.

Following Vaccaro's *Digital Control* (the paper's reference [2]) and SPEC.md ("Direct discrete
design"): the design model (6) is discretized with a zero-order hold, the integrators are
discrete, and the continuous Bessel poles ``s`` that :mod:`nestedctl.design` places are mapped by
``z = exp(s T)`` and placed for the standard loop, the inner (velocity) and outer (position)
loops and both observers of the velocity integrator x3.

Conventions (every difference equation at the sample instants ``t = k T``):

- plant (ZOH, exact for the linear model): ``x[k+1] = Phi x[k] + Gam u[k]``, ``x = [x1, x2]``;
- integrators: ``xa[k+1] = xa[k] + T (r[k] - y[k])`` and ``x3[k+1] = x3[k] + T (vc[k] - v[k])``.
  The factor T makes xa (m s) and x3 (m) the sampled counterparts of the continuous
  integrators, so the gains ``L1, L2, L1v, L2v, l`` tend to the continuous design's as T -> 0.
  (SPEC.md writes ``xa[k+1] = xa[k] + r[k] - y[k]``: the same loop with xa scaled by 1/T and L2
  by T.)
- control: ``u[k] = -L1 x[k] + L2 xa[k]`` (standard), ``u[k] = -L1v v[k] + L2v x3[k]`` and
  ``vc[k] = -L1 [y[k], v[k], x3_fb[k]] + L2 xa[k]`` (nested): u[k] uses y[k] and v[k] of the
  same instant (the controllers' D is not zero);
- full-order observer (prediction form): ``o[k+1] = (Ao - K co) o[k] + bo vc[k] + K v[k]``,
  ``x3_fb = o2``; reduced-order observer: ``x3_fb = w + l v``,
  ``w[k+1] = (a22 - l a12) x3_fb + (a21 - l a11) v + (b2o - l b1o) vc``, with ``Ao, bo`` the
  discrete inner loop's (x2, x3) block -- the continuous forms of :mod:`nestedctl.design` with
  the discrete matrices.

Numerically, the placement is done in the delta form ``(z - 1) / T`` (design model
``(Phi - I) / T``, ``Gam / T``, poles ``(exp(s T) - 1) / T``), which tends to the continuous
problem as T -> 0 and so stays as well conditioned as the continuous design for short sample
periods. With the T-scaled integrators, the delta-form design model is exactly eq. (4), so
:func:`nestedctl.design.integral_tracking` places it.
"""

from __future__ import annotations

import contextvars
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nestedctl import controllers
from nestedctl.catalog import ARCHITECTURES as SYSTEMS
from nestedctl.catalog import CONTROLLER_STATES, METHODS, PAPER_ALPHA, PAPER_BETA, PAPER_TS, TRANSFORMED_STATE_METHODS
from nestedctl.design import (
    FullOrderObserver,
    NestedDesign,
    ReducedOrderObserver,
    TrackingDesign,
    _NestedGains,
    full_order_observer,
    integral_tracking,
    nested_design,
    reduced_order_observer,
    sorted_poles,
    standard_design,
)
from nestedctl.errors import DesignError
from nestedctl.poles import PoleSource, bessel_poles, check_positive

if TYPE_CHECKING:
    import control

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

#: The controllers' inputs and output, with units.
INPUTS: tuple[tuple[str, str], ...] = (("r", "m"), ("y", "m"), ("v", "m/s"))
OUTPUTS: tuple[tuple[str, str], ...] = (("u", "V"),)
#: What each controller state is (see :func:`state_meaning`).
STATE_MEANING: dict[str, str] = {
    "xa": "position-error integrator, xa[k+1] = xa[k] + T (r[k] - y[k]) (m s)",
    "x3": "velocity integrator, x3[k+1] = x3[k] + T (vc[k] - v[k]) (m)",
    "o1": "the full-order observer's estimate of x2 (m/s)",
    "o2": "the full-order observer's estimate of x3 (m)",
}


def state_meaning(state: str, system: str, method: str | None = None) -> str:
    """What a controller state is, for the discrete design (``method`` None) or a continuous
    controller discretized by ``method``."""
    if state == "o1" and system == "nested-reduced":
        text = "the reduced-order observer's w = x3_fb - l v (m)"
    elif method is None:
        text = STATE_MEANING.get(state, "")
    else:
        text = {"xa": "position-error integrator xa' = r - y (m s)", "x3": "velocity integrator x3' = vc - v (m)"
                }.get(state, STATE_MEANING.get(state, ""))
    if method is not None:
        text += f" of the continuous controller, discretized by {method}"
        if method in TRANSFORMED_STATE_METHODS:
            text += " (a transformed state)"
    return text
#: An s-pole aliases when |Im(s)| T reaches this (the z-pole then stands for a slower s-pole).
ALIAS_LIMIT = math.pi
#: The slowest pole's |s| T at least this: below it, z = exp(s T) is 1 to within 1e-9 and the
#: shift-form matrices (A = I + T ...) keep too few digits of the dynamics.
MIN_POLE_T = 1e-9


def check_sample_period(T: float, name: str = "sample_period") -> float:
    """Return ``T`` as a float if it is a positive finite number of seconds, else raise DesignError."""
    return check_positive(name, T, " of seconds")


def z_poles(s: ArrayLike, T: float) -> CArray:
    """The z-plane poles ``exp(s T)`` of continuous poles ``s`` (sorted)."""
    return sorted_poles(np.exp(np.asarray(s, dtype=complex) * T))


def _delta(s: ArrayLike, T: float) -> CArray:
    """``(exp(s T) - 1) / T``, accurate for small ``s T`` (expm1)."""
    s = np.asarray(s, dtype=complex)
    x = s * T
    # expm1 for complex x: exp(a) (cos b + i sin b) - 1 = expm1(a) cos b - 2 sin^2(b/2) + i exp(a) sin b
    a, b = x.real, x.imag
    re = np.expm1(a) * np.cos(b) - 2.0 * np.sin(b / 2.0) ** 2
    im = np.exp(a) * np.sin(b)
    return np.asarray((re + 1j * im) / T, dtype=complex)


def _zoh_delta(alpha: float, beta: float, T: float) -> tuple[Array, Array]:
    """The ZOH discretization of model (6) in delta form: ``((Phi - I) / T, Gam / T)``, closed form.

    ``Phi = [[1, e1/alpha], [0, 1 - e1]]``, ``Gam = beta [(T - e1/alpha)/alpha, e1/alpha]`` with
    ``e1 = 1 - exp(-alpha T)`` (from expm1; the first entry of Gam by its series for small alpha T).
    """
    x = alpha * T
    e1 = -math.expm1(-x)
    # (x - e1) / x^2 = 1/2 - x/6 + x^2/24 - ... (alternating; error below x^9/11!)
    f = sum((-x) ** k / math.factorial(k + 2) for k in range(9)) if x < 0.1 else (x - e1) / x**2
    g = e1 / x if x > 1e-200 else 1.0 - x / 2.0  # (1 - exp(-x)) / x, also where x is subnormal
    Pd = np.array([[0.0, g], [0.0, -e1 / T]])
    Gd = np.array([beta * T * f, beta * g])
    return Pd, Gd


def zoh_plant(alpha: float, beta: float, T: float) -> tuple[Array, Array]:
    """``(Phi, Gam)``: the design model (6) discretized by a zero-order hold at period ``T``."""
    alpha = check_positive("alpha", alpha)
    beta = check_positive("beta", beta)
    T = check_sample_period(T)
    Pd, Gd = _zoh_delta(alpha, beta, T)
    return np.eye(2) + T * Pd, T * Gd


def _check_aliasing(s: ArrayLike, T: float, what: str) -> None:
    s = np.asarray(s, dtype=complex)
    slowest = float(np.min(np.abs(s)))
    if slowest * T < MIN_POLE_T:
        raise DesignError(
            f"sample_period: {T:g} s is too short for the {what} poles: the slowest, |s| = {slowest:.4g} 1/s, has "
            f"|s| T = {slowest * T:.3g} < {MIN_POLE_T:g}, so z = exp(s T) is 1 to double precision "
            f"(sample_period >= {MIN_POLE_T / slowest:.3g} s)")
    worst = float(np.max(np.abs(s.imag) * T))
    if worst >= ALIAS_LIMIT:
        fastest = s[int(np.argmax(np.abs(s.imag)))]
        need = ALIAS_LIMIT / abs(fastest.imag)
        raise DesignError(
            f"sample_period: {T:g} s is too long for the {what} poles: s = {fastest.real:.4g}{fastest.imag:+.4g}j 1/s "
            f"has |Im(s)| T = {worst:.3g} >= pi, so z = exp(s T) would stand for a slower pole "
            f"(sample_period < {need:.3g} s)")


def _frozen(a: ArrayLike) -> Array:
    out: Array = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


def _placing(T: float, what: str, fn: Any, *args: Any) -> Any:
    """Call a delta-form placement; a failure is the sample period's (the continuous design placed)."""
    try:
        return fn(*args)
    except DesignError as exc:
        raise DesignError(f"sample_period: {T:g} s does not allow the {what} design: {exc}") from None


@dataclass(frozen=True)
class DiscreteTrackingDesign:
    """A discrete integral tracking design and its discrete reference model.

    Attributes
    ----------
    T : sample period (s).
    A, b, c : ZOH-discretized plant ``x[k+1] = A x[k] + b u[k]``, ``y = c x`` (A n x n).
    s_poles : the continuous poles mapped (n + 1).  poles : requested z-poles ``exp(s_poles T)``.
    L1 : state-feedback gain (n).  L2 : integrator gain; ``u = -L1 x + L2 xa``,
        ``xa[k+1] = xa[k] + T (r - y)``.
    Ar, br, cr : discrete reference model, the closed loop from r[k] to y[k] at the sample
        instants, state ``[x, xa]`` (so state 0 is the position for the position loops).
    """

    T: float
    A: Array
    b: Array
    c: Array
    s_poles: CArray
    poles: CArray
    L1: Array
    L2: float
    Ar: Array
    br: Array
    cr: Array

    @property
    def achieved_poles(self) -> CArray:
        """Eigenvalues of the discrete reference model (z-plane)."""
        return sorted_poles(np.linalg.eigvals(self.Ar))

    @property
    def reference_model(self) -> control.StateSpace:
        """The discrete reference model as a python-control ``StateSpace`` (dt = T) from r to y."""
        import control  # noqa: PLC0415 - python-control costs more start-up than numpy, pandas and matplotlib together; a sweep needs no StateSpace

        n = self.A.shape[0]
        states = ["x1", "x2", "xa"] if n == 2 else ["x1", "x2", "x3", "xa"] if n == 3 else \
            [f"x{i + 1}" for i in range(n)] + ["xa"]
        return control.ss(self.Ar, self.br.reshape(-1, 1), self.cr.reshape(1, -1), 0.0, dt=self.T,
                          inputs=["r"], outputs=["y"], states=states)

    @property
    def plant(self) -> control.StateSpace:
        """The ZOH-discretized plant as a ``StateSpace`` (dt = T) from u to y."""
        import control  # noqa: PLC0415 - python-control costs more start-up than numpy, pandas and matplotlib together; a sweep needs no StateSpace

        return control.ss(self.A, self.b.reshape(-1, 1), self.c.reshape(1, -1), 0.0, dt=self.T)

    def controller(self, system: str = "standard", recorded: bool = False) -> control.StateSpace:
        """The standard system's discrete controller, a ``StateSpace`` (dt = T) from (r, y, v) to u.

        State ``xa``: ``xa[k+1] = xa[k] + T (r[k] - y[k])``, ``u[k] = -L1 [y[k], v[k]] + L2 xa[k]``.
        Only for the position plant of eq. (6). With ``recorded``, two more outputs, ``x3`` and
        ``x3fb``, both xa here (the layout of the engine's controller blocks).
        """
        if system != "standard":
            raise DesignError(f"system: {system!r} is not the standard system; a nested system needs "
                              "discrete_nested_design")
        if self.A.shape != (2, 2):
            raise DesignError("system: the standard controller is defined for the position plant (6) only")
        T = self.T
        C, D = np.array([[self.L2]]), np.array([[0.0, -self.L1[0], -self.L1[1]]])
        if recorded:
            C, D = np.vstack([C, [[1.0]], [[1.0]]]), np.vstack([D, np.zeros((2, 3))])
        return _ss(np.array([[1.0]]), np.array([[T, -T, 0.0]]), C, D, T, "standard")


def _discrete_tracking(Pd: Array, Gd: Array, c: Array, s: CArray, T: float, name: str) -> DiscreteTrackingDesign:
    """Place ``exp(s T)`` for the plant with delta-form matrices ``Pd = (Phi - I)/T``, ``Gd = Gam/T``."""
    dd = _placing(T, name, integral_tracking, Pd, Gd, c, _delta(s, T), name)
    n = Pd.shape[0]
    return DiscreteTrackingDesign(
        T, _frozen(np.eye(n) + T * Pd), _frozen(T * Gd), _frozen(c), sorted_poles(s), z_poles(s, T),
        _frozen(dd.L1), float(dd.L2), _frozen(np.eye(n + 1) + T * dd.Ar), _frozen(T * dd.br), _frozen(dd.cr))


def discrete_standard_design(alpha: float = PAPER_ALPHA, beta: float = PAPER_BETA, ts: float = PAPER_TS,
                             T: float = 0.001, pole_source: PoleSource = "table") -> DiscreteTrackingDesign:
    """The standard tracking system designed for sample period ``T``: z-poles ``exp(s3 T / Ts)``.

    Raises :class:`DesignError` for the continuous design's bad inputs (same messages as
    :func:`nestedctl.design.standard_design`), for a bad ``T`` and for a ``T`` too long for the poles.

    Examples
    --------
    >>> d = discrete_standard_design(T=0.001)
    >>> bool(np.allclose(d.achieved_poles, d.poles))
    True
    """
    cont = standard_design(alpha, beta, ts, pole_source)
    return _standard_from(cont, float(alpha), float(beta), check_sample_period(T))


def _standard_from(cont: TrackingDesign, alpha: float, beta: float, T: float) -> DiscreteTrackingDesign:
    _check_aliasing(cont.poles, T, "standard loop's")
    Pd, Gd = _zoh_delta(alpha, beta, T)
    return _discrete_tracking(Pd, Gd, np.array([1.0, 0.0]), cont.poles, T, "standard loop")


@dataclass(frozen=True)
class DiscreteNestedDesign(_NestedGains):
    """The nested tracking system of Sec. III designed for sample period ``T``.

    Attributes
    ----------
    alpha, beta, ts, tsv, tso, T : the design model, settling times and sample period (s).
    continuous : the continuous design whose poles are mapped.
    inner : velocity loop on the ZOH velocity plant (``A = exp(-alpha T)``), z-poles
        ``exp(s2 T / Tsv)``: ``L1v``, ``L2v``.
    A1, b1, c1 : the discrete inner loop as the outer loop's plant, state [x1, x2, x3], input vc.
    outer : position loop on (A1, b1, c1), z-poles ``exp([s2/Tsv, s2/Ts] T)``: ``L1`` (3), ``L2``;
        its reference model (state [x1, x2, x3, xa]) is the nested systems' discrete reference model.
    observer : full-order prediction observer, ``eig(Ao - K co) = exp(s2 T / Tso)``.
    reduced : reduced-order observer, pole ``exp(s1 T / Tso)``.
    """

    alpha: float
    beta: float
    ts: float
    tsv: float
    tso: float
    T: float
    continuous: NestedDesign
    inner: DiscreteTrackingDesign
    A1: Array
    b1: Array
    c1: Array
    outer: DiscreteTrackingDesign
    observer: FullOrderObserver
    reduced: ReducedOrderObserver
    observer_s_poles: CArray
    reduced_s_pole: float

    @property
    def Ar(self) -> Array:
        return self.outer.Ar

    @property
    def br(self) -> Array:
        return self.outer.br

    @property
    def cr(self) -> Array:
        return self.outer.cr

    def controller(self, system: str = "nested-reduced", recorded: bool = False) -> control.StateSpace:
        """One nested architecture's discrete controller, a ``StateSpace`` (dt = T) from (r, y, v) to u.

        States: nested-measured ``[xa, x3]``; nested-observer ``[xa, x3, o1, o2]`` (the full-order
        observer's estimates of x2 and x3); nested-reduced ``[xa, x3, o1]`` (o1 = w). The x3 fed to
        the outer loop is x3 itself, o2, or ``o1 + l v``. See the module docstring. With
        ``recorded``, two more outputs: ``x3`` and ``x3fb``, the x3 fed to the outer loop.
        """
        if system not in SYSTEMS[1:]:
            raise DesignError(f"system: {system!r} must be one of {', '.join(SYSTEMS[1:])} for a nested design")
        return _nested_controller(self, system, recorded)


def _nested_controller(d: DiscreteNestedDesign, system: str, recorded: bool = False) -> control.StateSpace:
    """Rows over q = [xa, x3, o1, o2, r, y, v]; the controller's states are the first ones used."""
    T = d.T
    IXA, IX3, IO1, IO2, IR, IY, IV = range(7)
    L1, L2 = d.outer.L1, d.outer.L2
    fb = np.zeros(7)  # the x3 fed to the outer loop
    if system == "nested-measured":
        fb[IX3] = 1.0
    elif system == "nested-observer":
        fb[IO2] = 1.0
    else:
        fb[IO1], fb[IV] = 1.0, d.reduced.l
    vc = -L1[0] * _e(IY) - L1[1] * _e(IV) - L1[2] * fb + L2 * _e(IXA)
    u = -d.L1v * _e(IV) + d.L2v * _e(IX3)
    rows = {IXA: _e(IXA) + T * (_e(IR) - _e(IY)),  # xa[k+1] = xa + T (r - y)
            IX3: _e(IX3) + T * (vc - _e(IV))}  # x3[k+1] = x3 + T (vc - v)
    if system == "nested-observer":
        obs = d.observer  # o[k+1] = (Ao - K co) o + bo vc + K v
        F = obs.Ao - np.outer(obs.K, obs.co)
        for i, row in enumerate((IO1, IO2)):
            rows[row] = F[i, 0] * _e(IO1) + F[i, 1] * _e(IO2) + obs.K[i] * _e(IV) + obs.bo[i] * vc
    elif system == "nested-reduced":
        red = d.reduced  # w[k+1] = (a22 - l a12) x3_fb + (a21 - l a11) v + (b2o - l b1o) vc
        (a11, a12), (a21, a22) = red.Ao
        b1o, b2o = red.bo
        rows[IO1] = (a22 - red.l * a12) * fb + (a21 - red.l * a11) * _e(IV) + (b2o - red.l * b1o) * vc
    idx = [IXA, IX3, IO1, IO2][:len(CONTROLLER_STATES[system])]
    M = np.array([rows[i] for i in idx])
    out = np.array([u, _e(IX3), fb]) if recorded else u.reshape(1, -1)
    return _ss(M[:, idx], M[:, IR:], out[:, idx], out[:, IR:], T, system)


_RAW: contextvars.ContextVar[bool] = contextvars.ContextVar("nestedctl_discrete_raw", default=False)


def controller_matrices(design: DiscreteTrackingDesign | DiscreteNestedDesign, system: str
                        ) -> tuple[Array, Array, Array, Array]:
    """``(A, B, C, D)`` of ``design.controller(system, recorded=True)`` (outputs u, x3, x3fb), without
    building a python-control ``StateSpace`` (for the simulator, which should not import it)."""
    token = _RAW.set(True)
    try:
        out: Any = design.controller(system, recorded=True)
    finally:
        _RAW.reset(token)
    return tuple(np.asarray(m, dtype=float) for m in out)  # type: ignore[return-value]


def _e(i: int) -> Array:
    out = np.zeros(7)
    out[i] = 1.0
    return out


def _ss(A: Array, B: Array, C: Array, D: Array, T: float, system: str) -> control.StateSpace:
    if _RAW.get():  # controller_matrices(): the engine's path, without importing python-control
        return (A, B, C, D)
    import control  # noqa: PLC0415 - python-control costs more start-up than numpy, pandas and matplotlib together; a sweep needs no StateSpace

    outputs = [n for n, _ in OUTPUTS] + (["x3", "x3fb"] if C.shape[0] == 3 else [])
    return control.ss(A, B, C, D, dt=T, inputs=[n for n, _ in INPUTS], outputs=outputs,
                      states=list(CONTROLLER_STATES[system]), name=f"{system} discrete controller")


def discrete_nested_design(alpha: float = PAPER_ALPHA, beta: float = PAPER_BETA, ts: float = PAPER_TS,
                           tsv: float | None = None, tso: float | None = None, T: float = 0.001,
                           pole_source: PoleSource = "table") -> DiscreteNestedDesign:
    """Design the nested tracking system for sample period ``T`` (inner loop, outer loop, both observers).

    The continuous design (:func:`nestedctl.design.nested_design`, same parameters, same
    refusals) gives the poles ``s``; each loop is placed at ``exp(s T)``. Raises
    :class:`DesignError` for a bad ``T`` and for a ``T`` too long for the poles (a pole's
    ``|Im(s)| T >= pi``, or a placement that the discretized model does not allow).

    Examples
    --------
    >>> d = discrete_nested_design(tsv=0.25, T=1e-4)
    >>> round(d.L1v, 2), round(d.L2v, 1)  # the continuous 23.9415, 269.5681 as T -> 0
    (23.93, 269.1)
    """
    cont = nested_design(alpha, beta, ts, tsv, tso, pole_source)
    return _nested_from(cont, check_sample_period(T), pole_source)


def discrete_pair(std: TrackingDesign | DesignError | None, nested: NestedDesign | DesignError | None, alpha: float,
                  beta: float, T: float, pole_source: PoleSource = "table"
                  ) -> tuple[DiscreteTrackingDesign | None, DiscreteNestedDesign | None]:
    """(discrete_standard_design, discrete_nested_design) from their continuous designs (made in a batch
    by nestedctl.design.standard_designs and nested_designs; None: not wanted), a DesignError raised in
    the order of the two calls, so that the same problem is reported first."""
    if isinstance(std, DesignError):
        raise std
    d_std = None if std is None else _standard_from(std, float(alpha), float(beta), check_sample_period(T))
    if isinstance(nested, DesignError):
        raise nested
    return d_std, None if nested is None else _nested_from(nested, check_sample_period(T), pole_source)


def _nested_from(cont: NestedDesign, T: float, pole_source: PoleSource) -> DiscreteNestedDesign:
    alpha, beta = cont.alpha, cont.beta
    s_obs = bessel_poles(2, cont.tso, pole_source)
    s_red = float(np.real(bessel_poles(1, cont.tso, pole_source)[0]))
    _check_aliasing(cont.outer.poles, T, "outer loop's")
    _check_aliasing(s_obs, T, "observer's")
    Pd, Gd = _zoh_delta(alpha, beta, T)
    inner = _discrete_tracking(Pd[1:, 1:], Gd[1:], np.array([1.0]), cont.inner.poles, T, "inner velocity loop")
    L1v, L2v = float(inner.L1[0]), inner.L2
    # the discrete inner loop as the outer loop's plant, delta form: state [x1, x2, x3], input vc
    A1d = np.array([[0.0, Pd[0, 1] - Gd[0] * L1v, Gd[0] * L2v],
                    [0.0, Pd[1, 1] - Gd[1] * L1v, Gd[1] * L2v],
                    [0.0, -1.0, 0.0]])
    b1d = np.array([0.0, 0.0, 1.0])
    c1 = np.array([1.0, 0.0, 0.0])
    outer = _discrete_tracking(A1d, b1d, c1, cont.outer.poles, T, "outer position loop")
    Aod, bod, co = A1d[1:, 1:], b1d[1:], np.array([1.0, 0.0])
    obs_d = _placing(T, "full-order observer", full_order_observer, Aod, bod, co, _delta(s_obs, T),
                     "full-order observer")
    red_d = _placing(T, "reduced-order observer", reduced_order_observer, Aod, bod,
                     float(np.real(_delta([s_red], T)[0])))
    # back to the shift form: Ao = I + T Aod, bo = T bod, K = T K_delta; l is the same in both forms
    Ao, bo = np.eye(2) + T * Aod, T * bod
    observer = FullOrderObserver(_frozen(Ao), _frozen(bo), _frozen(co), z_poles(s_obs, T), _frozen(T * obs_d.K))
    reduced = ReducedOrderObserver(_frozen(Ao), _frozen(bo), math.exp(s_red * T), red_d.l)
    return DiscreteNestedDesign(alpha, beta, cont.ts, cont.tsv, cont.tso, T, cont, inner,
                                _frozen(np.eye(3) + T * A1d), _frozen(T * b1d), _frozen(c1), outer, observer,
                                reduced, sorted_poles(s_obs), s_red)


# --- closed loops ---------------------------------------------------------------------------------

def continuous_system_poles(system: str, standard_poles: ArrayLike, nested: NestedDesign) -> CArray:
    """The continuous closed loop's poles of ``system`` (plant, controller and observer): the standard
    loop's ``standard_poles``, or the outer loop's and the observer's of the design ``nested``."""
    if system == "standard":
        return sorted_poles(standard_poles)
    extra: list[complex] = []
    if system == "nested-observer":
        extra = list(nested.observer.poles)
    elif system == "nested-reduced":
        extra = [complex(nested.reduced.pole)]
    return sorted_poles(np.concatenate([nested.outer.poles, np.asarray(extra, dtype=complex)]))


def zoh_closed_loop(ctrl: control.StateSpace, alpha: float, beta: float) -> control.StateSpace:
    """A discrete controller (r, y, v) -> u closed around the ZOH-discretized design model (6).

    Returns the closed loop as a ``StateSpace`` (dt of the controller) from r to y, state
    ``[x1, x2, controller states]``: ``x[k+1] = Phi x + Gam u[k]``, ``u[k] = Cc xc + Dc [r, y, v]``
    with ``y = x1``, ``v = x2`` -- the sampled-data loop at the sample instants, exactly.
    """
    import control  # noqa: PLC0415 - python-control costs more start-up than numpy, pandas and matplotlib together; a sweep needs no StateSpace

    T = float(ctrl.dt)
    Phi, Gam = zoh_plant(alpha, beta, T)
    Ac, Bc, Cc, Dc = (np.asarray(m, dtype=float) for m in (ctrl.A, ctrl.B, ctrl.C, ctrl.D))
    nc = Ac.shape[0]
    Cp = np.eye(2)  # [y, v] = [x1, x2]
    # u = Dc[:, r] r + Dc[:, yv] Cp x + Cc xc
    Du_x = Dc[:, 1:] @ Cp
    A = np.zeros((2 + nc, 2 + nc))
    A[:2, :2] = Phi + np.outer(Gam, Du_x[0])
    A[:2, 2:] = np.outer(Gam, Cc[0])
    A[2:, :2] = Bc[:, 1:] @ Cp
    A[2:, 2:] = Ac
    B = np.concatenate([Gam * Dc[0, 0], Bc[:, 0]]).reshape(-1, 1)
    C = np.zeros((1, 2 + nc))
    C[0, 0] = 1.0
    return control.ss(A, B, C, 0.0, dt=T, inputs=["r"], outputs=["y"],
                      states=["x1", "x2", *[f"{s}" for s in ctrl.state_labels]])


def discretized_controller(design: TrackingDesign | NestedDesign, system: str, T: float,
                       method: str = "zoh") -> control.StateSpace:
    """The continuous design's controller of ``system`` discretized by ``method`` at period ``T`` (one of
    :data:`METHODS`): the controller a sampled run executes (:func:`nestedctl.controllers.sampled_controller`,
    python-control's ``sample_system`` formulas), as a python-control ``StateSpace``."""
    if method not in METHODS:
        raise DesignError(f"method: {method!r} must be one of {', '.join(METHODS)}")
    if system not in SYSTEMS:
        raise DesignError(f"system: {system!r} must be one of {', '.join(SYSTEMS)}")
    T = check_sample_period(T)
    return controllers.sampled_controller(controllers.controller_block(system, design), T, method).statespace()
