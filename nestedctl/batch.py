"""Batched closed-loop simulation: runs in, result records out.

A :class:`Run` is one closed loop (architecture, design, plant, friction, reference,
step). :func:`simulate` integrates a batch of them with the compiled fixed-step engine
(:mod:`nestedctl.engine`, classical RK4, default step :data:`DEFAULT_STEP`) and returns one
:class:`RunResult` each, with F and P and, when asked, the decimated time series.

Memory: the engine keeps per run only its state and eight metric accumulators; series
cost ``6 * 8 bytes`` per recorded sample and are recorded only with ``record_every``.
Batches are cut into chunks of :data:`CHUNK` runs, and each chunk's steps into slices of
about :data:`SLICE_RUN_STEPS` run-steps (one call of the compiled engine each), so that an
interrupt is seen within a fraction of a second however long the runs.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nestedctl import _signals, blocks, engine, references, rules
from nestedctl._expm import expm
from nestedctl.blocks import IDEAL, Hardware
from nestedctl.catalog import SCORES
from nestedctl.design import NestedDesign, TrackingDesign
from nestedctl.errors import SimulationError
from nestedctl.friction import N_PARAMS, P_ZEXP, FrictionModel, stiffness
from nestedctl.loops import NX_RIGID, ClosedLoop, closed_loop, plant_rows
from nestedctl.metrics import STEADY_TOL
from nestedctl.rig import Memo, RigArrays, design_period, discrete_reference, run_problems

#: RK4's stability interval on the negative real axis is 2.785; refuse steps beyond this.
MAX_H_LAMBDA = 2.5
CHUNK = 4096
PROGRESS_CHUNK_MIN = 64
#: Run-steps per call of the compiled engine (about 0.05 s of one core): a long batch is
#: integrated in slices of this size, so that Ctrl-C and SIGTERM are seen within a fraction
#: of a second. The results do not depend on it.
SLICE_RUN_STEPS = 1_000_000
#: A linearized closed-loop pole with real part above this (1/s) is unstable.
UNSTABLE_TOL = 1e-9

# What batches with the same designs, references and steps repeat (a fit's hundreds of batches whose runs
# differ in the plant or the friction), made once (rig.Memo): the closed loops by (design, system), the sine's
# exact steps, the Stribeck-bump tables and a signal's or a discrete design's reference tables.
_LOOPS: Memo[ClosedLoop] = Memo(256)
_SINE_STEPS: Memo[NDArray[np.float64]] = Memo(1024)
_BUMPS: Memo[tuple[NDArray[np.float64], NDArray[np.float64]]] = Memo(16)
_TABLES: Memo[NDArray[np.float64]] = Memo(64, max_bytes=64 << 20)

Array = NDArray[np.float64]


def default_duration(freq: float, ts: float, step: float) -> float:
    """max(8 s, 3 Ts + 2/f), rounded up to a whole number of steps."""
    if not (step > 0 and math.isfinite(step)):
        raise SimulationError(f"step {step!r} must be a positive number of seconds")
    if not (freq > 0 and math.isfinite(freq)):
        raise SimulationError(f"frequency {freq!r} must be > 0 Hz")
    return rules.whole_steps_up(rules.default_length(ts, freq), step)


def signal_duration(signal: Any, ts: float, step: float) -> float:
    """Default length of a run with a non-periodic reference: max(8 s, its last corner + 3 Ts), whole steps."""
    end = float(np.max(signal.breakpoints)) if len(signal.breakpoints) else 0.0
    return rules.whole_steps_up(rules.signal_length(ts, end), step)


@dataclass(frozen=True, slots=True)
class Run:
    """One closed-loop simulation.

    system : architecture name (``nestedctl.loops.ARCHITECTURES``).
    design : the design (from the *model* alpha, beta), a TrackingDesign for ``standard``.
    plant_alpha, plant_beta : the simulated plant (alpha is the default viscous coefficient
        of the friction models).
    friction : friction model ``F(v)``.
    freq (Hz), amplitude (m) : reference ``r = A sin(2 pi f t)``.
    step, duration (s) : fixed step and simulated time.
    label : the run's parameter values, for tables and messages.
    hardware : what the rig adds (:class:`nestedctl.blocks.Hardware`: belt, sampled controller,
        actuator and sensors); the default is the ideal loop.
    on_unstable : ``error`` (an unstable loop or a diverging run stops the batch with its message) or
        ``skip`` (the run gets NaN figures and its status says why; for studies that map a boundary).
    signal, window : a reference of :mod:`nestedctl.references` other than the sine (a step, a move,
        a trajectory; ``freq`` is then 0), and the window (s) of F and P (default the signal's:
        from its start to the end of the run; a window ending earlier ends the run there).
    score : what F and P are computed from (:data:`nestedctl.catalog.SCORES`): ``exact``, the true cart
        position; or ``measured``, the position sensor's (``hardware.belt.measure``; a sampled controller's
        encoder reading, noise and rounding included, at its sample instants, which are then the metric's).
    """

    system: str
    design: TrackingDesign | NestedDesign
    plant_alpha: float
    plant_beta: float
    friction: FrictionModel
    freq: float
    amplitude: float
    step: float
    duration: float
    settling: float
    label: tuple[tuple[str, Any], ...] = ()
    hardware: Hardware = IDEAL
    on_unstable: str = "error"
    signal: Any = None
    window: tuple[float, float] | None = None
    score: str = "exact"

    def describe(self) -> str:
        what = f"f = {self.freq:g} Hz" if self.signal is None else f"{type(self.signal).__name__.lower()} reference"
        parts = [self.system, what] + [f"{k} = {v}" for k, v in self.label
                                                         if k not in ("system", "freq")]
        return ", ".join(parts)


def driven(run: Run, signal: Any, duration: float, hold: float | None = None) -> Run:
    """``run`` driven from rest by ``signal`` for ``duration`` s, scored over the whole run (a replayed
    log): its reference under its controller or, with ``hold``, the plant alone with ``signal`` as its
    input, held every ``hold`` s (:attr:`nestedctl.blocks.Hardware.open_loop`)."""
    hw = run.hardware if hold is None else dataclasses.replace(run.hardware, open_loop=True, sample_period=hold)
    return dataclasses.replace(run, signal=signal, freq=0.0, duration=duration, settling=0.0,
                               window=(0.0, duration), hardware=hw)


@dataclass(frozen=True)
class Series:
    """Decimated time series of one run."""

    t: Array
    r: Array
    y: Array
    yr: Array
    u: Array
    x3: Array
    x3fb: Array
    y_meas: Array | None = None  # the measured position (what a sampled controller saw at its last sample)

    @property
    def e(self) -> Array:
        return np.asarray(self.yr - self.y)


@dataclass(frozen=True, slots=True)
class RunResult:
    """Metrics (and optionally series) of one run.

    F, P_mm : over the last full period; F_prev, P_prev_mm : over the period before;
    steady : ``|F - F_prev| <= STEADY_TOL``; u_peak : max |u| over the last period (V).
    """

    run: Run
    F: float
    P_mm: float
    F_prev: float
    P_prev_mm: float
    u_peak: float
    series: Series | None = field(default=None, repr=False)
    status: str = "ok"  # or why the run has no figures (an unstable loop, with on_unstable = "skip")

    @property
    def steady(self) -> bool:
        return abs(self.F - self.F_prev) <= STEADY_TOL


def _linear_checks(m: Array, viscous: Array, steepest: Array, h: Array | None = None) -> tuple[Array, Array]:
    """Per closed loop (``m``: the linear parts ``M[:6, :6]``, stacked): the rightmost pole with the
    viscous slope, and the fastest dynamics (1/s) with the steepest slope. Batched eigenvalue calls.

    With the runs' steps ``h``, the fastest dynamics are computed only where the step check could
    fail: the spectral radius is at most the matrix's 1- and infinity-norms, so where ``h`` times
    that bound passes the check, the check passes, and the figure returned is the steepest slope
    (a lower bound, only ever shown in the message of a failing check: none there).
    """
    n = len(m)
    lin = m.copy()
    lin[:, 1, 1] -= viscous
    eig = np.linalg.eigvals(lin)
    worst = eig[np.arange(n), np.argmax(eig.real, axis=1)]
    stiff = m.copy()
    stiff[:, 1, 1] -= steepest
    fastest = steepest.copy()
    need = np.ones(n, dtype=bool)
    if h is not None:
        a = np.abs(stiff)
        bound = np.minimum(a.sum(axis=2).max(axis=1), a.sum(axis=1).max(axis=1)) * (1.0 + 1e-6)
        with np.errstate(invalid="ignore"):
            need = ~(h * np.maximum(bound, steepest) <= MAX_H_LAMBDA)
    if need.any():
        fastest[need] = np.maximum(np.max(np.abs(np.linalg.eigvals(stiff[need])), axis=1), steepest[need])
    return worst, fastest


def _check_run(i: int, run: Run, linear: tuple[complex, float],
               unstable: Callable[[str], None] | None = None) -> None:
    """Raise :class:`SimulationError` naming run ``i`` for a bad step, frequency or duration
    (:func:`run_problems`), a step too large for the model, or an unstable loop (``unstable(note)``, when
    given, is told of that instead)."""

    def where() -> str:  # only for a message (describe() is most of the cost of a check that passes)
        return f"run {i} ({run.describe()})"

    problem = run_problems(run)
    if problem is not None:
        raise SimulationError(f"{where()}: {problem}")
    worst, lam = linear
    if worst.real > UNSTABLE_TOL:
        note = (f"the closed loop is unstable with this plant (linearized pole {worst.real:.4g}{worst.imag:+.4g}j); "
                "check the plant and model parameters")
        if unstable is None:
            raise SimulationError(f"{where()}: {note}")
        unstable(note)
        return
    if run.step * lam > MAX_H_LAMBDA:
        raise SimulationError(
            f"{where()}: step {run.step:g} s is too large for this model (fastest dynamics "
            f"{lam:.4g} 1/s; RK4 needs step <= {MAX_H_LAMBDA / lam:.3g} s)")


def _failing(h: Array, freq: Array, duration: Array, settling: Array, worst: NDArray[Any], lam: Array
             ) -> NDArray[np.bool_]:
    """The runs that fail any check of :func:`_check_run` (the same tests on arrays)."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        bad = ~(np.isfinite(h) & (h > 0))
        bad |= ~(np.isfinite(freq) & (freq > 0))
        bad |= ~rules.divides(h, duration)
        bad |= rules.too_short(duration, settling + 1.0 / freq)
        bad |= worst.real > UNSTABLE_TOL
        bad |= h * lam > MAX_H_LAMBDA
    return bad


