"""Writing results: one writer per artifact kind (tables as CSV, markdown, figures as PNG, JSON records),
the manifest and run record of a study, and the plots of the other commands.

Where the files go, and that they appear whole or not at all, is :mod:`nestedctl.folders`'; figures are
drawn by :mod:`nestedctl.figures` (matplotlib's Figure on the Agg canvas, no pyplot); what they show is
:mod:`nestedctl.charts`'.
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import json
import platform
import subprocess
import time
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from nestedctl.analyses.base import Artifact
from nestedctl.analyses.timeseries import series_artifacts
from nestedctl.batch import RunResult
from nestedctl.catalog import VERSION
from nestedctl.charts import (
    _pyplot,
    _three_panels,
)
from nestedctl.figures import Chart, Charts, Plotter, draw, save_figure
from nestedctl.spec import Experiment
from nestedctl.study import Study

FLOAT_FORMAT = "%.10g"  # CSV number format (deterministic, full enough for the figures)


def write_csv(df: pd.DataFrame, path: Path) -> None:
    """``df`` as CSV: floats as :data:`FLOAT_FORMAT`, NaN as an empty field, no index.

    Byte for byte what ``df.to_csv(path, index=False, float_format=FLOAT_FORMAT)`` writes, about four
    times faster (a 10,000-run table: 0.24 -> 0.07 s) for tables of numbers, booleans and strings,
    the tables nestedctl writes; any other column type goes through pandas itself."""
    cols = _csv_columns(df)
    if cols is None:
        df.to_csv(path, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")
        return
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([str(c) for c in df.columns])
        w.writerows(zip(*cols, strict=True))


def _csv_columns(df: pd.DataFrame) -> list[list[str]] | None:
    """Each column's fields as pandas writes them, or None where a column is not plain numbers, booleans
    or strings (or the table has fewer than two columns: csv quotes a lone empty field, pandas does not)."""
    if df.shape[1] < 2 or not df.columns.is_unique:
        return None
    out: list[list[str]] = []
    for _, col in df.items():
        kind = col.dtype.kind
        if kind == "f":
            out.append([FLOAT_FORMAT % x if x == x else "" for x in col.to_numpy().tolist()])
        elif kind in "iub":
            out.append([str(x) for x in col.to_numpy().tolist()])
        else:
            vals = col.tolist()
            if not all(type(v) is str for v in vals):
                return None
            out.append(vals)
    return out


def plot_three_panels(t: np.ndarray, u: np.ndarray | None, y: np.ndarray, yr: np.ndarray,
                      window: tuple[float, float], path: Path, title: str) -> None:
    """The layout of the paper's Figs. 10 and 11 for a logged run: plant input (when logged); yr
    (dashed) vs y (solid); the error yr - y. ``window`` (shaded) is the metric window."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8.8, 7.5), sharex=True)
    if u is not None:
        axes[0].plot(t, u, color="C0", lw=1)
    else:
        axes[0].text(0.5, 0.5, "plant input not logged", ha="center", va="center", transform=axes[0].transAxes)
    _three_panels(axes, t, y, yr, yr - y)
    axes[2].set_xlabel("Time (s) from the log's first sample")
    for ax in axes:
        ax.axvspan(window[0], window[1], color="0.92", zorder=0)
        ax.grid(True, lw=0.3)
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path)
    plt.close(fig)




def plot_friction(curves: Sequence[tuple[str, np.ndarray, np.ndarray]], path: Path, title: str) -> None:
    """Force against velocity, like the paper's Fig. 3."""
    chart = Chart("Velocity (m/s)", "Force (N)", title, size=(6.5, 4.5), legend=len(curves) > 1)
    for i, (label, v, f) in enumerate(curves):
        chart.plot(v, f, "-", color=f"C{i % 10}", lw=1.5, label=label)
    chart.axhline(0, color="k", lw=0.5)
    chart.axvline(0, color="k", lw=0.5)
    draw(chart, path)


def _cell_panels(cells: pd.DataFrame) -> tuple[Any, Any, Any, list[str], list[str], dict[str, str]]:
    """The figure of a fit's cells: pyplot, the figure and one panel per quantity (F, P) present, the
    systems in order and a colour each (the same in every panel)."""
    plt = _pyplot()
    quantities = [q for q in ("F", "P_mm") if q in set(cells["quantity"])]
    systems = list(dict.fromkeys(cells["system"]))
    colour = {s: f"C{i % 10}" for i, s in enumerate(systems)}
    fig, axes = plt.subplots(1, len(quantities), figsize=(5.4 * len(quantities) + 0.4, 4.6), squeeze=False)
    return plt, fig, axes, quantities, systems, colour


