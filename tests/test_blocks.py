"""Engine v2: plant and controller blocks, sampled-data control, actuator and sensor effects, the belt drive."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import control
import numpy as np
import pytest
import yaml
from scipy import linalg

from nestedctl import blocks, catalog, controllers, engine
from nestedctl.batch import Run, default_duration, simulate
from nestedctl.blocks import Belt, Hardware
from nestedctl.catalog import ARCHITECTURES
from nestedctl.design import nested_design, standard_design
from nestedctl.discrete import discrete_nested_design, discrete_standard_design
from nestedctl.errors import ConfigError, SimulationError
from nestedctl.friction import Stribeck, Viscous
from nestedctl.loops import closed_loop
from nestedctl.references import Step, Trapezoid
from nestedctl.rig import run_problems
from nestedctl.schema import Spec
from nestedctl.spec import build_runs, parse_spec
from tests.conftest import run_cli

STD, NESTED = standard_design(), nested_design()
#: The Table II curve (configs/table2.yaml).
TABLE2 = Stribeck(Fc=0.0, Fs=0.584, vs=0.162, delta=4.2, sigma=0.62, sign="sat", dv=0.0108)


def _run(system: str, friction: object = TABLE2, freq: float = 0.5, step: float = 1e-3,
         hardware: Hardware = blocks.IDEAL, duration: float | None = None) -> Run:
    design = STD if system == "standard" else NESTED
    return Run(system, design, 1.3, 1.3, friction, freq, 0.05, step,  # type: ignore[arg-type]
               duration or default_duration(freq, 1.0, step), 3.0, (), hardware)


# ------------------------------------------------------------------ the blocks themselves

@pytest.mark.parametrize("system", ARCHITECTURES)
def test_interconnection_is_the_paper_loop(system: str) -> None:
    """The rigid plant and the continuous controller interconnect into the loop whose poles the design placed."""
    design = STD if system == "standard" else NESTED
    ctrl = controllers.controller_block(system, design)
    poles = blocks.loop_eigenvalues(blocks.rigid_plant(1.3), np.array([1.3]), ctrl)
    placed = STD.poles if system == "standard" else np.concatenate(
        [NESTED.outer.poles]
        + ([NESTED.observer.poles] if system == "nested-observer" else [])
        + ([np.array([NESTED.reduced.pole])] if system == "nested-reduced" else []))
    assert np.allclose(np.sort_complex(poles), np.sort_complex(placed), atol=1e-8)
    # the engine's rigid loop (closed_loop) carries the same matrix
    loop = closed_loop(system, design, 1.3)
    lin = loop.M[:6, :6].copy()
    lin[1, 1] -= 1.3
    idx = [0, 1, *(2 + s for s in ctrl.slots)]
    assert np.allclose(np.sort_complex(np.linalg.eigvals(lin[np.ix_(idx, idx)])), np.sort_complex(placed), atol=1e-8)


@pytest.mark.parametrize("method", catalog.METHODS)
@pytest.mark.parametrize("system", ARCHITECTURES)
def test_discrete_matrices_are_python_controls(system: str, method: str) -> None:
    design = STD if system == "standard" else NESTED
    cont = controllers.controller_block(system, design)
    T = 0.004
    ours = controllers.sampled_controller(cont, T, method)
    theirs = control.sample_system(control.ss(cont.A, cont.B, cont.C, cont.D), T, method=method)
    for a, b in ((ours.A, theirs.A), (ours.B, theirs.B), (ours.C, theirs.C), (ours.D, theirs.D)):
        assert np.allclose(a, b, rtol=1e-13, atol=1e-15)
    # and the user's StateSpace (r, y, v -> u) is python-control's of the continuous realization
    ss = ours.statespace()
    ref = control.sample_system(cont.statespace(), T, method=method)
    assert ss.dt == T and ss.input_labels == ["r", "y", "v"] and ss.output_labels == ["u"]
    assert np.allclose(ss.D, ref.D, rtol=1e-13, atol=1e-15) and np.allclose(ss.A, ref.A, rtol=1e-13, atol=1e-15)


def test_stiff_belt_is_the_rigid_cart_linearly() -> None:
    """A belt as stiff as you like: its slow poles are the rigid loop's, its own mode at f_res."""
    ctrl = controllers.controller_block("nested-reduced", NESTED)
    belt = blocks.belt_plant(1.3, Belt(500.0, 0.05, 1.0))
    poles = blocks.loop_eigenvalues(belt, np.array([1.3]), ctrl)
    rigid = blocks.loop_eigenvalues(blocks.rigid_plant(1.3), np.array([1.3]), ctrl)
    slow = np.sort_complex(poles[np.abs(poles) < 1000])
    assert np.allclose(slow, np.sort_complex(rigid), rtol=1e-3)
    fast = poles[np.abs(poles) >= 1000]
    assert np.allclose(np.abs(fast), 2 * math.pi * 500.0, rtol=0.01)