def _stage_inputs(signal: Any, h: float, n: int) -> Array:
    """r at the start, the middle and the end of each of ``n`` steps, interleaved (``3 k + 0, 1, 2``): the
    end's value is the left limit (r just before ``(k + 1) h``), so that a step at a grid point acts from
    the step that starts there, as in the exact reference-model output."""
    k = np.arange(n, dtype=float)
    out = np.empty((n, 3))
    out[:, 0] = signal(k * h)
    out[:, 1] = signal((k + 0.5) * h)
    out[:, 2] = signal((k + 1.0) * h * (1.0 - 1e-12) - 1e-15)
    return out.ravel()


def _reference_generator(loop: ClosedLoop, omega: float, amp: float, h: float) -> Array:
    """``h`` times the generator of [reference model; sin; cos], padded to NY: its matrix
    exponential is the exact one-step transition (Van Loan), see :func:`_reference_steps`."""
    nr = loop.Ar.shape[0]
    if not (loop.cr[0] == 1.0 and np.all(loop.cr[1:] == 0.0)):
        raise ValueError("reference model output must be its first state")
    big = np.zeros((engine.NY, engine.NY))
    big[:nr, :nr] = loop.Ar
    big[:nr, engine.NY - 2] = amp * loop.br  # r = amp * s
    big[engine.NY - 2, engine.NY - 1] = omega  # s' = w c
    big[engine.NY - 1, engine.NY - 2] = -omega  # c' = -w s
    return big * h


