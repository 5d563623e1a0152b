"""Writing results: one writer per artifact kind (CSV tables, time series, figures).

Where the files go, and that they appear whole or not at all, is :mod:`nestedctl.folders`'; figures are
drawn by :mod:`nestedctl.figures` (matplotlib's Figure on the Agg canvas, no pyplot).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from nestedctl.figures import SYSTEM_STYLES, Chart, Charts, Plotter, draw, layered, save_figure, subplots, system_style

if TYPE_CHECKING:
    from nestedctl.batch import RunResult, Series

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
    import csv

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


def series_frame(series: Series) -> pd.DataFrame:
    """The series as a table; ``ymeas_m`` (the measured position) only where it is not ``y`` itself."""
    df = pd.DataFrame({"t_s": series.t, "r_m": series.r, "y_m": series.y, "yr_m": series.yr,
                       "e_m": series.e, "u_V": series.u, "x3": series.x3, "x3_fb": series.x3fb})
    if series.y_meas is not None and not np.array_equal(series.y_meas, series.y):
        df["ymeas_m"] = series.y_meas
    return df


class _Agg:
    """The two calls of pyplot the plots use (:func:`subplots`, and ``close``, which only clears)."""

    subplots = staticmethod(subplots)

    @staticmethod
    def close(fig: Any) -> None:
        fig.clear()


def _pyplot() -> Any:
    return _Agg


def _three_panels(axes: Any, t: Any, y: Any, yr: Any, e: Any) -> None:
    """The panels' titles, units and the middle panel's two lines: the position (solid, wide) under the
    reference model (dashed, on top: visible where the two coincide), the legend beside the axes."""
    axes[0].set_title("Plant Input (V)")
    axes[0].set_ylabel("u (V)")
    axes[1].plot(t, y, "-", color="C0", lw=2.2, label="position $y$")
    axes[1].plot(t, yr, "--", color="C1", lw=1.2, label="reference model $y_r$")
    axes[1].set_title("Reference Model Output (dashed) vs. Actual Position (solid) (m)")
    axes[1].set_ylabel("y, $y_r$ (m)")
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8)
    axes[2].plot(t, e, color="C3", lw=1)
    axes[2].set_title("Error Between Reference Model Output and Actual Position (m)")
    axes[2].set_ylabel("$y_r$ − y (m)")


def plot_timeseries(result: RunResult, path: Path, title: str) -> None:
    """The layout of the paper's Figs. 4, 5 and 8: plant input; yr (dashed) vs y (solid); error."""
    plt = _pyplot()
    s = result.series
    assert s is not None
    fig, axes = plt.subplots(3, 1, figsize=(8.8, 7.5), sharex=True)
    axes[0].plot(s.t, s.u, color="C0", lw=1)
    _three_panels(axes, s.t, s.y, s.yr, s.e)
    axes[2].set_xlabel("Time (s)")
    run = result.run
    if run.signal is None:
        w0 = s.t[-1] - 1.0 / run.freq
    else:
        w0 = run.window[0] if run.window is not None else run.signal.default_window(run.duration)[0]
    for ax in axes:
        ax.axvspan(w0, s.t[-1], color="0.92", zorder=0)
        ax.grid(True, lw=0.3)
    fig.suptitle(f"{title}\nF = {result.F:.2f} %, P = {result.P_mm:.3g} mm (shaded: the metric window)",
                 fontsize=10)
    save_figure(fig, path)
    plt.close(fig)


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


