"""fit and fit-friction recover known parameters, refuse bad input, and (issue 23) search locally or
globally on the fitting core, reporting errors, correlations, costs and work."""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import yaml

from nestedctl.analyses.paper import paper_layout
from nestedctl.analyses.runs import results_frame
from nestedctl.batch import simulate
from nestedctl.fit import (
    cell_residuals,
    fit_budget_errors,
    fit_spec,
    fittable,
    runs_problem,
    spec_parameters,
)
from nestedctl.fitting import POPSIZE, candidate_bound
from nestedctl.schema import Spec
from nestedctl.spec import RUN_STEP_BUDGET, build_runs, parse_spec
from nestedctl.tables import load_paper_table
from tests.conftest import run_cli

SPEC = """
plant: {friction: {model: stribeck, Fc: 0.1, Fs: %s, vs: 0.15, sigma: 1.3, delta: 2.0}}
reference: {freqs: [0.5, 1.0]}
systems: [standard, nested-measured]
"""
TRUE_FS = 0.55
REPO = Path(__file__).resolve().parent.parent


def test_fit_recovers_a_known_static_level(tmp_path: Path) -> None:
    # the target table is our own simulation with Fs = 0.55; the fit starts from 0.4
    truth = parse_spec(yaml.safe_load(SPEC % TRUE_FS))
    table = paper_layout(results_frame(simulate(build_runs(truth))))
    table.to_csv(tmp_path / "target.csv", index=False)
    (tmp_path / "start.yaml").write_text(SPEC % 0.4)
    out = tmp_path / "fit"
    code, stdout, err = run_cli("fit-friction", str(tmp_path / "start.yaml"), "--compare", str(tmp_path / "target.csv"),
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
        (["--compare", "missing.csv"], "error: --compare: 'missing.csv' is neither table2, table3 nor an "
                                       "existing CSV file"),
        (["--f-scale", "0"], "error: --f-scale: 0 must be > 0"),
        (["--max-evals", "0"], "error: --max-evals: 0 must be >= 1"),
    ],
    ids=["param", "width", "twice", "empty", "fmax", "minf", "table", "scale", "evals"],
)
def test_bad_fit_options(tmp_path: Path, args: list[str], message: str) -> None:
    (tmp_path / "s.yaml").write_text(SPEC % 0.5)
    base = ["fit-friction", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "o")]
    if "--compare" not in args:
        base += ["--compare", "table2"]
    code, _, err = run_cli(*base, *args)
    assert code == 1 and err.strip() == message
    assert not (tmp_path / "o").exists()