def _reference_steps(generators: Array) -> Array:
    """The exact one-step transitions of a stack of :func:`_reference_generator` matrices
    (:func:`nestedctl._expm.expm`: numpy alone, since importing scipy.linalg would cost more of a
    Table II sweep than its runs)."""
    return expm(generators)


def simulate(runs: Sequence[Run], record_every: int | None = None,
             progress: Callable[[int], None] | None = None) -> list[RunResult]:
    """Integrate ``runs`` as batches; return one :class:`RunResult` per run, in order.

    Parameters
    ----------
    runs : sequence of Run
    record_every : int, optional
        Record the time series every ``record_every`` steps (``None``: metrics only).
    progress : callable, optional
        Called with the number of runs finished after each chunk, and with an estimate of it
        (never decreasing) during a long chunk.

    Raises
    ------
    SimulationError
        For a bad step, duration or frequency, a step too large for the model, or a run
        that diverges (non-finite or exploding states), naming the run.
    """
    if record_every is not None and (isinstance(record_every, bool) or not isinstance(record_every, (int, np.integer))
                                     or record_every < 1):
        raise SimulationError(f"record_every: {record_every!r} must be a whole number of steps >= 1 (or None)")
    if isinstance(runs, (str, bytes, Run)) or not isinstance(runs, Sequence):
        raise TypeError(f"runs: {type(runs).__name__} is not a sequence of Run "
                        "(nestedctl.spec.build_runs makes them)")
    for i, run in enumerate(runs):
        if not isinstance(run, Run):
            raise TypeError(f"runs[{i}]: {type(run).__name__} is not a Run (nestedctl.spec.build_runs makes them)")
        if run.score not in SCORES:
            raise SimulationError(f"runs[{i}].score: {run.score!r} must be one of {', '.join(SCORES)}")
    out: list[RunResult] = []
    # with a progress display, about 20 updates (chunks of 64 runs at least, both cores busy)
    size = CHUNK if progress is None else max(PROGRESS_CHUNK_MIN, min(CHUNK, math.ceil(len(runs) / 20)))
    shown = [0]

    def within(start: int, n: int) -> Callable[[float], None] | None:
        """Progress inside a chunk of ``n`` runs from ``start``: the share of its steps done, as runs."""
        if progress is None:
            return None

        def update(share: float) -> None:
            done = start + int(share * n)
            if done > shown[0]:
                shown[0] = done
                progress(done)

        return update

    for start in range(0, len(runs), size):
        chunk = runs[start:start + size]
        out.extend(_simulate_chunk(chunk, start, record_every, within(start, len(chunk))))
        if progress is not None:
            shown[0] = len(out)
            progress(len(out))
    return out