def plot_fit(cells: pd.DataFrame, path: Path, title: str) -> None:
    """A fit's cells against frequency, one colour per system: the table (crosses), the start
    (dotted) and the fit (solid). F as its shortfall 100 - F on a log axis (so 99.9 and 57 %
    are both readable), P in mm."""
    from matplotlib.lines import Line2D  # noqa: PLC0415 - matplotlib costs about 0.3 s of every command that draws nothing (design, validate, export)

    plt, fig, axes, quantities, systems, colour = _cell_panels(cells)
    for ax, q in zip(axes[0], quantities, strict=True):
        sub = cells[cells["quantity"] == q]

        def shown(column: pd.Series, q: str = q) -> np.ndarray:
            y = column.to_numpy(dtype=float)
            return np.maximum(100.0 - y, 1e-3) if q == "F" else y

        for s in systems:
            c = sub[sub["system"] == s].sort_values("freq_hz")
            if c.empty:
                continue
            ax.plot(c["freq_hz"], shown(c["start"]), ":", color=colour[s], lw=1.3)
            ax.plot(c["freq_hz"], shown(c["ours"]), "o-", color=colour[s], lw=1.4, ms=4, label=s)
            ax.plot(c["freq_hz"], shown(c["target"]), "x", color=colour[s], ms=8, mew=1.6)
        if q == "F":
            ax.set_yscale("log")
        ax.set_xlabel("Reference frequency (Hz)")
        ax.set_ylabel("Shortfall 100 - F (%), log scale" if q == "F" else "Peak error P (mm)")
        ax.grid(True, lw=0.3, which="both" if q == "F" else "major")
    axes[0][0].legend(fontsize=8, loc="best")  # the systems' colours, the same in every panel
    key = [Line2D([], [], color="k", ls="", marker="x", ms=7, mew=1.5, label="table"),
           Line2D([], [], color="k", ls=":", lw=1.3, label="start"),
           Line2D([], [], color="k", ls="-", marker="o", ms=4, lw=1.4, label="fitted")]
    fig.legend(handles=key, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path, rect=(0, 0.05, 1, 1))
    plt.close(fig)


def plot_replay(t: np.ndarray, logged: np.ndarray, model: np.ndarray, path: Path, title: str) -> None:
    """A log against the model's replay of it: the logged and the simulated position (mm), and the
    residual (model - log, mm), over the log's time."""
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7.5, 5.2), height_ratios=(2, 1))
    top.plot(t, 1e3 * logged, "-", color="k", lw=1.0, label="logged")
    top.plot(t, 1e3 * model, "--", color="C0", lw=1.3, label="model")
    top.set_ylabel("Position (mm)")
    top.legend(fontsize=8, loc="best")
    bottom.plot(t, 1e3 * (model - logged), "-", color="C3", lw=0.9)
    bottom.axhline(0, color="k", lw=0.5)
    bottom.set_ylabel("Residual (mm)")
    bottom.set_xlabel("Time from the log's start (s)")
    for ax in (top, bottom):
        ax.grid(True, lw=0.3)
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path)
    plt.close(fig)


def plot_residuals(cells: pd.DataFrame, path: Path, title: str) -> None:
    """The scaled residual ``difference / weight_scale`` of each fitted cell against frequency, one panel
    per quantity, one colour per system: at the start (hollow, dotted) and fitted (filled, solid). A
    residual of 1 is one weight scale off (see nestedctl.fit); the axis is symmetric-log beyond 1 so
    that both a cell at 0.1 and one at 50 are readable."""
    plt, fig, axes, quantities, systems, colour = _cell_panels(cells)
    for ax, q in zip(axes[0], quantities, strict=True):
        sub = cells[cells["quantity"] == q]
        for s in systems:
            c = sub[sub["system"] == s].sort_values("freq_hz")
            if c.empty:
                continue
            scale = c["weight_scale"].to_numpy(dtype=float)
            ax.plot(c["freq_hz"], (c["start"] - c["target"]) / scale, "o:", color=colour[s], mfc="none", lw=1.0,
                    ms=4)
            ax.plot(c["freq_hz"], c["difference"] / scale, "o-", color=colour[s], lw=1.4, ms=4, label=s)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel("Reference frequency (Hz)")
        ax.set_ylabel(f"Scaled residual of {'F' if q == 'F' else 'P'} (weight scales)")
        ax.grid(True, lw=0.3)
    axes[0][0].legend(fontsize=8, loc="best", title="fitted (solid), start (dotted)", title_fontsize=7)
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path)
    plt.close(fig)


