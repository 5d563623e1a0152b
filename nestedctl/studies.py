"""What the rig does to a design: the analyses a sweep adds when it sweeps the rig's keys.

- **Sample period** (``controller.sample_period`` swept): each run's F beside the same loop with
  the continuous controller (run alongside, not listed in runs.csv), the loss in points, and the
  sample period at which each system loses 0.1 and 1 point of F (:func:`sampling_frame`), with the
  figure of F against T (:func:`plot_sampling`).
- **Belt** (``plant.belt`` given): the least damped mode of each linearized loop, its damping
  ratio and frequency, at every design point (:func:`belt_modes`), so that a study sees where the
  inner loop starts to excite the resonance, and the figure of that damping against the swept
  parameter.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from nestedctl import blocks
from nestedctl.batch import Run, RunResult
from nestedctl.charts import param_label, param_value
from nestedctl.figures import SYSTEM_STYLES, save_figure, subplots
from nestedctl.friction import viscous_slope
from nestedctl.spec import Experiment

PERIOD = "controller.sample_period"
#: Losses of F (points) whose sample period the sampling table reports.
LOSSES = (0.1, 1.0)
SYSTEM_COLOURS = {k: str(v["color"]) for k, v in SYSTEM_STYLES.items()}


def continuous_twins(runs: Sequence[Run]) -> tuple[list[Run], list[int]]:
    """The continuous-controller twin of every sampled run (the same plant, belt and saturation), each
    distinct twin once; returns the twins and, per run, its twin's index (-1 for a continuous run, and for
    a discrete design, which has no continuous controller)."""
    twins: list[Run] = []
    index: dict[tuple[Any, ...], int] = {}
    of: list[int] = []
    for run in runs:
        hw = run.hardware
        if hw.sample_period is None or blocks.is_discrete(run.design):  # (a discrete design has none)
            of.append(-1)
            continue
        cont = dataclasses.replace(hw, sample_period=None, method="zoh", delay=0, dac=None,
                                   position_resolution=None, velocity="ideal", velocity_tau=None,
                                   noise_position=0.0, noise_velocity=0.0)
        twin = dataclasses.replace(run, hardware=blocks.IDEAL if cont == blocks.IDEAL else cont,
                                   label=tuple((k, v) for k, v in run.label if not k.startswith(("controller.",
                                                                                                "sensors.",
                                                                                                "actuator.dac"))))
        key = (id(run.design), run.system, run.plant_alpha, run.plant_beta, id(run.friction), run.freq,
               run.amplitude, run.step, run.duration, twin.hardware, twin.label)
        if key not in index:
            index[key] = len(twins)
            twins.append(twin)
        of.append(index[key])
    return twins, of


def with_continuous(df: pd.DataFrame, twins: Sequence[RunResult], of: Sequence[int]) -> pd.DataFrame:
    """``df`` (one row per run, in run order) with the continuous twin's F and the loss ``F_cont - F``."""
    out = df.copy()
    f_cont = np.array([twins[i].F if i >= 0 else np.nan for i in of])
    out["F_continuous"] = np.round(f_cont, 4)
    out["F_loss"] = np.round(f_cont - out["F"].to_numpy(), 4)
    return out


def _threshold(periods: np.ndarray, loss: np.ndarray, level: float) -> float:
    """The sample period (s) at which the loss first reaches ``level``: linear between the grid points,
    from a loss of 0 at T = 0 (the continuous controller); ``inf`` when the grid never reaches it."""
    t_prev, l_prev = 0.0, 0.0
    for t, v in zip(periods, loss, strict=True):
        if math.isnan(v):  # unstable: every loss is reached by then
            return float(t)
        if v >= level:
            return float(t_prev + (t - t_prev) * (level - l_prev) / (v - l_prev)) if v > l_prev else float(t)
        t_prev, l_prev = float(t), float(v)
    return math.inf


def sampling_frame(df: pd.DataFrame, params: Sequence[str]) -> pd.DataFrame:
    """Per system, frequency and the other swept values: the continuous F, the loss at the largest T,
    and the sample period (ms) at which F has lost each of :data:`LOSSES` points (inf: not in the grid)."""
    others = [p for p in params if p != PERIOD]
    keys = [*others, "system", *_point(df)]
    rows = []
    for key, sub in df.groupby(keys, sort=False, dropna=False):  # (a reference without a frequency: NaN)
        sub = sub.sort_values(PERIOD)
        periods, loss = sub[PERIOD].to_numpy(float), sub["F_loss"].to_numpy(float)
        row = dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True))
        row["F_continuous"] = float(sub["F_continuous"].iloc[0])
        stable = ~np.isnan(loss)
        row["worst_loss"] = float(np.max(loss[stable])) if stable.any() else math.nan
        for level in LOSSES:
            row[f"T_loss_{level:g}_ms"] = round(1000.0 * _threshold(periods, loss, level), 3)
        row["T_unstable_ms"] = round(1000.0 * float(periods[~stable][0]), 3) if (~stable).any() else math.inf
        rows.append(row)
    return pd.DataFrame(rows)