def _simulate_chunk(runs: Sequence[Run], offset: int, record_every: int | None,
                    progress: Callable[[float], None] | None = None) -> list[RunResult]:
    """One chunk of runs: its loops, friction and checks, references, integration and scores."""
    arrays = _run_arrays(runs)
    loops = _build_loops(runs, arrays.beta)
    friction = _pack_friction(runs)
    rig = _rig_loops(runs, offset, loops, friction)
    skipped = _pre_run_checks(runs, offset, arrays, loops, friction, rig)
    refs = _prepare_references(runs, loops, arrays)
    if refs.tabled:  # r and yr from the tables: the layout says so
        rig = rig if rig is not None else RigArrays(len(runs))
        rig.layout[sorted(refs.tabled), engine.LAYOUT.index("ref")] = 1
        for i in refs.discrete:  # F and P at the sample instants, where the discrete reference model is defined
            rig.layout[i, engine.LAYOUT.index("mevery")] = round(design_period(runs[i].design) / runs[i].step)
    measured = [i for i, run in enumerate(runs) if run.score == "measured"]
    if measured:  # F and P from the sensor: the layout says so
        rig = rig if rig is not None else RigArrays(len(runs))
        rig.score_measured(measured)
    batch = _engine_batch(loops, friction, arrays, refs, rig, record_every)
    for i in skipped:
        batch.status[i] = engine.STATUS_SKIPPED
    _integrate(batch, refs.nsteps, progress)
    _check_divergence(runs, offset, batch, skipped)
    return _score(runs, batch, refs, skipped, record_every)


@dataclass(frozen=True)
class _Arrays:
    """The runs' scalars as arrays."""

    beta: Array
    freq: Array
    amp: Array
    h: Array
    duration: Array
    settling: Array


def _run_arrays(runs: Sequence[Run]) -> _Arrays:
    return _Arrays(np.array([r.plant_beta for r in runs], dtype=float), np.array([r.freq for r in runs], dtype=float),
                   np.array([r.amplitude for r in runs], dtype=float), np.array([r.step for r in runs], dtype=float),
                   np.array([r.duration for r in runs], dtype=float), np.array([r.settling for r in runs], dtype=float))


@dataclass(frozen=True)
class _Loops:
    """The engine's linear parts of the chunk's runs (the ideal ones filled in here, the others by
    :class:`RigArrays`) and the continuous closed loops by (design, system)."""

    M: Array
    nvec: Array
    urow: Array
    x3row: Array
    fbrow: Array
    ideal: NDArray[np.bool_]
    closed: dict[tuple[int, str], ClosedLoop]  # M's plant row at some beta: read only through plant_rows


def _build_loops(runs: Sequence[Run], beta: Array) -> _Loops:
    """The closed loops, once per (design, system) for all of its plant betas at once (designs are shared
    between runs: nestedctl.spec caches them); the ideal runs' rows of the engine's arrays."""
    B, NX = len(runs), engine.NX
    M = np.zeros((B, NX, NX))
    nvec = np.zeros((B, NX))
    urow = np.zeros((B, NX))
    x3row = np.zeros((B, NX))
    fbrow = np.zeros((B, NX))
    ideal = np.array([(r.hardware is IDEAL or r.hardware == IDEAL) and not blocks.is_discrete(r.design) for r in runs])
    groups: dict[tuple[int, str], list[int]] = {}
    for i, run in enumerate(runs):
        groups.setdefault((id(run.design), run.system), []).append(i)
    closed: dict[tuple[int, str], ClosedLoop] = {}
    n7 = NX_RIGID
    for key, members in groups.items():
        run = runs[members[0]]
        if blocks.is_discrete(run.design):  # its controller and reference model come from nestedctl.discrete
            continue
        # the same for every plant beta but in the plant's row, which plant_rows writes for each run
        loop = closed[key] = _LOOPS.get((run.design,), (run.system,),
                                        functools.partial(closed_loop, run.system, run.design, run.plant_beta))
        idx = np.array([i for i in members if ideal[i]], dtype=np.int64)
        if len(idx):  # the ideal loop: the rigid cart under the continuous controller
            M[idx, :n7, :n7] = plant_rows(loop, beta[idx])
            nvec[idx, :n7], urow[idx, :n7], x3row[idx, :n7], fbrow[idx, :n7] = (loop.n, loop.urow, loop.x3row,
                                                                                loop.fbrow)
    return _Loops(M, nvec, urow, x3row, fbrow, ideal, closed)


