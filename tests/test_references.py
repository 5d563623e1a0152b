"""Reference signals and the exact reference-model output (nestedctl.references)."""

from __future__ import annotations

import itertools
import math
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import linalg
from scipy.integrate import solve_ivp

import nestedctl.references as references
from nestedctl.batch import simulate
from nestedctl.design import nested_design, standard_design
from nestedctl.errors import ConfigError
from nestedctl.references import (
    Samples,
    Sine,
    Step,
    Trapezoid,
    exact_output,
    expm_batch,
    signal_of,
    stage_samples,
)
from nestedctl.spec import build_runs, load_spec, parse_spec
from tests.conftest import run_cli

#: exact_output against an ODE solver at tight tolerances (m, for references of a few cm).
ODE_TOL = 1e-10

STD = standard_design()
NESTED = nested_design()
MODELS = {"standard": (STD.Ar, STD.br, STD.cr), "nested": (NESTED.outer.Ar, NESTED.outer.br, NESTED.outer.cr)}


def ode_output(model: tuple[np.ndarray, np.ndarray, np.ndarray], signal: object, t: np.ndarray) -> np.ndarray:
    """y at ``t`` by solve_ivp (DOP853, rtol 1e-12), restarted at every breakpoint of the signal,
    each piece's r evaluated as the polynomial that starts at its left end."""
    Ar, br, cr = model
    bp = np.asarray(getattr(signal, "breakpoints", np.array([])), dtype=float)
    edges = np.unique(np.concatenate([[0.0], bp[(bp > 0) & (bp < t[-1])], [t[-1]]]))
    x = np.zeros(len(br))
    y = np.full(len(t), np.nan)
    for a, b in itertools.pairwise(edges):
        if isinstance(signal, Sine):
            def r(tau: float) -> float:
                return float(signal(np.array([tau]))[0])
        else:
            mid = 0.5 * (a + b)  # the piece's polynomial from its middle, shifted to its left end
            rm, dm, r2 = (float(v[0]) for v in signal.derivatives(np.array([mid])))  # type: ignore[attr-defined]
            r0, r1 = rm - dm * (mid - a) + 0.5 * r2 * (mid - a) ** 2, dm - r2 * (mid - a)

            def r(tau: float, a: float = a, r0: float = r0, r1: float = r1, r2: float = r2) -> float:
                s = tau - a
                return r0 + r1 * s + 0.5 * r2 * s * s

        inside = (t >= a) & (t <= b)
        sol = solve_ivp(lambda tau, x, r=r: Ar @ x + br * r(tau), (a, b), x, t_eval=t[inside], method="DOP853",
                        rtol=1e-12, atol=1e-15)
        y[inside] = cr @ sol.y
        x = solve_ivp(lambda tau, x, r=r: Ar @ x + br * r(tau), (a, b), x, method="DOP853", rtol=1e-12,
                      atol=1e-15).y[:, -1]
    return y


def test_batched_exponential_equals_scipy() -> None:
    rng = np.random.default_rng(1)
    m = rng.normal(size=(40, 7, 7)) * rng.uniform(0.01, 5, size=(40, 1, 1))
    got = expm_batch(m)
    for a, e in zip(m, got, strict=True):
        want = linalg.expm(a)
        assert np.max(np.abs(e - want)) <= 1e-12 * np.max(np.abs(want))


SIGNALS = {
    "step at 0": Step(0.05),
    "step at 0.3 s": Step(0.05, 0.3),
    "trapezoid": Trapezoid(0.1, 0.2, 1.0, 0.5),
    "triangular": Trapezoid(-0.01, 0.2, 1.0, 0.25),
    "trajectory": Samples(np.array([0.0, 0.7, 1.3, 2.0, 3.1]), np.array([0.0, 0.04, -0.02, 0.01, 0.03])),
    "sine": Sine(0.05, 0.8),
}


@pytest.mark.parametrize("model", list(MODELS), ids=str)
@pytest.mark.parametrize("name", list(SIGNALS), ids=str)
def test_exact_output_equals_a_tight_ode_solution(name: str, model: str) -> None:
    signal = SIGNALS[name]
    t = np.linspace(0.0, 5.0, 501)
    y = exact_output(*MODELS[model], signal, t)  # type: ignore[arg-type]
    np.testing.assert_allclose(y, ode_output(MODELS[model], signal, t), rtol=0, atol=ODE_TOL)


@pytest.mark.parametrize("name", list(SIGNALS), ids=str)
def test_irregular_grid_gives_the_same_points(name: str) -> None:
    rng = np.random.default_rng(7)
    t = np.sort(np.concatenate([[0.0, 0.3, 0.5, 4.0], rng.uniform(0, 4, 300)]))  # a breakpoint or two on it
    y = exact_output(*MODELS["nested"], SIGNALS[name], t)  # type: ignore[arg-type]
    np.testing.assert_allclose(y, ode_output(MODELS["nested"], SIGNALS[name], t), rtol=0, atol=ODE_TOL)
    fine = np.linspace(0.0, 4.0, 4001)  # t = 0.3, 0.5, 4 are on both grids
    yf = exact_output(*MODELS["nested"], SIGNALS[name], fine)  # type: ignore[arg-type]
    for tt in (0.3, 0.5, 4.0):
        assert abs(y[np.flatnonzero(t == tt)[0]] - yf[round(tt * 1000)]) <= 1e-13