# ------------------------------------------------------------------ the engine with the blocks

def test_ideal_hardware_through_the_general_path_is_bit_identical() -> None:
    """The rig path with nothing that acts (a saturation no run reaches) gives the ideal loop's figures."""
    runs = [_run(s, freq=f) for s in ARCHITECTURES for f in (0.5, 1.5)]
    ideal = simulate(runs)
    wide = simulate([dataclasses.replace(r, hardware=Hardware(u_max=1e9)) for r in runs])
    for a, b in zip(ideal, wide, strict=True):
        assert abs(a.F - b.F) < 1e-9 and abs(a.P_mm - b.P_mm) < 1e-9


def test_sampled_controller_converges_to_the_continuous_one() -> None:
    """ZOH sampling costs F in proportion to T: within 0.01 points at T = 0.1 ms (0.5 and 1 Hz), and the
    error shrinks tenfold from 1 ms to 0.1 ms (first order) at every cell, 1.5 Hz included."""
    h = 1e-4
    runs = [_run(s, freq=f, step=h) for s in ARCHITECTURES for f in (0.5, 1.0, 1.5)]
    cont = simulate(runs)
    fine = simulate([dataclasses.replace(r, hardware=Hardware(sample_period=1e-4)) for r in runs])
    coarse = simulate([dataclasses.replace(r, hardware=Hardware(sample_period=1e-3)) for r in runs])
    for c, a, b in zip(cont, fine, coarse, strict=True):
        d_fine, d_coarse = abs(a.F - c.F), abs(b.F - c.F)
        if c.run.freq <= 1.0:
            assert d_fine <= 0.01, (c.run.describe(), d_fine)
        assert d_fine <= 0.2 * d_coarse + 2e-4, (c.run.describe(), d_fine, d_coarse)


def _exact_sampled_loop(system: str, T: float, n: int, velocity: str = "ideal", delay: int = 0,
                        tau: float = 0.01, amp: float = 0.05, freq: float = 0.5) -> np.ndarray:
    """The linear cart (x'' = -1.3 x' + 1.3 u) under the sampled controller, by the exact ZOH
    difference equations: y at the sample instants 0, T, ..., n T."""
    design = STD if system == "standard" else NESTED
    ctrl = controllers.sampled_controller(controllers.controller_block(system, design), T)
    A = np.array([[0.0, 1.0], [0.0, -1.3]])
    b = np.array([0.0, 1.3])
    gen = np.zeros((3, 3))
    gen[:2, :2], gen[:2, 2] = A * T, b * T
    ex = linalg.expm(gen)
    phi, gam = ex[:2, :2], ex[:2, 2]
    x = np.zeros(2)
    xc = np.zeros(len(ctrl.states))
    yprev = vf = unext = 0.0
    f = math.exp(-T / tau)
    ys = [0.0]
    for k in range(n):
        r = amp * math.sin(2 * math.pi * freq * k * T)
        y = x[0]
        if velocity == "ideal":
            v = x[1]
        else:
            d = (y - yprev) / T
            if velocity == "difference":
                v = d
            else:
                vf = f * vf + (1 - f) * d
                v = vf
        yprev = y
        w = np.array([r, y, v])
        u = float(ctrl.C[0] @ xc + ctrl.D[0] @ w)
        xc = ctrl.A @ xc + ctrl.B @ w
        applied, unext = (unext, u) if delay else (u, 0.0)
        x = phi @ x + gam * applied
        ys.append(x[0])
    return np.array(ys)


