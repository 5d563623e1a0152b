"""Issue 21: evaluate reads rig logs in their own units and checks every log against its spec.

The logs here are runs that follow their reference model (y = yr, or nearly), written in the
units a rig's logger uses (ms, mm, um, encoder counts); the audit rows (hostile-c8bd7fb.md) that
each test answers are named in it.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from nestedctl.errors import NestedCtlError
from nestedctl.evaluate import RESERVED_STEMS, Setting, evaluate_log, setting_from_spec
from nestedctl.logs import Columns, LogError, read_log, unique_names
from nestedctl.references import Samples, Sine, Step, exact_output
from nestedctl.spec import load_spec
from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parent.parent
TABLE2 = ROOT / "configs" / "table2.yaml"
TABLE3 = ROOT / "configs" / "table3.yaml"
STEP = ROOT / "configs" / "step.yaml"
RIG_LOG = ROOT / "docs" / "examples" / "rig_standard_0.5Hz.csv"
RIG_COLUMNS = "t=time_ms,r=ref_counts,y=enc_counts,u=volts"
#: F of one log read in two units: the conversions (t * 1e-3, counts * 2e-5) round at 1e-16.
UNIT_F_TOL = 1e-9
#: F of the shipped rig log (encoder counts of the simulated rig's standard system at 0.5 Hz, as
#: printed in docs/commands.md) and of a run that follows its reference model exactly.
RIG_F, RIG_F_TOL = 97.0188, 5e-4


def _setting(spec: Path = TABLE2, **kw: Any) -> Setting:
    return dataclasses.replace(setting_from_spec(load_spec(spec), None, None, None, "auto"), **kw)


def _run(f: float = 0.5, n: int = 801, dt: float = 0.01, amplitude: float = 0.05) -> pd.DataFrame:
    """A standard system's run (s, m, V) that follows its reference model to 0.1 %."""
    d = _setting().standard
    t = np.arange(n) * dt
    sine = Sine(amplitude, f)
    return pd.DataFrame({"t_s": t, "r_m": sine(t), "y_m": exact_output(d.Ar, d.br, d.cr, sine, t) * (1 + 1e-3),
                         "u_V": 0.8 * np.cos(2 * math.pi * f * t)})


def _refused(tmp_path: Path, log: Path, *opts: str, config: Path = TABLE2) -> str:
    """The one line evaluate refuses ``log`` with (and that it wrote nothing)."""
    out = tmp_path / "refused"
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        code, _, err = run_cli("evaluate", str(log), "--config", str(config), "--system", "standard", "--out",
                               str(out), *opts)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert not out.exists() and not [w for w in seen if issubclass(w.category, RuntimeWarning)]
    return lines[0]


def _write(df: pd.DataFrame, path: Path) -> Path:
    df.to_csv(path, index=False, float_format="%.12g")
    return path


# ------------------------------------------------------------------------ units (item 1)

def test_the_rig_log_in_ms_and_counts_scores_as_the_readme_says(tmp_path: Path) -> None:
    code, _, err = run_cli("evaluate", str(RIG_LOG), "--config", str(TABLE3), "--system", "standard",
                             "--columns", RIG_COLUMNS, "--time-unit", "ms", "--units", "counts", "--resolution",
                             "2e-5", "--out", str(tmp_path / "o"))
    assert code == 0, err
    got = pd.read_csv(tmp_path / "o" / "scores.csv")
    assert abs(got["F"][0] - RIG_F) <= RIG_F_TOL and got["freq_hz"][0] == 0.5
    assert got["yr_from"][0] == "the spec's signal"  # r within half a count of the spec's sine
    series = pd.read_csv(tmp_path / "o" / "rig_standard_0.5Hz.csv")
    assert abs(series["t_s"].iloc[-1] - 8.0) <= 1e-12 and abs(series["r_m"].abs().max() - 0.05) <= 2e-5


@pytest.mark.parametrize("time_unit, units", [("ms", "mm"), ("us", "um"), ("ms", "counts"), ("s", "mm")])
def test_a_log_in_other_units_scores_as_in_s_and_m(tmp_path: Path, time_unit: str, units: str) -> None:
    df = _run()
    k_t = {"s": 1.0, "ms": 1e3, "us": 1e6}[time_unit]
    k_p = {"mm": 1e3, "um": 1e6, "counts": 1 / 2e-5}[units]
    rig = pd.DataFrame({"time": df["t_s"] * k_t, "ref": df["r_m"] * k_p, "pos": df["y_m"] * k_p})
    _write(df, tmp_path / "si.csv")
    rig.to_csv(tmp_path / "rig.csv", index=False, float_format="%.17g")
    setting = _setting(system="standard")
    si = evaluate_log(read_log(tmp_path / "si.csv"), setting, "si")
    log = read_log(tmp_path / "rig.csv", Columns(t="time", r="ref", y="pos"), units,
                   2e-5 if units == "counts" else None, time_unit)
    other = evaluate_log(log, setting, "rig")
    assert abs(other.F - si.F) <= UNIT_F_TOL and abs(other.P_mm - si.P_mm) <= 1e-6 and other.freq == 0.5
    assert si.F > 99.9


