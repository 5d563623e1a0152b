"""The closed loop as an interconnection of a plant block and a controller block.

A **controller** is a linear system from ``(r, y_meas, v_meas)`` to ``u`` (:class:`ControllerBlock`,
``xc' = A xc + B [r, y, v]``, ``u = C[0] xc + D[0] [r, y, v]``); each of the four architectures is
one realization built from its design (:func:`controller_block`). Two more outputs ride along
for the recorded series: the velocity integrator ``x3`` (the position integrator ``xa`` for the
standard system) and the ``x3`` the outer loop is fed (``x3fb``). The controller runs in
continuous time, integrated with the plant, or is **sampled** at a period ``T``
(:func:`sampled_controller`: python-control's ``sample_system`` with a chosen method, ``u``
held between samples, optionally one sample late).

A **plant** (:class:`PlantBlock`) is the rigid cart of eq. (6), ``x1' = x2``,
``x2' = beta u - F(x2)``, or a two-mass **belt drive** (:func:`belt_plant`): motor-side mass and
cart coupled by a belt of stiffness and damping, in units per total mass (so that a stiff belt
is the rigid cart with the same ``beta``), with friction on the cart, the motor or both and the
position measured at the motor or the cart. The linear part holds no viscous term: that is the
friction model's (its ``sigma`` or the plant's alpha).

The designs always come from the rigid model; the blocks only change what is simulated.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from nestedctl._expm import expm
from nestedctl.catalog import (
    ARCHITECTURES,
    CONTROLLER_STATES,
    MAX_CONTROLLER_STATES,
    METHODS,
)
from nestedctl.design import NestedDesign, TrackingDesign

if TYPE_CHECKING:
    import control

Array = NDArray[np.float64]

#: Controller outputs: the plant input, then the two recorded channels.
OUT_U, OUT_X3, OUT_X3FB = range(3)

# the controller's local coordinates while it is built: measured y, v, then its four possible states
_LY, _LV, _LXA, _LX3, _LO1, _LO2 = range(6)
_STATE_NAMES = {_LXA: "xa", _LX3: "x3", _LO1: "o1", _LO2: "o2"}


@dataclass(frozen=True)
class ControllerBlock:
    """``xc' = A xc + B w``, ``[u, x3, x3fb] = C xc + D w`` with ``w = [r, y_meas, v_meas]``.

    In continuous time (``dt = 0``) or sampled (``dt = T``: ``xc[k+1] = A xc[k] + B w[k]``).
    ``slots`` gives each state's place among the four of :data:`MAX_CONTROLLER_STATES`
    (xa, x3, o1, o2), so that a continuous loop keeps one layout for every architecture.
    """

    system: str
    A: Array
    B: Array
    C: Array
    D: Array
    states: tuple[str, ...]
    slots: tuple[int, ...]
    dt: float = 0.0
    method: str | None = None

    def statespace(self) -> control.StateSpace:
        """The controller as a python-control ``StateSpace`` from (r, y, v) to u."""
        import control

        return control.ss(self.A, self.B, self.C[:1], self.D[:1], self.dt or None, inputs=["r", "y", "v"],
                          outputs=["u"], states=list(self.states), name=f"{self.system} controller")


def controller_block(system: str, design: TrackingDesign | NestedDesign) -> ControllerBlock:
    """The continuous-time controller of ``system``, built from its design (Secs. II and III).

    - ``standard``: ``u = -L1 [y, v] + L2 xa``, ``xa' = r - y``.
    - nested: ``u = -L1v v + L2v x3``, ``x3' = vc - v``, ``vc = -L1 [y, v, x3_fb] + L2 xa``,
      ``xa' = r - y``, where ``x3_fb`` is ``x3`` (``nested-measured``), the full-order
      observer's ``o2`` (``nested-observer``, eq. 13 with ``K co``: ``o' = (Ao - K co) o + bo vc
      + K v``), or ``o1 + l v`` (``nested-reduced``: ``o1' = (a22 - l a12) x3_fb + (a21 - l a11) v
      + (b2o - l b1o) vc``).

    The observers use the design's linear model; the plant input uses the controller's own x3.
    """

    if system not in ARCHITECTURES:
        raise ValueError(f"system: {system!r} must be one of {', '.join(ARCHITECTURES)}")
    n = 6
    R = np.zeros((n, n))  # state derivatives as rows over the local coordinates
    rin = np.zeros(n)  # ... and their r input
    u = np.zeros(n)
    R[_LXA, _LY] = -1.0  # xa' = r - y
    rin[_LXA] = 1.0
    if system == "standard":
        if not isinstance(design, TrackingDesign):
            raise TypeError("the standard system needs a TrackingDesign")
        u[_LY], u[_LV] = -design.L1[0], -design.L1[1]
        u[_LXA] = design.L2
        return _read_off(system, R, rin, u, _unit(_LXA), _unit(_LXA))
    if not isinstance(design, NestedDesign):
        raise TypeError(f"the {system} system needs a NestedDesign")
    L1, L2 = design.outer.L1, design.outer.L2
    fb = np.zeros(n)  # the x3 fed to the outer loop
    if system == "nested-measured":
        fb[_LX3] = 1.0
    elif system == "nested-observer":
        fb[_LO2] = 1.0
    else:
        fb[_LO1] = 1.0
        fb[_LV] = design.reduced.l
    vc = np.zeros(n)  # vc = -L1 [y, v, x3_fb] + L2 xa
    vc[_LY] -= L1[0]
    vc[_LV] -= L1[1]
    vc -= L1[2] * fb
    vc[_LXA] += L2
    u[_LV], u[_LX3] = -design.L1v, design.L2v  # u = -L1v v + L2v x3
    R[_LX3] = vc  # x3' = vc - v
    R[_LX3, _LV] -= 1.0
    if system == "nested-observer":
        obs = design.observer
        F = obs.Ao - np.outer(obs.K, obs.co)
        for i, row in enumerate((_LO1, _LO2)):
            R[row, _LO1] += F[i, 0]
            R[row, _LO2] += F[i, 1]
            R[row, _LV] += obs.K[i]
            R[row] += obs.bo[i] * vc
    elif system == "nested-reduced":
        red = design.reduced
        (a11, a12), (a21, a22) = red.Ao
        b1o, b2o = red.bo
        R[_LO1] += (a22 - red.l * a12) * fb
        R[_LO1, _LV] += a21 - red.l * a11
        R[_LO1] += (b2o - red.l * b1o) * vc
    return _read_off(system, R, rin, u, _unit(_LX3), fb)


def _read_off(system: str, R: Array, rin: Array, u: Array, x3: Array, fb: Array) -> ControllerBlock:
    names = CONTROLLER_STATES[system]
    idx = [k for k, v in _STATE_NAMES.items() if v in names]
    A = R[np.ix_(idx, idx)]
    B = np.column_stack([rin[idx], R[idx, _LY], R[idx, _LV]])
    out = np.vstack([u, x3, fb])
    C = out[:, idx]
    D = np.column_stack([np.zeros(3), out[:, _LY], out[:, _LV]])
    return ControllerBlock(system, A, B, C, D, names, tuple(i - _LXA for i in idx))


def discretize(A: Array, B: Array, C: Array, D: Array, T: float, method: str = "zoh") -> tuple[Array, ...]:
    """``(Ad, Bd, Cd, Dd)`` of ``(A, B, C, D)`` sampled at ``T``: the formulas of scipy's ``cont2discrete``,
    which python-control's ``sample_system`` calls (``tests/test_blocks.py`` checks they agree), without
    importing either (both take seconds to import on a cold start), the exponential from
    :func:`nestedctl._expm.expm`."""
    n, m = B.shape
    if method == "zoh":
        em = np.zeros((n + m, n + m))
        em[:n, :n], em[:n, n:] = A, B
        ms = expm(T * em)[:n]
        return ms[:, :n], ms[:, n:], C.copy(), D.copy()
    if method == "foh":
        em = np.zeros((n + 2 * m, n + 2 * m))
        em[:n, :n], em[:n, n:n + m] = A * T, B * T
        em[n:n + m, n + m:] = np.eye(m)
        ms = expm(em)
        ms11, ms12, ms13 = ms[:n, :n], ms[:n, n:n + m], ms[:n, n + m:]
        return ms11, ms12 - ms13 + ms11 @ ms13, C.copy(), D + C @ ms13
    alpha = {"tustin": 0.5, "euler": 0.0, "backward_diff": 1.0}.get(method)
    if alpha is None:
        raise ValueError(f"method: {method!r} must be one of {', '.join(METHODS)}")
    ima = np.eye(n) - alpha * T * A
    ad = np.asarray(np.linalg.solve(ima, np.eye(n) + (1.0 - alpha) * T * A), dtype=np.float64)
    bd = np.asarray(np.linalg.solve(ima, T * B), dtype=np.float64)
    cd = np.asarray(np.linalg.solve(ima.transpose(), C.transpose()).transpose(), dtype=np.float64)
    return ad, bd, cd, D + alpha * np.dot(C, bd)


def sampled_controller(block: ControllerBlock, T: float, method: str = "zoh") -> ControllerBlock:
    """``block`` sampled at period ``T`` (all three outputs), as python-control's ``sample_system`` does."""
    if block.dt:
        raise ValueError("the controller is already discrete")
    if method not in METHODS:
        raise ValueError(f"method: {method!r} must be one of {', '.join(METHODS)}")
    Ad, Bd, Cd, Dd = discretize(block.A, block.B, block.C, block.D, T, method)
    return ControllerBlock(block.system, np.asarray(Ad, float), np.asarray(Bd, float), np.asarray(Cd, float),
                           np.asarray(Dd, float), block.states, block.slots, float(T), method)