@pytest.mark.parametrize(("system", "velocity", "delay"), [
    ("standard", "ideal", 0), ("nested-measured", "ideal", 1), ("nested-observer", "difference", 0),
    ("nested-reduced", "filtered", 1), ("standard", "difference", 1)])
def test_linear_plant_under_a_sampled_controller_is_the_exact_difference_equation(
        system: str, velocity: str, delay: int) -> None:
    """At the sample instants the engine's linear cart is the exact ZOH discretization, to RK4's precision."""
    T, h = 0.005, 0.001
    hw = Hardware(sample_period=T, velocity=velocity, delay=delay,
                  velocity_tau=0.01 if velocity == "filtered" else None)
    run = _run(system, Viscous(), freq=0.5, step=h, hardware=hw, duration=8.0)
    (res,) = simulate([run], record_every=round(T / h))
    assert res.series is not None
    exact = _exact_sampled_loop(system, T, round(8.0 / T), velocity, delay)
    assert np.max(np.abs(res.series.y - exact)) < 1e-10


def test_quantizer_errors_are_bounded_by_half_a_count() -> None:
    q = 2e-4  # a coarse encoder, so that the rounding shows
    ns = 2
    hw = Hardware(sample_period=ns * 1e-3, position_resolution=q)
    (res,) = simulate([_run("nested-reduced", hardware=hw)], record_every=ns)
    s = res.series
    assert s is not None and s.y_meas is not None
    # the measured position recorded at t_j was taken at the sample t_{j-1}: it is y(t_{j-1}) rounded
    err = s.y_meas[1:] - s.y[:-1]
    assert np.max(np.abs(err)) <= q / 2 * (1 + 1e-9)
    assert np.max(np.abs(err)) > 0.4 * q  # the quantizer acts
    assert np.allclose(s.y_meas / q, np.round(s.y_meas / q), atol=1e-9)  # whole counts


@pytest.mark.parametrize("hw", [Hardware(u_max=0.3), Hardware(sample_period=0.002, u_max=0.3),
                                Hardware(sample_period=0.002, u_max=0.3, dac=0.07)])
def test_saturation_is_never_exceeded(hw: Hardware) -> None:
    runs = [_run(s, freq=1.5, hardware=hw) for s in ("standard", "nested-reduced")]
    free = simulate([dataclasses.replace(r, hardware=blocks.IDEAL) for r in runs], record_every=1)
    for res, ref in zip(simulate(runs, record_every=1), free, strict=True):
        assert res.series is not None and ref.series is not None
        assert np.max(np.abs(ref.series.u)) > 0.3  # the unsaturated loop asks for more
        assert np.max(np.abs(res.series.u)) <= 0.3
        assert res.u_peak <= 0.3
        if hw.dac:
            levels = res.series.u[np.abs(res.series.u) < 0.3] / hw.dac
            assert np.allclose(levels, np.round(levels), atol=1e-9)


def test_stiff_belt_reproduces_the_rigid_results() -> None:
    h = 5e-4  # 10 steps a period of a 200 Hz resonance
    runs = [_run(s, freq=f, step=h) for s in ARCHITECTURES for f in (0.2, 0.5, 0.8, 1.0, 1.5, 2.0)]
    rigid = simulate(runs)
    for measure in ("motor", "cart"):
        belt = simulate([dataclasses.replace(r, hardware=Hardware(belt=Belt(200.0, 0.05, 1.0, measure=measure)))
                         for r in runs])
        worst = max(abs(a.F - b.F) for a, b in zip(rigid, belt, strict=True))
        assert worst <= 0.05, (measure, worst)


