"""What the figures show: charts as data (:class:`nestedctl.figures.Chart`) of a sweep's tables, and the
few figures drawn directly with matplotlib (a run's time series, the spread of F over Monte Carlo samples).

Base layer: the analyses build their figures here; :mod:`nestedctl.outputs` writes them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from nestedctl.figures import SYSTEM_STYLES, Chart, Charts, layered, save_figure, subplots, system_style

if TYPE_CHECKING:
    from nestedctl.batch import RunResult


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



#: The unit of each key a spec may sweep (axis labels and legends; "" for a pure number).
PARAM_UNITS: dict[str, str] = {
    "design.ts": "s", "design.tsv": "s", "design.tso": "s", "design.tsv_ratio": "", "design.tso_ratio": "",
    "design.sample_period": "s", "model.alpha": "1/s", "model.beta": "m/s² per V", "plant.alpha": "1/s",
    "plant.beta": "m/s² per V", "plant.belt.f_res": "Hz", "plant.belt.zeta": "", "plant.belt.mass_ratio": "",
    "plant.belt.friction_split": "",
    "plant.friction.alpha": "N s/m", "plant.friction.Fc": "N", "plant.friction.Fs": "N",
    "plant.friction.vs": "m/s", "plant.friction.delta": "", "plant.friction.sigma": "N s/m",
    "plant.friction.v_eps": "m/s", "plant.friction.dv": "m/s", "plant.friction.sigma0": "N/m",
    "plant.friction.sigma1": "N s/m", "plant.friction.sigma2": "N s/m", "controller.sample_period": "s",
    "controller.delay": "samples", "actuator.u_max": "V", "actuator.dac_resolution": "V", "actuator.lag": "s",
    "sensors.position_resolution": "m", "sensors.velocity_filter": "s", "sensors.position_noise": "m",
    "sensors.velocity_noise": "m/s", "reference.amplitude": "m", "reference.start": "s",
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




def _box_labels(labels: list[str]) -> dict[str, list[str]]:
    """``boxplot``'s keyword for the boxes' tick labels: ``tick_labels`` from matplotlib 3.9 (which
    deprecates ``labels``), ``labels`` before."""
    import matplotlib  # noqa: PLC0415 - matplotlib costs about 0.3 s of every command that draws nothing (design, validate, export)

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



def chart_versus_frequency(df: pd.DataFrame, value: str, ylabel: str, title: str, threshold: float | None = None,
                           paper: pd.DataFrame | None = None, group: Sequence[str] = ("system",),
                           paper_label: str = "Table II", *, size: tuple[float, float] = (8.6, 4.5),
                           legend: bool = True, label: Callable[[tuple[Any, ...], np.ndarray], str] | None = None,
                           floor_of: Any = None) -> Chart:
    """``value`` against frequency, one line per group (in the order they appear, each sorted by frequency);
    optionally the paper's points and a threshold. A system's line has the system's look
    (:data:`nestedctl.figures.SYSTEM_STYLES`), other groups :func:`layered` ones; the legend is outside the
    axes; F below :data:`F_FLOOR` is marked on the lower edge (the note from ``floor_of``'s values, by
    default the lines'). ``label`` names a line from its group's key and values (default: the key)."""
    chart = Chart("Reference frequency (Hz)", ylabel, title, size=size, legend=legend)
    values = np.asarray(df[value] if floor_of is None else floor_of, dtype=float)
    grouped = df.groupby(list(group), sort=False)
    for i, (key, sub) in enumerate(grouped):
        key = key if isinstance(key, tuple) else (key,)
        sub = sub.sort_values("freq_hz")
        freq, ys = sub["freq_hz"].to_numpy(dtype=float), sub[value].to_numpy(dtype=float)
        one = len(group) == 1 and label is None
        style = system_style(str(key[0]), i, grouped.ngroups) if one else layered(i, grouped.ngroups)
        chart.plot(freq, ys, "", label=", ".join(str(k) for k in key) if label is None else label(key, ys), **style)
        if value == "F":
            _floor(chart, freq, ys, style["color"])
        if paper is not None and len(group) == 1:
            col = f"P_{str(key[0]).replace('-', '_')}_mm" if value == "P_mm" else \
                f"{value.split('_')[0]}_{str(key[0]).replace('-', '_')}"
            if col in paper:
                chart.plot(paper["freq_hz"], paper[col], "x", color=style["color"], ms=7, mew=1.5)
    if threshold is not None:
        chart.axhline(threshold, color="k", ls=":", lw=1, label=f"{threshold:g} % threshold")
    if paper is not None:
        chart.plot([], [], "kx", label=f"paper ({paper_label})")
    if value == "F":
        _floor_note(chart, values)
    return chart


def panels_versus_frequency(df: pd.DataFrame, value: str, ylabel: str, title: str, lines: Sequence[str],
                            threshold: float | None = None, held: str = "") -> Charts:
    """``value`` against frequency, a panel per system (:func:`chart_versus_frequency`) and in each a line
    per combination of the ``lines`` parameters (:func:`layered` looks, the legend beside the last panel);
    ``held`` is appended to the title (the parameters held at one value)."""

    def label(key: tuple[Any, ...], ys: np.ndarray) -> str:
        text = ", ".join(param_value(p, k) for p, k in zip(lines, key, strict=True))
        return text + ("" if np.isfinite(ys).any() else " (no values: see runs.csv)")  # not an empty entry

    systems = list(dict.fromkeys(df["system"]))
    panels = [chart_versus_frequency(df[df["system"] == system], value, ylabel, system, threshold, group=lines,
                                     size=(7.0, 4.5), legend=j == len(systems) - 1, label=label,
                                     floor_of=df[value])
              for j, system in enumerate(systems)]
    return Charts(title + held, panels, size=(3.6 * len(panels) + 2.6, 4.6))


#: The most lines a plot against frequency shows (one colour each, never recycled).
MAX_LINES = 10
#: The paper's threshold for "well described by its reference model" (Sec. III).
THRESHOLD = 95.0


def sweep_charts(source: pd.DataFrame, lines: list[str], title: str, median: str,
                 paper: pd.DataFrame | None, label: str) -> list[tuple[str, Chart | Charts]]:
    """merit.png and peak_error.png (the nested systems') of a sweep, from its table. Sine references:
    against frequency, a line per system, or with swept parameters a panel per system and a line per
    parameter value (at most :data:`MAX_LINES`; the last parameters held at one value, see
    :func:`plottable`). Other references (no frequency): a bar per system, or against the first swept
    parameter."""
    keyed = "reference" in source
    nested = source[source["system"] != "standard"]
    charts: list[tuple[str, Chart | Charts]] = []
    for value, ylabel, what, sub, threshold in (
            ("F", "Figure of merit F (%)", "figure of merit", source, THRESHOLD),
            ("P_mm", "Peak tracking error P (mm)", "peak tracking error", nested, None)):
        if not len(sub["system"]):
            continue
        head = f"{title}: {what}" + (median if value == "F" else "")
        chart: Chart | Charts
        if keyed and not lines:
            chart = chart_per_system(sub, value, ylabel, head, threshold)
        elif keyed:
            shown, group, held = plottable(sub, ["system", *lines[1:]], value, per_system=False)
            chart = chart_versus_parameter(shown, lines[0], value, ylabel, head + held, threshold, group)
        elif not lines:
            chart = chart_versus_frequency(sub, value, ylabel, head, threshold, paper=paper, paper_label=label)
        else:
            shown, group, held = plottable(sub, ["system", *lines], value)
            if len(group) > 1:
                chart = panels_versus_frequency(shown, value, ylabel, head, group[1:], threshold, held)
            else:  # the one parameter has too many values: held at one, a line per system
                chart = chart_versus_frequency(shown, value, ylabel, head + held, threshold)
        charts.append(("merit" if value == "F" else "peak_error", chart))
    return charts


def plottable(df: pd.DataFrame, group: list[str], value: str = "F",
              per_system: bool = True) -> tuple[pd.DataFrame, list[str], str]:
    """At most :data:`MAX_LINES` lines for each system (``per_system``, a panel each; else in all): the last
    parameters of ``group`` (after the system)
    are held at one value until the lines fit, the value with the most runs that have a ``value`` (the
    first of those: a value where the loops are unstable shows nothing); returns the rows to plot, the
    grouping and a note for the title (the full table is in the CSV)."""
    held: list[str] = []
    group = list(group)
    systems = max(df["system"].nunique(), 1) if per_system else 1
    while len(group) > 1 and (df.groupby(group, sort=False).ngroups + systems - 1) // systems > MAX_LINES:
        p = group.pop()
        counts = df[value].notna().groupby(df[p], sort=False).sum()
        v = counts.index[int(np.argmax(counts.to_numpy()))]
        df = df[df[p] == v]
        held.append(param_value(p, v))
    return df, group, (f"\n({', '.join(reversed(held))}; all in runs.csv)" if held else "")
