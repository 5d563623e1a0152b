"""fit-friction recovers known parameters and refuses bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from nestedctl.experiment import paper_layout, results_frame
from nestedctl.simulate import simulate
from nestedctl.spec import build_runs, parse_spec
from tests.conftest import run_cli

SPEC = """
plant: {friction: {model: stribeck, Fc: 0.1, Fs: %s, vs: 0.15, sigma: 1.3, delta: 2.0}}
reference: {freqs: [0.5, 1.0]}
systems: [standard, nested-measured]
"""
TRUE_FS = 0.55


def test_fit_recovers_a_known_static_level(tmp_path: Path) -> None:
    # the target table is our own simulation with Fs = 0.55; the fit starts from 0.4
    truth = parse_spec(__import__("yaml").safe_load(SPEC % TRUE_FS))
    table = paper_layout(results_frame(simulate(build_runs(truth))))
    table.to_csv(tmp_path / "target.csv", index=False)
    (tmp_path / "start.yaml").write_text(SPEC % 0.4)
    out = tmp_path / "fit"
    code, stdout, err = run_cli("fit-friction", str(tmp_path / "start.yaml"), "--against", str(tmp_path / "target.csv"),
                                "--params", "Fs", "--out", str(out))
    assert code == 0, err
    fit = json.loads((out / "fit.json").read_text())
    assert fit["fitted"]["Fs"] == pytest.approx(TRUE_FS, rel=1e-3)
    assert fit["initial"]["Fs"] == 0.4
    res = pd.read_csv(out / "residuals.csv")
    assert len(res) == 6 and res["difference"].abs().max() < 0.01
    assert (out / "friction.png").exists()
    assert stdout.startswith("fitted: Fs = 0.5499") or stdout.startswith("fitted: Fs = 0.55")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--params", "Fq"], "error: --params: 'Fq' cannot be fitted for friction model 'stribeck' "
                             "(choose from Fc, Fs, vs, delta, sigma, v_eps)"),
        (["--params", "Fs,dv"], "error: --params: 'dv' cannot be fitted for friction model 'stribeck' with sign "
                                "'tanh' (choose from Fc, Fs, vs, delta, sigma, v_eps)"),
        (["--params", "Fs,Fs"], "error: --params: 'Fs' is given twice"),
        (["--params", ","], "error: --params: no parameter given"),
        (["--f-max", "-1"], "error: --f-max: -1 must be > 0"),
        (["--min-f", "101"], "error: --min-f: 101 must be between 0 and 100"),
        (["--against", "missing.csv"], "error: --against: 'missing.csv' is neither table2, table3 nor an "
                                       "existing CSV file"),
        (["--f-scale", "0"], "error: --f-scale: 0 must be > 0"),
        (["--max-evals", "0"], "error: --max-evals: 0 must be >= 1"),
    ],
    ids=["param", "width", "twice", "empty", "fmax", "minf", "table", "scale", "evals"],
)
def test_bad_fit_options(tmp_path: Path, args: list[str], message: str) -> None:
    (tmp_path / "s.yaml").write_text(SPEC % 0.5)
    base = ["fit-friction", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "o")]
    if "--against" not in args:
        base += ["--against", "table2"]
    code, _, err = run_cli(*base, *args)
    assert code == 1 and err.strip() == message
    assert not (tmp_path / "o").exists()


def test_a_swept_spec_cannot_be_fitted(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text("design: {tsv: [0.2, 0.25]}\n")
    code, _, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--against", "table2")
    assert code == 1
    assert err.strip() == "error: design.tsv: fit-friction needs a spec without swept parameters"


TABLE_SPEC = """
plant: {friction: {model: table, v: [-0.5, -0.01, 0.0, 0.01, 0.5], F: [%s]}}
reference: {freqs: [0.5, 1.0]}
systems: [standard, nested-measured]
"""


def test_a_spec_with_nothing_to_fit_by_default_gets_one_line(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(TABLE_SPEC % "-1.0, -0.5, 0.0, 0.5, 1.0")
    code, out, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--against", "table2", "--out",
                             str(tmp_path / "o"))
    assert code == 1 and out == ""
    assert err.strip() == ("error: plant.friction.model: friction model 'table' has no parameter fitted by "
                           "default; ask for one with --params (F)")
    assert not (tmp_path / "o").exists()


def _table_target(tmp_path: Path, forces: str) -> Path:
    truth = parse_spec(__import__("yaml").safe_load(TABLE_SPEC % forces))
    paper_layout(results_frame(simulate(build_runs(truth)))).to_csv(tmp_path / "target.csv", index=False)
    return tmp_path / "target.csv"


def test_an_odd_table_is_fitted_on_its_own_velocity_grid_and_stays_odd(tmp_path: Path) -> None:
    # target: our own simulation with a table; the fit starts from the same grid scaled by 0.8
    target = _table_target(tmp_path, "-1.0, -0.55, 0.0, 0.55, 1.0")
    (tmp_path / "start.yaml").write_text(TABLE_SPEC % "-0.8, -0.44, 0.0, 0.44, 0.8")
    out = tmp_path / "fit"
    code, stdout, err = run_cli("fit-friction", str(tmp_path / "start.yaml"), "--against", str(target),
                                "--params", "F", "--out", str(out))
    assert code == 0, err
    assert ("note: plant.friction.F: the table is odd (F(-v) = -F(v) on a symmetric grid), so only its 2 forces "
            "at v > 0 are fitted and the curve stays odd") in err
    fit = json.loads((out / "fit.json").read_text())
    assert list(fit["fitted"]) == ["F[3]", "F[4]"]
    assert fit["initial"] == {"F[3]": 0.44, "F[4]": 0.8}
    assert fit["fitted"]["F[3]"] == pytest.approx(0.55, rel=1e-2)
    start_cost = float(err.splitlines()[0].split("cost ")[1].split()[0])
    assert fit["cost"] < 1e-3 * start_cost
    snippet = next(line for line in stdout.splitlines() if line.startswith("as a spec:"))
    forces = [float(x) for x in snippet.split("F: [")[1].split("]")[0].split(",")]
    assert forces[2] == 0.0 and forces[0] == -forces[4] and forces[1] == -forces[3]


def test_a_table_that_is_not_odd_has_every_force_fitted(tmp_path: Path) -> None:
    target = _table_target(tmp_path, "-1.0, -0.55, 0.0, 0.55, 1.0")
    (tmp_path / "start.yaml").write_text(TABLE_SPEC % "-1.0, -0.45, 0.02, 0.55, 1.0")
    out = tmp_path / "fit"
    code, _, err = run_cli("fit-friction", str(tmp_path / "start.yaml"), "--against", str(target),
                           "--params", "F", "--out", str(out), "-q")
    assert code == 0, err
    fit = json.loads((out / "fit.json").read_text())
    assert list(fit["fitted"]) == [f"F[{i}]" for i in range(5)] and fit["initial"]["F[1]"] == -0.45
    res = pd.read_csv(out / "residuals.csv")
    assert res["difference"].abs().max() < 0.01


def test_a_zero_start_is_fitted_from_a_small_value_and_the_costs_agree(tmp_path: Path) -> None:
    # Fc: 0 cannot start a log-scale fit: it starts from 1e-3, and says so; the cost printed while
    # fitting, the final cost printed and fit.json's cost are one quantity
    (tmp_path / "s.yaml").write_text(SPEC.replace("Fc: 0.1", "Fc: 0.0") % 0.5)
    out = tmp_path / "fit"
    code, stdout, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--against", "table2", "--params", "Fc,Fs",
                                "--max-evals", "4", "--out", str(out))
    assert code == 0, err
    assert ("note: plant.friction.Fc: starting from 0.001 instead of 0 (the fit works on the logarithm of a "
            "positive value)") in err
    fit = json.loads((out / "fit.json").read_text())
    assert fit["initial"]["Fc"] == 0.001
    assert fit["cells"] == 6  # every cell of the 2 systems x 2 frequencies (F and P) by default
    progress = [float(line.split("cost ")[1].split()[0]) for line in err.splitlines() if line.startswith("evaluation")]
    assert progress and min(progress) == pytest.approx(fit["cost"], rel=1e-5)
    assert f"cost {fit['cost']:.6g} (soft-L1, over 6 cells; as in fit.json)" in stdout
    assert "worst cell per column: F standard" in stdout
    assert [w["quantity"] for w in fit["worst"]] == ["F", "F", "P_mm"]


def test_min_f_leaves_out_the_cells_far_from_the_reference_model(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(SPEC % 0.5)
    out = tmp_path / "fit"
    code, _, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--against", "table2", "--params", "Fs",
                           "--min-f", "99", "--max-evals", "1", "--out", str(out), "-q")
    assert code == 0, err
    res = pd.read_csv(out / "residuals.csv")
    assert set(res["system"]) == {"nested-measured"}  # the standard system's F is below 99 % at 0.5, 1 Hz
    assert len(res) == 4


def test_a_start_that_cannot_run_is_refused_before_fitting(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(SPEC.replace("delta: 2.0", "delta: 2.0, sign: sat, dv: 1.0e-4") % 0.5)
    code, _, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--against", "table2", "--params", "dv",
                           "--out", str(tmp_path / "o"))
    assert code == 1
    assert len(err.strip().splitlines()) == 1 and "evaluation" not in err
    assert err.startswith("error: run 0 (standard, f = 0.5 Hz): step 0.001 s is too large for this model")
    assert not (tmp_path / "o").exists()