@dataclass(frozen=True)
class _Friction:
    """The kernel's friction arrays of the chunk's runs and the slopes of their linear checks."""

    code: NDArray[np.int64]
    par: Array
    viscous: Array
    steepest: Array
    tv: Array
    tf: Array
    tn: NDArray[np.int64]
    bump: Array  # the Stribeck bump's exponent (NaN: the model uses no bump)


def _pack_friction(runs: Sequence[Run]) -> _Friction:
    """Each run's friction as the kernel takes it (code, parameter row, tabulated curve, bump exponent) and
    the slopes of the linear checks, once per (model, plant alpha): what the model says of itself."""
    B = len(runs)
    code = np.zeros(B, dtype=np.int64)
    par = np.zeros((B, N_PARAMS))
    viscous = np.zeros(B)
    steepest = np.zeros(B)
    bump = np.full(B, np.nan)
    tmax = max([len(pts[0]) for r in runs if (pts := r.friction.points) is not None] + [2])
    tv = np.zeros((B, tmax))
    tf = np.zeros((B, tmax))
    tn = np.zeros(B, dtype=np.int64)
    models: dict[tuple[int, float], tuple[int, Array, float, float, float, float]] = {}
    for i, run in enumerate(runs):
        fr, alpha = run.friction, run.plant_alpha
        mkey = (id(fr), alpha)
        got = models.get(mkey)
        if got is None:
            c, p = fr.kernel(alpha)
            exponent = fr.bump_exponent
            got = models[mkey] = (c, p, fr.viscous_slope(alpha), stiffness(fr, alpha),
                                  np.nan if exponent is None else exponent, fr.relaxation(alpha))
        code[i], par[i], viscous[i], steepest[i], bump[i], relax = got
        # a state whose relaxation RK4 could not take at this step is integrated exponentially (RK4 where it
        # can, so that every run RK4 could take keeps its arithmetic): the relaxation then sets no step, and
        # the step check bounds what does (exact_stiffness; docs/numerics.md)
        if run.step * relax > MAX_H_LAMBDA:
            par[i, P_ZEXP] = 1.0
            steepest[i] = fr.exact_stiffness(alpha)
        pts = fr.points
        if pts is not None:
            k = len(pts[0])
            tv[i, :k], tf[i, :k], tn[i] = pts[0], pts[1], k
    return _Friction(code, par, viscous, steepest, tv, tf, tn, bump)


def _rig_loops(runs: Sequence[Run], offset: int, loops: _Loops, friction: _Friction) -> RigArrays | None:
    """The engine's arrays of the runs that are not the ideal loop, with their linear checks (None: none)."""
    if loops.ideal.all():
        return None
    rig = RigArrays(len(runs))
    for i in np.flatnonzero(~loops.ideal).tolist():
        rig.build(i, offset, runs[i], loops.M, loops.nvec, loops.urow, loops.x3row, loops.fbrow,
                  float(friction.viscous[i]), float(friction.steepest[i]))
    rig.finish()
    return rig


def _ideal_linear_checks(runs: Sequence[Run], loops: _Loops, friction: _Friction, arrays: _Arrays
                         ) -> tuple[NDArray[np.complex128], Array]:
    """The rightmost pole and the fastest dynamics of the ideal loops, once per distinct (loop, slopes, step)."""
    B = len(runs)
    worst = np.zeros(B, dtype=complex)
    lam = np.zeros(B)
    ideal_idx = np.flatnonzero(loops.ideal)
    ideal_list = ideal_idx.tolist()
    if not len(ideal_idx):
        return worst, lam
    viscous, steepest, h = friction.viscous, friction.steepest, arrays.h
    unique: dict[tuple[int, str, float, float, float, float], int] = {}
    inverse = np.array([unique.setdefault(key, len(unique)) for key in
                        zip([id(runs[i].design) for i in ideal_list], [runs[i].system for i in ideal_list],
                            arrays.beta[ideal_idx].tolist(), viscous[ideal_idx].tolist(),
                            steepest[ideal_idx].tolist(), h[ideal_idx].tolist(), strict=True)], dtype=np.int64)
    first = np.zeros(len(unique), dtype=np.int64)
    first[inverse[::-1]] = ideal_idx[::-1]
    worst_u, lam_u = _linear_checks(loops.M[first, :6, :6], viscous[first], steepest[first], h[first])
    worst[ideal_idx], lam[ideal_idx] = worst_u[inverse], lam_u[inverse]
    return worst, lam


def _skip_or_raise(runs: Sequence[Run], offset: int, skipped: dict[int, str], i: int, note: str) -> None:
    """Run ``i`` has no figures, for ``note``: recorded in ``skipped`` if its spec asks so, else the batch stops."""
    if runs[i].on_unstable != "skip":
        raise SimulationError(f"run {offset + i} ({runs[i].describe()}): {note}")
    skipped[i] = note


