"""nestedctl evaluate: logged runs scored against the spec's reference model (Sec. IV, Table III)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from nestedctl.analyses.timeseries import run_name, series_frame
from nestedctl.batch import RunResult, simulate
from nestedctl.evaluate import evaluate_log, recover_frequency, setting_from_spec
from nestedctl.logs import Columns, LogError, read_log
from nestedctl.outputs import write_csv
from nestedctl.references import Sine, Step, Trapezoid, exact_output
from nestedctl.spec import build_runs, load_spec
from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parent.parent
TABLE2 = ROOT / "configs" / "table2.yaml"
#: simulate's F and P given back from a log of every step, and at the default decimation (10).
EVERY_STEP_TOL = 1e-6
DECIMATED_F_TOL = 0.01
FREQS = (0.5, 2.0)


def _simulated(record_every: int) -> list[RunResult]:
    spec = load_spec(TABLE2)
    return simulate([r for r in build_runs(spec) if r.freq in FREQS], record_every=record_every)


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[Path, list[RunResult]]]:
    """Table II runs (all four systems at 0.5 and 2 Hz) written as simulate writes them."""
    out = {}
    for every in (1, 10):
        folder = tmp_path_factory.mktemp(f"every{every}")
        results = _simulated(every)
        for res in results:  # the CSVs of simulate (outputs.write_series), without its plots
            assert res.series is not None
            write_csv(series_frame(res.series), folder / f"{run_name(res.run)}.csv")
        out[every] = (folder, results)
    return out


def _setting(**kw: object) -> object:
    return dataclasses.replace(setting_from_spec(load_spec(TABLE2), None, None, None, "auto"), **kw)


def _log_of(folder: Path, res: RunResult) -> Path:
    return folder / f"{res.run.system}_f{res.run.freq:g}Hz.csv"


@pytest.mark.parametrize("every, tol", [(1, EVERY_STEP_TOL), (10, DECIMATED_F_TOL)], ids=["every step", "every 10"])
def test_simulate_logs_give_back_its_F_and_P(logs: dict[int, tuple[Path, list[RunResult]]], every: int,
                                             tol: float) -> None:
    folder, results = logs[every]
    setting = _setting()
    for res in results:
        ev = evaluate_log(read_log(_log_of(folder, res)), setting, "x")  # type: ignore[arg-type]
        assert ev.system == res.run.system and ev.freq == res.run.freq and ev.hold == "the spec's signal"
        assert abs(ev.F - res.F) <= tol, (res.run.describe(), ev.F, res.F)
        if every == 1:
            assert abs(ev.P_mm - res.P_mm) <= EVERY_STEP_TOL and abs(ev.F_prev - res.F_prev) <= EVERY_STEP_TOL
        else:  # the peak between samples is missed by at most a few micrometres
            assert res.P_mm - 0.01 <= ev.P_mm <= res.P_mm + 1e-9


def test_first_order_hold_of_the_logged_r(logs: dict[int, tuple[Path, list[RunResult]]]) -> None:
    """With --hold foh, yr is driven by r linear between the samples: at every step (1 ms) the
    sine's interpolation error is a fraction of a micrometre; F agrees to 1e-3 points."""
    folder, results = logs[1]
    setting = _setting(hold="foh")
    for res in results:
        ev = evaluate_log(read_log(_log_of(folder, res)), setting, "x")  # type: ignore[arg-type]
        assert ev.hold == "r (first-order hold)" and abs(ev.F - res.F) <= 1e-3


def test_irregular_log_resampled_from_a_fine_one(logs: dict[int, tuple[Path, list[RunResult]]],
                                                 tmp_path: Path) -> None:
    folder, results = logs[1]
    res = next(r for r in results if r.run.system == "nested-reduced" and r.run.freq == 0.5)
    fine = pd.read_csv(_log_of(folder, res))
    rng = np.random.default_rng(3)
    keep = np.sort(np.concatenate([[0, len(fine) - 1], rng.choice(np.arange(1, len(fine) - 1), 2500,
                                                                   replace=False)]))
    sparse = fine.iloc[keep]
    assert np.ptp(np.diff(sparse["t_s"])) > 0.005  # irregular indeed
    path = tmp_path / "nested-reduced_irregular.csv"
    sparse.to_csv(path, index=False, float_format="%.12g")
    for hold, tol in (("auto", 0.002), ("foh", 0.005)):
        ev = evaluate_log(read_log(path), _setting(hold=hold), "x")  # type: ignore[arg-type]
        assert abs(ev.F - res.F) <= tol, (hold, ev.F, res.F)


