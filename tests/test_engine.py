"""Engine internals: the Stribeck-bump table, the engine in slices and blocks, a missing kernel."""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib.util
import itertools
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import linalg

import nestedctl.batch as simulate_module
import nestedctl.rig as rig_module
from nestedctl import _engine_layout, controllers, engine
from nestedctl._expm import expm
from nestedctl.batch import Run, RunResult, default_duration, simulate
from nestedctl.blocks import Belt, Hardware
from nestedctl.catalog import ARCHITECTURES
from nestedctl.design import nested_design, standard_design
from nestedctl.discrete import discrete_nested_design
from nestedctl.engine import _bump, bump_table
from nestedctl.errors import SimulationError
from nestedctl.friction import P_DELTA, P_FC, P_FS, P_SIGMA, P_VEPS, P_VS, LuGre, Stribeck, Table, Viscous
from nestedctl.loops import closed_loop
from nestedctl.references import Samples, Step
from nestedctl.rig import Memo

BUMP_TOL = 1e-10


@pytest.mark.parametrize("delta", [1.0, 1.5, 2.0, 2.5, 3.0, 3.14, 3.5, 5.0], ids=str)
def test_bump_table_matches_the_exact_bump(delta: float) -> None:
    bt, bm = bump_table(delta)
    q = np.concatenate([np.linspace(-4.0, 4.0, 200_001), [1e-9, -1e-9, bm[0] * 0.999999, bm[0] * 1.01]])
    got = _bump(q, delta, bt, bm)
    exact = np.exp(-np.abs(q) ** delta)
    assert np.max(np.abs(got - exact)) < BUMP_TOL


@pytest.mark.parametrize("delta", [0.7, 1.5, 2.5], ids=str)
def test_exponents_not_smooth_enough_are_computed_exactly(delta: float) -> None:
    bt, bm = bump_table(delta)
    assert bm[0] == 0.0
    assert _bump(0.3, delta, bt, bm) == pytest.approx(np.exp(-(0.3**delta)), rel=1e-15)
    assert _bump(0.0, delta, bt, bm) == 1.0


def _kernel_tanh_threshold() -> float:
    """TANH_SATURATES as the compiled kernel reports it (nc_layout_real), checked against the layout module's."""
    _, reals, _ = engine.compiled_layout()
    got = dict(zip(_engine_layout.reals(), reals, strict=True))["TANH_SATURATES"]
    assert got == _engine_layout.TANH_SATURATES
    return got


def test_tanh_is_exactly_the_sign_beyond_the_kernels_threshold() -> None:
    # the kernel takes copysign(1, x) for tanh(x) where |x| >= TANH_SATURATES: the same double, so the
    # same figures as calling tanh; checked for the C library's tanh (the one the kernel links) and Python's
    t = _kernel_tanh_threshold()
    libm = ctypes.CDLL(ctypes.util.find_library("m"))
    libm.tanh.argtypes, libm.tanh.restype = [ctypes.c_double], ctypes.c_double
    inside = np.nextafter(t, 0.0)
    xs = np.concatenate([[t, np.nextafter(t, np.inf)], np.linspace(t, 2.0 * t, 20_001), np.geomspace(t, 1e308, 2_001),
                         [np.inf]])
    for x in itertools.chain(xs.tolist(), (-xs).tolist()):
        assert libm.tanh(x) == math.copysign(1.0, x), x
        assert math.tanh(x) == math.copysign(1.0, x), x
    # and the threshold is no vacuous bound: tanh is already exact at it, not far below it
    assert math.tanh(inside) == 1.0 and math.tanh(0.9 * t) < 1.0


def test_the_kernels_tanh_sign_force_is_the_formulas_with_tanh_on_both_sides_of_the_threshold() -> None:
    fr = Stribeck(sign="tanh", v_eps=1e-3)
    code, p = fr.kernel(1.3)
    bt, bm = bump_table(fr.delta)
    t = _kernel_tanh_threshold()
    for x in (0.5 * t, float(np.nextafter(t, 0.0)), t, float(np.nextafter(t, np.inf)), 1.5 * t):
        for v in (x * p[P_VEPS], -x * p[P_VEPS]):
            got, _ = engine._friction(code, p, np.zeros(2), np.zeros(2), 0, bt, bm, v, 0.0, 0.0)
            level = p[P_FC] + (p[P_FS] - p[P_FC]) * _bump(v / p[P_VS], p[P_DELTA], bt, bm)
            assert got == math.tanh(v / p[P_VEPS]) * level + p[P_SIGMA] * v, (x, v)


# --- the engine in slices: resumable calls give the very same figures -------------------------

