"""results_frame: the table of a batch's results, column by column, as one row per run would give it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from nestedctl import parallel, study
from nestedctl.analyses.runs import DECIMALS, results_frame
from nestedctl.batch import RunResult, simulate
from nestedctl.outputs import FLOAT_FORMAT, _csv_columns, write_csv
from nestedctl.spec import build_runs, parse_spec


def _results() -> list[RunResult]:
    spec = parse_spec({"name": "t", "plant": {"beta": [1.2, 1.3]}, "reference": {"freqs": [0.5]},
                       "systems": ["standard", "nested-observer"], "simulation": {"duration": 8.0}})
    runs = build_runs(spec)
    # metrics made up (no simulation needed): one unsteady run, one with a NaN F
    return [RunResult(r, 90.0 + i, 0.1 * i, 90.0 + i + (0.5 if i == 1 else 0.0), 0.1, 0.4)
            for i, r in enumerate(runs)] + [RunResult(runs[0], float("nan"), 1.0, 1.0, 1.0, 1.0)]


def _by_rows(results: list[RunResult]) -> pd.DataFrame:
    rows = [{**{k: v for k, v in res.run.label}, "system": res.run.system, "freq_hz": res.run.freq, "F": res.F,
             "P_mm": res.P_mm, "F_prev": res.F_prev, "P_prev_mm": res.P_prev_mm, "steady": res.steady,
             "u_peak_V": res.u_peak} for res in results]
    return pd.DataFrame(rows).round(DECIMALS)


def test_the_frame_equals_one_row_per_run() -> None:
    results = _results()
    df = results_frame(results)
    assert list(df.columns) == ["plant.beta", "system", "freq_hz", "F", "P_mm", "F_prev", "P_prev_mm", "steady",
                                "u_peak_V"]
    assert df.equals(_by_rows(results))
    assert list(df["steady"]) == [True, False, True, True, False]


def test_runs_with_different_parameters_get_the_union_of_the_columns() -> None:
    results = _results()
    other = replace(results[0], run=replace(results[0].run, label=(("plant.alpha", 1.1),)))
    df = results_frame([*results, other])
    assert df.equals(_by_rows([*results, other]))
    assert df["plant.alpha"].isna().sum() == len(results) and df["plant.beta"].isna().sum() == 1


def test_no_results_no_rows() -> None:
    assert results_frame([]).empty


def test_a_streamed_sweep_tables_the_runs_as_one_batch(monkeypatch: pytest.MonkeyPatch) -> None:
    """The sweep builds and simulates an ideal-loop spec a block at a time (memory flat but for the
    table); blocks of 5 runs give the very table of all runs at once."""
    spec = parse_spec({"samples": 7, "plant": {"beta": {"distribution": "uniform", "low": 1.0, "high": 1.6},
                                                "friction": {"model": "stribeck"}},
                       "model": {"beta": 1.3}, "systems": ["standard", "nested-reduced"],
                       "reference": {"freqs": [0.5, 1.0]}})
    seen: list[int] = []
    monkeypatch.setattr(study, "STREAM_BLOCK", 5)
    df, n = study.stream(spec, [], seen.append)
    whole = results_frame(simulate(build_runs(spec)))
    assert n == 28 and seen[-1] == 28 and seen == sorted(seen)
    pd.testing.assert_frame_equal(df, whole)


def test_a_streamed_sweep_in_local_processes_tables_the_runs_as_one_batch_and_draws_blocks_lazily(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """With --jobs the blocks go to one pool of processes, one block ahead of the one awaited: the same
    table as all runs at once here, and never more than AHEAD + 1 blocks of runs drawn unanswered."""
    spec = parse_spec({"samples": 7, "plant": {"beta": {"distribution": "uniform", "low": 1.0, "high": 1.6},
                                                "friction": {"model": "stribeck"}},
                       "model": {"beta": 1.3}, "systems": ["standard", "nested-reduced"],
                       "reference": {"freqs": [0.5, 1.0]}, "simulation": {"duration": 8.0}})
    monkeypatch.setattr(parallel, "cores", lambda: 2)
    monkeypatch.setattr(study, "STREAM_BLOCK", 5)
    seen: list[int] = []
    df, n = study.stream(spec, [], seen.append, jobs=2)
    whole = results_frame(simulate(build_runs(spec)))
    assert n == 28 and seen[-1] == 28 and seen == sorted(seen)
    pd.testing.assert_frame_equal(df, whole)

    runs = build_runs(spec)
    drawn: list[int] = []

    def blocks():  # type: ignore[no-untyped-def]
        for i in range(0, len(runs), 4):
            drawn.append(i)
            yield runs[i:i + 4]

    outstanding = []  # blocks drawn and not yet answered, at each answer
    got = []
    for k, results in enumerate(parallel.execute_blocks(blocks(), jobs=2)):
        outstanding.append(len(drawn) - k)
        got.extend(results)
    assert [r.F for r in got] == [r.F for r in simulate(runs)]
    assert max(outstanding) == parallel.AHEAD + 1  # the awaited block and the one ahead, no more


def test_write_csv_writes_what_pandas_writes(tmp_path: Path) -> None:
    """The fast CSV writer against pandas' own to_csv, byte for byte: floats (NaN, -0, inf, tiny, big),
    strings that need quoting, booleans, integers; and a column it does not handle goes to pandas."""
    tricky = pd.DataFrame({"a,b": [1.0, np.nan, -0.0, np.inf, -np.inf, 1e-300, 123456789012.5],
                           "s": ["x,y", 'q"t', "plain", "", "é", "a\nb", "z"],
                           "ok": [True, False, True, True, False, False, True], "n": np.arange(7),
                           "u": np.arange(7, dtype=np.uint8)})
    mixed = pd.DataFrame({"x": [1.0, 2.0], "label": [0.5, "half"]})  # an object column of mixed values
    single = pd.DataFrame({"F": [np.nan, 1.0]})
    assert _csv_columns(tricky) is not None
    assert _csv_columns(mixed) is None and _csv_columns(single) is None
    for i, df in enumerate((tricky, mixed, single)):
        ours, theirs = tmp_path / f"ours{i}.csv", tmp_path / f"pandas{i}.csv"
        write_csv(df, ours)
        df.to_csv(theirs, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")
        assert ours.read_bytes() == theirs.read_bytes()
