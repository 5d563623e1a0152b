"""The warm sweep's short path: for a spec of one point, the figures are made from the results' columns
and sent to the worker before pandas is imported. The charts, the tables and every file must be
what the pandas path gives."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from nestedctl import experiment
from nestedctl.batch import RunResult
from nestedctl.experiment import (
    DECIMALS,
    PAPER_TABLES,
    load_paper_table,
    paper_columns,
    results_columns,
    results_frame,
    rounded,
)
from nestedctl.figures import Chart, layered, system_style
from nestedctl.outputs import chart_versus_frequency, groups, sorted_rows
from nestedctl.spec import build_runs, parse_spec

ROOT = Path(__file__).resolve().parent.parent



def _by_groupby(df: pd.DataFrame, value: str, paper: pd.DataFrame | None, group: list[str]) -> Chart:
    """chart_versus_frequency as it was written with pandas (groupby, sort_values): the oracle."""
    chart = Chart("Reference frequency (Hz)", "y", "t", size=(8.6, 4.5))
    grouped = df.groupby(group, sort=False)
    for i, (key, sub) in enumerate(grouped):
        name = ", ".join(str(k) for k in (key if isinstance(key, tuple) else (key,)))
        sub = sub.sort_values("freq_hz")
        sysname = key[0] if isinstance(key, tuple) else key
        style = system_style(sysname) if len(group) == 1 else layered(i, grouped.ngroups)
        chart.plot(sub["freq_hz"], sub[value], "", label=name, **style)
        if paper is not None and len(group) == 1:
            col = f"{value.split('_')[0]}_{str(sysname).replace('-', '_')}"
            if value == "P_mm":
                col = f"P_{str(sysname).replace('-', '_')}_mm"
            if col in paper:
                chart.plot(paper["freq_hz"], paper[col], "x", color=style["color"], ms=7, mew=1.5)
    chart.axhline(95.0, color="k", ls=":", lw=1, label="95 % threshold")
    if paper is not None:
        chart.plot([], [], "kx", label="paper (Table II)")
    return chart


def _same(a: Chart, b: Chart) -> bool:
    return repr(a) == repr(b)  # (NaN as nan in both: == on the lists would call NaN unequal)


def _frames() -> list[tuple[pd.DataFrame, list[str]]]:
    rng = np.random.default_rng(3)
    n = 40
    systems = rng.choice(["standard", "nested-observer", "nested-reduced"], n)
    freqs = rng.choice([0.2, 0.5, 1.0, 2.0, float("nan")], n)  # repeated frequencies and a missing one
    tsv = rng.choice([0.25, 0.5, float("nan")], n)  # a missing key: groupby leaves the row out
    ts = rng.choice([1, 2], n)
    df = pd.DataFrame({"design.tsv": tsv, "design.ts": ts, "system": systems, "freq_hz": freqs,
                       "F": rng.uniform(0, 100, n).round(4), "P_mm": rng.uniform(0, 3, n)})
    return [(df, ["system"]), (df, ["system", "design.tsv"]), (df, ["system", "design.ts", "design.tsv"]),
            (df[df["system"] != "standard"], ["system"])]


@pytest.mark.parametrize("case", range(4))
@pytest.mark.parametrize("value", ["F", "P_mm"])
def test_the_chart_from_columns_is_the_chart_pandas_groupby_made(case: int, value: str) -> None:
    df, group = _frames()[case]
    paper = load_paper_table("table2") if len(group) == 1 else None
    want = _by_groupby(df, value, paper, group)
    args = (value, "y", "t", 95.0)
    from_frame = chart_versus_frequency(df, *args, paper=paper, group=group)
    columns = {c: df[c].to_numpy() for c in df.columns}
    from_columns = chart_versus_frequency(columns, *args, paper=None if paper is None else paper_columns("table2"),
                                          group=group)
    assert _same(from_frame, want) and _same(from_columns, want)
    assert len(want.artists) >= 3


def test_groups_and_sorted_rows_as_pandas() -> None:
    df, group = _frames()[1]
    got = [(k, list(rows)) for k, rows in groups(df, group)]
    want = [(k, list(sub.index)) for k, sub in df.groupby(group, sort=False)]
    assert got == want
    freq = df["freq_hz"].to_numpy()
    assert list(sorted_rows(freq)) == list(df.sort_values("freq_hz").index)


@pytest.mark.parametrize("name", sorted(PAPER_TABLES))
def test_the_paper_tables_read_without_pandas_are_pandas_numbers(name: str) -> None:
    cols = paper_columns(name)
    df = load_paper_table(name)
    assert list(cols) == list(df.columns)
    for c in df.columns:
        a, b = np.array(cols[c], dtype=float), df[c].to_numpy(dtype=float)
        assert np.array_equal(a, b, equal_nan=True) and a.tobytes() == b.tobytes()


def _results() -> list[RunResult]:
    spec = parse_spec({"name": "t", "plant": {"beta": 1.3}, "reference": {"freqs": [0.5, 1.0]},
                       "systems": ["standard", "nested-observer"], "simulation": {"duration": 8.0}})
    return [RunResult(r, 90.123456 + i / 3, 0.1 * i / 7, 90.0 + i, math.pi * i, 0.4 / 3)
            for i, r in enumerate(build_runs(spec))]


def test_the_rounded_columns_are_the_frame() -> None:
    results = _results()
    cols = results_columns(results)
    assert cols is not None
    df = results_frame(results)
    got = rounded(cols)
    assert list(got) == list(df.columns)
    for c in df.columns:
        if c in DECIMALS:
            assert np.asarray(got[c]).tobytes() == df[c].to_numpy().tobytes()
        else:
            assert list(got[c]) == list(df[c])


def test_results_columns_need_one_set_of_parameters() -> None:
    from dataclasses import replace

    results = _results()
    other = replace(results[0], run=replace(results[0].run, label=(("plant.alpha", 1.1),)))
    assert results_columns([*results, other]) is None and results_columns([]) is None


_PROBE = textwrap.dedent("""
    import sys
    from pathlib import Path
    from nestedctl.experiment import run_sweep
    from nestedctl.figures import Plotter
    from nestedctl.spec import load_spec

    class Probe(Plotter):
        def draw(self, chart, path):
            print(path.name, "pandas" in sys.modules)
            super().draw(chart, path)

    run_sweep(load_spec(sys.argv[1]), Path(sys.argv[2]), plotter=Probe())