ONE_CALL = 10**12  # run-steps per call: the whole batch in one call
ODD_SLICE = 997  # run-steps per call: many calls, cut at steps unrelated to RESYNC and CHECK_EVERY


def _mixed_runs() -> list[Run]:
    """Every architecture, several friction models and durations (so runs end in different slices)."""
    runs = []
    for i, system in enumerate(ARCHITECTURES):
        design = standard_design() if system == "standard" else nested_design()
        for friction, step in ((Stribeck(), 1e-3), (Stribeck(sign="karnopp"), 1e-4), (LuGre(), 5e-5),
                               (Table(v=(-1.0, 0.0, 1.0), F=(-1.6, 0.0, 1.6)), 1e-3)):
            freq = (0.5, 1.0, 2.0, 0.25)[i]
            duration = default_duration(freq, 1.0, step) if step == 1e-3 else 8.0
            runs.append(Run(system, design, 1.3, 1.3, friction, freq, 0.05, step, duration, 3.0))  # type: ignore[arg-type]
    return runs


def _figures(results: list[RunResult]) -> list[tuple[float, ...]]:
    return [(r.F, r.P_mm, r.F_prev, r.P_prev_mm, r.u_peak) for r in results]


def test_the_engine_in_slices_gives_bit_identical_results(monkeypatch: pytest.MonkeyPatch) -> None:
    runs = _mixed_runs()
    monkeypatch.setattr(simulate_module, "SLICE_RUN_STEPS", ONE_CALL)
    whole = simulate(runs, record_every=7)
    monkeypatch.setattr(simulate_module, "SLICE_RUN_STEPS", ODD_SLICE)
    calls = []
    real = engine.integrate

    def counted(batch: engine.Batch, k_start: int, k_stop: int) -> None:
        calls.append((k_start, k_stop))
        real(batch, k_start, k_stop)

    monkeypatch.setattr(engine, "integrate", counted)
    sliced = simulate(runs, record_every=7)
    assert len(calls) > 1000  # it was cut into many calls
    assert calls[0][0] == 0 and all(a[1] == b[0] for a, b in itertools.pairwise(calls))
    assert _figures(sliced) == _figures(whole)
    for a, b in zip(whole, sliced, strict=True):
        assert a.series is not None and b.series is not None
        for name in ("t", "r", "y", "yr", "u", "x3", "x3fb"):
            assert np.array_equal(getattr(a.series, name), getattr(b.series, name)), name