def _point(df: pd.DataFrame) -> list[str]:
    """The columns naming a row's reference: ``freq_hz``, after ``reference`` for runs keyed by it."""
    return ["reference", "freq_hz"] if "reference" in df.columns else ["freq_hz"]


def _where(row: Any) -> str:
    """A row's reference in words: ``0.5 Hz``, or its ``reference`` (a step, ...)."""
    if "reference" in row.index and isinstance(row["reference"], str):
        return str(row["reference"])
    return f"{float(row['freq_hz']):g} Hz"


#: Line styles of the values of a second parameter (as many as the methods of discretization, and more).
STYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (8, 2)), (0, (1, 3)), (0, (4, 2, 1, 2)))


def _look(system: str, i: int, n: int) -> dict[str, Any]:
    """The ``i``-th of ``n`` lines of ``system``: the system's colour, marker and width
    (:data:`nestedctl.figures.SYSTEM_STYLES`: the later systems, drawn on top, thinner), a line style of its
    own, the earlier values wider still, so that lines which coincide stay visible one inside the other."""
    base = SYSTEM_STYLES.get(system, {"color": "k", "marker": "o", "lw": 1.4, "ms": 4.5})
    share = (n - 1 - i) / max(n - 1, 1)
    return {"color": base["color"], "marker": base["marker"], "ls": STYLES[i % len(STYLES)],
            "lw": round(float(base["lw"]) * (0.6 + 0.5 * share), 3),
            "ms": round(float(base["ms"]) * (0.7 + 0.4 * share), 3), "mfc": base.get("mfc")}


def _legend_beside(ax: Any, **kwargs: Any) -> None:
    """The legend outside the axes, on their right: it covers no data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, **kwargs)


def _figure(n_panels: int, width: float = 5.2, height: float = 4.2) -> tuple[Any, Any]:
    fig, axes = subplots(1, n_panels, figsize=(width * n_panels, height), squeeze=False, sharey=False)
    return fig, axes[0]


def plot_sampling(df: pd.DataFrame, params: Sequence[str], path: Path, title: str, styled_by: str | None,
                  fixed: dict[str, Any]) -> None:
    """F against the sample period, as the change from the continuous controller's F (points, a symlog
    axis: the 0.1- and 1-point losses are the dotted lines): a panel per frequency, a colour per system, a
    line style per value of ``styled_by`` (the other swept parameters held at ``fixed``); an unstable
    loop is a cross on the bottom edge."""
    sub = df
    for k, v in fixed.items():
        sub = sub[sub[k] == v]
    point = "reference" if "reference" in sub.columns else "freq_hz"
    places = list(dict.fromkeys(sub[point])) if point == "reference" else sorted(set(sub["freq_hz"]))
    fig, axes = _figure(len(places), width=max(5.2, 9.0 / max(len(places), 1)))  # room for the title
    styles = list(dict.fromkeys(sub[styled_by])) if styled_by else [None]
    for ax, f in zip(axes, places, strict=True):
        at = sub[sub[point] == f]
        for system in SYSTEM_COLOURS:
            rows = at[at["system"] == system]
            if rows.empty:
                continue
            for i, value in enumerate(styles):
                line = rows if value is None else rows[rows[str(styled_by)] == value]
                line = line.sort_values(PERIOD)
                label = system if value is None else f"{system}, {str(styled_by).split('.')[-1]} {value}"
                look = _look(system, i, len(styles))
                ax.plot(1000 * line[PERIOD], -line["F_loss"], label=label, **look)
                bad = line[line["F"].isna()]
                if not bad.empty:
                    ax.plot(1000 * bad[PERIOD], np.full(len(bad), -30.0), "x", color=look["color"], ms=8, mew=2,
                            clip_on=False)
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=0.01)
        ax.set_ylim(-30.0, 30.0)
        for level in LOSSES:
            ax.axhline(-level, color="k", ls=":", lw=0.8)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel("sample period T (ms)")
        ax.set_ylabel("F − F(continuous controller) (points)")
        ax.set_title(f if point == "reference" else f"{f:g} Hz", fontsize=10)
        ax.grid(True, lw=0.3, which="major")
    _legend_beside(axes[-1], fontsize=7, ncol=1)
    fixed_text = ", ".join(f"{k.split('.')[-1]} {v}" for k, v in fixed.items())
    fig.suptitle(f"{title}{' (' + fixed_text + ')' if fixed_text else ''}; dotted: a loss of 0.1 and 1 point; "
                 "x: unstable", fontsize=10)
    save_figure(fig, path)


def sampling_figures(df: pd.DataFrame, params: Sequence[str], name: str) -> list[tuple[str, Callable[[Path], None]]]:
    """``sampling`` (the first method, styled by the delay or the next swept parameter) and, when the
    method is swept, ``sampling_methods`` (styled by method at the first value of the others): each a
    function drawing its figure into a path (:func:`plot_sampling`)."""
    others = [p for p in params if p != PERIOD]
    first = {p: df[p].iloc[0] for p in others}
    styled = next((p for p in others if p != "controller.method"), None)
    fixed = {k: v for k, v in first.items() if k != styled}
    figures: list[tuple[str, Callable[[Path], None]]] = [
        ("sampling", lambda path: plot_sampling(df, params, path, f"{name}: F against the sample period", styled,
                                                fixed))]
    if "controller.method" in others:
        held = {k: v for k, v in first.items() if k != "controller.method"}
        figures.append(("sampling_methods", lambda path: plot_sampling(
            df, params, path, f"{name}: the discretization methods", "controller.method", held)))
    return figures


def on_the_rig(spec: Experiment) -> bool:
    """Whether a spec gives the rig's keys (a belt, a sample period, or a discrete design): its sampled runs
    then get their continuous twins, its belts their loops' modes."""
    return any(k.startswith(("plant.belt.", "controller.sample_period")) and v != (None,)
               for k, v in spec.values.items()) or spec.design_period is not None