def test_log_in_encoder_counts(logs: dict[int, tuple[Path, list[RunResult]]], tmp_path: Path) -> None:
    folder, results = logs[10]
    res = next(r for r in results if r.run.system == "standard" and r.run.freq == 0.5)
    df = pd.read_csv(_log_of(folder, res))
    q = 2e-5  # m per count
    exact, rounded = df.copy(), df.copy()
    exact["r_m"], exact["y_m"] = df["r_m"] / q, df["y_m"] / q
    rounded["r_m"], rounded["y_m"] = np.round(df["r_m"] / q), np.round(df["y_m"] / q)
    exact.to_csv(tmp_path / "standard_exact.csv", index=False, float_format="%.15g")
    rounded.to_csv(tmp_path / "rounded.csv", index=False)
    metres = evaluate_log(read_log(_log_of(folder, res)), _setting(), "m")  # type: ignore[arg-type]
    counts = evaluate_log(read_log(tmp_path / "standard_exact.csv", units="counts", resolution=q), _setting(), "c")  # type: ignore[arg-type]
    assert abs(counts.F - metres.F) <= 1e-8
    code, _, err = run_cli("evaluate", str(tmp_path / "rounded.csv"), "--config", str(TABLE2), "--system",
                             "standard", "--units", "counts", "--resolution", str(q), "--out", str(tmp_path / "o"))
    assert code == 0, err
    got = pd.read_csv(tmp_path / "o" / "scores.csv")
    # r within half a count of the spec's sine: still the spec's signal; y quantized: F within 0.01
    assert got["yr_from"][0] == "the spec's signal" and abs(got["F"][0] - res.F) <= 0.01


def test_renamed_columns(logs: dict[int, tuple[Path, list[RunResult]]], tmp_path: Path) -> None:
    folder, results = logs[10]
    res = next(r for r in results if r.run.system == "nested-observer" and r.run.freq == 2.0)
    df = pd.read_csv(_log_of(folder, res)).rename(columns={"t_s": "time", "r_m": "ref", "y_m": "pos",
                                                          "u_V": "volt"})
    df[["volt", "pos", "time", "ref"]].to_csv(tmp_path / "rig.csv", index=False, float_format="%.10g")
    code, out, err = run_cli("evaluate", str(tmp_path / "rig.csv"), "--config", str(TABLE2), "--system",
                             "nested-observer", "--columns", "t=time,r=ref,y=pos,u=volt", "--out", str(tmp_path / "o"))
    assert code == 0, err
    line = next(x for x in out.splitlines() if "rig.csv" in x)
    assert "nested-observer, f = 2 Hz (recovered from r)" in line and "peak plant input" in line
    F = float(line.split("F = ")[1].split(" %")[0])
    assert abs(F - res.F) <= DECIMATED_F_TOL


def test_cli_writes_scores_plots_table_and_comparison(logs: dict[int, tuple[Path, list[RunResult]]],
                                                      tmp_path: Path) -> None:
    folder, results = logs[10]
    results = [r for r in results if r.run.system in ("standard", "nested-reduced")]  # 4 logs (plots take time)
    paths = sorted(str(_log_of(folder, r)) for r in results)
    out = tmp_path / "ev"
    code, stdout, err = run_cli("evaluate", *paths, "--config", str(TABLE2), "--out", str(out), "--compare",
                                "table3")
    assert code == 0, err
    lines = [x for x in stdout.splitlines() if "F = " in x]
    assert len(lines) == len(results) and all(" %, P = " in x and " mm" in x for x in lines)
    for p in paths:
        stem = Path(p).stem
        assert (out / f"{stem}.png").stat().st_size > 10_000
        series = pd.read_csv(out / f"{stem}.csv")
        assert list(series.columns) == ["t_s", "r_m", "y_m", "yr_m", "e_m", "u_V"]
    table = pd.read_csv(out / "table.csv")
    assert table["freq_hz"].tolist() == list(FREQS)
    by = {(r.run.system, r.run.freq): r for r in results}
    assert abs(table["F_standard"][0] - by[("standard", 0.5)].F) <= DECIMATED_F_TOL
    comp = pd.read_csv(out / "comparison.csv")
    assert set(comp["system"]) == {"standard", "nested-reduced"} and len(comp) == 2 * 1 + 2 * 2
    paper = comp[(comp["system"] == "standard") & (comp["freq_hz"] == 0.5)]["paper"]
    assert paper.tolist() == [96.67]  # Table III's standard system at 0.5 Hz (the paper's Fig. 10)
    assert "table3" in (out / "comparison.md").read_text()
    assert "F_nested_reduced" in (out / "table.md").read_text()
    # a second run replaces evaluate's own folder; another command's folder is refused
    assert run_cli("evaluate", paths[0], "--config", str(TABLE2), "--out", str(out))[0] == 0
    assert len(pd.read_csv(out / "table.csv")) == 1 and len(pd.read_csv(out / "scores.csv")) == 1
    code, _, err = run_cli("evaluate", paths[0], "--config", str(TABLE2), "--out", str(folder))
    assert code == 1 and "was not written by nestedctl" in err