#: The unit of each key a spec may sweep (axis labels and legends; "" for a pure number).
PARAM_UNITS: dict[str, str] = {
    "design.ts": "s", "design.tsv": "s", "design.tso": "s", "design.tsv_ratio": "", "design.tso_ratio": "",
    "design.sample_period": "s", "model.alpha": "1/s", "model.beta": "m/s² per V", "plant.alpha": "1/s",
    "plant.beta": "m/s² per V", "plant.belt.f_res": "Hz", "plant.belt.zeta": "", "plant.belt.mass_ratio": "",
    "plant.friction.alpha": "N s/m", "plant.friction.Fc": "N", "plant.friction.Fs": "N",
    "plant.friction.vs": "m/s", "plant.friction.delta": "", "plant.friction.sigma": "N s/m",
    "plant.friction.v_eps": "m/s", "plant.friction.dv": "m/s", "plant.friction.sigma0": "N/m",
    "plant.friction.sigma1": "N s/m", "plant.friction.sigma2": "N s/m", "controller.sample_period": "s",
    "controller.delay": "samples", "actuator.u_max": "V", "actuator.dac_bits": "bits",
    "sensors.position_resolution": "m", "sensors.velocity_tau": "s", "sensors.noise_position": "m",
    "sensors.noise_velocity": "m/s", "reference.amplitude": "m", "reference.start": "s",
    "reference.distance": "m", "reference.speed": "m/s", "reference.acceleration": "m/s²",
    "simulation.step": "s", "simulation.duration": "s",
}
#: Values of F below this (%) are drawn on the lower edge of a chart of F, not stretched to (F can be far
#: below 0, -1400 % say, where the error outgrows the reference); the numbers are in runs.csv.
F_FLOOR = -20.0


def param_label(key: str) -> str:
    """``key`` with its unit, for an axis: ``design.tsv (s)``; ``(dimensionless)`` for a pure number."""
    unit = PARAM_UNITS.get(key, "")
    return f"{key} ({unit or 'dimensionless'})" if key in PARAM_UNITS else key


def param_value(key: str, v: Any) -> str:
    """``key = value unit`` for a legend or a title: ``design.tsv = 0.1 s``."""
    text = f"{v:g}" if isinstance(v, (int, float, np.number)) and not isinstance(v, bool) else str(v)
    unit = PARAM_UNITS.get(key, "")
    return f"{key} = {text}{' ' + unit if unit else ''}"


def _floor(chart: Chart, x: Any, y: Any, colour: str) -> None:
    """Points of F below :data:`F_FLOOR` as triangles on the lower edge (the axis ends there)."""
    low = [(a, b) for a, b in zip(x, y, strict=True) if b < F_FLOOR]
    if low:
        chart.plot([a for a, _ in low], [F_FLOOR] * len(low), "", ls="", marker="v", color=colour, ms=7,
                   clip_on=False)


def _floor_note(chart: Chart, values: Any) -> None:
    v = np.asarray(values, dtype=float)
    if np.any(v < F_FLOOR):
        top = float(np.nanmax(v))
        chart.ylim = (F_FLOOR, top + 0.05 * (top - F_FLOOR))
        chart.plot([], [], "", ls="", marker="v", color="k", ms=7,
                   label=f"F below {F_FLOOR:g} % (at {np.nanmin(v):.0f} % lowest; runs.csv)")


def chart_versus_frequency(df: pd.DataFrame, value: str, ylabel: str, title: str, threshold: float | None = None,
                           paper: pd.DataFrame | None = None, group: Sequence[str] = ("system",),
                           paper_label: str = "Table II") -> Chart:
    """``value`` against frequency, one line per group (in the order they appear, each sorted by frequency);
    optionally the paper's points and a threshold. A system's line has the system's look
    (:data:`nestedctl.figures.SYSTEM_STYLES`), other groups :func:`layered` ones; the legend is outside the
    axes; F below :data:`F_FLOOR` is marked on the lower edge."""
    chart = Chart("Reference frequency (Hz)", ylabel, title, size=(8.6, 4.5))
    values = np.asarray(df[value], dtype=float)
    grouped = df.groupby(list(group), sort=False)
    for i, (key, sub) in enumerate(grouped):
        key = key if isinstance(key, tuple) else (key,)
        name = ", ".join(str(k) for k in key)
        sub = sub.sort_values("freq_hz")
        freq, ys = sub["freq_hz"].to_numpy(dtype=float), sub[value].to_numpy(dtype=float)
        style = system_style(str(key[0]), i, grouped.ngroups) if len(group) == 1 else layered(i, grouped.ngroups)
        chart.plot(freq, ys, "", label=name, **style)
        if value == "F":
            _floor(chart, freq, ys, style["color"])
        if paper is not None and len(group) == 1:
            sysname = key[0]
            col = f"{value.split('_')[0]}_{str(sysname).replace('-', '_')}"
            if value == "P_mm":
                col = f"P_{str(sysname).replace('-', '_')}_mm"
            if col in paper:
                chart.plot(paper["freq_hz"], paper[col], "x", color=style["color"], ms=7, mew=1.5)
    if threshold is not None:
        chart.axhline(threshold, color="k", ls=":", lw=1, label=f"{threshold:g} % threshold")
    if paper is not None:
        chart.plot([], [], "kx", label=f"paper ({paper_label})")
    if value == "F":
        _floor_note(chart, values)
    return chart