def test_a_swept_spec_cannot_be_fitted(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text("design: {tsv: [0.2, 0.25]}\n")
    code, _, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--compare", "table2")
    assert code == 1
    assert err.strip() == "error: design.tsv: fit-friction needs a spec without swept parameters"


TABLE_SPEC = """
plant: {friction: {model: table, v: [-0.5, -0.01, 0.0, 0.01, 0.5], F: [%s]}}
reference: {freqs: [0.5, 1.0]}
systems: [standard, nested-measured]
"""


def test_a_spec_with_nothing_to_fit_by_default_gets_one_line(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(TABLE_SPEC % "-1.0, -0.5, 0.0, 0.5, 1.0")
    code, out, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--compare", "table2", "--out",
                             str(tmp_path / "o"))
    assert code == 1 and out == ""
    assert err.strip() == ("error: plant.friction.model: friction model 'table' has no parameter fitted by "
                           "default; ask for one with --params (F)")
    assert not (tmp_path / "o").exists()


def _table_target(tmp_path: Path, forces: str) -> Path:
    truth = parse_spec(yaml.safe_load(TABLE_SPEC % forces))
    paper_layout(results_frame(simulate(build_runs(truth)))).to_csv(tmp_path / "target.csv", index=False)
    return tmp_path / "target.csv"


def test_an_odd_table_is_fitted_on_its_own_velocity_grid_and_stays_odd(tmp_path: Path) -> None:
    # target: our own simulation with a table; the fit starts from the same grid scaled by 0.8
    target = _table_target(tmp_path, "-1.0, -0.55, 0.0, 0.55, 1.0")
    (tmp_path / "start.yaml").write_text(TABLE_SPEC % "-0.8, -0.44, 0.0, 0.44, 0.8")
    out = tmp_path / "fit"
    code, stdout, err = run_cli("fit-friction", str(tmp_path / "start.yaml"), "--compare", str(target),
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
    code, _, err = run_cli("fit-friction", str(tmp_path / "start.yaml"), "--compare", str(target),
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
    code, stdout, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--compare", "table2", "--params", "Fc,Fs",
                                "--max-evals", "4", "--out", str(out))
    assert code == 0, err
    assert ("note: plant.friction.Fc: starting from 0.001 instead of 0 (the fit works on the logarithm of a "
            "positive value)") in err
    fit = json.loads((out / "fit.json").read_text())
    assert fit["initial"]["Fc"] == 0.001
    assert fit["cells"] == 6  # every cell of the 2 systems x 2 frequencies (F and P) by default
    progress = [float(line.split("cost ")[1].split()[0]) for line in err.splitlines() if line.startswith("evaluation")]
    assert progress and min(progress) == pytest.approx(fit["cost"], rel=1e-5)
    assert (f"cost {fit['cost']:.6g} (soft-L1, over 6 cells; as in fit.json; {fit['start_cost']:.6g} at the "
            "start)") in stdout
    assert "worst cell per column: F standard" in stdout
    assert [w["quantity"] for w in fit["worst"]] == ["F", "F", "P_mm"]


def test_min_f_leaves_out_the_cells_far_from_the_reference_model(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(SPEC % 0.5)
    out = tmp_path / "fit"
    code, _, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--compare", "table2", "--params", "Fs",
                           "--min-f", "99", "--max-evals", "1", "--out", str(out), "-q")
    assert code == 0, err
    res = pd.read_csv(out / "residuals.csv")
    assert set(res["system"]) == {"nested-measured"}  # the standard system's F is below 99 % at 0.5, 1 Hz
    assert len(res) == 4


def test_a_start_that_cannot_run_is_refused_before_fitting(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(SPEC.replace("delta: 2.0", "delta: 2.0, sign: sat, dv: 1.0e-4") % 0.5)
    code, _, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--compare", "table2", "--params", "dv",
                           "--out", str(tmp_path / "o"))
    assert code == 1
    assert len(err.strip().splitlines()) == 1 and "evaluation" not in err
    assert err.startswith("error: run 0 (standard, f = 0.5 Hz): step 0.001 s is too large for this model")
    assert not (tmp_path / "o").exists()


# --- nestedctl fit: any numeric key of the spec, by its dotted path ------------------------------

GENERAL = """
plant: {alpha: %s, friction: {model: stribeck, Fc: 0.1, Fs: %s, vs: 0.15, sigma: null, delta: 2.0}}
model: {alpha: 1.3}
reference: {freqs: [0.5, 1.0]}
systems: [standard, nested-measured]
"""
#: How close a fit must come to the parameters that made its target table (the starts are 30-40 % off).
RECOVERED = 2e-3


def _target_of(tmp_path: Path, text: str) -> Path:
    truth = parse_spec(yaml.safe_load(text))
    paper_layout(results_frame(simulate(build_runs(truth)))).to_csv(tmp_path / "target.csv", index=False)
    return tmp_path / "target.csv"


def test_fit_recovers_a_friction_level_and_the_plants_viscous_coefficient(tmp_path: Path) -> None:
    # the target is our own simulation with Fs = 0.5 and plant.alpha = 1.5 (the design model keeps
    # alpha 1.3, so plant.alpha is a model mismatch the cells show); the fit starts from 0.3 and 1.0
    target = _target_of(tmp_path, GENERAL % (1.5, 0.5))
    (tmp_path / "start.yaml").write_text(GENERAL % (1.0, 0.3))
    out = tmp_path / "fit"
    code, stdout, err = run_cli("fit", str(tmp_path / "start.yaml"), "--params", "plant.friction.Fs,plant.alpha",
                                "--compare", str(target), "--out", str(out))
    assert code == 0, err
    assert err.startswith("evaluation 1: cost ")
    fit = json.loads((out / "fit.json").read_text())
    assert fit["fitted"]["plant.friction.Fs"] == pytest.approx(0.5, rel=RECOVERED)
    assert fit["fitted"]["plant.alpha"] == pytest.approx(1.5, rel=RECOVERED)
    assert fit["initial"] == {"plant.friction.Fs": 0.3, "plant.alpha": 1.0}
    assert fit["bounds"] == {"plant.friction.Fs": [pytest.approx(0.03), pytest.approx(3.0)],
                             "plant.alpha": [pytest.approx(0.1), pytest.approx(10.0)]}
    assert fit["cost"] < 1e-4 * fit["start_cost"]
    res = pd.read_csv(out / "residuals.csv")
    assert list(res.columns) == ["quantity", "system", "freq_hz", "start", "ours", "target", "difference",
                                 "weight_scale"]
    assert len(res) == 6 and res["difference"].abs().max() < 0.01
    assert (res["start"] - res["target"]).abs().max() > 1.0  # the start was far off
    assert {"fit.json", "residuals.csv", "fit.png", "friction.png"} <= {p.name for p in out.iterdir()}
    assert stdout.startswith("fitted: plant.friction.Fs = 0.5")
    assert "as a spec: {plant: {friction: {Fs: 0.5" in stdout


def test_fit_of_a_design_parameter_redesigns_the_controllers(tmp_path: Path) -> None:
    # model.beta only changes the design; the target was designed with 1.1 (the plant's beta is 1.3)
    target = _target_of(tmp_path, GENERAL.replace("model: {alpha: 1.3}", "model: {beta: 1.1}") % (1.3, 0.5))
    (tmp_path / "start.yaml").write_text(GENERAL.replace("model: {alpha: 1.3}\n", "") % (1.3, 0.5))
    out = tmp_path / "fit"
    code, _, err = run_cli("fit", str(tmp_path / "start.yaml"), "--params", "model.beta", "--compare", str(target),
                           "--out", str(out), "-q")
    assert code == 0, err
    assert "note: model.beta: empty in the spec; the fit starts from 1.3 (from plant.beta)" in err
    fit = json.loads((out / "fit.json").read_text())
    assert fit["initial"] == {"model.beta": 1.3}
    assert fit["fitted"]["model.beta"] == pytest.approx(1.1, rel=RECOVERED)


def test_a_parameter_that_changes_no_cell_is_said_so(tmp_path: Path) -> None:
    # with the design model following the plant, pole placement cancels plant.alpha from F and P
    (tmp_path / "s.yaml").write_text(GENERAL.replace("model: {alpha: 1.3}\n", "") % (1.3, 0.5))
    code, _, err = run_cli("fit", str(tmp_path / "s.yaml"), "--params", "plant.friction.Fs,plant.alpha",
                           "--compare", "table2", "--max-evals", "1", "--out", str(tmp_path / "o"))
    assert code == 0, err
    assert "note: plant.alpha: changes no cell of the table at the start, so the table cannot fit it" in err
    assert "plant.friction.Fs: changes no cell" not in err


def test_a_fit_stays_within_its_bounds_and_says_when_it_ends_at_one(tmp_path: Path) -> None:
    target = _target_of(tmp_path, GENERAL % (1.3, 0.55))
    (tmp_path / "s.yaml").write_text(GENERAL % (1.3, 0.4))
    out = tmp_path / "fit"
    code, stdout, err = run_cli("fit", str(tmp_path / "s.yaml"), "--params", "plant.friction.Fs", "--compare",
                                str(target), "--bounds", "plant.friction.Fs=0.3:0.45", "--out", str(out))
    assert code == 0, err
    fit = json.loads((out / "fit.json").read_text())
    assert fit["bounds"] == {"plant.friction.Fs": [0.3, 0.45]}
    assert fit["fitted"]["plant.friction.Fs"] == pytest.approx(0.45, rel=1e-5)
    assert "note: plant.friction.Fs: ended at its upper bound 0.45; widen --bounds if the optimum may lie beyond" \
        in err
    assert "bounds: plant.friction.Fs 0.3..0.45" in stdout


def test_the_spec_compare_table_is_the_default(tmp_path: Path) -> None:
    target = _target_of(tmp_path, GENERAL % (1.3, 0.5))
    (tmp_path / "s.yaml").write_text(GENERAL % (1.3, 0.5) + "outputs: {compare: target.csv}\n")
    code, _, err = run_cli("fit", str(tmp_path / "s.yaml"), "--params", "plant.friction.Fs", "--max-evals", "1",
                           "--out", str(tmp_path / "o"), "-q")
    assert code == 0, err
    fit = json.loads((tmp_path / "o" / "fit.json").read_text())
    assert fit["compare"] == "target.csv" and target.exists()
    assert fit["cost"] < 1e-5  # the start is the truth; the table holds its cells rounded to 4 decimals


def test_every_number_key_of_the_schema_is_fittable_and_nothing_else() -> None:
    spec = parse_spec(yaml.safe_load(GENERAL % (1.3, 0.5)))
    paths = fittable(spec)
    doc = Spec.validate_document(yaml.safe_load(GENERAL % (1.3, 0.5)))
    # every sweepable number (another walk over the same models); choices, whole numbers, a file and a
    # window are sweepable or plain keys but no continuous parameter
    discrete = {"reference.file", "reference.signal", "controller.method", "sensors.velocity", "controller.delay",
                "reference.window", "plant.belt.friction_on", "plant.belt.measure"}
    assert set(doc.sweepables()) - discrete <= set(paths)
    assert not discrete & set(paths)
    assert {"plant.friction.v_eps", "plant.friction.dv", "design.tso_ratio", "reference.amplitude"} <= set(paths)
    assert not {"plant.friction.model", "plant.friction.sign", "reference.freqs", "simulation.record_every",
                "seed", "name", "plant.friction.sigma0"} & set(paths)


BAD_FIT_SPEC = GENERAL % (1.3, 0.5)


@pytest.mark.parametrize(
    ("spec", "args", "message"),
    [
        (BAD_FIT_SPEC, ["--params", "plant.friction.Fq"],
         "error: --params: 'plant.friction.Fq' is not a key of the spec; did you mean plant.friction.Fs?"),
        (BAD_FIT_SPEC, ["--params", "plnt.alpha"],
         "error: --params: 'plnt.alpha' is not a key of the spec; did you mean plant.alpha?"),
        (BAD_FIT_SPEC, ["--params", "plant.friction.model"],
         "error: --params: plant.friction.model is 'stribeck', not a number; only numeric keys can be fitted"),
        (BAD_FIT_SPEC, ["--params", "reference.freqs"],
         "error: --params: reference.freqs is [0.5, 1.0], not a number; only numeric keys can be fitted"),
        (BAD_FIT_SPEC, ["--params", "simulation.record_every"],
         "error: --params: simulation.record_every is a whole number (10), which a fit cannot vary continuously; "
         "only numeric keys can be fitted"),
        (BAD_FIT_SPEC, ["--params", "plant.friction"],
         "error: --params: plant.friction is a section, not a number; name one of its keys, e.g. "
         "plant.friction.Fc, plant.friction.Fs, plant.friction.vs"),
        ("reference: {freqs: [0.5]}\n", ["--params", "plant.friction.Fs"],
         "error: --params: plant.friction.Fs: the spec has no plant.friction; give it (with a starting value for "
         "Fs) to fit plant.friction.Fs"),
        (BAD_FIT_SPEC.replace("Fs: 0.5", "Fs: [0.4, 0.5]"), ["--params", "plant.friction.Fs"],
         "error: plant.friction.Fs: swept in the spec (0.4, 0.5); a fitted parameter needs a single value, its "
         "start"),
        (BAD_FIT_SPEC.replace("Fs: 0.5", "Fs: {distribution: uniform, low: 0.4, high: 0.6}") + "samples: 2\n",
         ["--params", "plant.friction.Fs"],
         "error: plant.friction.Fs: drawn from a uniform distribution in the spec; a fitted parameter needs a "
         "single value, its start"),
        (BAD_FIT_SPEC + "design: {tsv: [0.2, 0.25]}\n", ["--params", "plant.friction.Fs"],
         "error: design.tsv: fit needs a spec without swept parameters; give it a single value"),
        (BAD_FIT_SPEC + "design: {tsv: [0.2, 0.25]}\n", ["--params", "design.tso"],
         "error: design.tsv: fit needs a spec without swept parameters; give it a single value"),
        (BAD_FIT_SPEC, ["--params", "plant.alpha,plant.alpha"], "error: --params: 'plant.alpha' is given twice"),
        (BAD_FIT_SPEC, ["--params", " , "], "error: --params: no parameter given"),
        (BAD_FIT_SPEC, ["--params", "plant.alpha", "--bounds", "plant.alpha=2:1"],
         "error: --bounds: 'plant.alpha=2:1': the low bound 2 must be smaller than the high bound 1"),
        (BAD_FIT_SPEC, ["--params", "plant.alpha", "--bounds", "plant.alpha=a:2"],
         "error: --bounds: 'plant.alpha=a:2': 'a' is not a number"),
        (BAD_FIT_SPEC, ["--params", "plant.alpha", "--bounds", "plant.alpha"],
         "error: --bounds: 'plant.alpha' must be PATH=LOW:HIGH, e.g. plant.friction.Fs=0.1:1"),
        (BAD_FIT_SPEC, ["--params", "plant.alpha", "--bounds", "plant.alpha=2:3"],
         "error: --bounds: plant.alpha=2:3 does not hold the start 1.3 (the spec's plant.alpha)"),
        (BAD_FIT_SPEC, ["--params", "plant.alpha", "--bounds", "model.beta=1:2"],
         "error: --bounds: 'model.beta' is not among --params (plant.alpha)"),
        (BAD_FIT_SPEC, ["--params", "plant.alpha", "--bounds", "plant.alpha=1:2,plant.alpha=1:3"],
         "error: --bounds: 'plant.alpha' is given twice"),
        (BAD_FIT_SPEC.replace("Fc: 0.1", "Fc: 0.0"), ["--params", "plant.friction.Fc"],
         "error: plant.friction.Fc: starts at 0, so it has no default bounds (x0/10 to 10 x0); give them with "
         "--bounds plant.friction.Fc=LOW:HIGH"),
        (BAD_FIT_SPEC, ["--params", "simulation.duration"],
         "error: simulation.duration: empty in the spec, so the fit has no start; give it a starting value in the "
         "spec"),
        (BAD_FIT_SPEC, ["--params", "plant.alpha", "--compare", "missing.csv"],
         "error: --compare: 'missing.csv' is neither table2, table3 nor an existing CSV file"),
        (BAD_FIT_SPEC, ["--params", "plant.alpha", "--compare", "table2", "--f-scale", "0"],
         "error: --f-scale: 0 must be > 0"),
        (BAD_FIT_SPEC.replace("[0.5, 1.0]", "[0.3]"), ["--params", "plant.alpha", "--compare", "table2"],
         "error: --compare: the table has no F_<system> / P_<system>_mm cell at the spec's systems and "
         "frequencies"),
    ],
    ids=["unknown", "unknown-section", "not-numeric", "list", "whole-number", "section", "absent", "swept",
         "drawn", "other-swept", "other-swept-empty-start", "twice", "empty", "low-high", "non-numeric-bound",
         "bound-form", "start-outside", "bound-not-fitted", "bound-twice", "zero-start", "no-start",
         "compare-missing", "scale", "no-cells"],
)
def test_bad_fit_input_gets_one_line(tmp_path: Path, spec: str, args: list[str], message: str) -> None:
    (tmp_path / "s.yaml").write_text(spec)
    base = ["fit", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "o")]
    if "--compare" not in args:
        base += ["--compare", "table2"]
    code, stdout, err = run_cli(*base, *args)
    assert (code, err.strip()) == (1, message)
    assert stdout == ""
    assert not (tmp_path / "o").exists()


def test_nothing_to_compare_with_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(BAD_FIT_SPEC)
    code, _, err = run_cli("fit", str(tmp_path / "s.yaml"), "--params", "plant.alpha", "--out", str(tmp_path / "o"))
    assert code == 1
    assert err.strip() == ("error: --compare: nothing to compare with; give --compare table2, table3 or a CSV file, "
                           "or outputs.compare in the spec")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("search", [[], ["--method", "global", "--bounds", "plant.friction.Fs=0.1:1"]],
                         ids=["local", "global"])
def test_ctrl_c_stops_a_fit_at_once_and_writes_nothing(tmp_path: Path, search: list[str]) -> None:
    # one run of 10^9 steps: only the interrupt ends it (the engine checks for it between slices)
    (tmp_path / "long.yaml").write_text("plant: {friction: {model: stribeck}}\nreference: {freqs: [0.5]}\n"
                                        "systems: [nested-observer]\nsimulation: {duration: 1.0e+6}\n")
    proc = subprocess.Popen([sys.executable, "-m", "nestedctl", "fit", str(tmp_path / "long.yaml"), "--params",
                             "plant.friction.Fs", "--compare", "table2", "--out", str(tmp_path / "o"),
                             "--force", *search],  # 122 sweeps of 10^9 run-steps (local): beyond the budget
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60.0  # the output folder is reserved (locked) just before the fit starts
        while not (tmp_path / ".o.lock").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)  # the engine running the start
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10.0)  # a generous bound on "within about 2 s"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130
    assert err.strip() == "error: interrupted (SIGINT); nothing was written (earlier results are untouched)"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.yaml"]