WRONG_UNITS = {  # log's (time, position) unit, options given -> the refusal's telling part
    "ms read as s (the issue: F = -36.98 % at 0.0005 Hz)": (
        ("ms", "m"), (), "time looks like ms: the reference's period is 2000 in the log's time unit (read as s) "
                         "against 0.5-5 s in the spec; give --time-unit ms"),
    "ms read as s, --freq 0.5 (the issue: F = -2,155,818 %)": (
        ("ms", "m"), ("--freq", "0.5"), "time looks like ms: the reference's period is 2000 in the log's time unit "
                                        "(read as s) against the 0.5 Hz of --freq (2 s); give --time-unit ms"),
    "us read as ms": (("us", "m"), ("--time-unit", "ms"), "time looks like us: the reference's period is 2e+06 in "
                                                          "the log's time unit (read as ms)"),
    "s read as ms": (("s", "m"), ("--time-unit", "ms", "--freq", "0.5"), "time looks like s: the log spans 8 in its "
                                                                        "time unit (read as ms), shorter than one "
                                                                        "period (2 s at 0.5 Hz); give --time-unit s"),
    "mm read as m (the issue: P = 1662 mm)": (("s", "mm"), (), "positions look like mm: the reference peaks at 50 "
                                                               "in the log's position unit (read as m) against the "
                                                               "spec's amplitude 0.05 m; give --units mm"),
    "um read as mm": (("s", "um"), ("--units", "mm"), "positions look like um: the reference peaks at 5e+04"),
    "counts read as m": (("s", "counts"), (), "positions look like encoder counts: the reference peaks at 2500 in "
                                              "the log's position unit (read as m) against the spec's amplitude "
                                              "0.05 m (whole numbers); give --units counts --resolution 2e-05"),
    "counts of the wrong resolution": (("s", "counts"), ("--units", "counts", "--resolution", "1e-5"),
                                       "with --resolution 1e-05 m per count; is the encoder's resolution 2e-05 "
                                       "(give --resolution 2e-05)?"),
}


@pytest.mark.parametrize("case", list(WRONG_UNITS), ids=str)
def test_a_log_in_the_wrong_units_is_refused_naming_the_unit_that_fits(tmp_path: Path, case: str) -> None:
    (time_unit, units), opts, message = WRONG_UNITS[case]
    df = _run()
    k_p = {"m": 1.0, "mm": 1e3, "um": 1e6, "counts": 1 / 2e-5}[units]

    def pos(x: pd.Series) -> Any:
        return np.round(x * k_p) if units == "counts" else x * k_p

    rig = pd.DataFrame({"t_s": df["t_s"] * {"s": 1.0, "ms": 1e3, "us": 1e6}[time_unit], "r_m": pos(df["r_m"]),
                        "y_m": pos(df["y_m"])})
    assert message in _refused(tmp_path, _write(rig, tmp_path / "standard_rig.csv"), *opts)


def test_the_controllers_sample_period_tells_the_time_unit(tmp_path: Path) -> None:
    """configs/table3.yaml's controller samples every 1 ms: a log in ms read as s is 10000 times
    as sparse (refused, naming the unit); one decimated 100 times is a log of it."""
    df = _run()
    ms = _write(df.assign(t_s=df["t_s"] * 1e3), tmp_path / "ms.csv")
    line = _refused(tmp_path, ms, config=TABLE3)
    assert ("time looks like ms: the samples are 10 apart in the log's time unit (read as s) against the "
            "controller's sample period 0.001 s (controller.sample_period); give --time-unit ms") in line
    decimated = _write(_run(f=0.2, n=101, dt=0.1), tmp_path / "standard_dec.csv")
    code, _, err = run_cli("evaluate", str(decimated), "--config", str(TABLE3), "--out", str(tmp_path / "o"))
    assert code == 0, err


