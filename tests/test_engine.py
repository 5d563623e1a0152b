"""Engine internals: the Stribeck-bump table, the engine in slices, the compile check."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

import nestedctl.simulate as simulate_module
from nestedctl import engine
from nestedctl.design import nested_design, standard_design
from nestedctl.engine import _bump, bump_table, needs_compiling
from nestedctl.errors import SimulationError
from nestedctl.friction import LuGre, Stribeck, Table, Viscous
from nestedctl.loops import ARCHITECTURES
from nestedctl.simulate import Run, RunResult, default_duration, simulate

BUMP_TOL = 1e-10


@pytest.mark.parametrize("delta", [1.0, 1.5, 2.0, 2.5, 3.0, 3.14, 3.5, 5.0], ids=str)
def test_bump_table_matches_the_exact_bump(delta: float) -> None:
    bt, bm = bump_table(delta)
    q = np.concatenate([np.linspace(-4.0, 4.0, 200_001), [1e-9, -1e-9, bm[0] * 0.999999, bm[0] * 1.01]])
    got = np.array([_bump(x, delta, bt, bm) for x in q])
    exact = np.exp(-np.abs(q) ** delta)
    assert np.max(np.abs(got - exact)) < BUMP_TOL


@pytest.mark.parametrize("delta", [0.7, 1.5, 2.5], ids=str)
def test_exponents_not_smooth_enough_are_computed_exactly(delta: float) -> None:
    bt, bm = bump_table(delta)
    assert bm[0] == 0.0
    assert _bump(0.3, delta, bt, bm) == pytest.approx(np.exp(-(0.3**delta)), rel=1e-15)
    assert _bump(0.0, delta, bt, bm) == 1.0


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

    def counted(*args: object) -> None:
        calls.append(args[21:23])  # k_start, k_stop
        real(*args)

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


# --- is the kernel to be compiled? ---------------------------------------------------------------

def _square(x: float) -> float:
    return x * x


def test_needs_compiling_reads_an_empty_and_a_populated_cache(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    import numba
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path))  # as NUMBA_CACHE_DIR would
    cold = numba.njit(cache=True)(_square)
    assert needs_compiling(cold)  # empty cache folder, nothing compiled
    assert cold(3.0) == 9.0  # compiles and saves into tmp_path
    assert not needs_compiling(cold)  # compiled in this process
    assert list(tmp_path.rglob("*.nbi"))
    warm = numba.njit(cache=True)(_square)  # a new dispatcher, as in a new process
    assert not warm.signatures
    assert not needs_compiling(warm)  # found in the populated cache
    for f in tmp_path.rglob("*.nb*"):
        f.unlink()
    assert needs_compiling(numba.njit(cache=True)(_square))


def test_the_compile_note_is_given_once_and_only_when_compiling(monkeypatch: pytest.MonkeyPatch) -> None:
    notes: list[str] = []
    monkeypatch.setattr(engine, "_announced", [])
    monkeypatch.setattr(engine, "on_compile", lambda: notes.append("compiling"))
    monkeypatch.setattr(engine, "needs_compiling", lambda kernel=None: False)
    engine.announce_compiling()
    assert notes == []
    monkeypatch.setattr(engine, "needs_compiling", lambda kernel=None: True)
    engine.announce_compiling()
    engine.announce_compiling()
    assert notes == ["compiling"]