def is_discrete(design: Any) -> bool:
    """A design made in discrete time (:mod:`nestedctl.discrete`: it carries its sample period ``T``)."""
    return getattr(design, "T", None) is not None


def run_controller(system: str, design: Any, sample_period: float | None, method: str = "zoh") -> ControllerBlock:
    """The controller a run executes: a discrete design's own difference equations (at its ``T``), or
    the architecture's continuous controller, sampled at ``sample_period`` by ``method`` (``None``:
    continuous)."""
    if is_discrete(design):
        from nestedctl.discrete import controller_matrices

        A, B, C, D = controller_matrices(design, system)
        return ControllerBlock(system, A, B, C, D, CONTROLLER_STATES[system], tuple(range(len(A))),
                               float(design.T), "discrete design")
    ctrl = controller_block(system, design)
    return ctrl if sample_period is None else sampled_controller(ctrl, sample_period, method)


@dataclass(frozen=True, slots=True)
class Belt:
    """A two-mass belt drive, in the units read off a rig.

    f_res : the belt's resonance (Hz), the free mode of motor-side mass and cart on the belt;
    zeta : its damping ratio; mass_ratio : cart mass over the motor-side (reflected) mass;
    friction_on : ``cart``, ``motor`` or ``both`` (then ``friction_split`` of the force on the
    motor side, the rest on the cart); measure : where the position (and velocity) is measured.
    """

    f_res: float
    zeta: float = 0.05
    mass_ratio: float = 1.0
    friction_on: str = "cart"
    friction_split: float = 0.5
    measure: str = "motor"


