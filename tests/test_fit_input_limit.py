"""nestedctl fit --input-limit: the peak plant input of a run kept within a limit, a one-sided residual
after the table's cells (0 within the limit)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import yaml

from nestedctl.batch import simulate
from nestedctl.spec import build_runs, parse_spec
from tests.conftest import run_cli
from tests.test_fit import GENERAL, RECOVERED, _target_of

#: A zero residual added to the least squares moves its solution by rounding only (relative).
ROUNDING = 1e-12


def _fit(tmp_path: Path, out: str, *extra: str) -> dict:
    code, stdout, err = run_cli("fit", str(tmp_path / "start.yaml"), "--params", "plant.friction.Fs,plant.alpha",
                                "--compare", str(tmp_path / "target.csv"), "--out", str(tmp_path / out), *extra)
    assert code == 0, err
    fit = json.loads((tmp_path / out / "fit.json").read_text())
    fit["stdout"] = stdout
    return fit


def test_a_limit_never_reached_changes_nothing(tmp_path: Path) -> None:
    _target_of(tmp_path, GENERAL % (1.5, 0.5))
    (tmp_path / "start.yaml").write_text(GENERAL % (1.0, 0.3))
    free = _fit(tmp_path, "free")
    limited = _fit(tmp_path, "limited", "--input-limit", "standard@0.5=100")
    for key, value in free["fitted"].items():
        assert limited["fitted"][key] == pytest.approx(value, rel=ROUNDING)
    assert limited["cost"] == pytest.approx(free["cost"], rel=ROUNDING, abs=1e-15)
    assert limited["fitted"]["plant.friction.Fs"] == pytest.approx(0.5, rel=RECOVERED)
    assert limited["input_limits"] == [{"system": "standard", "freq_hz": 0.5, "volts": 100.0}]
    assert limited["cells"] == free["cells"] == 6 and free["input_limits"] == []
    assert "cost " in limited["stdout"] and "(soft-L1, over 6 cells and 1 input limit;" in limited["stdout"]
    rows = pd.read_csv(tmp_path / "limited" / "residuals.csv")
    row = rows[rows["quantity"] == "u_peak_V"].iloc[0]
    assert row["system"] == "standard" and row["target"] == 100.0 and 0 < row["ours"] < 100.0
    assert row["weight_scale"] == pytest.approx(10.0)  # a tenth of the limit


def test_a_limit_that_binds_holds_the_input_down(tmp_path: Path) -> None:
    # the table is our own simulation with Fs = 0.5; its peak input at 0.5 Hz is u_true; a limit of
    # 0.95 u_true, with the cells weighted loosely (scales of 5 points, 5 mm), makes the fit trade
    # cells for input: less friction (Fs < 0.5), the input near the limit
    truth = GENERAL % (1.3, 0.5)
    _target_of(tmp_path, truth)
    runs = build_runs(parse_spec(yaml.safe_load(truth)))
    u_true = next(r.u_peak for r in simulate(runs) if r.run.system == "standard" and r.run.freq == 0.5)
    (tmp_path / "start.yaml").write_text(GENERAL % (1.3, 0.5))
    code, _, err = run_cli("fit", str(tmp_path / "start.yaml"), "--params", "plant.friction.Fs", "--compare",
                           str(tmp_path / "target.csv"), "--out", str(tmp_path / "o"), "-q", "--f-scale", "5",
                           "--f-max", "5", "--p-scale", "5", "--input-limit", f"standard@0.5={0.95 * u_true!r}")
    assert code == 0, err
    fit = json.loads((tmp_path / "o" / "fit.json").read_text())
    rows = pd.read_csv(tmp_path / "o" / "residuals.csv")
    u_fit = float(rows.loc[rows["quantity"] == "u_peak_V", "ours"].iloc[0])
    assert fit["fitted"]["plant.friction.Fs"] < 0.5 * (1 - 10 * RECOVERED)
    assert u_fit < u_true * (1 - 0.01)
    assert fit["start_cost"] > 0 and fit["cost"] < fit["start_cost"]  # the start (the truth) broke the limit


@pytest.mark.parametrize(("limit", "message"), [
    ("abc", "error: --input-limit: 'abc' must be SYSTEM@FREQ=VOLTS, e.g. standard@0.5=0.5"),
    ("standard@0.5", "error: --input-limit: 'standard@0.5' must be SYSTEM@FREQ=VOLTS"),
    ("standard@fast=1", "error: --input-limit: 'standard@fast=1' must be SYSTEM@FREQ=VOLTS"),
    ("standard@0.5=-1", "error: --input-limit: 'standard@0.5=-1': the limit -1 V must be > 0"),
    ("foo@0.5=1", "error: --input-limit: 'foo' is not one of the spec's systems (standard, nested-measured)"),
    ("standard@0.7=1", "error: --input-limit: standard@0.7: 0.7 Hz is not one of the spec's frequencies "
                       "(0.5, 1 Hz)"),
])
def test_bad_input_limits_say_what_is_wrong(limit: str, message: str, tmp_path: Path) -> None:
    (tmp_path / "start.yaml").write_text(GENERAL % (1.3, 0.5))
    code, out, err = run_cli("fit", str(tmp_path / "start.yaml"), "--params", "plant.friction.Fs", "--compare",
                             "table2", "--out", str(tmp_path / "o"), "--input-limit", limit)
    assert code == 1 and out == "" and err.startswith(message) and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