def test_fit_does_not_replace_what_fit_friction_wrote(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(SPEC % 0.5)
    out = tmp_path / "o"
    code, _, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--compare", "table2", "--params", "Fs",
                           "--max-evals", "1", "--out", str(out), "-q")
    assert code == 0, err
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    code, _, err = run_cli("fit", str(tmp_path / "s.yaml"), "--compare", "table2", "--params", "plant.friction.Fs",
                           "--out", str(out))
    assert code == 1
    assert err.strip() == (f"error: --out: {str(out)!r} holds the results of 'nestedctl fit-friction', which "
                           "'nestedctl fit' does not replace; choose another folder")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


# --- issue 23: the fitting core under fit and fit-friction ------------------------------------------

#: A rig model of Table III, the local fit that configs/table3.yaml held before issue 24 (the plant at the
#: design's beta 1.3, no actuator lag): fixed here, so that these tests do not follow the shipped fit.
#: In it the design model follows the plant, so plant.beta alone moves the plant and the design together
#: and changes no cell (the fit says so); the question is the real plant's gain under the 1.3 design, so
#: TABLE3_PINNED pins the design model's beta at 1.3.
TABLE3_RIG = {
    "name": "table3-local",
    "plant": {"friction": {"model": "stribeck", "Fc": 0.012, "Fs": 0.520, "vs": 0.287, "delta": 2.36,
                           "sigma": 0.208, "sign": "sat", "dv": 0.0209},
              "belt": {"f_res": 29.4, "zeta": 0.109, "mass_ratio": 1.0, "measure": "cart"}},
    "controller": {"sample_period": 0.001}, "actuator": {"u_max": 6.0},
    "sensors": {"position_resolution": 2.0e-5, "velocity": "difference"}, "outputs": {"compare": "table3"},
}
TABLE3_PINNED = {"model.beta": 1.3}
TABLE3_PARAMS = ["plant.beta", "plant.friction.Fs", "plant.friction.vs", "plant.friction.sigma"]
TABLE3_BOUNDS = {"plant.beta": (0.5, 2.0), "plant.friction.Fs": (0.05, 2.0), "plant.friction.vs": (0.01, 1.0),
                 "plant.friction.sigma": (0.01, 2.0)}