@dataclass(frozen=True, slots=True)
class Hardware:
    """What a rig adds to the ideal loop; the defaults are the ideal loop.

    belt : a two-mass belt drive instead of the rigid cart.
    sample_period : the controller is sampled at this period T (s), a whole number of steps;
        ``None``: continuous. method : its discretization (:data:`METHODS`); delay : 1 applies
        each sample's input one sample late (the computation time), 0 at once.
    u_max : the amplifier's limit, ``|u| <= u_max`` (V); dac : the DAC's step (V).
    position_resolution : the encoder's step (m per count), the measured position rounded to it.
    velocity : ``ideal`` (the true velocity), ``difference`` (of the measured position over T) or
        ``filtered`` (that difference through a first-order low-pass of time constant
        ``velocity_tau``).
    noise_position, noise_velocity : standard deviations of Gaussian noise on the measured
        position (m; added before the encoder's rounding) and, with ``ideal`` velocity, the
        measured velocity (m/s); ``seed`` seeds it.
    """

    belt: Belt | None = None
    sample_period: float | None = None
    method: str = "zoh"
    delay: int = 0
    u_max: float | None = None
    dac: float | None = None
    position_resolution: float | None = None
    velocity: str = "ideal"
    velocity_tau: float | None = None
    noise_position: float = 0.0
    noise_velocity: float = 0.0
    seed: int = 0

    @property
    def sampled(self) -> bool:
        return self.sample_period is not None

    @property
    def ideal(self) -> bool:
        return self == IDEAL


IDEAL = Hardware()


