"""The fixed-step engine: linear plant == reference model, the paper's figures, accuracy, bad input."""

from __future__ import annotations

import importlib
import math
import re
from pathlib import Path

import control
import numpy as np
import pytest
from scipy import linalg
from scipy.integrate import solve_ivp

from nestedctl import batch
from nestedctl._expm import expm
from nestedctl.batch import Run, RunResult, default_duration, simulate
from nestedctl.catalog import ARCHITECTURES, DEFAULT_STEP
from nestedctl.design import nested_design, standard_design
from nestedctl.errors import SimulationError
from nestedctl.friction import Stribeck, Viscous
from nestedctl.loops import closed_loop, plant_rows
from nestedctl.spec import build_runs, load_spec

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
LINEAR_MAX_ERROR = 1e-6  # m, after the first second
LINEAR_MIN_F = 99.9999
STEP_HALVING_DF = 0.01  # points
IVP_STATE_TOL = 1e-6


def _run(system: str, friction: object, freq: float = 0.5, step: float = DEFAULT_STEP,
         duration: float | None = None, beta: float = 1.3) -> Run:
    design = standard_design() if system == "standard" else nested_design()
    return Run(system, design, 1.3, beta, friction, freq, 0.05, step,  # type: ignore[arg-type]
               duration or default_duration(freq, 1.0, step), 3.0)


def _config(name: str, **sim: float) -> RunResult:
    spec = load_spec(CONFIGS / f"{name}.yaml")
    runs = build_runs(spec)
    if sim:
        runs = [Run(r.system, r.design, r.plant_alpha, r.plant_beta, r.friction, r.freq, r.amplitude,
                    sim["step"], r.duration, r.settling, r.label) for r in runs]
    (res,) = simulate(runs, record_every=1)
    return res


@pytest.mark.parametrize("system", ARCHITECTURES)
@pytest.mark.parametrize("freq", [0.2, 1.0, 2.0], ids=lambda f: f"{f}Hz")
def test_linear_plant_tracks_its_reference_model_to_numerical_precision(system: str, freq: float) -> None:
    (res,) = simulate([_run(system, Viscous(), freq)], record_every=1)
    s = res.series
    assert s is not None
    after = s.t >= 1.0
    assert np.max(np.abs(s.e[after])) <= LINEAR_MAX_ERROR
    assert res.F >= LINEAR_MIN_F
    assert np.max(np.abs(s.yr)) > 0.01  # the comparison is not vacuous


def test_fig4_plant_input_is_a_sinusoid_of_about_0_4_volt() -> None:
    res = _config("fig4")
    s = res.series
    assert s is not None
    last = s.t >= s.t[-1] - 2.0
    amp = np.max(np.abs(s.u[last]))
    assert 0.30 <= amp <= 0.45
    # sinusoidal: a least-squares sine at 0.5 Hz explains the input to 1e-6
    w = 2 * np.pi * 0.5
    basis = np.column_stack([np.sin(w * s.t[last]), np.cos(w * s.t[last])])
    coef, *_ = np.linalg.lstsq(basis, s.u[last], rcond=None)
    assert np.max(np.abs(basis @ coef - s.u[last])) < 1e-6 * amp + 1e-9


def test_fig5_nonlinear_friction_degrades_the_standard_system() -> None:
    lin, nl = _config("fig4"), _config("fig5")
    assert 93.0 <= nl.F <= 97.5
    assert nl.u_peak >= 1.5 * lin.u_peak


def test_fig8_nested_observer_follows_its_reference_model() -> None:
    fig5, fig8 = _config("fig5"), _config("fig8")
    assert fig8.F >= 99.8
    assert fig8.P_mm <= fig5.P_mm / 4


@pytest.mark.parametrize("name", ["fig5", "fig8"])
def test_halving_the_step_changes_f_by_at_most_0_01(name: str) -> None:
    a = _config(name)
    b = _config(name, step=DEFAULT_STEP / 2)
    assert abs(a.F - b.F) <= STEP_HALVING_DF
    assert abs(a.P_mm - b.P_mm) <= 0.01