def test_read_log_refuses_a_unit_it_does_not_know(tmp_path: Path) -> None:
    """Audit L24d: read_log(path, units='feet') was read as metres."""
    path = _write(_run(), tmp_path / "log.csv")
    with pytest.raises(LogError, match=r"units: 'feet' is not a position unit; give one of m, mm, um, counts"):
        read_log(path, units="feet")
    with pytest.raises(ValueError, match=r"time_unit: 'min' is not a time unit; give one of s, ms, us"):
        read_log(path, time_unit="min")
    with pytest.raises(NestedCtlError, match=r"resolution: only with units counts"):
        read_log(path, units="mm", resolution=1e-5)
    with pytest.raises(LogError, match=r"resolution: required with units counts"):
        read_log(path, units="counts")
    log = read_log(path, units="mm", time_unit="ms")
    assert (log.units, log.time_unit) == ("mm", "ms") and abs(log.r.max() - 0.05e-3) <= 1e-9
    assert abs(log.t[-1] - 8e-3) <= 1e-15


def test_the_units_options_refuse_the_rest(tmp_path: Path) -> None:
    path = _write(_run(), tmp_path / "standard_a.csv")
    code, _, err = run_cli("evaluate", str(path), "--config", str(TABLE2), "--units", "feet")
    assert code != 0 and "'feet' is not one of 'm', 'mm', 'um', 'counts'" in err
    code, _, err = run_cli("evaluate", str(path), "--config", str(TABLE2), "--time-unit", "min")
    assert code != 0 and "'min' is not one of 's', 'ms', 'us'" in err
    assert "--resolution: only with --units counts" in _refused(tmp_path, path, "--units", "mm", "--resolution", "1")


# ------------------------------------------------------------- checks against the spec (item 2)

def test_a_jittery_offset_rig_log_that_starts_idle_is_scored(tmp_path: Path) -> None:
    """What a rig writes: a clock that does not start at 0 (ms since boot), jitter, a dropped
    sample, r held at 0 for a second before the sine starts, positions in counts. yr follows
    the logged r (first-order hold); the run follows yr to 0.1 %."""
    rng = np.random.default_rng(21)
    t = np.arange(0, 9.0, 0.002) + rng.uniform(-2e-4, 2e-4, 4500)
    t = np.delete(t, [1000, 2500])
    r = np.where(t < 1.0, 0.0, 0.05 * np.sin(2 * math.pi * 0.5 * (t - 1.0)))
    d = _setting().standard
    q = 2e-5
    counts = np.round(r / q)
    y = exact_output(d.Ar, d.br, d.cr, Samples(t - t[0], counts * q), t - t[0]) * (1 + 1e-3)
    rig = pd.DataFrame({"ms": np.round((t + 1234.5) * 1e3, 3), "ref": counts.astype(int), "pos": np.round(y / q)})
    rig.to_csv(tmp_path / "rig.csv", index=False)
    out = tmp_path / "o"
    code, _, err = run_cli("evaluate", str(tmp_path / "rig.csv"), "--config", str(TABLE2), "--system",
                                "standard", "--columns", "t=ms,r=ref,y=pos", "--time-unit", "ms", "--units",
                                "counts", "--resolution", str(q), "--freq", "0.5", "--out", str(out))
    assert code == 0, err
    got = pd.read_csv(out / "scores.csv")
    assert got["yr_from"][0] == "r (first-order hold)" and got["F"][0] >= 99.9 and got["P_mm"][0] <= 0.1


def test_a_frequency_that_is_not_the_spec_s(tmp_path: Path) -> None:
    path = _write(_run(f=0.3, n=1001), tmp_path / "standard_f.csv")
    line = _refused(tmp_path, path)
    assert "the logged r (r_m) is a 0.3 Hz sine (period 3.333 s), not the spec's 0.2-2 Hz" in line
    assert "give --freq 0.3 to score it at its own frequency" in line
    assert "--freq: 0.5 Hz is not the frequency of" in _refused(tmp_path, path, "--freq", "0.5")
    code, _, err = run_cli("evaluate", str(path), "--config", str(TABLE2), "--freq", "0.3", "--out",
                           str(tmp_path / "o"))
    assert code == 0, err


def test_an_amplitude_that_is_not_the_spec_s(tmp_path: Path) -> None:
    path = _write(_run(amplitude=0.03), tmp_path / "standard_a.csv")
    assert ("the reference peaks at 0.03 in the log's position unit (read as m) against the spec's amplitude "
            "0.05 m; check --units and --columns r= (column r_m), or give the --config the rig ran") in \
        _refused(tmp_path, path)