@dataclass(frozen=True)
class PlantBlock:
    """``x' = A x + b u - sum_s coef_s e_{row_s} F(x[vel_s])`` with the output ``x[iy]`` (the cart position).

    ``sites``: the friction sites ``(vel, row, coef)``; ``imy``, ``imv``: the measured position and
    velocity. Units per total mass, so the rigid cart is ``A = [[0, 1], [0, 0]]``, ``b = [0, beta]``.
    """

    A: Array
    b: Array
    iy: int
    imy: int
    imv: int
    sites: tuple[tuple[int, int, float], ...]
    states: tuple[str, ...]
    belt: Belt | None = None

    @property
    def n(self) -> int:
        return len(self.b)

    def linear(self, slopes: Array) -> Array:
        """``A`` with each site's friction replaced by the slope ``slopes[s]`` (per unit coefficient)."""
        return linearized(self.A, self.sites, slopes)


def linearized(A: Array, sites: tuple[tuple[int, int, float], ...], slopes: Array) -> Array:
    """A copy of a plant's ``A`` with each friction site ``(velocity, row, coefficient)`` replaced by its
    slope ``slopes[s]`` (:meth:`PlantBlock.linear`)."""
    a = A.copy()
    for (vel, row, coef), s in zip(sites, slopes, strict=True):
        a[row, vel] -= coef * s
    return a


def rigid_plant(beta: float) -> PlantBlock:
    """The cart of eq. (6): ``x1' = x2``, ``x2' = beta u - F(x2)``."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    return PlantBlock(A, np.array([0.0, beta]), 0, 0, 1, ((1, 1, 1.0),), ("x1", "x2"))


def belt_coefficients(belt: Belt) -> tuple[float, float, float, float]:
    """``(r_m, r_c, kappa, gamma)``: the mass fractions and the belt's stiffness and damping per total mass.

    The free mode of the two masses on the belt has ``omega^2 = kappa / (r_m r_c)`` and
    ``2 zeta omega = gamma / (r_m r_c)``.
    """
    r_c = belt.mass_ratio / (1.0 + belt.mass_ratio)
    r_m = 1.0 - r_c
    w = 2.0 * math.pi * belt.f_res
    return r_m, r_c, r_m * r_c * w * w, 2.0 * belt.zeta * w * r_m * r_c


def belt_plant(beta: float, belt: Belt) -> PlantBlock:
    """The two-mass belt drive: ``[xm, vm, xc, vc]``, motor side driven by ``beta u`` (per total mass).

    ``r_m vm' = beta u - kappa (xm - xc) - gamma (vm - vc) - F_m``,
    ``r_c vc' = kappa (xm - xc) + gamma (vm - vc) - F_c``; the output is the cart position ``xc``.
    """
    A, r_m, sites = _belt_linear(belt)
    at_motor = belt.measure == "motor"
    return PlantBlock(A, np.array([0.0, beta / r_m, 0.0, 0.0]), 2, 0 if at_motor else 2, 1 if at_motor else 3,
                      sites, ("xm", "vm", "xc", "vc"), belt)


@functools.lru_cache(maxsize=256)
def _belt_linear(belt: Belt) -> tuple[Array, float, tuple[tuple[int, int, float], ...]]:
    """What a belt's plant blocks share whatever their beta: ``A`` (read-only), ``r_m`` and the friction sites."""
    r_m, r_c, kappa, gamma = belt_coefficients(belt)
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    A[1] = np.array([-kappa, -gamma, kappa, gamma]) / r_m
    A[3] = np.array([kappa, gamma, -kappa, -gamma]) / r_c
    A.flags.writeable = False
    sites: list[tuple[int, int, float]] = []
    if belt.friction_on in ("motor", "both"):
        share = 1.0 if belt.friction_on == "motor" else belt.friction_split
        sites.append((1, 1, share / r_m))
    if belt.friction_on in ("cart", "both"):
        share = 1.0 if belt.friction_on == "cart" else 1.0 - belt.friction_split
        sites.append((3, 3, share / r_c))
    return A, r_m, tuple(sites)


def plant_block(beta: float, belt: Belt | None) -> PlantBlock:
    return rigid_plant(beta) if belt is None else belt_plant(beta, belt)


@dataclass(frozen=True)
class ContinuousLoop:
    """Plant and continuous controller as one linear system ``X' = M X + n r + bu u`` (friction apart).

    ``X`` = the plant's states, the four controller slots (xa, x3, o1, o2; unused ones zero), then
    one friction state per site (LuGre; zero rows otherwise). Without saturation ``M`` holds the
    plant input (``bu`` is zero); with it, ``u = clip(urow X)`` enters through ``bu``.
    """

    M: Array
    n: Array
    bu: Array
    urow: Array
    x3row: Array
    fbrow: Array


