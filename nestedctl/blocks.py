"""The closed loop as an interconnection of a plant block and a controller block.

A **controller** block (:class:`nestedctl.controllers.ControllerBlock`) is one of the four
architectures' realizations, continuous or sampled; :func:`run_controller` picks the one a run
executes (a discrete design's own difference equations, or the continuous controller, sampled or not).

A **plant** (:class:`PlantBlock`) is the rigid cart of eq. (6), ``x1' = x2``,
``x2' = beta u - F(x2)``, or a two-mass **belt drive** (:func:`belt_plant`): motor-side mass and
cart coupled by a belt of stiffness and damping, in units per total mass (so that a stiff belt
is the rigid cart with the same ``beta``), with friction on the cart, the motor or both and the
position measured at the motor or the cart. The linear part holds no viscous term: that is the
friction model's (its ``sigma`` or the plant's alpha).

The designs always come from the rigid model; the blocks only change what is simulated.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nestedctl._expm import expm
from nestedctl.catalog import CONTROLLER_STATES, MAX_CONTROLLER_STATES
from nestedctl.controllers import ControllerBlock, controller_block, pass_through, sampled_controller
from nestedctl.discrete import controller_matrices

Array = NDArray[np.float64]

def is_discrete(design: Any) -> bool:
    """A design made in discrete time (:mod:`nestedctl.discrete`: it carries its sample period ``T``)."""
    return getattr(design, "T", None) is not None


def run_controller(system: str, design: Any, sample_period: float | None, method: str = "zoh",
                   open_loop: bool = False) -> ControllerBlock:
    """The controller a run executes: a discrete design's own difference equations (at its ``T``), or
    the architecture's continuous controller, sampled at ``sample_period`` by ``method`` (``None``:
    continuous); with ``open_loop``, none: the reference is the plant's input, held at ``sample_period``."""
    if open_loop:
        if sample_period is None:
            raise ValueError("an open-loop run needs the sample period its input is held at")
        return pass_through(system, sample_period)
    if is_discrete(design):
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
    lag : the actuator's time constant (s): the input reaches the plant through a first-order lag
        (:func:`lagged`); ``None``: at once.
    open_loop : no controller: the reference is the plant's input ``u`` (V), sampled at
        ``sample_period`` and held, through the actuator (``u_max``, ``dac``, ``delay``): a logged
        input replayed on the plant alone (``nestedctl identify``).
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
    lag: float | None = None
    open_loop: bool = False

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


def plant_block(beta: float, belt: Belt | None, lag: float | None = None) -> PlantBlock:
    """The rig's plant: the rigid cart or the belt drive, behind the actuator's lag when it has one."""
    plant = rigid_plant(beta) if belt is None else belt_plant(beta, belt)
    return plant if lag is None else lagged(plant, lag)


def lagged(plant: PlantBlock, tau: float) -> PlantBlock:
    """``plant`` driven through a first-order lag of time constant ``tau`` (s): the actuator (an amplifier
    or current loop of bandwidth ``1 / (2 pi tau)``, a motor's electrical time constant) as one more state
    ``ua' = (u - ua) / tau``, appended last, that drives the plant where ``u`` did (``b ua``)."""
    n = plant.n
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = plant.A
    A[:n, n] = plant.b
    A[n, n] = -1.0 / tau
    b = np.zeros(n + 1)
    b[n] = 1.0 / tau
    return dataclasses.replace(plant, A=A, b=b, states=(*plant.states, "ua"))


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


def _unit_n(n: int, i: int) -> Array:
    e = np.zeros(n)
    e[i] = 1.0
    return e