def chart_per_system(df: pd.DataFrame, value: str, ylabel: str, title: str, threshold: float | None = None) -> Chart:
    """``value`` of each run as a bar, a system's colour each, its value written above it: the figure for
    runs that are one per system, such as a step, a move or a trajectory reference (no frequency)."""
    vals = np.asarray(df[value], dtype=float)
    systems = [str(s) for s in df["system"]]
    refs = [str(r) for r in df["reference"]] if "reference" in df else [""] * len(systems)
    several = len(set(refs)) > 1
    unit = "%" if value == "F" else "mm"
    chart = Chart("System" + ("" if several else f" (reference: {refs[0]})" if refs and refs[0] else ""),
                  ylabel, title, size=(7.5, 4.5), legend=threshold is not None)
    x = list(range(len(vals)))
    for i, (sysname, v) in enumerate(zip(systems, vals, strict=True)):
        colour = system_style(sysname, i, len(vals))["color"] if sysname in SYSTEM_STYLES else f"C{i % 10}"
        shown = v if math.isfinite(v) else 0.0
        chart.bar([i], [shown], color=colour, width=0.6)
        text = f"{v:.3f} {unit}" if math.isfinite(v) else "no value (unstable)"
        chart.text(i, max(shown, 0.0), text, ha="center", va="bottom", fontsize=8)
    if threshold is not None:
        chart.axhline(threshold, color="k", ls=":", lw=1, label=f"{threshold:g} % threshold")
    labels = [f"{s}\n{r}" if several else s for s, r in zip(systems, refs, strict=True)]
    chart.xticks = ([float(i) for i in x], labels)
    finite = vals[np.isfinite(vals)]
    top = float(np.max(finite)) if finite.size else 1.0
    low = float(np.min(finite)) if finite.size else 0.0
    chart.ylim = (min(0.0, max(low, F_FLOOR) * 1.1) if value == "F" else 0.0, max(top, 1e-12) * 1.12)
    if value == "F" and np.any(finite < F_FLOOR):
        chart.ylim = (F_FLOOR, max(top, 1e-12) * 1.12)
    return chart


def chart_versus_parameter(df: pd.DataFrame, param: str, value: str, ylabel: str, title: str,
                           threshold: float | None = None, group: Sequence[str] = ("system",)) -> Chart:
    """``value`` against a swept parameter (its unit on the axis), one line per group (a system's look for
    a system), each sorted by the parameter; the legend outside the axes."""
    chart = Chart(param_label(param), ylabel, title, size=(8.6, 4.5))
    values = np.asarray(df[value], dtype=float)
    grouped = df.groupby(list(group), sort=False)
    for i, (key, sub) in enumerate(grouped):
        key = key if isinstance(key, tuple) else (key,)
        sub = sub.sort_values(param)
        xs, ys = sub[param].to_numpy(dtype=float), sub[value].to_numpy(dtype=float)
        style = system_style(str(key[0]), i, grouped.ngroups) if len(group) == 1 else layered(i, grouped.ngroups)
        name = ", ".join(str(k) if j == 0 else param_value(group[j], k) for j, k in enumerate(key))
        chart.plot(xs, ys, "", label=name, **style)
        if value == "F":
            _floor(chart, xs, ys, style["color"])
    if threshold is not None:
        chart.axhline(threshold, color="k", ls=":", lw=1, label=f"{threshold:g} % threshold")
    if value == "F":
        _floor_note(chart, values)
    return chart