def state_count(plant: PlantBlock, continuous: bool) -> int:
    """Length of the engine's state: the plant's, the controller slots (continuous only), a friction state per site."""
    return plant.n + (MAX_CONTROLLER_STATES if continuous else 0) + len(plant.sites)


def friction_state(plant: PlantBlock, site: int, continuous: bool) -> int:
    """Index of site ``site``'s friction (LuGre bristle) state in the engine's state."""
    return plant.n + (MAX_CONTROLLER_STATES if continuous else 0) + site


def interconnect(plant: PlantBlock, ctrl: ControllerBlock, nx: int, saturated: bool = False) -> ContinuousLoop:
    """The continuous closed loop of ``plant`` and ``ctrl`` (see :class:`ContinuousLoop`), in ``nx`` states."""
    if ctrl.dt:
        raise ValueError("interconnect takes a continuous-time controller")
    M = np.zeros((nx, nx))
    n = np.zeros(nx)
    M[:plant.n, :plant.n] = plant.A
    base = plant.n
    cs = [base + s for s in ctrl.slots]

    def rows_over_x(C: Array, D: Array) -> tuple[Array, Array]:
        """Output rows ``C xc + D [r, y, v]`` as rows over X (and their r coefficient)."""
        out = np.zeros((len(C), nx))
        out[:, plant.imy] += D[:, 1]
        out[:, plant.imv] += D[:, 2]
        out[:, cs] += C
        return out, D[:, 0]

    for k, row in enumerate(cs):
        M[row, cs] = ctrl.A[k]
        M[row, plant.imy] += ctrl.B[k, 1]
        M[row, plant.imv] += ctrl.B[k, 2]
        n[row] = ctrl.B[k, 0]
    outs, _ = rows_over_x(ctrl.C, ctrl.D)
    urow, x3row, fbrow = outs
    bu = np.zeros(nx)
    driven = np.flatnonzero(plant.b)
    if saturated:
        bu[:plant.n] = plant.b
    else:
        for i in driven:
            M[i] += plant.b[i] * urow
    return ContinuousLoop(M, n, bu, urow, x3row, fbrow)


def loop_matrix(plant: PlantBlock, slopes: Array, ctrl: ControllerBlock, velocity: str = "ideal",
                tau: float | None = None, delay: int = 0) -> Array:
    """The linearized loop's matrix (friction replaced by ``slopes``), see :func:`loop_eigenvalues`.

    Continuous controller: the poles (1/s) of ``X' = M X``. Sampled: the eigenvalues ``z`` of the
    loop at the sample instants: the plant under a zero-order hold, the velocity measurement
    (``difference``: the previous measured position is a state; ``filtered``: so is the filter's),
    a one-sample ``delay`` (the held input is a state).
    """
    m: Array = with_inputs(loop_parts(plant, slopes, ctrl, velocity, tau, delay), plant.b[None, :])[0]
    return m


@dataclass(frozen=True)
class LoopParts:
    """A linearized loop's matrix without the plant's input gain: ``M = base``, plus in the plant's rows
    ``(gain b) (x) right``, where ``gain`` is the hold's integral (sampled) or None (continuous: b itself).
    Plants that differ only in their input column ``b`` (in beta) share the parts."""

    base: Array
    gain: Array | None
    right: Array