def test_frequency_recovery() -> None:
    rng = np.random.default_rng(5)
    t = np.sort(rng.uniform(0, 6, 3000))
    got = recover_frequency(t, 0.05 * np.sin(2 * math.pi * 0.73 * t))
    assert got is not None and abs(got - 0.73) <= 1e-8
    assert recover_frequency(t, np.where(t > 1, 0.05, 0.0)) is None  # a step is no sine
    assert recover_frequency(t[t < 1], 0.05 * np.sin(2 * math.pi * 0.5 * t[t < 1])) is None  # half a period


def test_step_and_trapezoid_logs_are_scored_over_a_window(tmp_path: Path) -> None:
    """A linear plant follows its reference model: a log whose y is the reference model's
    response (computed independently, on a finer grid) scores F = 100 over the window."""
    for ref, signal in (("{signal: step, amplitude: 0.02, start: 0.5}", Step(0.02, 0.5)),
                        ("{signal: trapezoid, distance: 0.1, speed: 0.2, acceleration: 1.0, window: [0.5, 4]}",
                         Trapezoid(0.1, 0.2, 1.0))):
        spec = tmp_path / "s.yaml"
        spec.write_text(f"reference: {ref}\nsystems: [nested-reduced]\n")
        exp = load_spec(spec)
        setting = setting_from_spec(exp, None, None, None, "auto")
        t = np.linspace(0, 5, 501)
        fine = np.linspace(0, 5, 5001)
        Ar, br, cr = setting.nested.outer.Ar, setting.nested.outer.br, setting.nested.outer.cr
        y = exact_output(Ar, br, cr, signal, fine)[::10] * (1 + 1e-3)
        pd.DataFrame({"t": t, "r": signal(t), "y": y}).to_csv(tmp_path / "log.csv", index=False)
        ev = evaluate_log(read_log(tmp_path / "log.csv"), setting, "x")
        assert ev.freq is None and ev.hold == "the spec's signal"
        assert ev.window == ((0.5, 5.0) if isinstance(signal, Step) else (0.5, 4.0))
        assert abs(ev.F - 100 * (1 - 1e-6)) <= 1e-7  # e = -1e-3 yr


# ----------------------------------------------------------------------------- bad input