def _path(stem: Path, suffix: str) -> Path:
    """``stem`` with ``suffix`` appended (a run's stem may hold dots), its folder made."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    return stem.parent / (stem.name + suffix)


def write_table(frame: pd.DataFrame, stem: Path, plotter: Plotter) -> None:
    """A table, in every table format (CSV: :func:`write_csv`)."""
    write_csv(frame, _path(stem, ".csv"))


def write_text(markdown: str, stem: Path, plotter: Plotter) -> None:
    _path(stem, ".md").write_text(markdown)


def write_figure(chart: Any, stem: Path, plotter: Plotter) -> None:
    """A chart as data drawn by ``plotter``; a figure matplotlib draws directly by its own function."""
    path = _path(stem, ".png")
    if isinstance(chart, (Chart, Charts)):
        plotter.draw(chart, path)
    else:
        chart(path)


def write_record(record: dict[str, Any], stem: Path, plotter: Plotter) -> None:
    _path(stem, ".json").write_text(json.dumps(record, indent=2) + "\n")


#: The writer of each kind of :class:`nestedctl.analyses.base.Artifact`.
WRITERS: dict[str, Callable[[Any, Path, Plotter], None]] = {
    "table": write_table, "text": write_text, "figure": write_figure, "record": write_record}


def write_artifacts(artifacts: Sequence[Artifact], folder: Path, plotter: Plotter | None = None) -> None:
    """Each artifact into ``folder`` by the writer of its kind (:data:`WRITERS`)."""
    plotter = plotter or Plotter()
    for artifact in artifacts:
        WRITERS[artifact.kind](artifact.content, folder / artifact.name, plotter)


def write_study(study: Study, folder: Path, plotter: Plotter | None = None, finished: float | None = None) -> None:
    """A study's artifacts, then its manifest.json and run.json (:func:`manifest`, :func:`run_record`)."""
    write_artifacts(study.artifacts, folder, plotter)
    finished = time.time() if finished is None else finished
    write_artifacts([Artifact("record", "manifest", manifest(study.spec, study.n_runs, study.manifest)),
                     Artifact("record", "run", run_record(study.spec, study.started, finished))], folder)


def write_series(results: Sequence[RunResult], folder: Path, title_prefix: str) -> list[str]:
    """Each run's time series CSV and three-panel plot; returns the file stems."""
    found = series_artifacts(list(results), title_prefix)
    write_artifacts(found.artifacts, folder)
    return list(dict.fromkeys(a.name for a in found.artifacts))



def spec_hash(resolved: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(resolved, sort_keys=True, default=str).encode()).hexdigest()


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=Path(__file__).parent, capture_output=True, text=True,
                             timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def _git_state() -> dict[str, Any]:
    """The commit of the source tree nestedctl runs from, and whether it has uncommitted changes."""
    commit = (_git("rev-parse", "HEAD") or "").strip() or None
    status = _git("status", "--porcelain") if commit else None
    return {"commit": commit, "dirty": None if status is None else bool(status.strip())}


def manifest(spec: Experiment, n_runs: int, extra: dict[str, Any]) -> dict[str, Any]:
    """What the results are: determined by the spec and the code's results only (byte-stable under a rerun).

    When, where and with what they were computed goes to :func:`run_record` (``run.json``).
    """
    resolved = spec.resolved()
    return {
        "name": spec.name,
        "spec": resolved,
        "spec_sha256": spec_hash(resolved),
        "runs": n_runs,
        "status": "complete",
        **extra,
    }


def run_record(spec: Experiment, started: float, finished: float) -> dict[str, Any]:
    """How one run of a spec went: the spec file, times, git commit (and dirty flag), package versions."""
    iso = _dt.UTC
    return {
        "spec_file": str(spec.path) if spec.path else None,
        "started": _dt.datetime.fromtimestamp(started, iso).isoformat(timespec="seconds"),
        "finished": _dt.datetime.fromtimestamp(finished, iso).isoformat(timespec="seconds"),
        "wall_time_s": round(finished - started, 3),
        "git": _git_state(),
        "versions": {"nestedctl": VERSION, **{p: _version(p) for p in ("numpy", "scipy", "control",
                                                                             "pandas", "matplotlib")},
                     "python": platform.python_version()},
    }