def loop_parts(plant: PlantBlock, slopes: Array, ctrl: ControllerBlock, velocity: str = "ideal",
               tau: float | None = None, delay: int = 0) -> LoopParts:
    """The parts of :func:`loop_matrix` that do not depend on the plant's input column."""
    a = plant.linear(slopes)
    npl = plant.n
    if not ctrl.dt:
        nc = len(ctrl.states)
        big = np.zeros((npl + nc, npl + nc))
        big[:npl, :npl] = a
        cm = np.zeros((2, npl))  # measured y, v over the plant's states
        cm[0, plant.imy] = 1.0
        cm[1, plant.imv] = 1.0
        big[npl:, :npl] = ctrl.B[:, 1:] @ cm
        big[npl:, npl:] = ctrl.A
        # u = D (y, v) + C xc: in the plant's rows b u, over (plant, controller)
        return LoopParts(big, None, np.concatenate([ctrl.D[0, 1:] @ cm, ctrl.C[0]]))
    T = ctrl.dt
    phi, integral = _zoh(a.tobytes(), npl, T)
    nc = len(ctrl.states)
    # the loop's state at a sample: plant, controller, then the optional ones
    extra = []
    if velocity in ("difference", "filtered"):
        extra.append("yprev")
    if velocity == "filtered":
        extra.append("vf")
    if delay:
        extra.append("uprev")
    n = npl + nc + len(extra)
    ix = {name: npl + nc + i for i, name in enumerate(extra)}
    # measured y, v at the sample as rows over the loop's state
    ym = np.zeros(n)
    ym[plant.imy] = 1.0
    if velocity == "ideal":
        vm = np.zeros(n)
        vm[plant.imv] = 1.0
    else:
        diff = (ym - _unit_n(n, ix["yprev"])) / T
        if velocity == "difference":
            vm = diff
        else:
            f = math.exp(-T / float(tau or T))
            vm = f * _unit_n(n, ix["vf"]) + (1.0 - f) * diff
    xc = np.zeros((nc, n))
    xc[:, npl:npl + nc] = np.eye(nc)
    u = ctrl.C[0] @ xc + ctrl.D[0, 1] * ym + ctrl.D[0, 2] * vm  # the controller's output (r = 0)
    applied = _unit_n(n, ix["uprev"]) if delay else u
    nxt = np.zeros((n, n))
    nxt[:npl, :npl] = phi  # the held input enters through (integral b) applied
    nxt[npl:npl + nc] = ctrl.A @ xc + np.outer(ctrl.B[:, 1], ym) + np.outer(ctrl.B[:, 2], vm)
    if "yprev" in ix:
        nxt[ix["yprev"]] = ym
    if "vf" in ix:
        nxt[ix["vf"]] = vm
    if delay:
        nxt[ix["uprev"]] = u
    return LoopParts(nxt, integral, applied)


def with_inputs(parts: LoopParts, b: Array) -> Array:
    """The loop matrices of :func:`loop_parts` for a stack of plant input columns ``b`` (k, n_plant):
    ``(k, n, n)``, in elementwise arithmetic (no BLAS), so that a loop's matrix is the same bit for bit
    whatever stack it is in."""
    k, npl = b.shape
    if parts.gain is None:
        col = b
    else:  # gain @ b, term by term in a fixed order
        col = b[:, 0, None] * parts.gain[None, :, 0]
        for j in range(1, npl):
            col = col + b[:, j, None] * parts.gain[None, :, j]
    m = np.repeat(parts.base[None], k, axis=0)
    m[:, :npl] += col[:, :, None] * parts.right[None, None, :]
    return m


def loop_eigenvalues(plant: PlantBlock, slopes: Array, ctrl: ControllerBlock, velocity: str = "ideal",
                     tau: float | None = None, delay: int = 0) -> NDArray[np.complex128]:
    """Eigenvalues of the linearized loop (friction replaced by ``slopes``).

    Continuous controller: the poles (1/s) of ``X' = M X``. Sampled: the eigenvalues ``z`` of the
    loop at the sample instants: the plant under a zero-order hold, the velocity measurement
    (``difference``: the previous measured position is a state; ``filtered``: so is the filter's),
    a one-sample ``delay`` (the held input is a state).
    """
    return np.asarray(np.linalg.eigvals(loop_matrix(plant, slopes, ctrl, velocity, tau, delay)))


@functools.lru_cache(maxsize=4096)
def _zoh(a_bytes: bytes, n: int, T: float) -> tuple[Array, Array]:
    """``(e^{A T}, int_0^T e^{A s} ds)`` of the ``n x n`` matrix ``A`` (given as bytes, for the cache: the
    plant's linear part does not depend on its input gain, so a batch of plants that differ in beta
    shares one exponential)."""
    a = np.frombuffer(a_bytes).reshape(n, n)
    gen = np.zeros((2 * n, 2 * n))
    gen[:n, :n] = a * T
    gen[:n, n:] = np.eye(n) * T
    ex = expm(gen)
    return ex[:n, :n], ex[:n, n:]


def _unit(i: int) -> Array:
    e = np.zeros(6)
    e[i] = 1.0
    return e


def _unit_n(n: int, i: int) -> Array:
    e = np.zeros(n)
    e[i] = 1.0
    return e