def test_divergence_is_found_at_the_same_step_in_slices(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(simulate_module, "UNSTABLE_TOL", np.inf)  # let an unstable loop explode
    design = standard_design()
    bad = Run("standard", design, 1.3, -1.3, Viscous(), 0.5, 0.05, 1e-3, 8.0, 3.0)  # type: ignore[arg-type]
    good = Run("standard", design, 1.3, 1.3, Viscous(), 0.5, 0.05, 1e-3, 8.0, 3.0)  # type: ignore[arg-type]
    messages = []
    for size in (ONE_CALL, ODD_SLICE):
        monkeypatch.setattr(simulate_module, "SLICE_RUN_STEPS", size)
        with pytest.raises(SimulationError, match=r"run 1 \(standard, f = 0.5 Hz\): the simulation diverged at t = ") \
                as info:
            simulate([good, bad])
        messages.append(str(info.value))
    assert messages[0] == messages[1]


def test_progress_moves_during_a_long_chunk_and_never_back(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(simulate_module, "SLICE_RUN_STEPS", 5000)
    design = nested_design()
    runs = [Run("nested-observer", design, 1.3, 1.3, Stribeck(), 0.5, 0.05, 1e-3, 8.0 + 2.0 * i, 3.0)  # type: ignore[arg-type]
            for i in range(8)]
    seen: list[int] = []
    simulate(runs, progress=seen.append)
    assert seen[-1] == len(runs)
    assert len(seen) > 2 and seen == sorted(seen) and len(set(seen)) == len(seen)


# --- what batches repeat, made once (rig.Memo): the same figures from the memo as without it ---------

def test_a_memo_answers_only_for_the_very_objects_and_forgets_the_least_recent() -> None:
    memo: Memo[np.ndarray] = Memo(2, max_bytes=3 * 8 * 100)
    a, twin = nested_design(), replace(nested_design())
    made = []

    def make(tag: str) -> np.ndarray:
        made.append(tag)
        return np.zeros(100)

    first = memo.get((a,), ("x",), lambda: make("a"))
    assert memo.get((a,), ("x",), lambda: make("again")) is first  # the same object and key: no new value
    assert memo.get((twin,), ("x",), lambda: make("twin")) is not first  # an equal design, another object
    assert memo.peek((a,), ("x",)) is first  # used last: kept
    memo.get((a,), ("y",), lambda: make("y"))  # another key: a third entry, beyond two
    assert made == ["a", "twin", "y"]
    assert memo.peek((twin,), ("x",)) is None  # the least recently used went
    assert memo.peek((a,), ("x",)) is first and memo.peek((a,), ("y",)) is not None
    big = Memo[np.ndarray](10, max_bytes=8 * 150)
    big.put((), (1,), np.zeros(100))
    big.put((), (2,), np.zeros(100))  # 1,600 bytes together: beyond max_bytes, the first goes
    assert big.peek((), (1,)) is None and big.peek((), (2,)) is not None


def _memo_runs() -> list[Run]:
    """A sine on the ideal loop, a step and a trajectory (signal tables), a discrete design (its reference
    model's tables) and a sampled belt rig: every memo of the batch (loops, sine steps, bumps, tables, controllers)."""
    sine = _mixed_runs()[::4]
    base = replace(sine[1], freq=0.0, duration=4.0, settling=0.0)
    signals = [replace(base, signal=Step(0.05, 0.3)),
               replace(base, signal=Samples(np.array([0.0, 1.0, 2.5]), np.array([0.0, 0.04, 0.01])))]
    discrete = [replace(sine[1], design=discrete_nested_design(T=1e-3),  # type: ignore[arg-type]
                        hardware=Hardware(sample_period=1e-3))]
    belt = [replace(sine[2], step=1e-4, hardware=Hardware(belt=Belt(f_res=40.0), sample_period=1e-3,
                                                          position_resolution=2e-5, velocity="difference"))]
    runs = sine + signals + discrete + belt
    return [replace(r, plant_beta=b) for r in runs for b in (1.2, 1.4)]


def test_batches_from_the_memo_give_the_figures_and_series_of_batches_made_afresh(
        monkeypatch: pytest.MonkeyPatch) -> None:
    runs = _memo_runs()
    warm = [simulate(runs, record_every=25) for _ in range(2)]  # the second from the memo

    def fresh() -> list[RunResult]:
        for name in ("_LOOPS", "_SINE_STEPS", "_BUMPS", "_TABLES"):
            monkeypatch.setattr(simulate_module, name, Memo(256))
        monkeypatch.setattr(rig_module, "_CONTROLLERS", Memo(256))
        return simulate(runs, record_every=25)

    for got in (warm[1], fresh()):
        assert _figures(got) == _figures(warm[0])
        for a, b in zip(got, warm[0], strict=True):
            assert a.series is not None and b.series is not None
            assert all(np.array_equal(getattr(a.series, c), getattr(b.series, c))
                       for c in ("t", "r", "y", "yr", "u", "x3", "x3fb"))
    # other plants on the same designs and references (a fit's next batch): as each run alone, afresh
    again = [replace(r, plant_beta=r.plant_beta * 0.9) for r in runs]
    from_memo = _figures(simulate(again))
    assert from_memo == [_figures(fresh_one)[0] for fresh_one in (simulate([r]) for r in again)]


def test_a_trajectory_keeps_its_own_copy_of_the_samples() -> None:
    t, r = np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.05, 0.0])
    sig = Samples(t, r)
    r[1] = 1.0  # the caller's array changes; the signal (a memo key by identity) does not
    assert sig(np.array([1.0]))[0] == 0.05
    with pytest.raises(ValueError, match="read-only"):
        sig.r[0] = 1.0


# --- lockstep blocks and threads: a run's figures do not depend on its neighbours -------------

