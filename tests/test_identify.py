"""nestedctl identify: a rig's model from its logs (issue 23, part 2).

Logs are made by the tool from a known model (closed loop under the sampled controller with the
encoder's rounding and noise, or open loop through the pass-through block); identify must find the
model again, within the issue's bounds, and predict a run it was not fitted to.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from nestedctl import api, identification
from nestedctl.batch import driven, simulate
from nestedctl.cli import app
from nestedctl.errors import ConfigError, NestedCtlError
from nestedctl.fit import spec_parameters
from nestedctl.identification import replay_model, replays
from nestedctl.logs import Columns, LogError, read_log
from nestedctl.references import Samples
from nestedctl.spec import build_runs, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "identify"
#: The model the closed-loop logs come from, and the start identify is given.
TRUE = {"alpha": 1.1, "beta": 1.45, "Fs": 0.5}
START = {"alpha": 1.3, "beta": 1.3, "Fs": 0.6}
RESOLUTION = 2e-5  # the encoder (m per count)
NOISE = 5e-6  # the encoder's noise (m rms), before its rounding
#: The issue's bounds: alpha and beta within 2 %, Fs within 10 %, a run not fitted within 0.5 point of F.
ALPHA_BETA_TOL = 0.02
FS_TOL = 0.10
F_TOL = 0.5
#: Noiseless open-loop steps of a linear plant: alpha and beta to 1e-6 relative.
OPEN_LOOP_TOL = 1e-6
#: The pass-through block on the linear cart against its analytic step response (m).
ANALYTIC_TOL = 1e-12
PARAMS = ["plant.alpha", "plant.beta", "plant.friction.Fs"]


def _doc(alpha: float, beta: float, Fs: float, freqs: list[float], systems: list[str],
         duration: float = 5.0) -> dict[str, Any]:
    return {"name": "rig",
            "plant": {"alpha": alpha, "beta": beta,
                      "friction": {"model": "stribeck", "Fc": 0.05, "Fs": Fs, "vs": 0.15, "delta": 2.0, "sign": "sat",
                                   "dv": 0.01, "sigma": None}},
            "model": {"alpha": 1.3, "beta": 1.3}, "systems": systems,
            "reference": {"amplitude": 0.05, "freqs": freqs}, "controller": {"sample_period": 0.001},
            "sensors": {"position_resolution": RESOLUTION, "velocity": "difference"},
            "simulation": {"duration": duration}}


def _rig_log(series: Any, path: Path, rng: np.random.Generator) -> Path:
    """A log as a rig's logger writes it: ms, the reference and the encoder in counts, volts."""
    pd.DataFrame({"time_ms": np.round(series.t * 1e3, 6), "ref_counts": series.r / RESOLUTION,
                  "pos_counts": np.round((series.y + rng.normal(0.0, NOISE, len(series.y))) / RESOLUTION),
                  "volt": series.u}).to_csv(path, index=False)
    return path


RIG = Columns(t="time_ms", r="ref_counts", y="pos_counts", u="volt")