def test_friction_split_between_motor_and_cart() -> None:
    """Friction on both sides, split: a stiff belt again gives the rigid cart (the forces add up)."""
    h = 5e-4
    runs = [_run("nested-reduced", freq=f, step=h) for f in (0.5, 1.5)]
    rigid = simulate(runs)
    for on in ("motor", "both"):
        belt = simulate([dataclasses.replace(r, hardware=Hardware(belt=Belt(200.0, 0.05, 1.0, friction_on=on,
                                                                            friction_split=0.3))) for r in runs])
        assert max(abs(a.F - b.F) for a, b in zip(rigid, belt, strict=True)) <= 0.05


def test_a_soft_belt_is_excited_by_a_fast_inner_loop() -> None:
    """The paper's Sec. IV: a faster inner loop excites the belt. With a 5 Hz belt measured at the motor,
    the least damped mode of the loop loses damping steadily as Tsv shrinks; measured at the cart (the belt
    between the sensor and the motor) the rigid design is unstable outright, and simulate says so."""
    belt = Belt(5.0, 0.05, 1.0)
    damping = []
    for tsv in (0.5, 0.25, 0.1, 0.05):
        ctrl = controllers.controller_block("nested-reduced", nested_design(1.3, 1.3, 1.0, tsv, tsv / 4))
        z = blocks.loop_eigenvalues(blocks.belt_plant(1.3, belt), np.array([0.62]), ctrl)
        damping.append(float(np.min(-z.real / np.abs(z))))
    assert all(a > b for a, b in itertools.pairwise(damping)), damping
    assert damping[-1] < 0.1 < damping[1]
    cart = dataclasses.replace(belt, measure="cart")
    with pytest.raises(SimulationError, match=r"the closed loop is unstable with this plant"):
        simulate([_run("nested-reduced", hardware=Hardware(belt=cart))])


def test_noise_is_seeded_and_reproducible() -> None:
    hw = Hardware(sample_period=0.001, noise_position=2e-5, noise_velocity=1e-3, seed=7)
    run = _run("nested-reduced", hardware=hw)
    (a,), (b,) = simulate([run]), simulate([run])
    (c,) = simulate([dataclasses.replace(run, hardware=dataclasses.replace(hw, seed=8))])
    (quiet,) = simulate([dataclasses.replace(run, hardware=Hardware(sample_period=0.001))])
    assert a.F == b.F and a.P_mm == b.P_mm
    assert a.F != c.F and a.F != quiet.F
    z = engine.normals(12345, 200_000)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01


# ------------------------------------------------------------------ bad input

def test_unstable_sampled_loop_is_refused_before_the_run() -> None:
    run = _run("nested-measured", hardware=Hardware(sample_period=0.1))
    with pytest.raises(SimulationError, match=r"the sampled loop is unstable \(largest \|z\| = 1\.1\d+ at "
                                              r"T = 0\.1 s, zoh\); shorten the sample period"):
        simulate([run])


def test_sample_period_not_a_whole_number_of_steps_in_the_library() -> None:
    with pytest.raises(SimulationError, match=r"sample period 0\.0015 s is not a whole number of steps"):
        simulate([_run("standard", hardware=Hardware(sample_period=0.0015))])


def test_belt_the_step_cannot_resolve_in_the_library() -> None:
    with pytest.raises(SimulationError, match=r"step 0\.001 s cannot resolve the belt resonance at 300 Hz"):
        simulate([_run("standard", hardware=Hardware(belt=Belt(300.0)))])


def test_a_rig_with_two_problems_is_refused_for_its_sample_period_first() -> None:
    run = _run("standard", hardware=Hardware(belt=Belt(300.0), sample_period=0.0015))
    with pytest.raises(SimulationError, match=r"^run 0 \(standard, f = 0\.5 Hz\): the controller's sample period "
                                              r"0\.0015 s is not a whole number of steps \(0\.001 s\)$"):
        simulate([run])