@pytest.mark.parametrize("system", ARCHITECTURES)
def test_engine_agrees_with_solve_ivp_on_a_smooth_friction_run(system: str) -> None:
    friction = Stribeck(Fc=0.3, Fs=0.5, vs=0.05, sign="tanh", v_eps=1e-2)
    run = _run(system, friction, freq=0.8, step=1e-4, duration=5.0)
    (res,) = simulate([run], record_every=10)
    s = res.series
    assert s is not None
    loop = closed_loop(system, run.design, run.plant_beta)
    w = 2 * math.pi * run.freq

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        dx = loop.M @ x + loop.n * (run.amplitude * math.sin(w * t))
        dx[1] -= float(friction.force(np.array([x[1]]), run.plant_alpha)[0])
        return dx

    sol = solve_ivp(rhs, (0.0, 5.0), np.zeros(7), method="DOP853", t_eval=s.t, rtol=1e-11, atol=1e-13)
    assert sol.success
    np.testing.assert_allclose(s.y, sol.y[0], atol=IVP_STATE_TOL, rtol=0)
    np.testing.assert_allclose(s.x3, loop.x3row @ sol.y, atol=IVP_STATE_TOL, rtol=0)
    np.testing.assert_allclose(s.x3fb, loop.fbrow @ sol.y, atol=IVP_STATE_TOL, rtol=0)
    np.testing.assert_allclose(s.u, loop.urow @ sol.y, atol=IVP_STATE_TOL * 100, rtol=0)


def test_reference_model_output_is_exact() -> None:
    """yr from the engine equals python-control's response of the reference model (eq. 11)."""
    run = _run("nested-reduced", Viscous(), freq=1.0, step=1e-3, duration=8.0)
    (res,) = simulate([run], record_every=1)
    s = res.series
    assert s is not None
    nd = nested_design()
    t = np.linspace(0, 8.0, 8001)
    resp = control.forced_response(nd.outer.reference_model, t, 0.05 * np.sin(2 * np.pi * t))
    # forced_response holds the input piecewise linear: its own error is O(dt^2)
    np.testing.assert_allclose(s.yr, resp.outputs, atol=1e-7)


def test_a_batch_equals_its_runs_one_by_one() -> None:
    runs = [_run(s, Stribeck(), f) for s in ARCHITECTURES for f in (0.5, 2.0)]
    together = simulate(runs)
    for run, res in zip(runs, together, strict=True):
        (alone,) = simulate([run])
        assert (alone.F, alone.P_mm, alone.u_peak) == (res.F, res.P_mm, res.u_peak)


def test_metrics_only_runs_keep_no_series() -> None:
    (res,) = simulate([_run("standard", Stribeck())])
    assert res.series is None


def test_result_records_carry_every_signal() -> None:
    (res,) = simulate([_run("nested-observer", Stribeck())], record_every=5)
    s = res.series
    assert s is not None
    n = len(s.t)
    assert all(len(x) == n for x in (s.r, s.y, s.yr, s.e, s.u, s.x3, s.x3fb))
    np.testing.assert_allclose(s.r, 0.05 * np.sin(2 * np.pi * 0.5 * s.t), atol=1e-12)
    assert not np.allclose(s.x3, s.x3fb)  # with friction the observer's x3 differs from x3, by design
    assert res.run.system == "nested-observer"


def test_unsteady_runs_are_flagged() -> None:
    # heavy friction at high frequency: the standard system need not be periodic
    res = simulate([_run("standard", Stribeck(Fc=0.8, Fs=1.5), 2.0)])[0]
    assert res.steady == (abs(res.F - res.F_prev) <= 0.1)


def test_an_unstable_loop_is_refused_naming_the_run() -> None:
    # a plant whose input acts with the opposite sign of the design model's: unstable loop
    run = _run("standard", Viscous(), 0.5, beta=-1.3)
    with pytest.raises(SimulationError, match=r"run 0 \(standard, f = 0.5 Hz\): the closed loop is unstable with "
                                              r"this plant \(linearized pole "):
        simulate([run])


