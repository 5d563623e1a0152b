"""``simulate``, ``sweep``, ``validate``, ``friction`` through the CLI: outputs, determinism, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

import nestedctl.analyses.paper as paper
from tests.conftest import run_cli

SMALL = """
name: small
plant: {friction: {model: stribeck}}
reference: {freqs: [0.5, 1.0]}
systems: [standard, nested-reduced]
simulation: {step: 5.0e-4, record_every: 20}
"""


@pytest.fixture
def small(tmp_path: Path) -> Path:
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    return p


def test_simulate_writes_series_plots_and_prints_metrics(small: Path, tmp_path: Path) -> None:
    out = tmp_path / "sim"
    code, stdout, _ = run_cli("simulate", str(small), "--system", "nested-reduced", "--freq", "0.5",
                              "--out", str(out))
    assert code == 0
    assert "nested-reduced, f = 0.5 Hz: F = " in stdout and "P = " in stdout
    assert sorted(p.name for p in out.iterdir()) == [".nestedctl", ".nestedctl-files", "nested-reduced_f0.5Hz.csv",
                                                    "nested-reduced_f0.5Hz.png", "summary.csv"]
    series = pd.read_csv(out / "nested-reduced_f0.5Hz.csv")
    assert list(series.columns) == ["t_s", "r_m", "y_m", "yr_m", "e_m", "u_V", "x3", "x3_fb"]
    assert series["t_s"].iloc[-1] == pytest.approx(8.0)
    summary = pd.read_csv(out / "summary.csv")
    assert summary.loc[0, "F"] > 99


def test_sweep_writes_every_output(small: Path, tmp_path: Path) -> None:
    out = tmp_path / "sw"
    code, _stdout, _ = run_cli("sweep", str(small), "--out", str(out), "--timeseries")
    assert code == 0
    names = {p.name for p in out.iterdir()}
    assert {"runs.csv", "table.csv", "table.md", "merit.png", "peak_error.png", "manifest.json",
            "timeseries"} <= names
    runs = pd.read_csv(out / "runs.csv")
    assert list(runs.columns) == ["system", "freq_hz", "F", "P_mm", "F_prev", "P_prev_mm", "steady", "u_peak_V"]
    assert len(runs) == 4
    table = pd.read_csv(out / "table.csv")
    assert list(table["freq_hz"]) == [0.5, 1.0]
    assert {"F_standard", "F_nested_reduced", "P_nested_reduced_mm"} <= set(table.columns)
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "complete" and m["runs"] == 4 and len(m["spec_sha256"]) == 64
    assert {"nestedctl", "numpy", "scipy", "control"} <= set(json.loads((out / "run.json").read_text())["versions"])
    assert m["spec"]["reference"]["freqs"] == [0.5, 1.0]
    assert len(list((out / "timeseries").glob("*.png"))) == 4


def test_sweep_is_deterministic(small: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_cli("sweep", str(small), "--out", str(a), "-q")[0] == 0
    assert run_cli("sweep", str(small), "--out", str(b), "-q")[0] == 0
    for name in ("runs.csv", "table.csv", "table.md"):
        assert (a / name).read_bytes() == (b / name).read_bytes()


def test_sweep_with_parameters_labels_runs(tmp_path: Path) -> None:
    p = tmp_path / "tsv.yaml"
    p.write_text("plant: {friction: {model: stribeck}}\ndesign: {tsv: [0.2, 0.3]}\n"
                 "reference: {freqs: [1.0]}\nsystems: [nested-observer]\nsimulation: {step: 5.0e-4}\n")
    code, _, _ = run_cli("sweep", str(p), "--out", str(tmp_path / "o"), "-q")
    assert code == 0
    runs = pd.read_csv(tmp_path / "o" / "runs.csv")
    assert list(runs["design.tsv"]) == [0.2, 0.3]
    assert runs.loc[0, "F"] > runs.loc[1, "F"]  # a faster inner loop compensates friction better


def test_validate_prints_the_run_list(small: Path) -> None:
    code, out, _ = run_cli("validate", str(small))
    assert code == 0
    assert "valid. 4 runs = 1 parameter point(s) x 2 system(s) x 2 frequency(ies)" in out
    assert "run 3: nested-reduced, f = 1 Hz" in out


def test_friction_plot(small: Path, tmp_path: Path) -> None:
    target = tmp_path / "curve.png"
    code, _out, _ = run_cli("friction", str(small), "--out", str(target))
    assert code == 0 and target.stat().st_size > 1000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_failed_sweep_leaves_earlier_results_untouched(small: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "keep"
    assert run_cli("sweep", str(small), "--out", str(out), "-q")[0] == 0
    before = (out / "runs.csv").read_bytes()

    def broken(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(paper, "sweep_charts", broken)  # an interrupt while the figures are made
    code, _, err = run_cli("sweep", str(small), "--out", str(out))
    assert code == 130
    assert err.strip() == (f"error: interrupted (SIGINT); nothing was written to {out} "
                           "(earlier results there are untouched)")
    assert (out / "runs.csv").read_bytes() == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@pytest.mark.parametrize("command", ["simulate", "sweep", "validate", "friction"])
def test_missing_config(command: str) -> None:
    code, out, err = run_cli(command, "no-such-spec.yaml")
    assert code == 1 and err.strip() == "error: no-such-spec.yaml: no such file" and out == ""


def test_not_yaml(tmp_path: Path) -> None:
    p = tmp_path / "x.yaml"
    p.write_text("design: {tsv: [0.2,\n")
    code, _, err = run_cli("sweep", str(p))
    assert code == 1
    assert err.startswith(f"error: {p}: not valid YAML (line 2, column 1)")
    assert len(err.strip().splitlines()) == 1


def test_all_errors_one_per_line(tmp_path: Path) -> None:
    p = tmp_path / "x.yaml"
    p.write_text("design: {tsv: 1.5}\nreference: {freqs: []}\nsystem: [standard]\n")
    code, _, err = run_cli("validate", str(p))
    assert code == 1
    assert err.strip().splitlines() == [
        "error: system: unknown key (allowed: name, description, plant, model, design, reference, simulation, "
        "controller, actuator, sensors, outputs, systems, samples, seed, executor)",
        "error: design.tsv: 1.5 must be smaller than design.ts (1)",  # cross-field rules run beside other errors
        "error: reference.freqs: an empty list; give at least one frequency (Hz)",
    ]


def test_cross_field_error(tmp_path: Path) -> None:
    p = tmp_path / "x.yaml"
    p.write_text("design: {tsv: 1.5}\n")
    code, _, err = run_cli("sweep", str(p), "--out", str(tmp_path / "o"))
    assert code == 1
    assert err.strip() == "error: design.tsv: 1.5 must be smaller than design.ts (1)"
    assert not (tmp_path / "o").exists()


def test_unwritable_output_folder(small: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    out = blocker / "results"
    code, _, err = run_cli("sweep", str(small), "--out", str(out))
    assert code == 1
    assert err.strip().startswith(f"error: --out: cannot create {str(blocker)!r}")
    code, _, err = run_cli("simulate", str(small), "--out", str(out))
    assert code == 1 and err.strip().startswith(f"error: --out: cannot create {str(blocker)!r}")


def test_unknown_system_and_frequency_for_simulate(small: Path) -> None:
    code, _, err = run_cli("simulate", str(small), "--system", "nested-observer")
    assert code == 1 and err.strip() == ("error: --system: 'nested-observer' is not among the spec's systems "
                                         "(standard, nested-reduced)")
    code, _, err = run_cli("simulate", str(small), "--freq", "0.7")
    assert code == 1 and err.strip() == "error: --freq: 0.7 Hz is not among the spec's frequencies (0.5, 1)"


def test_unstable_simulation_is_one_line(tmp_path: Path) -> None:
    p = tmp_path / "unstable.yaml"
    # plant input gain 26x smaller than the design model's: the standard loop is unstable
    p.write_text("plant: {beta: 0.05}\nmodel: {beta: 1.3}\nsystems: [standard]\nreference: {freqs: [0.5]}\n")
    code, _, err = run_cli("sweep", str(p), "--out", str(tmp_path / "o"))
    assert code == 1
    lines = err.strip().splitlines()
    assert lines[0] == ("error: run 0 (standard, f = 0.5 Hz): the closed loop is unstable with "
                        "this plant (linearized pole 0.08623+1.734j); check the plant and model parameters")
    assert lines[1] == f"error: nothing was written to {tmp_path / 'o'}"
    assert not (tmp_path / "o").exists()


def test_timeseries_for_a_huge_sweep_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "big.yaml"
    p.write_text("design: {tsv: [0.1, 0.11, 0.12, 0.13, 0.14, 0.15, 0.16, 0.17, 0.18, 0.19, 0.2, 0.21, 0.22, 0.23, "
                 "0.24, 0.25, 0.26, 0.27, 0.28, 0.29, 0.3, 0.31]}\n")
    code, _, err = run_cli("sweep", str(p), "--timeseries", "--out", str(tmp_path / "o"))
    assert code == 1
    assert err.strip().splitlines()[0] == (
        "error: --timeseries: the spec has 528 runs, which would write 1,056 files (at most 500 runs); use "
        "'nestedctl simulate --system --freq' for the runs you want to see")
    assert not (tmp_path / "o").exists()