def test_the_batch_rules_in_one_place() -> None:
    """rig.run_problems: the run-length, whole-step and belt rules the batch applies (through nestedctl.rules)."""
    run = _run("standard", hardware=Hardware(belt=Belt(300.0), sample_period=0.0015))
    assert run_problems(run) is None
    assert run_problems(run, "sampling", 0.0015) == ("the controller's sample period 0.0015 s is not a whole number "
                                                      "of steps (0.001 s)")
    assert run_problems(run, "belt") == ("step 0.001 s cannot resolve the belt resonance at 300 Hz "
                                          "(10 steps a period: step <= 0.000333 s)")
    assert run_problems(run, "sampling", 0.002) is None
    short = dataclasses.replace(run, duration=2.0)
    assert run_problems(short) == "duration 2 s is shorter than the settling time plus one period (5 s)"


@pytest.mark.parametrize(("doc", "line"), [
    ({"controller": {"sample_period": 0.0015}},
     "controller.sample_period: 0.0015 s is not a whole number of simulation steps (0.001 s)"),
    ({"controller": {"sample_period": 0.0005}},
     "controller.sample_period: 0.0005 s is not a whole number of simulation steps (0.001 s)"),
    ({"controller": {"sample_period": -0.001}}, "controller.sample_period: -0.001 must be > 0"),
    ({"controller": {"sample_period": 0.002, "method": "magic"}},
     "controller.method: 'magic' is not a discretization method; choose from zoh, foh, tustin, euler, backward_diff"),
    ({"controller": {"delay": 2}}, "controller.delay: 2 must be 0 or 1 (samples)"),
    ({"actuator": {"u_max": 0}}, "actuator.u_max: 0 must be > 0"),
    ({"actuator": {"dac_resolution": -1}}, "actuator.dac_resolution: -1 must be > 0"),
    ({"actuator": {"dac_resolution": 0.01}},
     "actuator.dac_resolution: needs a sampled controller (set controller.sample_period)"),
    ({"sensors": {"position_resolution": 0}}, "sensors.position_resolution: 0 must be > 0"),
    ({"sensors": {"position_resolution": 1e-5}},
     "sensors.position_resolution: needs a sampled controller (set controller.sample_period)"),
    ({"sensors": {"velocity": "difference"}},
     "sensors.velocity: needs a sampled controller (set controller.sample_period)"),
    ({"sensors": {"velocity": "psychic"}, "controller": {"sample_period": 0.001}},
     "sensors.velocity: 'psychic' is not a velocity measurement; choose from ideal, difference, filtered"),
    ({"sensors": {"velocity": "filtered"}, "controller": {"sample_period": 0.001}},
     "sensors.velocity_filter: required with velocity: filtered (the filter's time constant, s)"),
    ({"sensors": {"velocity_filter": 0.01}, "controller": {"sample_period": 0.001}},
     "sensors.velocity_filter: given, but velocity is ideal (the filter is used with velocity: filtered)"),
    ({"sensors": {"position_noise": -1e-6}, "controller": {"sample_period": 0.001}},
     "sensors.position_noise: -1e-06 must be >= 0"),
    ({"sensors": {"velocity_noise": 1e-3}},
     "sensors.velocity_noise: needs a sampled controller (set controller.sample_period)"),
    ({"sensors": {"noise_seed": -3}}, "sensors.noise_seed: -3 must be a whole number >= 0 (and below 2**63)"),
    ({"plant": {"belt": {"zeta": 0.1}}}, "plant.belt.f_res: missing"),
    ({"plant": {"belt": {"f_res": 0}}}, "plant.belt.f_res: 0 must be > 0"),
    ({"plant": {"belt": {"f_res": 300}}},
     "plant.belt.f_res: the step 0.001 s cannot resolve a 300 Hz resonance (simulation.step <= 0.000333 s: "
     "10 steps a period)"),
    ({"plant": {"belt": {"f_res": 10, "zeta": -0.1}}}, "plant.belt.zeta: -0.1 must be >= 0"),
    ({"plant": {"belt": {"f_res": 10, "mass_ratio": 0}}}, "plant.belt.mass_ratio: 0 must be > 0"),
    ({"plant": {"belt": {"f_res": 10, "friction_split": 1.5}}},
     "plant.belt.friction_split: 1.5 must be between 0 and 1"),
    ({"plant": {"belt": {"f_res": 10, "friction_on": "wheels"}}},
     "plant.belt.friction_on: 'wheels' must be one of cart, motor, both"),
    ({"plant": {"belt": {"f_res": 10, "measure": "belt"}}}, "plant.belt.measure: 'belt' must be one of motor, cart"),
    ({"plant": {"belt": {"f_res": 10, "stiffness": 3}}}, "plant.belt.stiffness: unknown key"),
    ({"controller": {"period": 0.001}}, "controller.period: unknown key"),
])
def test_bad_rig_keys_get_one_line(doc: dict[str, object], line: str) -> None:
    with pytest.raises(ConfigError) as info:
        Spec(**doc)
    assert any(e == line or e.startswith(line) for e in info.value.errors), info.value.errors