def test_grid_need_not_start_at_zero() -> None:
    sig = SIGNALS["trapezoid"]
    t = np.linspace(0.0, 3.0, 301)
    full = exact_output(*MODELS["standard"], sig, t)  # type: ignore[arg-type]
    late = exact_output(*MODELS["standard"], sig, t[100:])  # type: ignore[arg-type]
    np.testing.assert_allclose(late, full[100:], rtol=0, atol=1e-14)


def test_sine_equals_steady_state_plus_transient() -> None:
    Ar, br, cr = MODELS["nested"]
    A, f = 0.05, 0.5
    w = 2 * math.pi * f
    t = np.linspace(0, 8, 801)
    # x_ss(t) = Im(X e^{jwt}) with X = A (jw I - Ar)^-1 br; the transient starts from -x_ss(0)
    X = A * np.linalg.solve(1j * w * np.eye(len(br)) - Ar, br)
    xss = np.imag(np.outer(np.exp(1j * w * t), X))
    trans = np.stack([linalg.expm(Ar * tt) @ (-np.imag(X)) for tt in t])
    want = (xss + trans) @ cr
    np.testing.assert_allclose(exact_output(Ar, br, cr, Sine(A, f), t), want, rtol=0, atol=1e-13)


def test_sine_equals_the_engine_reference_model() -> None:
    spec = parse_spec({"reference": {"freqs": [1.5]}, "systems": ["standard", "nested-reduced"]})

    for res in simulate(build_runs(spec), record_every=1):
        assert res.series is not None
        d = res.run.design
        ref = d if isinstance(d, type(STD)) else d.outer  # type: ignore[union-attr]
        y = exact_output(ref.Ar, ref.br, ref.cr, Sine(res.run.amplitude, res.run.freq), res.series.t)
        assert np.max(np.abs(y - res.series.yr)) <= 1e-12


def test_first_order_hold_is_exact_for_a_piecewise_linear_input() -> None:
    """A ramp-up, hold, ramp-down given as four samples is the same signal as a trapezoid with an
    infinite acceleration: check against the ODE, and the value held after the last sample."""
    sig = Samples(np.array([0.2, 1.2, 2.0, 2.5]), np.array([0.0, 0.05, 0.05, 0.0]))
    t = np.linspace(0, 6, 601)
    y = exact_output(*MODELS["standard"], sig, t)  # type: ignore[arg-type]
    np.testing.assert_allclose(y, ode_output(MODELS["standard"], sig, t), rtol=0, atol=ODE_TOL)
    assert sig(np.array([0.0, 0.7, 3.0])).tolist() == pytest.approx([0.0, 0.025, 0.0])


def test_trapezoid_geometry() -> None:
    move = Trapezoid(0.1, 0.2, 1.0, 0.5)
    ta, tc, total = move.times
    assert (ta, tc, total) == pytest.approx((0.2, 0.3, 0.7))
    t = np.linspace(0, 3, 30001)
    r, dr, ddr = move.derivatives(t)
    assert r[-1] == pytest.approx(0.1) and np.max(dr) == pytest.approx(0.2) and np.max(np.abs(ddr)) == 1.0
    np.testing.assert_allclose(np.gradient(r, t)[1:-1], dr[1:-1], atol=1e-4)  # continuous, with its slope
    tri = Trapezoid(-0.01, 0.2, 1.0)
    assert tri.peak_speed == pytest.approx(0.1) and tri.times[1] == 0.0
    assert tri(np.array([10.0]))[0] == pytest.approx(-0.01)
    with pytest.raises(ValueError, match="speed"):
        Trapezoid(0.1, 0.0, 1.0)


def test_stage_samples_are_r_at_half_steps() -> None:
    sig = Trapezoid(0.1, 0.2, 1.0)
    got = stage_samples(sig, 0.01, 100)
    assert got.shape == (201,)
    np.testing.assert_array_equal(got, sig(np.arange(201) * 0.005))
    assert stage_samples(Step(0.05, 0.5), 0.1, 10)[10] == 0.05  # the step's own time: after the jump
    with pytest.raises(ValueError, match="step"):
        stage_samples(sig, 0.0, 10)


def test_default_windows() -> None:
    assert Sine(0.05, 0.5).default_window(8.0) == (6.0, 8.0)
    assert Step(0.05, 1.0).default_window(8.0) == (1.0, 8.0)
    assert Trapezoid(0.1, 0.2, 1.0).period is None
    assert Samples(np.array([0.5, 1.0]), np.array([0.0, 1.0])).default_window(3.0) == (0.5, 3.0)