def test_negative_F_and_P_beyond_the_amplitude_are_refused(tmp_path: Path) -> None:
    df = _run()
    flipped = _write(df.assign(y_m=-df["y_m"]), tmp_path / "flipped.csv")  # the encoder counts backwards
    line = _refused(tmp_path, flipped)
    assert "F = -300.4 % over the window 6..8 s is negative" in line and "check --columns y=, y's sign" in line
    spike = df["y_m"].where(df.index != 700, df["y_m"][700] + 0.06)  # one sample 60 mm off, in the window
    line = _refused(tmp_path, _write(df.assign(y_m=spike), tmp_path / "spike.csv"))
    assert "P = 60.04" in line and "mm over the window 6..8 s is larger than the reference's amplitude (50 mm)" in line
    assert "not zeroed" not in line
    offset = _write(df.assign(y_m=df["y_m"] + 0.03), tmp_path / "offset.csv")  # the encoder's zero 30 mm off
    assert "F = -14.23 % over the window 6..8 s is negative" in (line := _refused(tmp_path, offset))
    assert "(y starts 0.03 away from r: an encoder not zeroed?)" in line


def test_y_in_another_unit_than_r_is_refused(tmp_path: Path) -> None:
    """r in m, y in mm (two loggers): y reaches 1000 amplitudes, no position of this run."""
    df = _run()
    path = _write(df.assign(y_m=df["y_m"] * 1e3), tmp_path / "mixed.csv")
    line = _refused(tmp_path, path)
    assert f"line {int(np.argmax(np.abs(df['y_m']))) + 2}, column y_m: y reaches" in line
    assert "times the reference's peak 0.05 m: not the position of this run; check --columns y= and --units" in line


def test_a_step_log_in_ms_and_a_window_before_the_step(tmp_path: Path) -> None:
    """Audit E55: a window before the step (yr = 0 there) gave F = nan %, exit 0."""
    setting = setting_from_spec(load_spec(STEP), "standard", None, None, "auto")
    t = np.linspace(0, 5, 501)
    step = Step(0.05, 0.5)
    y = exact_output(setting.standard.Ar, setting.standard.br, setting.standard.cr, step, t)
    path = _write(pd.DataFrame({"t": t, "r": step(t), "y": y}), tmp_path / "standard_step.csv")
    line = _refused(tmp_path, path, "--window", "0,0.4", config=STEP)
    assert ("F is undefined over --window 0..0.4 s: the reference model's output is 0 there (the reference starts "
            "at 0.5 s); give a --window where the reference moves") in line
    in_ms = _write(pd.DataFrame({"t": t * 1e3, "r": step(t), "y": y}), tmp_path / "standard_ms.csv")
    assert ("time looks like ms: the samples are 10 apart in the log's time unit (read as s) against the design's "
            "settling time 1 s (design.ts); give --time-unit ms") in _refused(tmp_path, in_ms, config=STEP)
    code, _, err = run_cli("evaluate", str(in_ms), "--config", str(STEP), "--time-unit", "ms", "--out",
                           str(tmp_path / "o"))
    assert code == 0, err


# --------------------------------------------------------------------- audit rows (item 3)

def _with_cell(df: pd.DataFrame, column: str, row: int, text: str) -> pd.DataFrame:
    out = df.astype({column: object})
    out.loc[row, column] = text
    return out


GLITCHES = {  # audit row: (column, row, cell) -> line N+2
    "E24b y 1.7e308 outside the window": ("y_m", 100, "1.7e308"),
    "E31f u 1.7e308": ("u_V", 100, "1.7e308"),
    "E31 y 1e200 in the window": ("y_m", 700, "1e200"),
    "E31b y 1e308 in the window": ("y_m", 700, "1e308"),
    "E31c r 1e300": ("r_m", 300, "1e300"),
    "E24 y 1e200 outside the window": ("y_m", 100, "1e200"),
}


@pytest.mark.parametrize("case", list(GLITCHES), ids=str)
def test_values_near_the_float_limits_are_refused_naming_the_cell(tmp_path: Path, case: str) -> None:
    """Audit E24b/E31f: a traceback in matplotlib's tick code; E31/E31b/E31c: F = nan %, exit 0;
    E24: RuntimeWarnings on stderr. Now one line naming the line and column, no warning."""
    column, row, cell = GLITCHES[case]
    path = tmp_path / "standard_glitch.csv"
    _with_cell(_run(), column, row, cell).to_csv(path, index=False)
    line = _refused(tmp_path, path)
    assert f"line {row + 2}, column {column}: {float(cell):g} is more than 1000 times the column's other" in line