def test_divergence_during_the_run_names_the_run(monkeypatch: pytest.MonkeyPatch) -> None:
    # the engine's own detector, for what the linearization cannot foresee: switch the
    # a-priori check off and let an unstable loop explode
    monkeypatch.setattr(importlib.import_module("nestedctl.batch"), "UNSTABLE_TOL", np.inf)
    run = _run("standard", Viscous(), 0.5, beta=-1.3)
    with pytest.raises(SimulationError, match=r"run 0 \(standard, f = 0.5 Hz\): the simulation diverged at t = "):
        simulate([run])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"step": 0.0, "duration": 8.0}, "step 0.0 must be a positive number of seconds"),
        ({"step": -1e-4, "duration": 8.0}, "step -0.0001 must be a positive number of seconds"),
        ({"step": 3e-4, "duration": 8.0}, "step 0.0003 s does not divide the duration 8 s"),
        ({"freq": 0.0, "duration": 8.0}, "frequency 0.0 must be > 0 Hz"),
        ({"freq": 0.2, "duration": 5.0}, "duration 5 s is shorter than the settling time plus one period (8 s)"),
        ({"step": 0.05, "duration": 8.0}, "step 0.05 s is too large for this model"),
    ],
    ids=lambda x: str(x) if isinstance(x, dict) else "",
)
def test_bad_run_parameters(kwargs: dict[str, float], message: str) -> None:
    args = {"freq": 0.5, "step": DEFAULT_STEP, "duration": None} | kwargs
    run = _run("standard", Stribeck(), args["freq"], args["step"], args["duration"])
    with pytest.raises(SimulationError, match=re.escape(message)):
        simulate([run])


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"beta": -1.3}, "the closed loop is unstable with this plant"),
        ({"step": 3e-4, "duration": 8.0}, "step 0.0003 s does not divide the duration 8 s"),
        ({"step": 0.05, "duration": 8.0}, "step 0.05 s is too large for this model"),
    ],
    ids=["unstable", "step-divides", "step-too-large"],
)
def test_the_first_bad_run_of_a_batch_is_named(bad: dict[str, float], message: str) -> None:
    # the checks run on the whole batch at once: the message must still name the first bad run
    good = [_run("standard", Stribeck(), 0.5, beta=b) for b in (1.1, 1.2)]
    first = _run("standard", Stribeck(), 1.0, **bad)
    later = _run("standard", Stribeck(), 0.5, beta=-2.0)  # unstable too, but after the first
    with pytest.raises(SimulationError, match=r"^run 2 \(standard, f = 1 Hz\): " + re.escape(message)):
        simulate([*good, first, good[0], later])


def test_loops_for_many_betas_equal_the_loops_one_by_one() -> None:
    betas = np.array([0.7, 1.3, 1.69, -0.2])
    for system in ARCHITECTURES:
        design = standard_design() if system == "standard" else nested_design()
        many = plant_rows(closed_loop(system, design, 1.0), betas)
        for b, m in zip(betas, many, strict=True):
            assert np.array_equal(m, closed_loop(system, design, float(b)).M)


def test_the_bounded_step_check_decides_as_the_exact_one() -> None:
    # the fastest dynamics are only bounded where the bound already passes the step check:
    # the check's verdict must be the exact one's, on either side of the limit
    runs = build_runs(load_spec(CONFIGS / "table2.yaml"))
    loops = [closed_loop(r.system, r.design, r.plant_beta) for r in runs]
    m = np.stack([lp.M[:6, :6] for lp in loops])
    visc = np.full(len(runs), 1.3)
    steep = np.linspace(10.0, 800.0, len(runs))
    _, exact = batch._linear_checks(m, visc, steep)
    for h in (1e-4, 1e-3, 3e-3, 5e-3, 2e-2):
        steps = np.full(len(runs), h)
        _, bounded = batch._linear_checks(m, visc, steep, steps)
        assert np.array_equal(h * bounded > batch.MAX_H_LAMBDA, h * exact > batch.MAX_H_LAMBDA)
        assert np.all(bounded <= exact)
    _, bounded = batch._linear_checks(m, visc, steep, np.full(len(runs), 5e-3))
    assert np.any(bounded == exact) and np.any(5e-3 * exact > batch.MAX_H_LAMBDA)


def test_a_bad_run_in_a_later_chunk_is_named_by_its_index_in_the_batch(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(importlib.import_module("nestedctl.batch"), "CHUNK", 2)
    runs = [_run("standard", Stribeck(), 0.5, beta=b) for b in (1.1, 1.2, 1.3, -1.3, 1.2)]
    with pytest.raises(SimulationError, match=r"^run 3 \(standard, f = 0.5 Hz\): the closed loop is unstable"):
        simulate(runs)


def test_the_reference_steps_of_a_stack_equal_those_one_by_one() -> None:
    # one expm call for a chunk's reference models: it must give each matrix's own figures, bit for
    # bit, and scipy's to rounding
    runs = build_runs(load_spec(CONFIGS / "table2.yaml"))
    gens = np.stack([batch._reference_generator(closed_loop(r.system, r.design, r.plant_beta), 2 * math.pi * r.freq,
                                                r.amplitude, r.step) for r in runs])
    many = batch._reference_steps(gens)
    for g, m in zip(gens, many, strict=True):
        assert np.array_equal(m, expm(g))
        assert np.max(np.abs(m - linalg.expm(g))) <= 1e-14