def test_exact_output_is_fast_enough_for_table2_runs() -> None:
    """10,000 points (irregular) in one call: the work is vectorized, not a Python loop per point.
    Bounded generously (no timing assertion beyond a sanity bound)."""
    t = np.sort(np.random.default_rng(0).uniform(0, 10, 10_000))
    start = time.perf_counter()
    y = exact_output(*MODELS["nested"], Samples(t, 0.05 * np.sin(t)), t)  # type: ignore[arg-type]
    assert time.perf_counter() - start < 10.0 and np.all(np.isfinite(y))


# ----------------------------------------------------------------------------- spec keys

def _spec(tmp_path: Path, reference: str) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(f"reference: {reference}\nsystems: [standard]\n")
    return p


def test_sine_stays_the_default() -> None:
    spec = parse_spec({})
    point = next(spec.points())
    assert point["reference.signal"] == "sine" and signal_of(point, 0.5) == Sine(0.05, 0.5)
    assert spec.n_runs == 24 and spec.varied == []


def test_spec_signals(tmp_path: Path) -> None:
    (tmp_path / "traj.csv").write_text("t,r\n0,0\n1,0.05\n2,0.05\n")
    cases = {
        "{signal: step, amplitude: 0.02, start: 0.5}": Step(0.02, 0.5),
        "{signal: trapezoid, distance: 0.1, speed: 0.2, acceleration: 1.0, window: [0, 5]}":
            Trapezoid(0.1, 0.2, 1.0),
    }
    for ref, want in cases.items():
        spec = load_spec(_spec(tmp_path, ref))
        assert signal_of(next(spec.points())) == want
    spec = load_spec(_spec(tmp_path, "{signal: file, file: traj.csv}"))
    got = signal_of(next(spec.points()), base=tmp_path)
    assert isinstance(got, Samples) and got.r.tolist() == [0, 0.05, 0.05]
    assert spec.n_runs == 1 and spec.varied == []  # one run per system, the new keys are not sweeps


BAD_REFERENCES = {
    "{signal: ramp}": "reference.signal: 'ramp' must be one of sine, step, trapezoid, file",
    "{signal: trapezoid, distance: 0.1, speed: 0.2}": "reference.acceleration: required for signal: trapezoid",
    "{signal: trapezoid, distance: 0.1, speed: -1, acceleration: 1}": "reference.speed: -1 must be > 0",
    "{signal: trapezoid, distance: 0.1, speed: 1, acceleration: 0}": "reference.acceleration: 0 must be > 0",
    "{signal: trapezoid, distance: 0, speed: 1, acceleration: 1}": "reference.distance: 0 must be a distance other",
    "{distance: 0.1}": "reference.distance: only for signal: trapezoid (reference.signal is sine)",
    "{signal: step, start: -1}": "reference.start: -1 must be a time >= 0 s",
    "{signal: file}": "reference.file: required for signal: file",
    "{signal: file, file: missing.csv}": "missing.csv': no such file",
    "{signal: file, file: back.csv}": "back.csv' line 4, column t: time 0.5 s does not increase (after 1 s)",
    "{signal: file, file: nan.csv}": "nan.csv' line 3, column r: 'x' is not a finite number",
    "{signal: file, file: nocol.csv}": "nocol.csv' has no column r (or r_m)",
    "{signal: file, file: one.csv}": "one.csv' has 1 sample(s); a trajectory needs two or more",
    "{window: [3, 1]}": "reference.window: [3, 1]: the end 1 s must come after the start 3 s",
    "{window: [1]}": "reference.window: [1] must be a list [start, end] of two times (s)",
}


@pytest.mark.parametrize("ref", list(BAD_REFERENCES), ids=str)
def test_bad_reference_keys_get_one_line(tmp_path: Path, ref: str) -> None:
    (tmp_path / "back.csv").write_text("t,r\n0,0\n1,0.05\n0.5,0\n")
    (tmp_path / "nan.csv").write_text("t,r\n0,0\n1,x\n")
    (tmp_path / "nocol.csv").write_text("t,pos\n0,0\n1,1\n")
    (tmp_path / "one.csv").write_text("t,r\n0,0\n")
    path = _spec(tmp_path, ref)
    code, _, err = run_cli("validate", str(path))
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and lines[0].startswith("error: reference.")
    assert BAD_REFERENCES[ref].replace("'ramp'", "ramp") in lines[0]
    with pytest.raises(ConfigError):
        parse_spec(yaml.safe_load(path.read_text()), base=tmp_path)  # the resolver reads the files


@pytest.mark.parametrize("name", ["sine", "trajectory"], ids=str)
def test_long_grids_are_propagated_in_blocks(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    t = np.sort(np.random.default_rng(2).uniform(0, 4, 1000))
    whole = exact_output(*MODELS["nested"], SIGNALS[name], t)  # type: ignore[arg-type]
    monkeypatch.setattr(references, "BLOCK", 97)
    np.testing.assert_allclose(exact_output(*MODELS["nested"], SIGNALS[name], t), whole,  # type: ignore[arg-type]
                               rtol=0, atol=1e-15)


def test_exact_output_refuses_a_grid_that_goes_back() -> None:
    with pytest.raises(ValueError, match="nondecreasing"):
        exact_output(*MODELS["standard"], Step(0.05), np.array([0.0, 2.0, 1.0]))