def _write(tmp_path: Path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def _sine_log(n: int = 400, dt: float = 0.02, f: float = 0.5) -> pd.DataFrame:
    """A standard system's run that follows its reference model (y = yr: evaluate refuses a y that
    is farther from yr than yr is from 0, which y = r is at 0.5 Hz: F = -128 %)."""
    t = np.arange(n) * dt
    r = 0.05 * np.sin(2 * math.pi * f * t)
    d = setting_from_spec(load_spec(TABLE2), None, None, None, "auto").standard
    return pd.DataFrame({"t_s": t, "r_m": r, "y_m": exact_output(d.Ar, d.br, d.cr, Sine(0.05, f), t)})


BAD_LOGS: dict[str, tuple[object, ...]] = {
    "time not increasing": (lambda df: df.assign(t_s=df["t_s"].where(df.index != 10, 0.1)),
                            "line 12, column t_s: time 0.1 s does not increase (after 0.18 s)"),
    "missing column": (lambda df: df.drop(columns=["y_m"]), "no y column (y_m or y"),
    "non-numeric column": (lambda df: df.assign(y_m=df["y_m"].astype(object).where(df.index != 5, "abc")),
                           "line 7, column y_m: 'abc' is not a number"),
    "NaN": (lambda df: df.assign(r_m=df["r_m"].astype(object).where(df.index != 3, "NaN")),
            "line 5, column r_m: 'NaN' is NaN"),
    "infinite": (lambda df: df.assign(y_m=df["y_m"].astype(object).where(df.index != 3, "inf")),
                 "line 5, column y_m: 'inf' is not finite"),
    "empty cell": (lambda df: df.assign(r_m=df["r_m"].astype(object).where(df.index != 3, "")),
                   "line 5, column r_m: '' is empty"),
    "shorter than one period": (lambda df: df.iloc[:50], "spans 0.98 s, shorter than one period (2 s at 0.5 Hz)",
                                "--freq", "0.5"),
    "frequency not recoverable": (lambda df: df.assign(r_m=np.where(df["t_s"] > 1, 0.05, 0.0)),
                                  "cannot recover the reference frequency from column r_m"),
    "one row": (lambda df: df.iloc[:1], "has 1 row(s); a log needs two or more samples"),
}


@pytest.mark.parametrize("case", list(BAD_LOGS), ids=str)
def test_bad_logs_get_one_line(tmp_path: Path, case: str) -> None:
    change, message, *opts = BAD_LOGS[case]
    path = tmp_path / "standard_log.csv"
    change(_sine_log()).to_csv(path, index=False)  # type: ignore[operator]
    out = tmp_path / "o"
    code, _, err = run_cli("evaluate", str(path), "--config", str(TABLE2), "--out", str(out), *opts)  # type: ignore[arg-type]
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and lines[0].startswith("error: ") and str(message) in lines[0], err
    assert not out.exists()


def test_unreadable_logs(tmp_path: Path) -> None:
    binary = tmp_path / "standard_bin.csv"
    binary.write_bytes(b"t_s,r_m\n\xff\xfe\x00\x01\n")
    cases = {str(tmp_path / "nope.csv"): "nope.csv: no such file", str(tmp_path): "is a folder, not a log file",
             str(binary): "is not a UTF-8 CSV file (byte 0xff", _write(tmp_path, "standard_e.csv", ""):
             "is not a readable CSV file"}
    for path, message in cases.items():
        code, _, err = run_cli("evaluate", path, "--config", str(TABLE2), "--out", str(tmp_path / "o"))
        assert code == 1 and len(err.strip().splitlines()) == 1 and message in err, (path, err)


def test_bad_options_get_one_line(tmp_path: Path) -> None:
    log = tmp_path / "standard_a.csv"
    _sine_log().to_csv(log, index=False)
    cases = {
        ("--columns", "t=time,q=x"): "--columns: 'q=x' must be KEY=COLUMN with KEY one of t, r, y, u",
        ("--columns", "t=time"): "no column 'time' (--columns t=time)",
        ("--window", "5"): "--window: '5' must be two times t0,t1 in s",
        ("--window", "3,1"): "--window: '3,1' must be 0 <= t0 < t1",
        ("--window", "2,20"): "--window: 2..20 s is not inside the log",
        ("--units", "counts"): "--resolution: required with --units counts",
        ("--resolution", "1e-5"): "--resolution: only with --units counts",
        ("--units", "counts", "--resolution", "-1"): "--resolution: -1 must be > 0 m per count",
        ("--freq", "-2"): "--freq: -2 must be a frequency > 0 Hz",
        ("--compare", "nope.csv"): "--compare: 'nope.csv' is neither table2, table3 nor an existing CSV file",
    }
    for opts, message in cases.items():
        code, _, err = run_cli("evaluate", str(log), "--config", str(TABLE2), "--out", str(tmp_path / "o"), *opts)
        lines = err.strip().splitlines()
        assert code == 1 and len(lines) == 1 and message in lines[0], (opts, err)
    two = tmp_path / "two.yaml"
    two.write_text("systems: [standard, nested-reduced]\n")
    code, _, err = run_cli("evaluate", str(tmp_path / "standard_a.csv"), "--config", str(two), "--out",
                           str(tmp_path / "o"))
    assert code == 0, err
    (tmp_path / "rig.csv").write_bytes(log.read_bytes())
    code, _, err = run_cli("evaluate", str(tmp_path / "rig.csv"), "--config", str(two), "--out", str(tmp_path / "o"))
    assert code == 1 and "--system: give the system of" in err
    step = tmp_path / "step.yaml"
    step.write_text("reference: {signal: step}\nsystems: [standard]\n")
    code, _, err = run_cli("evaluate", str(log), "--config", str(step), "--freq", "1", "--out", str(tmp_path / "o"))
    assert code == 1 and "--freq: the spec's reference is a step, which has no frequency" in err


def test_columns_parse() -> None:
    assert Columns.parse("t=time, y=pos") == Columns(t="time", y="pos")
    with pytest.raises(LogError, match="given twice"):
        Columns.parse("t=a,t=b")