def _pre_run_checks(runs: Sequence[Run], offset: int, arrays: _Arrays, loops: _Loops, friction: _Friction,
                    rig: RigArrays | None) -> dict[int, str]:
    """Every check before the integration (:func:`_check_run`, the rig's problems), naming the first run that
    fails; returns the runs found unstable whose spec asks to record them rather than stop (why, by run)."""
    worst, lam = _ideal_linear_checks(runs, loops, friction, arrays)
    skipped: dict[int, str] = {}
    unstable = functools.partial(_skip_or_raise, runs, offset, skipped)
    signals = [i for i, r in enumerate(runs) if r.signal is not None]
    freq_check = arrays.freq.copy()
    freq_check[signals] = math.inf  # no period to fit in the run
    with np.errstate(divide="ignore"):
        bad_runs = _failing(arrays.h, np.where(np.isinf(freq_check), 1e300, freq_check), arrays.duration,
                            arrays.settling, worst, lam)
    viscous, steepest = friction.viscous, friction.steepest
    for bad in np.flatnonzero(bad_runs & loops.ideal).tolist():
        # the fastest dynamics exactly (not only bounded), for the message
        _, fastest = _linear_checks(loops.M[bad:bad + 1, :6, :6], viscous[bad:bad + 1], steepest[bad:bad + 1])
        _check_run(offset + bad, runs[bad], (0j, float(fastest[0])))  # raises, naming the run
        _check_run(offset + bad, runs[bad], (complex(worst[bad]), float(fastest[0])), functools.partial(unstable, bad))
    if rig is not None:
        for i in np.flatnonzero(~loops.ideal).tolist():
            rig_worst, rig_lam = rig.linear[i]
            if not (bad_runs[i] or i in rig.problems or rig_worst.real > UNSTABLE_TOL
                    or arrays.h[i] * rig_lam > MAX_H_LAMBDA):
                continue  # every check below passes (bad_runs: run_problems' twin on arrays)
            _check_run(offset + i, runs[i], (0j, rig.linear[i][1]))
            if i in rig.problems and i not in rig.unstable:
                raise SimulationError(f"run {offset + i} ({runs[i].describe()}): {rig.problems[i]}")
            _check_run(offset + i, runs[i], rig.linear[i], functools.partial(unstable, i))
            if i in rig.problems and i not in skipped:
                unstable(i, rig.problems[i])
    return skipped


@dataclass
class _References:
    """How the engine generates each run's r and yr: the exact one-step transitions ``phi`` of the sine
    and its reference model, or rows of the tables ``rtab`` (r at the stage times) and ``yrtab`` (yr at
    the steps) for the runs in ``tabled``; the step counts and the metric windows."""

    phi: Array
    nsteps: NDArray[np.int64]
    wprev: Array
    wlast: Array
    signals: list[int]
    discrete: list[int]
    tabled: set[int]
    rtab: Array | None = None
    yrtab: Array | None = None
    rt_idx: NDArray[np.int64] | None = None
    yt_idx: NDArray[np.int64] | None = None


def _prepare_references(runs: Sequence[Run], loops: _Loops, arrays: _Arrays) -> _References:
    """The three reference pipelines: the sine's exact steps, a signal's tables (nestedctl.references), and
    the discrete reference model's tables."""
    signals = [i for i, r in enumerate(runs) if r.signal is not None]
    discrete = [i for i, r in enumerate(runs) if blocks.is_discrete(r.design)]
    tabled = set(signals) | set(discrete)  # r and yr from tables, not from the sine's exact step
    phi = _sine_steps(runs, loops, arrays, tabled)
    nsteps = np.round(arrays.duration / arrays.h).astype(np.int64)
    with np.errstate(divide="ignore"):
        t_end = nsteps * arrays.h
        wlast = t_end - 1.0 / arrays.freq
        wprev = t_end - 2.0 / arrays.freq
    refs = _References(phi, nsteps, wprev, wlast, signals, discrete, tabled)
    if signals or discrete:
        _reference_tables(runs, loops, refs)
    return refs


def _sine_steps(runs: Sequence[Run], loops: _Loops, arrays: _Arrays, tabled: set[int]) -> Array:
    """The exact one-step transition of [reference model; sin; cos] of each sine run, once per distinct
    (design, kind of system, frequency, amplitude, step), all exponentials in one call."""
    omega = 2.0 * math.pi * arrays.freq
    phi = np.zeros((len(runs), engine.NY, engine.NY))
    steps: dict[tuple[int, bool, float, float, float], list[int]] = {}
    for i, run in enumerate(runs):
        if i not in tabled:
            steps.setdefault((id(run.design), run.system == "standard", run.freq, run.amplitude, run.step),
                             []).append(i)
    known = {key: _SINE_STEPS.peek((runs[m[0]].design,), key[1:]) for key, m in steps.items()}
    missing = [key for key, step in known.items() if step is None]
    gens = []
    for key in missing:
        i = steps[key][0]
        run = runs[i]
        gens.append(_reference_generator(loops.closed[(id(run.design), run.system)], float(omega[i]), run.amplitude,
                                         run.step))
    for key, step in zip(missing, _reference_steps(np.stack(gens)) if gens else [], strict=True):
        step.setflags(write=False)
        known[key] = _SINE_STEPS.put((runs[steps[key][0]].design,), key[1:], step)
    for key, members in steps.items():
        phi[members] = known[key]
    return phi


