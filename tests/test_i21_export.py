"""Issue 21, the export helper's items: export refuses unstable sampled loops and C it cannot write,
load_controller checks its file, a fit counts all its sweeps against the budget, --compare tables,
friction --vmax, the API's argument checks, the fit commands' default folders and names, and --help."""

from __future__ import annotations

import json
import os
import re
import subprocess
import warnings
from pathlib import Path

import control
import numpy as np
import pytest
import yaml

import nestedctl
from nestedctl import tables
from nestedctl.batch import simulate
from nestedctl.errors import ConfigError, OutputError, SimulationError
from nestedctl.export import _c_number, c_sources, controller_export, load_controller
from nestedctl.fit import fit_budget_errors, fit_spec
from nestedctl.fitting import candidate_bound
from nestedctl.spec import RUN_STEP_BUDGET, parse_spec
from tests.conftest import run_cli

SMALL = """
name: small
plant: {friction: {model: stribeck, Fc: 0.1}}
reference: {freqs: [1.0]}
systems: [standard, nested-reduced]
simulation: {step: 5.0e-4}
"""
#: One run of 10^9 run-steps: a sweep under the budget (2e10), a fit of 60 x 2 + 2 such sweeps far beyond it.
BIG = ("plant: {friction: {model: stribeck}}\nreference: {freqs: [0.5]}\nsystems: [nested-observer]\n"
       "simulation: {duration: 1.0e+6}\n")


