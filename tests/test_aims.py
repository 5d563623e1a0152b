"""outputs.aims (the comparison's cells beyond their aims) and the paper's statements about its
hardware (Table III, Sec. IV, Figs. 10 and 11), checked on any table in the paper's layout."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from nestedctl.analyses.paper import aim_of, comparison, paper_claims
from nestedctl.errors import ConfigError
from nestedctl.spec import parse_spec
from nestedctl.tables import load_paper_table
from tests.conftest import run_cli

TABLE3 = load_paper_table("table3")


def _runs(u_standard: float, u_reduced: float) -> pd.DataFrame:
    return pd.DataFrame({"system": ["standard", "nested-reduced"], "freq_hz": [0.5, 0.5],
                         "u_peak_V": [u_standard, u_reduced]})


def test_the_hardware_table_satisfies_its_own_statements() -> None:
    claims = paper_claims(TABLE3, _runs(0.45, 0.9), "table3")
    assert [c.holds for c in claims] == [True] * 6
    assert "standard: 96.67%, nested-reduced: 99.97%" in claims[0].detail
    assert claims[-1].detail == "standard: peak 0.45 V, nested-reduced: peak 0.90 V"


def test_each_hardware_statement_can_fail() -> None:
    t = TABLE3.copy()
    t.loc[t["freq_hz"] == 0.5, "F_standard"] = 96.0  # 0.67 from Fig. 10's F
    assert paper_claims(t, _runs(0.45, 0.9), "table3")[0].holds is False
    t = TABLE3.copy()
    t.loc[t["freq_hz"] == 1.5, "F_nested_observer"] = 95.5  # below x3-measured's 95.64
    claims = paper_claims(t, _runs(0.45, 0.9), "table3")
    assert claims[3].holds is False and claims[3].detail == "fails at 1.5 Hz"
    t = TABLE3.copy()
    t.loc[t["freq_hz"] == 2.0, "P_nested_reduced_mm"] = 1.8
    assert paper_claims(t, _runs(0.45, 0.9), "table3")[4].detail == "fails at 2 Hz"
    over = paper_claims(TABLE3, _runs(0.45, 1.2), "table3")[-1]
    assert over.holds is False and over.detail == "standard: peak 0.45 V, nested-reduced: peak 1.20 V"
    assert paper_claims(TABLE3, None, "table3")[-1].holds is None


def test_a_column_aim_comes_before_its_quantitys() -> None:
    aims = {"F": 0.5, "F_standard": 3.0, "P_mm": 0.4}
    assert aim_of(aims, "F", "standard") == 3.0
    assert aim_of(aims, "F", "nested-reduced") == 0.5
    assert aim_of(aims, "P_mm", "nested-observer") == 0.4
    assert aim_of({"F": 0.5}, "P_mm", "nested-observer") is None


def test_comparison_marks_each_cell_against_its_aim() -> None:
    ours = TABLE3.copy()
    ours["F_standard"] += 2.9  # within 3
    ours.loc[ours["freq_hz"] == 1.0, "F_nested_measured"] += 0.6  # beyond 0.5
    comp = comparison(ours, TABLE3, {"F": 0.5, "F_standard": 3.0})
    beyond = comp[comp["within"].notna() & ~comp["within"].astype(bool)]
    assert list(zip(beyond["system"], beyond["freq_hz"], strict=True)) == [("nested-measured", 1.0)]
    assert comp.loc[comp["quantity"] == "P_mm", "within"].isna().all()  # no aim for P: no verdict
    assert "aim" not in comparison(ours, TABLE3).columns  # without aims the comparison is as before


def test_a_sweep_with_aims_lists_the_cells_beyond_them(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.csv").write_text("freq_hz,F_standard\n0.5,90.0\n1.0,99.0\n")
    (tmp_path / "aimed.yaml").write_text(
        "plant: {friction: {model: stribeck}}\nreference: {freqs: [0.5, 1.0]}\nsystems: [standard]\n"
        "outputs: {compare: mine.csv, aims: {F: 50}}\n")
    code, out, err = run_cli("sweep", "aimed.yaml", "--out", "out")
    assert code == 0, err
    ours = pd.read_csv(tmp_path / "out" / "table.csv").set_index("freq_hz")["F_standard"]
    assert (ours - pd.Series({0.5: 90.0, 1.0: 99.0})).abs().max() < 50  # the test's premise
    assert "aims (outputs.aims): 2 of 2 cells within\n" in out
    (tmp_path / "aimed.yaml").write_text(
        "plant: {friction: {model: stribeck}}\nreference: {freqs: [0.5, 1.0]}\nsystems: [standard]\n"
        "outputs: {compare: mine.csv, aims: {F_standard: 0.01, F: 50}}\n")
    code, out, err = run_cli("sweep", "aimed.yaml", "--out", "out2")
    assert code == 0, err
    assert "aims (outputs.aims): 0 of 2 cells within; beyond: see out2/comparison.md" in out
    md = (tmp_path / "out2" / "comparison.md").read_text()
    assert "0 of 2 cells are within their aims." in md and "- F of standard at 0.5 Hz: " in md and "(aim 0.01)" in md
    manifest = json.loads((tmp_path / "out2" / "manifest.json").read_text())
    aims = manifest["aims"]
    assert aims["given"] == {"F_standard": 0.01, "F": 50.0} and aims["within"] == 0 and len(aims["beyond"]) == 2


@pytest.mark.parametrize(("aims", "message"), [
    ("{Q: 1}", "outputs.aims.Q: 'Q' is neither F, P_mm nor a column of the paper's layout; choose from F, P_mm, "
               "F_standard,"),
    ("{F: -1}", "outputs.aims.F: -1 must be > 0"),
    ("{F: true}", "outputs.aims.F: True must be a finite number"),
    ("[1]", "outputs.aims: [1] must map F, P_mm or a column (F_standard, ...) to a tolerance"),
    ("{}", "outputs.aims: {} must map F, P_mm or a column"),
])
def test_bad_aims_say_what_is_wrong(aims: str, message: str, tmp_path: Path) -> None:
    (tmp_path / "bad.yaml").write_text(f"outputs: {{compare: table3, aims: {aims}}}\n")
    code, out, err = run_cli("sweep", str(tmp_path / "bad.yaml"), "--out", str(tmp_path / "out"))
    assert code == 1 and out == "" and err.startswith("error: ") and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_aims_need_a_table() -> None:
    with pytest.raises(ConfigError, match=r"^outputs: aims need a table to compare with: give outputs.compare"):
        parse_spec({"outputs": {"aims": {"F": 0.5}}})


def test_evaluated_logs_are_compared_against_the_specs_aims(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parent.parent
    code, _, err = run_cli("evaluate", str(root / "docs" / "examples" / "rig_standard_0.5Hz.csv"), "--config",
                           str(root / "configs" / "table3.yaml"), "--system", "standard", "--columns",
                           "t=time_ms,r=ref_counts,y=enc_counts,u=volts", "--time-unit", "ms", "--units", "counts",
                           "--resolution", "2e-5", "--out", str(tmp_path / "o"))
    assert code == 0, err
    comp = pd.read_csv(tmp_path / "o" / "comparison.csv")
    assert list(comp["aim"]) == [3.0] and comp["within"].tolist() == [abs(comp["difference"][0]) <= 3.0]
    assert "## Against the aims" in (tmp_path / "o" / "comparison.md").read_text()