@pytest.fixture(scope="module")
def rig_logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Three closed-loop logs of the true model: the standard system at 0.3 and 1 Hz, nested-reduced at 1 Hz."""
    folder = tmp_path_factory.mktemp("logs")
    rng = np.random.default_rng(1)
    runs = build_runs(parse_spec(_doc(TRUE["alpha"], TRUE["beta"], TRUE["Fs"], [0.5, 1.0],
                                      ["standard", "nested-reduced"]), name="rig"))
    out = []
    for res in simulate([r for r in runs if r.system == "standard" or r.freq == 1.0], record_every=1):
        assert res.series is not None
        out.append(_rig_log(res.series, folder / f"{res.run.system}_f{res.run.freq:g}Hz.csv", rng))
    return out


@pytest.fixture(scope="module")
def identified(rig_logs: list[Path], tmp_path_factory: pytest.TempPathFactory) -> api.Identification:
    folder = tmp_path_factory.mktemp("out") / "identify"
    spec = parse_spec(_doc(START["alpha"], START["beta"], START["Fs"], [1.0], ["standard", "nested-reduced"]),
                      name="rig")
    return api.identify(rig_logs, config=spec, params=PARAMS, columns="t=time_ms,r=ref_counts,y=pos_counts,u=volt",
                        units="counts", resolution=RESOLUTION, time_unit="ms", out=folder)


def test_closed_loop_logs_with_encoder_and_noise_give_the_model_back(identified: api.Identification) -> None:
    got = identified.result.values
    assert got["plant.alpha"] == pytest.approx(TRUE["alpha"], rel=ALPHA_BETA_TOL)
    assert got["plant.beta"] == pytest.approx(TRUE["beta"], rel=ALPHA_BETA_TOL)
    assert got["plant.friction.Fs"] == pytest.approx(TRUE["Fs"], rel=FS_TOL)
    # the residual is the encoder's: its noise and rounding (about 8 um rms), not a model error
    noise_mm = 1e3 * np.hypot(NOISE, RESOLUTION / np.sqrt(12))
    assert all(rms < 1.5 * noise_mm for rms in identified.result.rms_mm)
    assert all(np.isfinite(identified.result.solution.stderr))
    corr = identified.result.solution.correlation
    np.testing.assert_allclose(np.diag(corr), 1.0, rtol=1e-12)
    np.testing.assert_allclose(corr, corr.T, rtol=1e-12)


def test_the_identified_model_predicts_a_run_it_was_not_fitted_to(identified: api.Identification) -> None:
    """nested-observer at 1.5 Hz and standard at 0.8 Hz: neither was logged."""
    folder = identified.folder
    assert folder is not None
    doc = yaml.safe_load((folder / "identified.yaml").read_text())
    assert doc["systems"] == ["standard", "nested-measured", "nested-observer", "nested-reduced"]
    assert doc["model"] == {"alpha": 1.3, "beta": 1.3}  # the controller that ran
    for system, freq in (("nested-observer", 1.5), ("standard", 0.8)):
        ours = dict(doc, systems=[system], reference={"amplitude": 0.05, "freqs": [freq]})
        truth = _doc(TRUE["alpha"], TRUE["beta"], TRUE["Fs"], [freq], [system])
        f_ours, f_true = (simulate(build_runs(parse_spec(d, name="rig")))[0].F for d in (ours, truth))
        assert abs(f_ours - f_true) <= F_TOL, (system, freq, f_ours, f_true)


def test_identify_writes_every_file_and_the_fit_report(identified: api.Identification) -> None:
    folder = identified.folder
    assert folder is not None
    names = sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))  # not the folder's own record
    assert names == sorted(["identified.yaml", "identify.json", "parameters.csv", "logs.csv", "friction.png",
                            "standard_f0.5Hz.png", "standard_f1Hz.png", "nested-reduced_f1Hz.png"])
    report = json.loads((folder / "identify.json").read_text())
    assert report["params"] == PARAMS
    assert set(report["stderr"]) == set(PARAMS) and len(report["correlation"]) == 3
    assert report["cost"] < report["start_cost"] and report["evaluations"] > report["batches"] > 0
    assert report["wall_s"] > 0 and report["method"] == "local"
    logs = pd.read_csv(folder / "logs.csv")
    assert list(logs["kind"]) == ["closed-loop"] * 3 and (logs["rms_mm"] < logs["start_rms_mm"]).all()
    # the identified spec is a valid spec: sweep takes it as it is
    load_spec(folder / "identified.yaml")


def test_without_out_it_writes_under_the_specs_outputs_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    t = np.round(np.arange(0.0, 1.0005, 0.001), 12)
    pd.DataFrame({"t": t, "u": 0.5 * (t >= 0.1), "y": 0.0 * t}).to_csv(tmp_path / "steps.csv", index=False)
    (tmp_path / "cart.yaml").write_text(yaml.safe_dump(_linear(1.3, 1.3)))
    monkeypatch.chdir(tmp_path)
    got = CliRunner().invoke(app, ["identify", "steps.csv", "--config", "cart.yaml", "--params", "plant.beta", "-q"])
    assert got.exit_code == 0, got.output
    assert (tmp_path / "results" / "cart-identify" / "identified.yaml").is_file()


def test_a_batch_equals_its_candidates_one_at_a_time(rig_logs: list[Path], monkeypatch: pytest.MonkeyPatch) -> None:
    """The batched evaluation equals the one-at-a-time one (to the printed digits, and beyond)."""
    spec = parse_spec(_doc(START["alpha"], START["beta"], START["Fs"], [1.0], ["standard", "nested-reduced"]),
                      name="rig")
    logs = [read_log(p, RIG, "counts", RESOLUTION, "ms", open_loop=True) for p in rig_logs]
    params, _ = spec_parameters(spec, PARAMS, None)
    model, _ = replay_model(spec, params, replays(spec, logs, [p.stem for p in rig_logs]))
    assert model.runs.start_runs is not None and set(model.designs) == {"standard", "nested-reduced"}
    values = np.array([[1.3, 1.3, 0.6], [1.1, 1.45, 0.5], [0.9, 1.6, 0.4]])
    batched = model.batch(values)
    alone = np.vstack([model.batch(v[None, :]) for v in values])
    assert [f"{x:.6g}" for x in batched.ravel()] == [f"{x:.6g}" for x in alone.ravel()]
    np.testing.assert_array_equal(batched, alone)
    monkeypatch.setattr(identification, "MAX_RECORDED", 1)  # a batch beyond the memory bound: in groups
    np.testing.assert_array_equal(model.batch(values), batched)
    # the start's runs reused (only the plant side changes) are the runs the document resolves to
    for v in values:
        reused, resolved = model.runs.runs_at(v), model.runs.resolved_runs(v)
        assert isinstance(reused, list) and isinstance(resolved, list)
        assert [dataclasses.replace(r, label=()) for r in reused] == \
            [dataclasses.replace(r, label=(), design=q.design) for r, q in zip(resolved, reused, strict=True)]


# ----------------------------------------------------------------------------- open loop

def _linear(alpha: float, beta: float) -> dict[str, Any]:
    return {"name": "cart", "plant": {"alpha": alpha, "beta": beta, "friction": {"model": "viscous"}},
            "systems": ["standard"], "controller": {"sample_period": 0.001}}


def _open_loop_series(doc: dict[str, Any], t: np.ndarray, u: np.ndarray) -> Any:
    run = build_runs(parse_spec(doc, name="cart"))[0]
    series = simulate([driven(run, Samples(t, u), float(t[-1]), hold=0.001)], record_every=1)[0].series
    assert series is not None
    return series


def _steps(t: np.ndarray) -> np.ndarray:
    return 0.5 * (t >= 0.1) - 1.0 * (t >= 1.0) + 0.5 * (t >= 2.0)


def test_the_open_loop_mode_is_the_analytic_response_of_the_cart() -> None:
    """u = r held: v' = -alpha v + beta u, y' = v from rest, step by step of u."""
    alpha, beta = 2.0, 1.5
    t = np.round(np.arange(0.0, 3.0005, 0.001), 12)
    s = _open_loop_series(_linear(alpha, beta), t, _steps(t))
    y = np.zeros_like(s.t)
    for t0, du in ((0.1, 0.5), (1.0, -1.0), (2.0, 0.5)):
        tau = np.clip(s.t - t0, 0.0, None)
        y += du * beta / alpha * (tau - (1.0 - np.exp(-alpha * tau)) / alpha)
    np.testing.assert_allclose(s.y, y, rtol=0, atol=ANALYTIC_TOL)
    np.testing.assert_array_equal(s.x3, 0.0)  # no controller state


def test_open_loop_steps_give_a_linear_plants_alpha_and_beta_to_1e_6(tmp_path: Path) -> None:
    t = np.round(np.arange(0.0, 3.0005, 0.001), 12)
    u = _steps(t)
    s = _open_loop_series(_linear(0.8, 1.7), t, u)
    log = tmp_path / "steps.csv"
    pd.DataFrame({"t": s.t, "u": u, "y": s.y}).to_csv(log, index=False)
    done = api.identify([log], config=_linear(1.3, 1.3), params="plant.alpha,plant.beta")
    got = done.result.values
    assert got["plant.alpha"] == pytest.approx(0.8, rel=OPEN_LOOP_TOL)
    assert got["plant.beta"] == pytest.approx(1.7, rel=OPEN_LOOP_TOL)
    assert done.result.logs()["kind"].tolist() == ["open-loop"]


# ----------------------------------------------------------------------------- the worked example

def test_the_worked_example_finds_the_plant_its_logs_came_from(tmp_path: Path) -> None:
    """docs/examples/identify, as docs/identify.md runs it: the five plant values within 1 %."""
    spec_ = importlib.util.spec_from_file_location("make_logs", EXAMPLE / "make_logs.py")
    assert spec_ is not None and spec_.loader is not None
    make_logs = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(make_logs)
    logs = [EXAMPLE / f"{n}.csv" for n in ("steps", "standard_slow", "standard_move", "nested-reduced_1Hz")]
    got = CliRunner().invoke(app, ["identify", *map(str, logs), "--config", str(EXAMPLE / "rig.yaml"), "--params",
                                   ",".join(make_logs.TRUTH), "--columns",
                                   "t=time_ms,r=ref_counts,y=enc_counts,u=dac_V",
                                   "--units", "counts", "--resolution", "1e-5", "--time-unit", "ms", "--out",
                                   str(tmp_path / "id"), "--quiet"])
    assert got.exit_code == 0, got.output
    values = json.loads((tmp_path / "id" / "identify.json").read_text())["identified"]
    for key, truth in make_logs.TRUTH.items():
        assert values[key] == pytest.approx(truth, rel=0.01), key


# ----------------------------------------------------------------------------- bad input, one line each

def _refused(args: list[str], tmp_path: Path) -> str:
    got = CliRunner().invoke(app, ["identify", *args, "--out", str(tmp_path / "out")])
    assert got.exit_code == 1, got.output
    lines = got.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in got.output, got.output
    assert not (tmp_path / "out").exists()
    return lines[0]


@pytest.fixture()
def spec_file(tmp_path: Path) -> Path:
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(_doc(1.3, 1.3, 0.6, [1.0], ["standard", "nested-reduced"])))
    return path


def test_a_log_with_neither_r_nor_u_is_refused(tmp_path: Path, spec_file: Path) -> None:
    log = tmp_path / "run.csv"
    log.write_text("t,y\n0,0\n0.001,0\n")
    line = _refused([str(log), "--config", str(spec_file), "--params", "plant.beta"], tmp_path)
    assert "has neither an r column (a closed-loop log: t, r, y) nor a u column" in line


def test_a_log_in_mm_read_as_m_names_the_unit(tmp_path: Path, spec_file: Path, rig_logs: list[Path]) -> None:
    frame = pd.read_csv(rig_logs[0])
    log = tmp_path / "standard_mm.csv"
    pd.DataFrame({"t": frame["time_ms"] / 1e3, "r": frame["ref_counts"] * RESOLUTION * 1e3,
                  "y": frame["pos_counts"] * RESOLUTION * 1e3}).to_csv(log, index=False)
    line = _refused([str(log), "--config", str(spec_file), "--params", "plant.beta"], tmp_path)
    assert "positions look like mm" in line and "give --units mm" in line


def test_a_log_in_s_read_as_ms_names_the_time_unit(tmp_path: Path, spec_file: Path, rig_logs: list[Path]) -> None:
    line = _refused([str(rig_logs[0]), "--config", str(spec_file), "--params", "plant.beta", "--columns",
                     "t=time_ms,r=ref_counts,y=pos_counts,u=volt", "--units", "counts", "--resolution",
                     str(RESOLUTION), "--time-unit", "s"], tmp_path)
    assert "time looks like ms" in line and "give --time-unit ms" in line


def test_an_open_loop_log_off_the_step_grid_needs_a_sample_period(tmp_path: Path) -> None:
    spec = tmp_path / "cart.yaml"
    spec.write_text(yaml.safe_dump({k: v for k, v in _linear(1.3, 1.3).items() if k != "controller"}))
    log = tmp_path / "steps.csv"
    t = np.arange(0, 1.0, 0.0015)
    pd.DataFrame({"t": t, "u": 0.5 * (t > 0.1), "y": 0.0 * t}).to_csv(log, index=False)
    line = _refused([str(log), "--config", str(spec), "--params", "plant.beta"], tmp_path)
    assert "not a whole number of simulation steps (0.001 s): give controller.sample_period" in line


def test_a_closed_loop_log_needs_its_system(tmp_path: Path, spec_file: Path, rig_logs: list[Path]) -> None:
    log = tmp_path / "run1.csv"
    log.write_bytes(rig_logs[0].read_bytes())
    line = _refused([str(log), "--config", str(spec_file), "--params", "plant.beta", "--columns",
                     "t=time_ms,r=ref_counts,y=pos_counts,u=volt", "--units", "counts", "--resolution",
                     str(RESOLUTION), "--time-unit", "ms"], tmp_path)
    assert "--system: give the system of" in line and "standard, nested-reduced" in line


def test_a_log_of_a_system_the_spec_does_not_run_is_refused(tmp_path: Path, spec_file: Path,
                                                            rig_logs: list[Path]) -> None:
    cols = ["--columns", "t=time_ms,r=ref_counts,y=pos_counts,u=volt", "--units", "counts", "--resolution",
            str(RESOLUTION), "--time-unit", "ms"]
    log = tmp_path / "nested-observer_f1Hz.csv"
    log.write_bytes(rig_logs[0].read_bytes())
    line = _refused([str(log), "--config", str(spec_file), "--params", "plant.beta", *cols], tmp_path)
    assert "its name names the system 'nested-observer', which the spec does not run (systems: standard, " \
           "nested-reduced)" in line
    line = _refused([str(rig_logs[0]), "--config", str(spec_file), "--params", "plant.beta", "--system", "fast",
                     *cols], tmp_path)
    assert line.startswith("error: --system names the system 'fast', which the spec does not run"), line


def test_an_unknown_parameter_is_named(tmp_path: Path, spec_file: Path, rig_logs: list[Path]) -> None:
    line = _refused([str(rig_logs[0]), "--config", str(spec_file), "--params", "plant.betta"], tmp_path)
    assert "--params: 'plant.betta' is not a key of the spec; did you mean plant.beta?" in line


def test_work_beyond_the_budget_is_refused_before_it_starts(tmp_path: Path, spec_file: Path,
                                                             rig_logs: list[Path]) -> None:
    line = _refused([str(rig_logs[0]), "--config", str(spec_file), "--params", ",".join(PARAMS), "--method",
                     "global", "--max-evals", "100000", "--columns", "t=time_ms,r=ref_counts,y=pos_counts,u=volt",
                     "--units", "counts", "--resolution", str(RESOLUTION), "--time-unit", "ms"], tmp_path)
    assert "the identification may take" in line and "beyond the budget" in line and "--force" in line


def test_bad_options_are_named(tmp_path: Path, spec_file: Path, rig_logs: list[Path]) -> None:
    line = _refused([str(rig_logs[0]), "--config", str(spec_file), "--params", "plant.beta", "--max-evals", "0"],
                    tmp_path)
    assert line.startswith("error: --max-evals: 0 must be a whole number >= 1"), line
    line = _refused([str(rig_logs[0]), "--config", str(spec_file), "--params", "plant.beta", "--bounds",
                     "plant.beta=2:3"], tmp_path)
    assert "--bounds: plant.beta=2:3 does not hold the start 1.3" in line


def test_the_api_refuses_no_logs(spec_file: Path) -> None:
    with pytest.raises(ConfigError, match="LOG: give one or more logs"):
        api.identify([], config=spec_file, params="plant.beta")


def test_read_log_without_open_loop_still_needs_r(tmp_path: Path) -> None:
    log = tmp_path / "ol.csv"
    log.write_text("t,u,y\n0,0,0\n0.001,1,0\n")
    with pytest.raises(LogError, match="no r column"):
        read_log(log)
    assert read_log(log, open_loop=True).r is None
    with pytest.raises(NestedCtlError, match="has no reference column r"):
        _ = read_log(log, open_loop=True).ref


_HUP = textwrap.dedent("""
    import os, signal, sys, time
    import nestedctl.identification as target

    def hang_up(*args, **kwargs):  # the terminal closes while identify works
        os.kill(os.getpid(), signal.SIGHUP)
        time.sleep(10)
        raise AssertionError("not interrupted")

    target.solve = hang_up
    sys.argv = ["nestedctl", *sys.argv[1:]]
    from nestedctl.__main__ import main
    main()
""")


def test_sighup_while_identify_works_leaves_nothing(tmp_path: Path) -> None:
    t = np.round(np.arange(0.0, 1.0005, 0.001), 12)
    log = tmp_path / "steps.csv"
    pd.DataFrame({"t": t, "u": 0.5 * (t >= 0.1), "y": 0.0 * t}).to_csv(log, index=False)
    spec = tmp_path / "cart.yaml"
    spec.write_text(yaml.safe_dump(_linear(1.3, 1.3)))
    done = subprocess.run([sys.executable, "-c", _HUP, "identify", str(log), "--config", str(spec), "--params",
                           "plant.beta", "--out", str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert done.returncode == 129
    assert done.stderr.startswith("error: interrupted (SIGHUP); nothing was written") and \
        done.stderr.count("\n") == 1, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cart.yaml", "steps.csv"]