def test_drawn_sample_period_is_checked_at_every_draw() -> None:
    doc = {"controller": {"sample_period": {"distribution": "uniform", "low": 0.001, "high": 0.005}},
           "samples": 5, "systems": ["standard"], "reference": {"freqs": [0.5]}}
    with pytest.raises(ConfigError) as info:
        parse_spec(doc)
    assert info.value.errors[0].startswith("controller.sample_period: ") and "whole number" in info.value.errors[0]


def test_unstable_sampled_loop_from_the_cli(tmp_path: Path) -> None:
    spec = tmp_path / "slow.yaml"
    spec.write_text(yaml.safe_dump({"controller": {"sample_period": 0.1}, "systems": ["nested-measured"],
                                    "reference": {"freqs": [0.5]}}))
    code, _out, err = run_cli("sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet")
    assert code == 1
    lines = err.strip().splitlines()
    assert "the sampled loop is unstable (largest |z| = 1.10" in lines[0], err
    assert lines[1:] == [f"error: nothing was written to {tmp_path / 'out'}"]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("system", ARCHITECTURES)
def test_linear_plant_tracks_a_step_and_a_move_exactly(system: str) -> None:
    """Beyond sines: r and yr from nestedctl.references; the linear cart is its reference model to ~1e-10."""
    for signal in (Step(0.05, 0.5), Trapezoid(0.1, 0.2, 1.0, 0.3)):
        run = dataclasses.replace(_run(system, Viscous(), duration=5.0), freq=0.0, signal=signal)
        (res,) = simulate([run], record_every=1)
        assert res.series is not None
        assert np.max(np.abs(res.series.e)) < 1e-9
        assert res.F > 100 - 1e-9
        # the recorded r at t_k is the end of the step before (its left limit at the jump)
        assert np.allclose(res.series.r[1:], signal(res.series.t[1:] - 1e-9))


def test_a_step_spec_runs_one_run_per_system_with_a_window() -> None:
    doc = {"reference": {"signal": "step", "amplitude": 0.05, "start": 0.5, "window": [0.5, 3.0]},
           "simulation": {"duration": 5.0}, "plant": {"friction": {"model": "stribeck"}}}

    runs = build_runs(parse_spec(doc))
    assert len(runs) == 4 and all(r.freq == 0.0 and r.window == (0.5, 3.0) for r in runs)
    res = simulate(runs, record_every=10)
    for r in res:
        assert r.series is not None and abs(r.series.t[-1] - 3.0) < 1e-9  # the window ends the run
        assert 90 < r.F <= 100