def _table3_rig(pinned: bool = True) -> Any:
    doc = copy.deepcopy(TABLE3_RIG)
    if pinned:
        doc["model"] = {"beta": TABLE3_PINNED["model.beta"]}
    return parse_spec(doc)


def _table3() -> tuple[Any, pd.DataFrame]:
    return _table3_rig(), load_paper_table("table3")


def test_the_global_fit_of_table3_beats_the_local_one_from_the_same_start() -> None:
    """plant.beta and the friction curve (Fs, vs, sigma) on every cell of Table III (24 runs): the local
    fit stays near the spec's values (cost about 66), differential evolution with a small budget
    (3 generations of 60 candidates, seed 0) finds a lower cost, with beta well below 1.3."""
    exp, table = _table3()
    local = fit_spec(exp, table, TABLE3_PARAMS, TABLE3_BOUNDS, method="local")
    glob = fit_spec(exp, table, TABLE3_PARAMS, TABLE3_BOUNDS, method="global", seed=0, max_evals=3)
    assert local.start_cost == glob.start_cost  # the same start
    assert glob.cost < local.cost
    assert glob.params["plant.beta"] < 1.2
    assert (glob.method, glob.seed, local.method) == ("global", 0, "local")
    assert glob.evaluations > glob.batches >= 3