def test_a_degenerate_time_axis_is_refused(tmp_path: Path) -> None:
    """Audit E31e: t = i * 1e-300 gave f = 1.59e+297 Hz (recovered from r), F = nan %, exit 0."""
    df = _run()
    tiny = tmp_path / "standard_tiny.csv"
    df.assign(t_s=[f"{i}e-300" for i in range(len(df))]).to_csv(tiny, index=False)
    assert ("column t_s: the samples are 1e-300 s apart (median), less than 1e-09 s: a degenerate time axis, not a "
            "logger's; check --columns t= and --time-unit") in _refused(tmp_path, tiny)


def test_a_window_without_samples_is_refused(tmp_path: Path) -> None:
    """Audit E38e: --window 1,1.0000000000000002 gave P = nan mm, exit 0."""
    path = _write(_run(), tmp_path / "standard_w.csv")
    line = _refused(tmp_path, path, "--window", "1,1.0000000000000002")
    assert "--window: 1..1.0000000000000002 s holds 0 sample(s)" in line and "give a wider --window" in line


@pytest.mark.parametrize("freq, message", [
    ("1e300", "--freq: 1e+300 Hz has a period of 1e-300 s, shorter than 8 samples of"),  # E39d
    ("1e6", "--freq: 1e+06 Hz has a period of 1e-06 s, shorter than 8 samples of"),  # E39f
])
def test_a_freq_the_log_cannot_resolve_names_freq(tmp_path: Path, freq: str, message: str) -> None:
    """Audit E39d: 'reference.window: 8..8 s is not inside the log'; E39f: F = 99.7 % over a 1 us
    'period', exit 0."""
    path = _write(_run(), tmp_path / "standard_f.csv")
    line = _refused(tmp_path, path, "--freq", freq)
    assert message in line and "(0.01 s apart), and the logged r (r_m) is a 0.5 Hz sine" in line


def test_a_long_header_is_cut_in_the_message(tmp_path: Path) -> None:
    """Audit E05b (a 450 MB header of NUL bytes) and E32b (a 50 MB column name): the 'one line'
    held the whole header. Now a column list of at most about 200 characters."""
    long_name = tmp_path / "long.csv"
    long_name.write_text("x" * 1_000_000 + ",r_m,y_m\n1,2,3\n")
    line = _refused(tmp_path, long_name)
    assert "no t column (t_s or t" in line and len(line) < 500 and "xxx..." in line
    many = tmp_path / "many.csv"
    many.write_text(",".join(f"c{i}" for i in range(10_000)) + "\n" + ",".join("0" * 10_000) + "\n")
    line = _refused(tmp_path, many)
    assert len(line) < 500 and "more) (10000 columns)" in line
    nul = tmp_path / "nul.csv"
    nul.write_bytes(b"\0" * 1_000_000)
    assert "is not a text CSV file (a NUL byte at position 0, line 1)" in _refused(tmp_path, nul)


def test_unique_names_avoid_every_file_evaluate_writes() -> None:
    assert unique_names([Path("a/table.csv"), Path("b/Table.csv"), Path("comparison.csv"), Path("scores.csv"),
                         Path("x/run.csv"), Path("y/RUN.csv")], RESERVED_STEMS) == \
        ["table-2", "Table-3", "comparison-2", "scores-2", "run", "RUN-2"]


@pytest.mark.parametrize("name", ["table", "comparison"])
def test_a_log_named_like_the_table_keeps_its_series(tmp_path: Path, name: str) -> None:
    """Audit E28/E44: a log named table.csv (comparison.csv) had its series overwritten by the table."""
    path = _write(_run(), tmp_path / f"{name}.csv")
    out = tmp_path / "o"
    code, stdout, err = run_cli("evaluate", str(path), "--config", str(TABLE2), "--system", "standard", "--compare",
                                "table3", "--out", str(out))
    assert code == 0, err
    assert f"-> {out / name}-2.png" in stdout
    assert list(pd.read_csv(out / f"{name}-2.csv").columns)[:5] == ["t_s", "r_m", "y_m", "yr_m", "e_m"]
    assert "F_standard" in pd.read_csv(out / "table.csv").columns
    assert "paper" in pd.read_csv(out / "comparison.csv").columns


def test_scoring_a_good_log_warns_nothing(tmp_path: Path) -> None:
    """Audit E24: RuntimeWarnings on stderr (here: none raised while reading and scoring)."""
    path = _write(_run(), tmp_path / "standard_ok.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ev = evaluate_log(read_log(path), _setting(), "ok")
    assert ev.F > 99.9 and ev.freq == 0.5