@pytest.fixture
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The current folder, holding small.yaml."""
    (tmp_path / "small.yaml").write_text(SMALL)
    monkeypatch.chdir(tmp_path)
    return tmp_path


# --- 1. export: an unstable sampled loop (X16, X16b, X16d) --------------------------------------

@pytest.mark.parametrize(("args", "z"), [
    (["--system", "nested-reduced", "--sample-period", "0.05", "--method", "euler"], "1.79763"),
    (["--system", "standard", "--sample-period", "0.2", "--method", "euler"], "1.54083"),
    (["--system", "nested-reduced", "--sample-period", "0.3", "--method", "tustin"], "50.568"),
])
def test_export_refuses_a_sampled_loop_that_sweep_refuses(tmp_path: Path, args: list[str], z: str) -> None:
    code, stdout, err = run_cli("export", *args, "--out", str(tmp_path / "o"))
    assert (code, stdout) == (1, "")
    assert err.startswith(f"error: --sample-period: the sampled loop is unstable (largest |z| = {z} at T = "), err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "o").exists()
    # sweep refuses the same loop with the same words (one check, simulate.sampled_loop_problem)
    system, T, method = args[1], args[3], args[5]
    (tmp_path / "s.yaml").write_text(f"systems: [{system}]\nreference: {{freqs: [0.5]}}\n"
                                     f"controller: {{sample_period: {T}, method: {method}}}\n")
    code, _, err2 = run_cli("sweep", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "sw"), "-q")
    assert code == 1 and f"the sampled loop is unstable (largest |z| = {z} at T = " in err2


def test_export_records_the_closed_loops_largest_z(tmp_path: Path) -> None:
    code, _, err = run_cli("export", "--system", "nested-reduced", "--sample-period", "0.001", "--out",
                           str(tmp_path / "o"))
    assert code == 0, err
    data = json.loads((tmp_path / "o" / "nestedctl_nested_reduced.json").read_text())
    loop = data["closed_loop"]
    assert 0.9 < loop["max_abs_z"] < 1.0 and loop["plant"]["beta"] == 1.3

    assert load_controller(tmp_path / "o" / "nestedctl_nested_reduced.json").closed_loop == loop


# --- 2. export: C literals and --u-max within the C type (X18e, X18d) -----------------------------

@pytest.mark.parametrize(("args", "message"), [
    (["--u-max", "1e300", "--format", "c", "--float"],
     "error: --u-max: 1e+300 V is beyond the range of C float (at most 3.403e+38); with --float"),
    (["--u-max", "1e-320", "--format", "c", "--float"],
     "error: --u-max: 9.99989e-321 V is below the smallest normal C float (1.175e-38; it rounds to 0 or loses "
     "its digits); with --float"),
    (["--u-max", "1e-320"], "error: --u-max: 9.99989e-321 V is below the smallest normal C double (2.225e-308; "
                            "it rounds to 0 or loses its digits)"),
])
def test_export_refuses_a_limit_outside_the_c_type(tmp_path: Path, args: list[str], message: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow RuntimeWarning either
        code, stdout, err = run_cli("export", "--system", "nested-reduced", "--sample-period", "0.001", *args,
                                    "--out", str(tmp_path / "o"))
    assert (code, stdout, err.strip()) == (1, "", message)
    assert not (tmp_path / "o").exists()


def test_a_limit_within_double_but_not_float_is_fine_without_float(tmp_path: Path) -> None:
    code, _, err = run_cli("export", "--system", "nested-reduced", "--sample-period", "0.001", "--u-max", "1e300",
                           "--format", "c", "--out", str(tmp_path / "o"))
    assert code == 0, err
    header = (tmp_path / "o" / "nestedctl_nested_reduced.h").read_text()
    assert "#define NESTEDCTL_NESTED_REDUCED_U_MAX 1e+300  " in header


def test_no_c_literal_is_inf_or_nan() -> None:
    with pytest.raises(ConfigError, match=r"the controller's B: 1e\+39 is beyond the range of C float"):
        _c_number(1e39, True, "the controller's B")
    with pytest.raises(ConfigError, match="is not finite"):
        _c_number(float("inf"), False, "u_max")
    assert _c_number(1e-45, True) == "1.401298464324817e-45f"  # a subnormal gain is still a C literal
    assert _c_number(3.0, False) == "3.0" and _c_number(-0.0, True) == "0.0f"

    ctrl = control.ss(np.eye(1) * 0.5, [[1e39, 0.0, 0.0]], [[1.0]], [[0.0, 0.0, 0.0]], dt=0.001)
    exp = controller_export(ctrl, "standard", {}, None)
    with pytest.raises(ConfigError, match="export it without --float"):
        c_sources(exp, single=True)
    _, header, source = c_sources(exp, single=False)
    assert "1e+39" in source
    assert not re.search(r"\b(inf|inff|nan|nanf|INFINITY|NAN)\b", header + source)


@pytest.mark.skipif(not any(Path(d, "gcc").exists() for d in os.environ.get("PATH", "").split(os.pathsep)),
                    reason="no gcc")
def test_the_float_c_with_a_large_limit_compiles(tmp_path: Path) -> None:
    code, _, err = run_cli("export", "--system", "standard", "--sample-period", "0.001", "--u-max", "1e38",
                           "--format", "c", "--float", "--out", str(tmp_path / "o"))
    assert code == 0, err
    done = subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-c", str(tmp_path / "o" / "nestedctl_standard.c"),
                           "-o", str(tmp_path / "a.o")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


# --- 3. load_controller checks its file (L25d) ---------------------------------------------------

def test_load_controller_refuses_a_fifo_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match=r"fifo.json: is a FIFO, not a regular file; give a file"):
        load_controller(fifo)
    with pytest.raises(ConfigError, match="is a folder, not a file"):
        load_controller(tmp_path)
    big = tmp_path / "big.json"
    with big.open("wb") as fh:
        fh.truncate(10_000_001)
    with pytest.raises(ConfigError, match="more than the 10 MB"):
        load_controller(big)
    with pytest.raises(ConfigError, match="no such file"):
        load_controller(tmp_path / "missing.json")


# --- 4. a fit's budget: max_evals x (n + 1) sweeps (F22) -----------------------------------------

def test_a_fit_beyond_the_budget_is_refused_before_it_runs(tmp_path: Path) -> None:
    (tmp_path / "big.yaml").write_text(BIG)
    assert run_cli("validate", str(tmp_path / "big.yaml"))[0] == 0  # one sweep is within the budget
    code, _, err = run_cli("fit", str(tmp_path / "big.yaml"), "--params", "plant.friction.Fs", "--compare", "table2",
                           "--out", str(tmp_path / "o"))
    assert code == 1
    assert err.startswith("error: the fit may take 1.22e+11 run-steps: up to 122 sweeps (--max-evals 60 x "
                          "(1 parameter + 1), the start and the end) of 1e+09 run-steps (1 run)"), err
    assert "or pass --force to run it anyway" in err and not (tmp_path / "o").exists()
    code, _, err = run_cli("fit-friction", str(tmp_path / "big.yaml"), "--params", "Fs,vs", "--compare", "table2",
                           "--out", str(tmp_path / "o"))
    assert code == 1 and "up to 182 sweeps (--max-evals 60 x (2 parameters + 1)" in err


def test_the_fit_budget_counts_what_the_fit_does() -> None:
    spec = parse_spec(yaml.safe_load(BIG))
    assert candidate_bound(1, 60) == 122 and candidate_bound(3, 5) == 22
    per = spec.run_steps()
    assert per <= RUN_STEP_BUDGET
    fits = int(RUN_STEP_BUDGET // per)  # the most sweeps within the budget
    n = 1
    within = (fits - 2) // (n + 1)
    assert fit_budget_errors(spec, n, within) == []
    assert fit_budget_errors(spec, n, within + 1) != []

    with pytest.raises(ConfigError, match="the fit may take"):  # the library refuses as well (force=False)
        fit_spec(spec, tables.load_paper_table("table2"), ["plant.friction.Fs"])


# --- 5. --compare tables (F15e, F15f, F15g) ------------------------------------------------------

@pytest.mark.parametrize(("rows", "message"), [
    ("0.5,1e400,1.0\n", "line 2, column F_standard: '1e400' is not finite"),
    ("0.5,-5,1.0\n", "line 2, column F_standard: '-5' must be an F between 0 and 100 (%)"),
    ("0.5,98,1.0\n1.0,500,1.0\n", "line 3, column F_standard: '500' must be an F between 0 and 100 (%)"),
    ("0.2,98,1.0\n0.2,97,1.1\n", "line 3, column freq_hz: 0.2 Hz is given twice (also on line 2); give each "
                                 "frequency once"),
])
def test_compare_tables_are_checked_cell_by_cell(work: Path, rows: str, message: str) -> None:
    (work / "t.csv").write_text("freq_hz,F_standard,P_standard_mm\n" + rows)
    code, _, err = run_cli("fit", "small.yaml", "--params", "plant.friction.Fs", "--compare", "t.csv")
    assert (code, err.strip()) == (1, f"error: --compare: 't.csv' {message}")
    assert not (work / "results").exists()


# --- 6. friction --vmax (M03b) -------------------------------------------------------------------

@pytest.mark.parametrize("vmax", ["1e300", "1e4", "1e-12"])
def test_friction_refuses_an_absurd_vmax(work: Path, vmax: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        code, _, err = run_cli("friction", "small.yaml", "--vmax", vmax)
    assert code == 1
    assert err.strip() == (f"error: --vmax: {float(vmax):g} m/s is outside the range a friction curve is plotted "
                           "over (1e-09 to 1000 m/s)")
    assert not (work / "results").exists()


# --- 7. the Python API's arguments (L15b, L29b, L10, L11) ----------------------------------------

def test_api_simulate_refuses_record_every_0() -> None:
    spec = {"systems": ["standard"], "reference": {"freqs": [1.0]}}
    for bad in (0, -1, 1.5, True):
        with pytest.raises(SimulationError, match=r"record_every: .* must be a whole number of steps >= 1"):
            nestedctl.simulate(spec, record_every=bad)  # type: ignore[arg-type]


def test_low_level_simulate_names_a_bad_run() -> None:
    with pytest.raises(TypeError, match=r"runs\[0\]: NoneType is not a Run"):
        simulate([None])  # type: ignore[list-item]
    with pytest.raises(TypeError, match="runs: str is not a sequence of Run"):
        simulate("runs")  # type: ignore[arg-type]


def test_api_sweep_names_out_not_outputs_dir(tmp_path: Path) -> None:
    (tmp_path / "decoy").mkdir()
    (tmp_path / "decoy" / "notes.txt").write_text("mine")
    spec = {"systems": ["standard"], "reference": {"freqs": [1.0]}}
    with pytest.raises(OutputError, match=r"^out=: .*decoy' exists and was not written by nestedctl"):
        nestedctl.sweep(spec, out=tmp_path / "decoy")
    with pytest.raises(OutputError, match=r"^out=: '' is not a folder name"):
        nestedctl.sweep(spec, out="")
    assert (tmp_path / "decoy" / "notes.txt").read_text() == "mine"


# --- 8. fit and fit-friction: each its own default folder ---------------------------------------

def test_the_readme_order_fit_friction_then_fit_runs_with_the_defaults(work: Path) -> None:
    code, _, err = run_cli("fit-friction", "small.yaml", "--compare", "table2", "--params", "Fs", "--max-evals", "1",
                           "-q")
    assert code == 0, err
    code, _, err = run_cli("fit", "small.yaml", "--compare", "table2", "--params", "plant.friction.Fs",
                           "--max-evals", "1", "-q")
    assert code == 0, err
    for folder, command in (("small-fit-friction", "fit-friction"), ("small-fit", "fit")):
        assert json.loads((work / "results" / folder / ".nestedctl").read_text())["command"] == command


def test_a_refused_default_folder_names_out(work: Path) -> None:
    (work / "results" / "small-fit").mkdir(parents=True)
    (work / "results" / "small-fit" / "notes.txt").write_text("mine")
    code, _, err = run_cli("fit", "small.yaml", "--compare", "table2", "--params", "plant.friction.Fs")
    assert code == 1 and err.strip().endswith("(or give --out)"), err


# --- 9. names and help ---------------------------------------------------------------------------

def test_fit_friction_takes_compare_as_fit_does_and_no_against(work: Path) -> None:
    # issue 23: one name for the table in 'fit' and 'fit-friction'; the old hidden --against is gone
    code, _, err = run_cli("fit-friction", "small.yaml", "--against", "missing.csv")
    assert code == 2 and err.strip().splitlines()[-1] == "Error: No such option: --against"
    code, _, err = run_cli("fit-friction", "small.yaml", "--compare", "missing.csv")
    assert (code, err.strip()) == (1, "error: --compare: 'missing.csv' is neither table2, table3 nor an existing "
                                      "CSV file")
    code, _, err = run_cli("fit-friction", "small.yaml")
    assert (code, err.strip()) == (1, "error: --compare: required: the table to fit to (table2, table3 or a CSV file)")
    code, stdout, _ = run_cli("fit-friction", "--help")
    assert "--compare TEXT" in stdout and "--against" not in stdout


@pytest.mark.parametrize("command", ["design", "export", "validate", "simulate", "evaluate", "sweep", "friction",
                                     "fit", "fit-friction", "schema"])
def test_every_command_takes_h_and_shows_plain_metavars(command: str) -> None:
    code, stdout, _ = run_cli(command, "-h")
    assert code == 0 and stdout == run_cli(command, "--help")[1]
    assert "-h, --help" in stdout
    for typer_style in ("{config}", "<path>", "<float>", "<str>", "<int>", "<list["):
        assert typer_style not in stdout, (command, typer_style)


def test_help_shows_plain_names_and_min_f_one_default() -> None:
    out = run_cli("fit", "-h")[1]
    assert "Usage: nestedctl fit [OPTIONS] CONFIG" in out and "--min-f FLOAT" in out
    min_f = out.split("--min-f FLOAT")[1].split("\n  --")[0]
    assert min_f.count("[default:") == 1 and "[default: 0, every cell]" in " ".join(min_f.split())
    export_help = run_cli("export", "-h")[1]
    # a repeatable option: TEXT... (Typer >= 0.17 draws its own help) or TEXT (older Typer); never <list[str]>
    assert re.search(r"--format TEXT(\.\.\.)? ", export_help)
    assert not re.search(r"<\w+(\[\w+\])?>|\{\w+\}", export_help)  # no <list[str]>, <float>, {config}
    assert "--format [table|json]" in run_cli("design", "-h")[1]
    # LOG... (Typer >= 0.17) or LOG (older Typer) for the variadic argument; plain either way
    assert re.search(r"Usage: nestedctl evaluate \[OPTIONS\] LOG(\.\.\.)?\n", run_cli("evaluate", "-h")[1])


@pytest.mark.parametrize(("args", "suggestion"), [
    (["export", "--system", "nestd-reduced", "--sample-period", "0.001", "--out", "o"], "'nested-reduced'"),
    (["export", "--system", "Standard", "--sample-period", "0.001", "--out", "o"], "'standard'"),
    (["export", "--system", "standard", "--sample-period", "0.001", "--method", "tustn", "--out", "o"], "'tustin'"),
    (["export", "--system", "standard", "--sample-period", "0.001", "--format", "jsn", "--out", "o"], "'json'"),
    (["simulate", "small.yaml", "--system", "standrd"], "'standard'"),
])
def test_a_mistyped_choice_gets_did_you_mean(work: Path, args: list[str], suggestion: str) -> None:
    code, _, err = run_cli(*args)
    assert code == 1 and err.strip().endswith(f"(did you mean {suggestion}?)"), err


def test_no_suggestion_when_nothing_is_close(work: Path) -> None:
    code, _, err = run_cli("simulate", "small.yaml", "--system", "nested-observer")  # valid, not in the spec
    assert code == 1 and "did you mean" not in err