def test_a_step_spec_without_a_duration_runs_past_its_last_corner() -> None:
    move = {"signal": "trapezoid", "distance": 0.6, "speed": 0.1, "acceleration": 0.5, "start": 1.0}
    (run,) = build_runs(parse_spec({"reference": move, "systems": ["standard"]}))
    assert run.duration == pytest.approx(1.0 + 6.2 + 3.0)  # the move ends at 7.2 s, then 3 Ts
    (step,) = build_runs(parse_spec({"reference": {"signal": "step", "amplitude": 0.05}, "systems": ["standard"]}))
    assert step.duration == pytest.approx(8.0)


# ------------------------------------------------------------------ a discrete-time design in the engine

def _discrete_runs(T: float, friction: object, freqs: tuple[float, ...], step: float = 1e-3) -> list[Run]:
    std, nested = discrete_standard_design(T=T), discrete_nested_design(T=T)
    return [Run(s, std if s == "standard" else nested, 1.3, 1.3, friction, f, 0.05, step,  # type: ignore[arg-type]
                default_duration(f, 1.0, step), 3.0, (), Hardware(sample_period=T))
            for s in ARCHITECTURES for f in freqs]


def test_linear_plant_under_a_discrete_design_tracks_its_discrete_reference_model() -> None:
    """At the sample instants the linear cart under the discrete controller is the discrete reference
    model (ZOH design model = the plant): F = 100 and |e| ~ RK4's error at every sample."""
    T = 0.005
    for res in simulate(_discrete_runs(T, Viscous(), (0.5, 2.0)), record_every=5):
        assert res.series is not None
        assert np.max(np.abs(res.series.e)) < 1e-10, res.run.describe()
        assert res.F > 100 - 1e-9


def test_discrete_design_tends_to_the_continuous_one() -> None:
    """As T -> 0 the discrete design's F (against its discrete reference model) tends to the continuous
    design's at first order: the largest difference over the four systems at 0.5 and 1.5 Hz shrinks about
    tenfold from T = 5 ms to 0.5 ms (seen: 2.06 -> 0.21 points, the standard system at 1.5 Hz)."""
    cont = simulate([_run(s, freq=f, step=5e-4) for s in ARCHITECTURES for f in (0.5, 1.5)])
    gaps = []
    for T in (0.005, 0.0005):
        res = simulate(_discrete_runs(T, TABLE2, (0.5, 1.5), step=5e-4))
        gaps.append(max(abs(a.F - b.F) for a, b in zip(res, cont, strict=True)))
    assert gaps[1] < 0.15 * gaps[0], gaps


@pytest.mark.parametrize(("doc", "line"), [
    ({"design": {"domain": "discrete"}}, "design.sample_period: required with design.domain: discrete"),
    ({"design": {"sample_period": 0.002}}, "design.sample_period: given, but design.domain is continuous"),
    ({"design": {"domain": "discrete", "sample_period": 0.002}, "controller": {"sample_period": 0.001}},
     "controller.sample_period: 0.001 differs from design.sample_period (0.002)"),
    ({"design": {"domain": "discrete", "sample_period": 0.0015}},
     "design.sample_period: 0.0015 s is not a whole number of simulation steps (0.001 s)"),
    ({"design": {"domain": "discrete", "sample_period": 0.002}, "controller": {"method": "tustin"}},
     "controller.method: a discrete design is not discretized (leave it out)"),
    ({"design": {"domain": "digital"}}, "design.domain: 'digital' must be one of continuous, discrete"),
])
def test_bad_discrete_design_keys(doc: dict[str, object], line: str) -> None:
    with pytest.raises(ConfigError) as info:
        Spec(**doc)
    assert any(e.startswith(line) for e in info.value.errors), info.value.errors


def test_a_discrete_design_spec_sweeps() -> None:
    doc = {"design": {"domain": "discrete", "sample_period": 0.002}, "reference": {"freqs": [0.5]},
           "plant": {"friction": {"model": "stribeck"}}}
    runs = build_runs(parse_spec(doc))
    assert all(r.hardware.sample_period == 0.002 and r.design.T == 0.002 for r in runs)  # type: ignore[union-attr]
    res = simulate(runs)
    assert all(90 < r.F <= 100 for r in res)