def test_a_run_gives_the_same_figures_alone_in_any_block_and_on_any_number_of_threads(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # groups of 21 runs (a full block of 16, a narrow one of 4, one alone) and runs alone
    groups = [replace(r, plant_beta=1.2 + 0.01 * i) for r in _mixed_runs() if r.step == 1e-3 for i in range(21)]
    runs = _mixed_runs() + groups
    together = _figures(simulate(runs))
    alone = [_figures(simulate([r]))[0] for r in runs]
    assert together == alone
    monkeypatch.setattr(engine, "threads", 1)
    assert _figures(simulate(runs)) == together
    monkeypatch.setattr(engine, "threads", 3)
    assert _figures(simulate(runs[::-1])) == together[::-1]


def test_blocks_hold_runs_of_one_step_count_model_and_pattern() -> None:
    runs = _mixed_runs() * 5
    results = simulate(runs[:1])  # the kernel is loaded
    assert results
    n = len(runs)
    fcode = np.array([r.friction.kernel(1.3)[0] for r in runs], dtype=np.int64)
    fpar = np.stack([r.friction.kernel(1.3)[1] for r in runs])
    nsteps = np.array([round(r.duration / r.step) for r in runs], dtype=np.int64)

    loops = [closed_loop(r.system, r.design, r.plant_beta) for r in runs]
    M = np.stack([lp.M for lp in loops])
    nvec = np.stack([lp.n for lp in loops])
    blocks = engine.make_blocks(fcode, fpar, nsteps, M, nvec)
    assert blocks.shape[1] == engine.lanes()
    members = blocks[blocks >= 0]
    assert sorted(members.tolist()) == list(range(n))  # every run once
    for row in blocks:
        b = row[row >= 0]
        assert len(set(nsteps[b])) == 1 and len(set(fcode[b])) == 1 and len({float(x) for x in fpar[b, 9]}) == 1
        assert all(np.array_equal(M[b[0]] != 0, M[i] != 0) for i in b)
    # the order the threads take them in: the same blocks, the most work first
    ordered = engine.by_work(blocks, nsteps)
    assert sorted(map(tuple, ordered.tolist())) == sorted(map(tuple, blocks.tolist()))
    work = [int(nsteps[row[row >= 0]].sum()) for row in ordered]
    assert work == sorted(work, reverse=True) and work[0] > work[-1]


# --- a missing kernel ----------------------------------------------------------------------------

def test_a_missing_kernel_is_one_line_saying_to_reinstall(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(engine, "_lib", [])
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(engine.KernelMissingError,
                       match=r"missing .*; reinstall nestedctl to build it: pip install -e \.$"):
        simulate(_mixed_runs()[:1])


def test_the_cli_says_to_reinstall_when_the_kernel_is_missing(tmp_path: Path) -> None:
    code = ("import importlib.util, sys; real = importlib.util.find_spec; "
            "importlib.util.find_spec = lambda n, *a: None if n == 'nestedctl._engine' else real(n, *a); "
            "from nestedctl.cli import main; sys.argv = ['nestedctl', 'simulate', 'configs/table2.yaml', '--out', "
            f"{str(tmp_path / 'out')!r}]; main()")
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: the compiled simulation kernel nestedctl._engine is "
                                                   "missing"), done.stderr
    assert lines[0].endswith("pip install -e .")
    assert not (tmp_path / "out").exists()


# --- the matrix exponential of the run path (numpy alone) --------------------------------------

def test_expm_agrees_with_scipy_on_the_engines_matrices_and_on_random_ones() -> None:
    design = nested_design()
    loop = closed_loop("nested-observer", design, 1.3)
    mats = [simulate_module._reference_generator(loop, 2 * np.pi * f, 0.05, h)
            for f in (0.2, 2.0) for h in (1e-4, 1e-2)]
    ctrl = controllers.controller_block("nested-observer", design)
    n, m = ctrl.B.shape
    zoh = np.zeros((n + m, n + m))
    zoh[:n, :n], zoh[:n, n:] = ctrl.A, ctrl.B
    mats += [T * zoh for T in (1e-3, 2e-2)]  # a sampled controller's hold: norms up to about 10
    rng = np.random.default_rng(3)
    mats += list(rng.standard_normal((40, 6, 6)) * rng.uniform(0.01, 3.0, (40, 1, 1)))
    extended = np.finfo(np.longdouble).eps < 1e-17  # x86's 80-bit long double, or a quad
    for a in mats:
        size = np.max(np.abs(linalg.expm(a)))
        # scipy's expm itself is off by up to 2e-13 of the largest entry on the random ones
        assert np.max(np.abs(expm(a) - linalg.expm(a))) <= 1e-12 * size
        if extended:  # against a Taylor series in extended precision, scaled much further down
            assert np.max(np.abs(expm(a) - _expm_extended(a))) <= 2e-14 * size
    stack = np.stack(mats[-40:])  # a stack gives each matrix its own scaling
    assert np.array_equal(expm(stack), np.stack([expm(a) for a in stack]))
    assert np.array_equal(expm(np.zeros((3, 3))), np.eye(3))


def _expm_extended(a: np.ndarray) -> np.ndarray:
    """e^a by a 30-term Taylor series in long double, scaled to a 1-norm below 0.05 and squared back."""
    b = a.astype(np.longdouble)
    s = max(0, int(np.ceil(np.log2(float(np.max(np.sum(np.abs(b), axis=0))) / 0.05))))
    b = b / np.longdouble(2) ** s
    eye = np.eye(len(a), dtype=np.longdouble)
    e = eye.copy()
    for k in range(30, 0, -1):
        e = eye + (b @ e) / k
    for _ in range(s):
        e = e @ e
    return e


@pytest.mark.parametrize(("a", "message"), [(np.zeros((2, 3)), r"square matrix .* shape \(2, 3\)"),
                                             (np.array([[np.nan]]), "non-finite entries")])
def test_expm_refuses_what_it_cannot_take(a: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        expm(a)