def _same(a: Any, b: Any) -> bool:
    """Whether two runs (or their parts) are equal, arrays element by element."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(_same(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and np.array_equal(a, b)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def test_reused_runs_equal_the_runs_resolved_from_the_document() -> None:
    """Candidates that change only the friction curve and the plant's gain (under a pinned design model)
    put a new friction model into the start's runs; those runs equal the ones parse_spec + build_runs
    make from the rewritten document, field by field, and an invalid candidate is invalid both ways."""
    exp, _ = _table3()
    parameters, _ = spec_parameters(exp, TABLE3_PARAMS, TABLE3_BOUNDS)
    prob = runs_problem(exp, parameters)
    assert prob.start_runs is not None  # the reuse applies
    for values in ([1.3, 0.52, 0.287, 0.208], [0.8, 0.3, 0.5, 0.05], [1.9, 1.5, 0.02, 1.7]):
        fast, slow = prob.runs_at(values), prob.resolved_runs(values)
        assert isinstance(fast, list) and isinstance(slow, list) and len(fast) == len(slow) == 24
        assert all(_same(a, b) for a, b in zip(fast, slow, strict=True))
    fc_above_fs = [1.0, 0.005, 0.3, 0.2]  # Fs below the spec's Fc = 0.012
    assert not isinstance(prob.runs_at(fc_above_fs), list) and not isinstance(prob.resolved_runs(fc_above_fs), list)
    follows, _ = spec_parameters(_table3_rig(pinned=False), TABLE3_PARAMS, TABLE3_BOUNDS)
    assert runs_problem(_table3_rig(pinned=False), follows).start_runs is None  # beta re-designs


def test_the_batched_evaluation_equals_one_candidate_at_a_time() -> None:
    """k candidates in one residuals() call (one simulation of their 4 x 24 runs) against k calls of one, with
    the runs reused and resolved from the document: the same residuals, so the same cells to the
    printed digits (here to the last bit)."""
    exp, table = _table3()
    parameters, _ = spec_parameters(exp, TABLE3_PARAMS, TABLE3_BOUNDS)
    weights = {"f_scale": 0.01, "p_scale": 0.2, "f_rel": 0.2, "f_max": 1.0, "min_f": 0.0}
    V = np.array([[1.3, 0.52, 0.287, 0.208], [0.8, 0.3, 0.5, 0.05], [1.0, 0.4, 0.1, 0.3], [1.9, 1.5, 0.02, 1.7]])
    reused = cell_residuals(exp, table, parameters, weights)
    resolved = cell_residuals(exp, table, parameters, weights, reuse=False)
    batched = reused(V)
    assert batched.shape == (4, len(reused.cells)) == (4, 42)
    one_at_a_time = np.vstack([resolved(V[i:i + 1]) for i in range(len(V))])
    # the last candidate cannot run (beta 1.9 under the 1.3 design: the sampled loop is unstable): NaN both ways
    assert np.all(np.isfinite(batched[:3])) and np.all(np.isnan(batched[3]))
    assert np.array_equal(batched, one_at_a_time, equal_nan=True)
    assert np.array_equal(reused(V[:3]), batched[:3])  # and a batch of the three that run, on the fast path
    cells = batched * reused.scale + reused.target
    printed = [[f"{x:.2f}" for x in row] for row in cells]
    assert printed == [[f"{x:.2f}" for x in row] for row in one_at_a_time * resolved.scale + resolved.target]


def test_a_global_fit_reports_everything_and_repeats_with_its_seed(tmp_path: Path) -> None:
    (tmp_path / "s.yaml").write_text(SPEC % 0.4)
    runs = []
    for name in ("a", "b"):
        code, stdout, err = run_cli("fit-friction", str(tmp_path / "s.yaml"), "--compare", "table2", "--params",
                                    "Fs,vs", "--bounds", "Fs=0.1:1,plant.friction.vs=0.05:0.5", "--method", "global",
                                    "--seed", "5", "--max-evals", "2", "--out", str(tmp_path / name))
        assert code == 0, err
        runs.append(json.loads((tmp_path / name / "fit.json").read_text()))
        assert (tmp_path / name / "residuals.png").exists() and (tmp_path / name / "friction.png").exists()
    fit = runs[0]
    assert runs[0]["fitted"] == runs[1]["fitted"]  # the same seed, the same fit
    assert (fit["method"], fit["seed"], fit["compare"], fit["max_evals"]) == ("global", 5, "table2", 2)
    assert "against" not in fit and "iterations" not in fit
    assert fit["bounds"] == {"Fs": [0.1, 1.0], "vs": [0.05, 0.5]}
    assert set(fit["stderr"]) == {"Fs", "vs"} and fit["correlation"]["params"] == ["Fs", "vs"]
    assert len(fit["correlation"]["matrix"]) == 2 and fit["correlation"]["matrix"][0][0] == pytest.approx(1.0)
    assert fit["cost"] <= fit["start_cost"] and fit["wall_s"] > 0
    assert fit["evaluations"] >= 3 + 2 * 30 and fit["batches"] >= 3  # the start's batch, 2 generations of 15 x 2
    assert isinstance(fit["at_bound"], list)
    for text in ("standard errors: Fs ± ", "correlation:", f"cost {fit['cost']:.6g} (soft-L1, over 6 cells",
                 "global fit, seed 5: ", f"{fit['evaluations']} evaluations in {fit['batches']} batches"):
        assert text in stdout, text


def test_a_parameter_at_its_bound_is_reported(tmp_path: Path) -> None:
    truth = parse_spec(yaml.safe_load(SPEC % TRUE_FS))
    paper_layout(results_frame(simulate(build_runs(truth)))).to_csv(tmp_path / "target.csv", index=False)
    (tmp_path / "s.yaml").write_text(SPEC % 0.4)
    code, stdout, err = run_cli("fit", str(tmp_path / "s.yaml"), "--compare", str(tmp_path / "target.csv"),
                                "--params", "plant.friction.Fs", "--bounds", "plant.friction.Fs=0.3:0.45",
                                "--out", str(tmp_path / "o"))
    assert code == 0, err
    fit = json.loads((tmp_path / "o" / "fit.json").read_text())
    assert fit["at_bound"] == [{"param": "plant.friction.Fs", "side": "upper", "bound": pytest.approx(0.45)}]
    assert "at a bound: plant.friction.Fs at its upper bound 0.45" in stdout
    assert (tmp_path / "o" / "residuals.png").exists() and (tmp_path / "o" / "fit.png").exists()


@pytest.mark.parametrize(("command", "args", "code", "message"), [
    ("fit-friction", ["--method", "newton"], 1, "error: --method: 'newton' is not a fit method; choose local or "
                                                "global"),
    ("fit", ["--method", "newton"], 1, "error: --method: 'newton' is not a fit method; choose local or global"),
    ("fit", ["--seed", "-1"], 1, "error: --seed: -1 must be a whole number from 0 to 4294967295"),
    # Click's usage error (exit 2): its wording differs between Click versions (the lowest allowed names an
    # env var and says "is not a valid integer"), its start does not
    ("fit-friction", ["--seed", "abc"], 2, "Error: Invalid value for '--seed'"),
    ("fit-friction", ["--method", "global"], 1, "error: --method global: plant.friction.Fs has no upper bound; "
                                                "give --bounds plant.friction.Fs=LOW:HIGH"),
    ("fit", ["--method", "global", "--bounds", "plant.friction.Fs=0.1:"], 1,
     "error: --method global: plant.friction.Fs has no upper bound; give --bounds plant.friction.Fs=LOW:HIGH"),
    ("fit-friction", ["--bounds", "Fq=0:1"], 1, "error: --bounds: 'Fq' is not among the fitted parameters (Fs)"),
    ("fit-friction", ["--bounds", "Fs=0.6:1"], 1, "error: --bounds: Fs=0.6:1 does not hold the start 0.5"),
    ("fit-friction", ["--bounds", "Fs=1"], 1, "error: --bounds: 'Fs=1' must be PATH=LOW:HIGH, e.g. "
                                              "plant.friction.Fs=0.1:1"),
], ids=["method-friction", "method", "seed-negative", "seed-text", "global-unbounded", "global-open",
        "bounds-name", "bounds-start", "bounds-form"])
def test_bad_search_options_say_what_is_wrong(tmp_path: Path, command: str, args: list[str], code: int,
                                              message: str) -> None:
    (tmp_path / "s.yaml").write_text(SPEC % 0.5)
    params = ["--params", "Fs" if command == "fit-friction" else "plant.friction.Fs"]
    got, _, err = run_cli(command, str(tmp_path / "s.yaml"), "--compare", "table2", *params, *args,
                          "--out", str(tmp_path / "o"))
    last = err.strip().splitlines()[-1]
    assert got == code and (last == message if code == 1 else last.startswith(message)), err
    assert not (tmp_path / "o").exists()


def test_the_budget_counts_the_global_generations() -> None:
    """A global fit's sweeps: the local ones, the start's batch and max_evals generations of 15 x n."""
    assert candidate_bound(1, 60, "global") == candidate_bound(1, 60) + 2 + 60 * POPSIZE
    exp = parse_spec(yaml.safe_load(SPEC % 0.5))
    n, per = 2, exp.run_steps()
    evals = int(RUN_STEP_BUDGET // per) // (n + 1) - 1  # within the budget locally
    assert fit_budget_errors(exp, n, evals) == []
    problems = fit_budget_errors(exp, n, evals, "global")
    assert len(problems) == 1 and f"(--method global: --max-evals {evals} generations x 30 candidates" in problems[0]
