"""The Table II reproduction: configs/table2.yaml through the CLI, checked against the paper.

The paper's Fig. 3 friction curve is only a picture; configs/table2.yaml carries a curve
fitted to Table II (see the config and docs/studies/friction-curve.md). These tests check the paper's headline
claims and the agreement bounds on the CSVs the sweep writes (every F within 2 points, the
nested F within 0.15 points up to 1.5 Hz, every P within 0.4 mm), that the fresh run equals
the committed results/table2/runs.csv, and that halving the step changes nothing that matters.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import yaml

from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "table2.yaml"
COMMITTED = ROOT / "results" / "table2"
PAPER = ROOT / "nestedctl" / "data" / "table2.csv"
NESTED = ("nested_measured", "nested_observer", "nested_reduced")
THRESHOLD = 95.0
F_BOUND = 2.0  # points, every system, every frequency
F_NESTED_BOUND = 0.15  # points, nested variants, f <= 1.5 Hz
P_BOUND = 0.4  # mm, nested variants (the paper gives no P for the standard system), every frequency
STEP_HALVING = 1e-3  # points of F and mm of P
PRINTED = 1e-4  # runs.csv prints F and P with 4 decimals: one unit of the last digit


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("table2")
    code, stdout, err = run_cli("sweep", str(CONFIG), "--out", str(out))
    assert code == 0, err
    assert stdout.count("[checked]") == 5 and "FAILED" not in stdout
    return out


@pytest.fixture(scope="module")
def table(sweep: Path) -> pd.DataFrame:
    return pd.read_csv(sweep / "table.csv").sort_values("freq_hz").reset_index(drop=True)


def _bandwidth(t: pd.DataFrame, col: str) -> float:
    bw = 0.0
    for f, v in zip(t["freq_hz"], t[col], strict=True):
        if v < THRESHOLD:
            break
        bw = f
    return bw


def test_claim_1_standard_bandwidth_is_half_a_hertz(table: pd.DataFrame) -> None:
    assert _bandwidth(table, "F_standard") == 0.5


@pytest.mark.parametrize("system", NESTED)
def test_claim_2_nested_bandwidth_is_three_times_wider(table: pd.DataFrame, system: str) -> None:
    assert _bandwidth(table, f"F_{system}") == 1.5


def test_claim_3_ranking_up_to_1_5_hz(table: pd.DataFrame) -> None:
    low = table[table["freq_hz"] <= 1.5]
    assert (low["F_nested_reduced"] >= low["F_nested_observer"]).all()
    assert (low["F_nested_observer"] >= low["F_nested_measured"]).all()
    assert (low["F_nested_measured"] > low["F_standard"]).all()


def test_claim_4_reduced_observer_has_the_smaller_peak_error(table: pd.DataFrame) -> None:
    assert (table["P_nested_reduced_mm"] < table["P_nested_observer_mm"]).all()


def test_claim_5_reduced_observer_cuts_the_peak_error_at_0_2_hz(table: pd.DataFrame) -> None:
    row = table[table["freq_hz"] == 0.2].iloc[0]
    assert row["P_nested_reduced_mm"] <= 0.65 * row["P_nested_measured_mm"]


def _paper() -> pd.DataFrame:
    return pd.read_csv(PAPER).sort_values("freq_hz").reset_index(drop=True)


@pytest.mark.parametrize("system", ("standard", *NESTED))
def test_every_f_cell_is_within_two_points_of_the_paper(table: pd.DataFrame, system: str) -> None:
    paper = _paper()
    assert list(paper["freq_hz"]) == list(table["freq_hz"])
    dF = (table[f"F_{system}"] - paper[f"F_{system}"]).abs()
    assert dF.max() <= F_BOUND


@pytest.mark.parametrize("system", NESTED)
def test_nested_cells_are_close_to_the_paper(table: pd.DataFrame, system: str) -> None:
    paper = _paper()
    low = paper["freq_hz"] <= 1.5
    dF = (table[f"F_{system}"] - paper[f"F_{system}"]).abs()
    dP = (table[f"P_{system}_mm"] - paper[f"P_{system}_mm"]).abs()
    assert dF[low].max() <= F_NESTED_BOUND
    assert dP.max() <= P_BOUND


def test_comparison_files_say_what_holds(sweep: Path) -> None:
    comp = pd.read_csv(sweep / "comparison.csv")
    assert len(comp) == 6 * 7  # 6 frequencies x (4 F + 3 P) cells
    md = (sweep / "comparison.md").read_text()
    assert md.count("— holds") == 5
    assert "Largest differences" in md


def test_fresh_run_equals_the_committed_results(sweep: Path) -> None:
    fresh = pd.read_csv(sweep / "runs.csv")
    committed = pd.read_csv(COMMITTED / "runs.csv")
    assert list(fresh.columns) == list(committed.columns)
    assert fresh[["system", "freq_hz", "steady"]].equals(committed[["system", "freq_hz", "steady"]])
    for col in ("F", "P_mm", "F_prev", "P_prev_mm", "u_peak_V"):
        assert (fresh[col] - committed[col]).abs().max() <= PRINTED + 1e-12, col


def test_table_is_converged_in_the_step(table: pd.DataFrame, tmp_path: Path) -> None:
    spec = yaml.safe_load(CONFIG.read_text())
    spec["simulation"]["step"] /= 2
    spec["outputs"] = {"compare": None}
    cfg = tmp_path / "half.yaml"
    cfg.write_text(yaml.safe_dump(spec))
    code, _, err = run_cli("sweep", str(cfg), "--out", str(tmp_path / "half"), "-q")
    assert code == 0, err
    half = pd.read_csv(tmp_path / "half" / "table.csv").sort_values("freq_hz").reset_index(drop=True)
    for col in [c for c in table.columns if c.startswith(("F_", "P_"))]:
        assert (half[col] - table[col]).abs().max() <= STEP_HALVING, col


def test_the_sharp_crossing_curve_misses_the_standard_system_above_1_hz(tmp_path: Path) -> None:
    # the shipped alternative (configs/table2-sharp.yaml): the nested variants still match, the
    # standard system collapses at 1.5 and 2 Hz -- the reason the default has a soft crossing
    code, _, err = run_cli("sweep", str(ROOT / "configs" / "table2-sharp.yaml"), "--out", str(tmp_path / "s"), "-q")
    assert code == 0, err
    t = pd.read_csv(tmp_path / "s" / "table.csv").sort_values("freq_hz").reset_index(drop=True)
    paper = _paper()
    d = t["F_standard"] - paper["F_standard"]
    assert d.iloc[-2:].max() < -5.0  # 1.5 and 2 Hz: 9 and 29 points short
    nested = [f"F_{s}" for s in NESTED]
    assert (t[nested] - paper[nested]).abs()[paper["freq_hz"] <= 1.5].max().max() <= F_NESTED_BOUND


def test_the_readme_fit_command_converges_back_to_the_config(tmp_path: Path) -> None:
    # docs/studies/friction-curve.md: the fit command as written, started from the shipped values
    code, _, err = run_cli("fit-friction", str(CONFIG), "--compare", "table2", "--params", "Fs,vs,sigma,delta,dv",
                           "--out", str(tmp_path / "fit"), "-q")
    assert code == 0, err
    fit = json.loads((tmp_path / "fit" / "fit.json").read_text())
    assert fit["cells"] == 42 and fit["success"]
    shipped = yaml.safe_load(CONFIG.read_text())["plant"]["friction"]
    for name, value in fit["fitted"].items():
        assert value == pytest.approx(shipped[name], rel=5e-3), name  # the config rounds to 3 figures
