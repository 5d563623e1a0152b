"""The rig's part of a batch: the engine's arrays for the runs that are not the ideal continuous loop.

A run on a rig (:class:`nestedctl.blocks.Hardware`: a belt drive, a sampled controller, an actuator, sensors)
gets its plant block, its controller block (interconnected with the plant, or sampled), the kernel's
layout and hardware rows, its linear checks and any problem found here (:class:`RigArrays`); the
batch (:mod:`nestedctl.batch`) asks for them run by run. The pre-run rules a rig adds (whole sample
periods, the belt's resolution) are :func:`run_problems`' (through :mod:`nestedctl.rules`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from nestedctl import blocks, engine, rules
from nestedctl.blocks import Hardware
from nestedctl.catalog import STEPS_PER_RESONANCE
from nestedctl.controllers import ControllerBlock

if TYPE_CHECKING:
    from nestedctl.batch import Run

Array = NDArray[np.float64]
T = TypeVar("T")


class Memo(Generic[T]):
    """A bounded memo of what batches with the same designs repeat (a fit calls ``simulate()`` hundreds of
    times with runs that differ only in the plant or the friction): values by the identity of the objects
    they are made of (a design, a signal: frozen, compared by ``is``) and a plain key (system, step, ...).

    The memo holds each entry's objects, so that their ids cannot be reused by other objects while the entry
    lives; the least recently used entries go first beyond ``size`` entries (or ``max_bytes`` of arrays). A
    value is shared by every caller: only values that are never written to go in (read-only arrays, frozen
    records).
    """

    def __init__(self, size: int, max_bytes: int | None = None) -> None:
        self._size, self._max_bytes, self._bytes = size, max_bytes, 0
        self._entries: OrderedDict[tuple[Any, ...], tuple[tuple[Any, ...], T]] = OrderedDict()
        self._lock = threading.Lock()  # batches may run in threads (a Dask worker's)

    def peek(self, objects: tuple[Any, ...], key: tuple[Any, ...]) -> T | None:
        """The value of (``objects``, ``key``), or None."""
        ident = (*(id(o) for o in objects), *key)
        with self._lock:
            hit = self._entries.get(ident)
            if hit is None or not all(a is b for a, b in zip(hit[0], objects, strict=True)):
                return None
            self._entries.move_to_end(ident)
            return hit[1]

    def put(self, objects: tuple[Any, ...], key: tuple[Any, ...], value: T) -> T:
        """Keep ``value`` for (``objects``, ``key``); returns it."""
        ident = (*(id(o) for o in objects), *key)
        with self._lock:
            old = self._entries.pop(ident, None)
            self._bytes += _nbytes(value) - (_nbytes(old[1]) if old is not None else 0)
            self._entries[ident] = (objects, value)
            while len(self._entries) > 1 and (len(self._entries) > self._size or (
                    self._max_bytes is not None and self._bytes > self._max_bytes)):
                self._bytes -= _nbytes(self._entries.popitem(last=False)[1][1])
        return value

    def get(self, objects: tuple[Any, ...], key: tuple[Any, ...], make: Callable[[], T]) -> T:
        """The value of (``objects``, ``key``), made by ``make()`` the first time."""
        hit = self.peek(objects, key)
        return hit if hit is not None else self.put(objects, key, make())


def _nbytes(value: Any) -> int:
    """The bytes of an array value (0 for any other)."""
    return int(value.nbytes) if isinstance(value, np.ndarray) else 0


#: Controllers by (design, system, sample period, method): a batch's runs of one kind share one.
_CONTROLLERS: Memo[ControllerBlock] = Memo(256)


#: The rules of :func:`run_problems`.
RUN_RULES = ("run", "sampling", "belt")


def run_problems(run: Run, rule: str = "run", sample_period: float | None = None) -> str | None:
    """The pre-run rules (:mod:`nestedctl.rules`, which the schema and the resolver apply too: the run
    length, whole steps, the belt's resolution) as the batch applies them: the run's problem under
    ``rule`` (:data:`RUN_RULES`), or None.

    ``run``: a bad step or frequency, a step that does not divide the duration, a run shorter than the
    settling time plus a period (the first of them); ``sampling``: a controller ``sample_period`` (s) that
    is not a whole number of steps; ``belt``: a belt resonance the step cannot resolve.
    :func:`_failing` is the ``run`` rule's twin on arrays.
    """
    if rule == "sampling":
        T = float(sample_period)  # type: ignore[arg-type]
        if not rules.whole_steps(T, run.step):
            return f"the controller's sample period {T:g} s is not a whole number of steps ({run.step:g} s)"
        return None
    if rule == "belt":
        belt = run.hardware.belt
        if belt is None:
            return None
        need = rules.belt_step_limit(belt.f_res)
        if not rules.resolves_belt(run.step, belt.f_res):
            return (f"step {run.step:g} s cannot resolve the belt resonance at {belt.f_res:g} Hz "
                    f"({STEPS_PER_RESONANCE} steps a period: step <= {need:.3g} s)")
        return None
    if not (math.isfinite(run.step) and run.step > 0):
        return f"step {run.step!r} must be a positive number of seconds"
    if run.signal is None and not (math.isfinite(run.freq) and run.freq > 0):
        return f"frequency {run.freq!r} must be > 0 Hz"
    if not rules.divides(run.step, run.duration):
        return f"step {run.step:g} s does not divide the duration {run.duration:g} s"
    need = run.settling + (1.0 / run.freq if run.signal is None else 0.0)
    if rules.too_short(run.duration, need):
        return f"duration {run.duration:g} s is shorter than the settling time plus one period ({need:g} s)"
    return None


LAYOUT_AT = {name: i for i, name in enumerate(engine.LAYOUT)}  # the layout's and hw's columns by name
HW_AT = {name: i for i, name in enumerate(engine.HW)}


@dataclass(frozen=True)
class RigProto:
    """What the runs of one kind (design, system, rig, step) share in the engine's arrays."""

    layout: NDArray[np.int64]
    coef: Array
    hw: Array
    hardware: Hardware  # the rig as run (a discrete design's at its own period)
    continuous: bool
    problem: str | None


class RigArrays:
    """The engine's arrays for the runs that are not the ideal loop (:class:`nestedctl.blocks.Hardware`).

    Per run: the plant block (rigid or belt), the controller block (continuous, interconnected
    with the plant; or sampled), the layout, the sensors' and actuator's figures, the linear
    checks (continuous poles, or the sampled loop's largest |z|) and any problem found.
    """

    def __init__(self, n: int) -> None:
        NX = engine.NX
        self.layout = np.tile(engine.default_layout(), (n, 1))
        self.bu = np.zeros((n, NX))
        self.coef = np.ones((n, 2))
        self.hw = np.tile(engine.default_hw(), (n, 1))
        self.cA = np.zeros((n, engine.NC, engine.NC))
        self.cB = np.zeros((n, engine.NC, 3))
        self.cC = np.zeros((n, 3, engine.NC))
        self.cD = np.zeros((n, 3, 3))
        self.seed = np.zeros(n, dtype=np.uint64)
        self.linear: dict[int, tuple[complex, float]] = {}
        self.problems: dict[int, str] = {}
        self.unstable: set[int] = set()  # the runs whose problem is an unstable sampled loop
        self._ctrl: dict[tuple[Any, ...], ControllerBlock] = {}
        self._checks: dict[tuple[Any, ...], int] = {}  # a loop's key -> its index in _pending
        self._pending: list[tuple[Run, blocks.PlantBlock, ControllerBlock, float, float]] = []
        self._check_of: dict[int, int] = {}  # run -> its loop in _pending
        self._protos: dict[tuple[Any, ...], RigProto] = {}

    def arrays(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("layout", "bu", "coef", "hw", "cA", "cB", "cC", "cD", "seed")}

    def controller(self, run: Run) -> ControllerBlock:
        hw = run.hardware
        key = (id(run.design), run.system, hw.sample_period, hw.method, hw.open_loop)
        got = self._ctrl.get(key)
        if got is None:
            got = self._ctrl[key] = _CONTROLLERS.get(
                (run.design,), (run.system, hw.sample_period, hw.method, hw.open_loop),
                functools.partial(blocks.run_controller, run.system, run.design, hw.sample_period, hw.method,
                                  hw.open_loop))
        return got

    def build(self, i: int, offset: int, run: Run, M: Array, nvec: Array, urow: Array, x3row: Array, fbrow: Array,
              viscous: float, steepest: float) -> None:
        plant = blocks.plant_block(run.plant_beta, run.hardware.belt, run.hardware.lag)
        ctrl = self.controller(run)
        kind = (id(run.design), run.system, run.hardware, run.step)
        proto = self._protos.get(kind)
        if proto is None:  # what the runs that differ only in beta share: built once
            proto = self._protos[kind] = self._proto(run, plant, ctrl)
        hw, continuous, problem = proto.hardware, proto.continuous, proto.problem
        self.layout[i], self.coef[i], self.hw[i] = proto.layout, proto.coef, proto.hw
        if problem is not None:
            self.problems[i] = problem
        if continuous:
            nx = blocks.state_count(plant, continuous)
            loop = blocks.interconnect(plant, ctrl, nx, hw.u_max is not None)
            M[i, :nx, :nx] = loop.M
            nvec[i, :nx], urow[i, :nx], x3row[i, :nx], fbrow[i, :nx] = loop.n, loop.urow, loop.x3row, loop.fbrow
            self.bu[i, :nx] = loop.bu
        else:
            M[i, :plant.n, :plant.n] = plant.A
            self.bu[i, :plant.n] = plant.b
            nc = len(ctrl.states)
            self.cA[i, :nc, :nc], self.cB[i, :nc], self.cC[i, :, :nc], self.cD[i] = ctrl.A, ctrl.B, ctrl.C, ctrl.D
        if hw.noise_position or hw.noise_velocity:
            text = repr((hw.seed, run.system, run.freq, run.amplitude, run.label)).encode()
            self.seed[i] = int.from_bytes(hashlib.blake2b(text, digest_size=8).digest(), "little")
        key = (id(run.design), run.system, hw, run.plant_beta, viscous, steepest, run.step)
        if key not in self._checks:
            self._checks[key] = len(self._pending)
            self._pending.append((run, plant, ctrl, viscous, steepest))
        self._check_of[i] = self._checks[key]

    def _proto(self, run: Run, plant: blocks.PlantBlock, ctrl: ControllerBlock) -> RigProto:
        """The layout, hardware figures and problem of a run's kind (all but its plant's beta)."""
        hw = run.hardware
        L = LAYOUT_AT.__getitem__
        H = HW_AT.__getitem__
        lay = engine.default_layout()
        coef = np.ones(2)
        hwrow = engine.default_hw()
        problem = None
        continuous = hw.sample_period is None
        if blocks.is_discrete(run.design) and hw.sample_period != design_period(run.design):
            problem = (f"a discrete design (T = {design_period(run.design):g} s) runs sampled at its own period; "
                       f"the run's controller sample period is {hw.sample_period}")
            hw = dataclasses.replace(hw, sample_period=design_period(run.design))
            continuous = False
        lay[L("iy")] = plant.iy
        lay[L("imy")], lay[L("imv")] = plant.imy, plant.imv
        lay[L("sites")] = len(plant.sites)
        for s, (vel, row, c) in enumerate(plant.sites):
            lay[L(f"iv{s}")], lay[L(f"ir{s}")] = vel, row
            lay[L(f"iz{s}")] = blocks.friction_state(plant, s, continuous)
            coef[s] = c
        if len(plant.sites) == 1:
            lay[L("iv1")], lay[L("ir1")], lay[L("iz1")] = lay[L("iv0")], lay[L("ir0")], lay[L("iz0")]
        if hw.u_max is not None:
            hwrow[H("u_max")] = hw.u_max
        if continuous:
            lay[L("sat")] = int(hw.u_max is not None)
        else:
            T = float(hw.sample_period)  # type: ignore[arg-type]
            ns = round(T / run.step)
            sampling = run_problems(run, "sampling", T)
            if sampling is not None:
                problem = sampling
                ns = max(ns, 1)
            lay[L("ns")], lay[L("nxc")], lay[L("delay")] = ns, len(ctrl.states), hw.delay
            lay[L("vel")] = engine.VEL_CODES[hw.velocity]
            hwrow[H("T")] = T
            hwrow[H("dac")] = hw.dac or 0.0
            hwrow[H("q_pos")] = hw.position_resolution or 0.0
            if hw.velocity == "filtered":
                hwrow[H("vf_a")] = math.exp(-T / float(hw.velocity_tau or T))
            hwrow[H("noise_y")], hwrow[H("noise_v")] = hw.noise_position, hw.noise_velocity
        return RigProto(lay, coef, hwrow, hw, continuous, problem)

    def score_measured(self, runs: list[int]) -> None:
        """F and P of ``runs`` from the measured position (layout ``score``): x[imy] under a continuous
        controller; a sampled one's encoder reading, taken at the metric instants, which become sample
        instants (``mevery`` a multiple of the steps per sample)."""
        self.layout[runs, LAYOUT_AT["score"]] = 1
        for i in runs:
            ns, every = int(self.layout[i, LAYOUT_AT["ns"]]), int(self.layout[i, LAYOUT_AT["mevery"]])
            if ns > 0:
                self.layout[i, LAYOUT_AT["mevery"]] = math.lcm(ns, max(every, 1))

    def finish(self) -> None:
        """The linear checks of every distinct loop built, their eigenvalues in one call per matrix size."""
        mats: list[tuple[int, str, Array]] = []  # (pending index, what, matrix)
        # the loops grouped by their parts (everything but the plant's input column, i.e. beta): one
        # loop_parts a group, its matrices for all of the group's plants at once
        groups: dict[tuple[Any, ...], tuple[str, float, tuple[Any, ...], list[int]]] = {}
        for j, (run, plant, ctrl, viscous, steepest) in enumerate(self._pending):
            hw = run.hardware
            sensing = (hw.velocity, hw.velocity_tau, hw.delay) if ctrl.dt else ()
            for what, slope in (("z", viscous),) if ctrl.dt else (("poles", viscous), ("fast", steepest)):
                key = (what, plant.A.tobytes(), plant.sites, plant.imy, plant.imv, id(ctrl), slope, sensing)
                groups.setdefault(key, (what, slope, sensing, []))[3].append(j)
        for what, slope, sensing, js in groups.values():
            _, plant, ctrl, _, _ = self._pending[js[0]]
            parts = blocks.loop_parts(plant, np.full(len(plant.sites), slope), ctrl, *sensing)
            stack = blocks.with_inputs(parts, np.stack([self._pending[j][1].b for j in js]))
            mats.extend((j, what, m) for j, m in zip(js, stack, strict=True))
        eig: dict[tuple[int, str], NDArray[np.complex128]] = {}
        by_shape: dict[int, list[int]] = {}
        for k, (_, _, m) in enumerate(mats):
            by_shape.setdefault(len(m), []).append(k)
        for ks in by_shape.values():
            values = np.linalg.eigvals(np.stack([mats[k][2] for k in ks]))
            for k, v in zip(ks, values, strict=True):
                eig[(mats[k][0], mats[k][1])] = v
        results = [self._result(j, eig) for j in range(len(self._pending))]
        for i, j in self._check_of.items():
            linear, problem = results[j]
            self.linear[i] = linear
            if problem is not None and i not in self.problems:
                self.problems[i] = problem
                if problem.startswith("the sampled loop is unstable"):
                    self.unstable.add(i)

    def _result(self, j: int, eig: dict[tuple[int, str], NDArray[np.complex128]]
                ) -> tuple[tuple[complex, float], str | None]:
        """((rightmost continuous pole, fastest dynamics), problem) of pending loop ``j``."""
        run, plant, ctrl, _viscous, steepest = self._pending[j]
        hw = run.hardware
        problem = run_problems(run, "belt")
        if ctrl.dt:
            big = float(np.max(np.abs(eig[(j, "z")])))
            if problem is None and ctrl.closes_loop:  # the plant alone (a replayed input) closes no loop
                problem = sampled_loop_problem(big, ctrl.dt, ctrl.method, hw.delay)
            fastest = stiff_radius(plant.A.tobytes(), plant.n, plant.sites, steepest)
            return (0j, max(fastest, steepest)), problem
        poles = eig[(j, "poles")]
        worst = complex(poles[np.argmax(poles.real)])
        return (worst, max(float(np.max(np.abs(eig[(j, "fast")]))), steepest)), problem


def sampled_loop_problem(big: float, T: float, method: str | None, delay: int = 0) -> str | None:
    """The verdict on a sampled loop whose eigenvalues' largest magnitude is ``big``: None (stable), or
    why it is refused (sweep's check; ``nestedctl export`` uses it as well)."""
    if big < 1.0 - 1e-9:
        return None
    return (f"the sampled loop is unstable (largest |z| = {big:.6g} at T = {T:g} s, "
            f"{method}{', one-sample delay' if delay else ''}); shorten the sample period")


def design_period(design: Any) -> float:
    """A discrete design's sample period (s)."""
    return float(design.T)


def discrete_reference(run: Run, n: int, ns: int) -> Array:
    """yr on the step grid of ``n`` steps: the discrete reference model ``x[k+1] = Ar x + br r(kT)``,
    ``yr = cr x`` at the sample instants (every ``ns`` steps), held between them."""
    d: Any = run.design
    Ar, br, cr = np.asarray(d.Ar), np.asarray(d.br), np.asarray(d.cr)
    T = d.T
    samples = n // ns + 1
    r = run.amplitude * np.sin(2.0 * math.pi * run.freq * T * np.arange(samples))
    x = np.zeros(len(br))
    yr = np.empty(samples)
    for k in range(samples):
        yr[k] = cr @ x
        x = Ar @ x + br * r[k]
    return np.repeat(yr, ns)[:n + 1]


@functools.lru_cache(maxsize=4096)
def stiff_radius(a_bytes: bytes, n: int, sites: tuple[tuple[int, int, float], ...], slope: float) -> float:
    """The largest |eigenvalue| of a plant's linear part with its friction replaced by ``slope`` (the
    fastest dynamics under a held input; plants that differ only in beta share it)."""
    a = blocks.linearized(np.frombuffer(a_bytes).reshape(n, n), sites, np.full(len(sites), slope))
    return float(np.max(np.abs(np.linalg.eigvals(a))))