def _reference_tables(runs: Sequence[Run], loops: _Loops, refs: _References) -> None:
    """The rows of ``refs``' tables, once per distinct input: a signal's r at the stage times and the exact
    yr of its reference model at the steps (its window may end the run); a discrete design's sine at the
    stage times and its reference model's yr at the samples, held."""
    B = len(runs)
    refs.rt_idx = np.zeros(B, dtype=np.int64)
    refs.yt_idx = np.zeros(B, dtype=np.int64)
    r_rows: dict[tuple[int, float, int], int] = {}
    y_rows: dict[tuple[Any, ...], int] = {}
    r_list: list[Array] = []
    y_list: list[Array] = []

    def row(rows: dict[Any, int], table: list[Array], key: Any, make: Callable[[], Array],
            objects: tuple[Any, ...]) -> int:
        """The row of ``key`` in ``table``; made by ``make()`` (or taken from the memo, by ``objects`` and the
        rest of ``key``) the first time."""
        if key not in rows:
            rows[key] = len(table)
            tag = "r" if table is r_list else "yr"
            table.append(_TABLES.get(objects, (tag, *key[len(objects):]), functools.partial(_frozen_row, make)))
        return rows[key]

    for i in refs.signals:
        run = runs[i]
        w0, w1 = run.window if run.window is not None else run.signal.default_window(run.duration)
        if w1 < run.duration - 1e-12:  # the window ends the run
            refs.nsteps[i] = round(w1 / run.step)
        refs.wlast[i] = refs.wprev[i] = w0
        n = int(refs.nsteps[i])
        loop = loops.closed.get((id(run.design), run.system))
        refs.rt_idx[i] = row(r_rows, r_list, (id(run.signal), run.step, n),
                             functools.partial(_stage_inputs, run.signal, run.step, n), (run.signal,))
        refs.yt_idx[i] = row(y_rows, y_list, (id(run.signal), id(run.design), run.system, run.step, n),
                             functools.partial(_signal_output, loop, run, n), (run.signal, run.design))
    for i in refs.discrete:
        run = runs[i]
        n = int(refs.nsteps[i])
        sine = references.Sine(run.amplitude, run.freq)
        ns = round(design_period(run.design) / run.step)
        refs.rt_idx[i] = row(r_rows, r_list, ("sine", run.amplitude, run.freq, run.step, n),
                             functools.partial(_stage_inputs, sine, run.step, n), ())
        refs.yt_idx[i] = row(y_rows, y_list, (id(run.design), run.system, run.amplitude, run.freq, run.step, n),
                             functools.partial(discrete_reference, run, n, ns), (run.design,))
    refs.rtab, refs.yrtab = _padded(r_list), _padded(y_list)


def _frozen_row(make: Callable[[], Array]) -> Array:
    """A table row made once and shared (read-only)."""
    out = np.asarray(make(), dtype=float)
    out.setflags(write=False)
    return out


def _signal_output(loop: ClosedLoop | None, run: Run, n: int) -> Array:
    """The exact yr of a signal's run at its ``n + 1`` step instants."""
    if loop is None:
        raise KeyError((id(run.design), run.system))
    return references.exact_output(loop.Ar, loop.br, loop.cr, run.signal, np.arange(n + 1, dtype=float) * run.step)


def _padded(rows: list[Array]) -> Array:
    """The rows as one zero-padded table."""
    out = np.zeros((len(rows), max(len(r) for r in rows)))
    for j, r in enumerate(rows):
        out[j, :len(r)] = r
    return out


def _bump_tables(friction: _Friction) -> tuple[Array, Array, NDArray[np.int64]]:
    """One Stribeck-bump table per exponent of the models that use the bump, and each run's table."""
    bumped = ~np.isnan(friction.bump)
    deltas = [float(d) for d in np.unique(friction.bump[bumped])] or [2.0]
    tables = [_BUMPS.get((), (d,), functools.partial(_frozen_bump, d)) for d in deltas]
    bump = np.stack([t for t, _ in tables])
    bump_meta = np.stack([m for _, m in tables])
    bump_idx = np.where(bumped, np.searchsorted(np.array(deltas), np.where(bumped, friction.bump, 0.0)), 0)
    return bump, bump_meta, bump_idx.astype(np.int64)


def _frozen_bump(delta: float) -> tuple[Array, Array]:
    """:func:`engine.bump_table` of ``delta``, read-only (shared through the memo)."""
    table, meta = engine.bump_table(delta)
    table.setflags(write=False)
    meta.setflags(write=False)
    return table, meta