def panels_versus_frequency(df: pd.DataFrame, value: str, ylabel: str, title: str, lines: Sequence[str],
                            threshold: float | None = None, held: str = "") -> Charts:
    """``value`` against frequency, a panel per system and in each a line per combination of the ``lines``
    parameters (:func:`layered` looks, the legend beside the last panel); ``held`` is appended to the
    title (the parameters held at one value)."""
    systems = list(dict.fromkeys(df["system"]))
    panels = []
    for j, system in enumerate(systems):
        sub = df[df["system"] == system]
        chart = Chart("Reference frequency (Hz)", ylabel, system, legend=j == len(systems) - 1)
        grouped = sub.groupby(list(lines), sort=False)
        for i, (key, line) in enumerate(grouped):
            key = key if isinstance(key, tuple) else (key,)
            line = line.sort_values("freq_hz")
            freq, ys = line["freq_hz"].to_numpy(dtype=float), line[value].to_numpy(dtype=float)
            style = layered(i, grouped.ngroups)
            label = ", ".join(param_value(p, k) for p, k in zip(lines, key, strict=True))
            if not np.isfinite(ys).any():  # nothing to draw: say so, not an empty legend entry
                label += " (no values: see runs.csv)"
            chart.plot(freq, ys, "", label=label, **style)
            if value == "F":
                _floor(chart, freq, ys, style["color"])
        if threshold is not None:
            chart.axhline(threshold, color="k", ls=":", lw=1, label=f"{threshold:g} % threshold")
        if value == "F":
            _floor_note(chart, np.asarray(df[value], dtype=float))
        panels.append(chart)
    return Charts(title + held, panels, size=(3.6 * len(panels) + 2.6, 4.6))


def plot_parameter(df: pd.DataFrame, param: str, value: str, path: Path, ylabel: str, title: str,
                   plotter: Plotter | None = None) -> None:
    """``value`` against a swept parameter, one line per system (:func:`chart_versus_parameter`)."""
    (plotter or Plotter()).draw(chart_versus_parameter(df, param, value, ylabel, title), path)


def _box_labels(labels: list[str]) -> dict[str, list[str]]:
    """``boxplot``'s keyword for the boxes' tick labels: ``tick_labels`` from matplotlib 3.9 (which
    deprecates ``labels``), ``labels`` before."""
    import matplotlib

    return {"tick_labels" if matplotlib.__version_info__ >= (3, 9) else "labels": labels}


def plot_robustness(runs: pd.DataFrame, path: Path, title: str) -> None:
    """Distribution of F per system at each frequency: boxes 25-75 %, whiskers 5-95 %."""
    plt = _pyplot()
    systems = list(dict.fromkeys(runs["system"]))
    keyed = "reference" in runs.columns  # runs without a frequency: a box per reference
    key = "reference" if keyed else "freq_hz"
    freqs = list(dict.fromkeys(runs["reference"])) if keyed else sorted(set(runs["freq_hz"]))
    fig, axes = plt.subplots(1, len(systems), figsize=(3.2 * len(systems) + 1, 4.5), sharey=True, squeeze=False)
    for ax, system in zip(axes[0], systems, strict=True):
        sub = runs[runs["system"] == system]
        data = [sub.loc[sub[key] == f, "F"].to_numpy() for f in freqs]
        ax.boxplot(data, whis=(5, 95), showfliers=False, **_box_labels([str(f) if keyed else f"{f:g}" for f in freqs]))
        ax.axhline(95.0, color="k", ls=":", lw=1)
        ax.set_title(system, fontsize=10)
        ax.set_xlabel("reference" if keyed else "frequency (Hz)")
        ax.grid(True, lw=0.3)
    axes[0][0].set_ylabel("Figure of merit F (%)")
    fig.suptitle(title + " (boxes 25-75 %, whiskers 5-95 %, dotted: 95 %)", fontsize=10)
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


def plot_fit(cells: pd.DataFrame, path: Path, title: str) -> None:
    """A fit's cells against frequency, one colour per system: the table (crosses), the start
    (dotted) and the fit (solid). F as its shortfall 100 - F on a log axis (so 99.9 and 57 %
    are both readable), P in mm."""
    from matplotlib.lines import Line2D

    plt = _pyplot()
    quantities = [q for q in ("F", "P_mm") if q in set(cells["quantity"])]
    systems = list(dict.fromkeys(cells["system"]))
    colour = {s: f"C{i % 10}" for i, s in enumerate(systems)}
    fig, axes = plt.subplots(1, len(quantities), figsize=(5.4 * len(quantities) + 0.4, 4.6), squeeze=False)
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