def belt_modes(runs: Sequence[Run], df: pd.DataFrame, params: Sequence[str],
               seen: set[tuple[Any, ...]] | None = None) -> pd.DataFrame:
    """The least damped mode of each run's linearized loop (friction at its viscous slope): damping
    ratio and frequency (Hz) for a continuous controller, |z| for a sampled one; one row per distinct
    parameter point and system (frequencies apart). ``seen``: the points and systems already given (by
    the earlier blocks of a streamed sweep), which it adds to."""
    rows = []
    seen = set() if seen is None else seen
    for run, (_, row) in zip(runs, df.iterrows(), strict=True):
        key = (*(row[p] for p in params), run.system)
        if key in seen:
            continue
        seen.add(key)
        hw = run.hardware
        plant = blocks.plant_block(run.plant_beta, hw.belt, hw.lag)
        ctrl = blocks.run_controller(run.system, run.design, hw.sample_period, hw.method)
        slope = np.full(len(plant.sites), viscous_slope(run.friction, run.plant_alpha))
        out: dict[str, Any] = {p: row[p] for p in params}
        out["system"] = run.system
        if hw.sample_period is None:
            z = blocks.loop_eigenvalues(plant, slope, ctrl)
            zeta = -z.real / np.abs(z)
            i = int(np.argmin(zeta))
            out.update(least_damping=round(float(zeta[i]), 4), mode_hz=round(float(abs(z[i]) / (2 * math.pi)), 3),
                       max_abs_z=np.nan)
        else:
            z = blocks.loop_eigenvalues(plant, slope, ctrl, hw.velocity, hw.velocity_tau, hw.delay)
            s = np.log(z.astype(complex)) / hw.sample_period  # the equivalent continuous poles
            zeta = -s.real / np.maximum(np.abs(s), 1e-300)
            i = int(np.argmin(zeta))
            out.update(least_damping=round(float(zeta[i]), 4), mode_hz=round(float(abs(s[i]) / (2 * math.pi)), 3),
                       max_abs_z=round(float(np.max(np.abs(z))), 6))
        rows.append(out)
    return pd.DataFrame(rows)


def plot_belt_modes(modes: pd.DataFrame, param: str, path: Path, title: str, styled_by: str | None = None) -> None:
    """The least damping ratio of each system's loop against a swept parameter (its unit on the axis), a
    colour and marker per system, a line style per value of ``styled_by``; the legend beside the axes."""
    fig, axes = _figure(1, 8.6, 4.4)
    ax = axes[0]
    values = list(dict.fromkeys(modes[styled_by])) if styled_by else [None]
    for system in SYSTEM_COLOURS:
        for i, value in enumerate(values):
            sub = modes[modes["system"] == system]
            if value is not None:
                sub = sub[sub[str(styled_by)] == value]
            sub = sub.sort_values(param)
            if sub.empty:
                continue
            label = system if value is None else f"{system}, {param_value(str(styled_by), value)}"
            ax.plot(sub[param], sub["least_damping"], label=label, **_look(system, i, len(values)))
    ax.axhline(0.0, color="k", lw=0.6)
    ax.axhline(0.1, color="k", ls=":", lw=0.8)
    ax.set_xlabel(param_label(param))
    ax.set_ylabel("least damping ratio of the loop (dimensionless)")
    ax.grid(True, lw=0.3)
    _legend_beside(ax, fontsize=7)
    fig.suptitle(title + " (dotted: 0.1; below 0: unstable)", fontsize=10)
    save_figure(fig, path)