def _engine_batch(loops: _Loops, friction: _Friction, arrays: _Arrays, refs: _References, rig: RigArrays | None,
                  record_every: int | None) -> engine.Batch:
    """The engine's batch of the chunk's arrays."""
    bump, bump_meta, bump_idx = _bump_tables(friction)
    rec_every = record_every or 1
    n_rec = int(np.max(refs.nsteps)) // rec_every + 1 if record_every else 0
    extra = rig.arrays() if rig is not None else {}
    if refs.rtab is not None:
        extra.update(rtab=refs.rtab, rt_idx=refs.rt_idx, yrtab=refs.yrtab, yt_idx=refs.yt_idx)
    return engine.Batch(loops.M, loops.nvec, loops.urow, loops.x3row, loops.fbrow, friction.code, friction.par,
                        friction.tv, friction.tf, friction.tn, refs.phi, arrays.amp, 2.0 * math.pi * arrays.freq,
                        arrays.h, refs.nsteps, refs.wprev, refs.wlast, rec_every, n_rec, bump, bump_meta, bump_idx,
                        **extra)


def _integrate(batch: engine.Batch, nsteps: NDArray[np.int64], progress: Callable[[float], None] | None) -> None:
    """The batch in slices of about SLICE_RUN_STEPS run-steps (a fraction of a second): Python sees Ctrl-C
    and SIGTERM between them; the state carried over makes the slicing invisible."""
    status = batch.status
    total = int(nsteps.sum())
    k0, last = 0, int(np.max(nsteps))
    while k0 < last:
        active = nsteps > k0
        active &= status == engine.STATUS_OK
        n_active = int(np.count_nonzero(active))
        if n_active == 0:
            break
        k1 = min(last, k0 + max(1, SLICE_RUN_STEPS // n_active))
        _signals.check()  # a signal whose KeyboardInterrupt was swallowed still stops the run
        engine.integrate(batch, k0, k1)
        k0 = k1
        if progress is not None and k0 < last:
            progress(int(np.minimum(nsteps, k0).sum()) / total)


def _check_divergence(runs: Sequence[Run], offset: int, batch: engine.Batch, skipped: dict[int, str]) -> None:
    """A run that diverged stops the batch, naming it (or, with on_unstable skip, joins ``skipped``);
    the skipped runs' accumulators become NaN."""
    status, fail = batch.status, batch.fail_step
    for bad in np.flatnonzero((status != engine.STATUS_OK) & (status != engine.STATUS_SKIPPED)).tolist():
        run = runs[bad]
        what = "a non-finite state" if status[bad] == engine.STATUS_NONFINITE else \
            f"a state beyond {engine.EXPLODE_LIMIT:g}"
        note = (f"the simulation diverged at t = {fail[bad] * run.step:.4g} s ({what}); the closed loop is "
                "unstable for this plant, or the step is too large")
        _skip_or_raise(runs, offset, skipped, bad, note)
    for i in skipped:
        batch.acc[i] = np.nan


def _score(runs: Sequence[Run], batch: engine.Batch, refs: _References, skipped: dict[int, str],
           record_every: int | None) -> list[RunResult]:
    """The metrics of every run at once (merit_from_integrals on arrays: the same operations), and the
    recorded series."""
    acc, rec = batch.acc, batch.rec
    with np.errstate(invalid="ignore", divide="ignore"):
        F = np.where(acc[:, 1] <= 0.0, np.nan, 100.0 * (1.0 - acc[:, 0] / acc[:, 1])).tolist()
        F_prev = np.where(acc[:, 5] <= 0.0, np.nan, 100.0 * (1.0 - acc[:, 4] / acc[:, 5])).tolist()
    P, P_prev, u_peak = (1000.0 * acc[:, 2]).tolist(), (1000.0 * acc[:, 6]).tolist(), acc[:, 3].tolist()
    for i in refs.signals:  # no previous period: the window is the whole measure
        F_prev[i], P_prev[i] = F[i], P[i]
    if not record_every:
        return [RunResult(run, F[i], P[i], F_prev[i], P_prev[i], u_peak[i], status=skipped.get(i, "ok"))
                for i, run in enumerate(runs)]
    results = []
    channels = (engine.CH_R, engine.CH_Y, engine.CH_YR, engine.CH_U, engine.CH_X3, engine.CH_X3FB, engine.CH_YM)
    for i, run in enumerate(runs):
        k = int(refs.nsteps[i]) // record_every + 1
        t: Array = np.arange(k, dtype=float) * (run.step * record_every)
        series = Series(t, *(np.array(rec[i, c, :k], dtype=float) for c in channels))
        results.append(RunResult(run, F[i], P[i], F_prev[i], P_prev[i], u_peak[i], series, skipped.get(i, "ok")))
    return results