""")


def test_a_table2_sweep_sends_its_figures_before_pandas_is_imported(tmp_path: Path) -> None:
    """In a fresh process: if a module on the sweep's path imported pandas at its top (or the figures were
    made from the DataFrame), the figures would wait for its 0.2 s."""
    done = subprocess.run([sys.executable, "-c", _PROBE, str(ROOT / "configs" / "table2.yaml"), str(tmp_path / "o")],
                          capture_output=True, text=True, cwd=ROOT, check=True)
    assert done.stdout.split("\n")[:2] == ["merit.png False", "peak_error.png False"]


@pytest.mark.parametrize("config", ["table2", "table3"])
def test_the_early_figures_are_the_figures_of_the_streamed_sweep(config: str, tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The same spec once by the short path and once by the streamed one (its block size below the runs):
    every file the same, byte for byte (run.json holds the times)."""
    from nestedctl.spec import load_spec

    spec = load_spec(ROOT / "configs" / f"{config}.yaml")
    experiment.run_sweep(spec, tmp_path / "early")
    monkeypatch.setattr(experiment, "STREAM_BLOCK", spec.n_runs - 1)
    experiment.run_sweep(spec, tmp_path / "streamed")
    names = sorted(p.name for p in (tmp_path / "early").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "streamed").iterdir())
    assert {"merit.png", "peak_error.png", "comparison.csv", "runs.csv"} <= set(names)
    for name in names:
        if name != "run.json":
            assert (tmp_path / "early" / name).read_bytes() == (tmp_path / "streamed" / name).read_bytes(), name