def sampling_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per method and delay (the other swept values as they come): the first sample period (ms) at which
    any system loses 0.1 and 1 point at any frequency, which system that is, and the first unstable one."""
    keys = [c for c in ("controller.method", "controller.delay") if c in table.columns]
    rows = []
    groups: Any = table.groupby(keys, sort=False) if keys else [((), table)]
    for key, sub in groups:
        row = dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True))
        for level in LOSSES:
            col = f"T_loss_{level:g}_ms"
            values = sub[col].to_numpy(float)
            j = int(np.argmin(values))
            row[col] = float(values[j])
            row[f"first_{level:g}"] = (f"{sub['system'].iloc[j]} at {_where(sub.iloc[j])}"
                                       if math.isfinite(row[col]) else "none")
        unstable = sub[np.isfinite(sub["T_unstable_ms"].astype(float))]
        row["T_unstable_ms"] = float(unstable["T_unstable_ms"].min()) if not unstable.empty else math.inf
        row["unstable"] = ", ".join(dict.fromkeys(unstable.sort_values("T_unstable_ms")["system"])) or "none"
        rows.append(row)
    return pd.DataFrame(rows)


def belt_summary(modes: pd.DataFrame, bandwidth: pd.DataFrame | None) -> pd.DataFrame:
    """Per belt resonance and system: the fastest inner loop (smallest design.tsv) whose loop is stable,
    its least damping ratio and the usable bandwidth there (when the spec sweeps design.tsv)."""
    if "design.tsv" not in modes.columns:
        return pd.DataFrame()
    keys = [c for c in modes.columns if c.startswith("plant.belt.")] + ["system"]
    rows = []
    for key, sub in modes.groupby(keys, sort=False):
        row = dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True))
        stable = sub[sub["least_damping"] > 0].sort_values("design.tsv")
        row["fastest_stable_tsv"] = float(stable["design.tsv"].iloc[0]) if not stable.empty else math.nan
        row["least_damping_there"] = float(stable["least_damping"].iloc[0]) if not stable.empty else math.nan
        if bandwidth is not None and not stable.empty:
            at = bandwidth
            for k, v in row.items():
                if k in at.columns:
                    at = at[at[k] == v]
            at = at[at["design.tsv"] == row["fastest_stable_tsv"]]
            row["bandwidth_hz_there"] = float(at["bandwidth_hz"].iloc[0]) if not at.empty else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def plot_responses(results: Sequence[RunResult], path: Path, title: str) -> None:
    """Position of each run and each distinct reference-model output (black, once for the systems that
    share it) on one set of axes (a step response of the four systems), with the error below; each system
    its colour, width and line style (:data:`nestedctl.figures.SYSTEM_STYLES`), the legend beside."""
    fig, (top, bottom) = subplots(2, 1, figsize=(9.0, 6.0), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    models: list[tuple[Any, list[str]]] = []  # each distinct reference model once, with its systems
    for res in results:
        s = res.series
        if s is None:
            continue
        look = SYSTEM_STYLES.get(res.run.system, {"color": "k", "lw": 1.3, "ls": "-"})
        line = {"color": look["color"], "lw": look["lw"], "ls": look["ls"]}
        top.plot(s.t, s.y, label=f"{res.run.system}: F = {res.F:.2f} %, P = {res.P_mm:.2f} mm", **line)
        bottom.plot(s.t, 1000.0 * s.e, **line)
        for yr, names in models:
            if yr.shape == s.yr.shape and np.allclose(yr, s.yr, rtol=0.0, atol=1e-12 * max(1.0, float(np.max(
                    np.abs(yr))))):
                names.append(res.run.system)
                break
        else:
            models.append((s.yr, [res.run.system]))
    first = next(r for r in results if r.series is not None).series
    assert first is not None
    for (yr, names), ls in zip(models, (":", (0, (6, 3)), "-.", (0, (1, 1))), strict=False):
        who = names[0] if len(names) == 1 else "nested" if all(n.startswith("nested") for n in names) else \
            ", ".join(names)
        top.plot(first.t, yr, ls=ls, color="k", lw=1.0, label=f"reference model $y_r$ ({who})")
    top.plot(first.t, first.r, color="0.6", lw=0.8, label="reference r")
    top.set_ylabel("position y (m)")
    _legend_beside(top, fontsize=8)
    top.grid(True, lw=0.3)
    bottom.set_ylabel("error yr − y (mm)")
    bottom.set_xlabel("time (s)")
    bottom.grid(True, lw=0.3)
    fig.suptitle(title + " (coloured: positions; black: reference models)", fontsize=10)
    save_figure(fig, path)
