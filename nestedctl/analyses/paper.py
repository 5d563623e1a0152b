"""The paper's layout of a sweep (Table II's columns), its figures, and the comparison with the paper's
table and its claims."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from nestedctl.analyses.bandwidth import usable_bandwidth
from nestedctl.analyses.base import Base, Findings, Options, Sweep, figure, md, table, text
from nestedctl.analyses.robustness import medians
from nestedctl.analyses.runs import point_keys, score_words
from nestedctl.catalog import ARCHITECTURES, NESTED, PAPER_FREQS
from nestedctl.charts import sweep_charts
from nestedctl.spec import Experiment
from nestedctl.tables import load_paper_table


def _col(system: str) -> str:
    return system.replace("-", "_")


def paper_layout(runs: pd.DataFrame, params: Sequence[str] = ()) -> pd.DataFrame:
    """Pivot to the paper's Table II columns: F for the standard system; F and P for each nested variant.
    Runs keyed by their reference (a ``reference`` column: a step, a move, a file) keep it before the
    frequency, which is empty for them."""
    index = [*params, *point_keys(runs)]
    out = runs[index].drop_duplicates().sort_values(index).reset_index(drop=True)
    for system in ARCHITECTURES:
        sub = runs[runs["system"] == system]
        if sub.empty:
            continue
        keep = sub[[*index, "F", "P_mm", "steady"]].rename(columns={
            "F": f"F_{_col(system)}", "P_mm": f"P_{_col(system)}_mm", "steady": f"steady_{_col(system)}"})
        if system == "standard":
            keep = keep.drop(columns=[f"P_{_col(system)}_mm"])
        out = out.merge(keep, on=index, how="left")
    return out



def aim_of(aims: Mapping[str, float], qty: str, system: str) -> float | None:
    """A cell's aim (``outputs.aims``): its column's (``F_standard``), else its quantity's (``F``), else none."""
    column = f"F_{_col(system)}" if qty == "F" else f"P_{_col(system)}_mm"
    return aims.get(column, aims.get(qty))


def comparison(ours: pd.DataFrame, paper: pd.DataFrame, aims: Mapping[str, float] | None = None) -> pd.DataFrame:
    """Cell by cell: quantity, system, frequency, ours, paper, difference (ours - paper); with ``aims``
    (``outputs.aims``) each cell's aim (empty where none applies) and whether it is within it."""
    rows = []
    for col in paper.columns:
        if col == "freq_hz" or col not in ours.columns:
            continue
        qty = "F" if col.startswith("F_") else "P_mm"
        system = col[2:].removesuffix("_mm").replace("_", "-")
        for _, prow in paper.iterrows():
            match = ours[np.isclose(ours["freq_hz"], prow["freq_hz"])]
            if match.empty:
                continue
            mine = float(match[col].iloc[0])
            if not (math.isfinite(mine) and math.isfinite(float(prow[col]))):
                continue  # an empty cell of the table (or a cell we do not have): nothing to compare
            diff = mine - float(prow[col])
            row = {"quantity": qty, "system": system, "freq_hz": float(prow["freq_hz"]),
                   "ours": round(mine, 2), "paper": float(prow[col]), "difference": round(diff, 2)}
            if aims:
                aim = aim_of(aims, qty, system)
                row["aim"] = math.nan if aim is None else aim
                row["within"] = None if aim is None else bool(abs(diff) <= aim)
            rows.append(row)
    return pd.DataFrame(rows)


def aims_summary(comp: pd.DataFrame) -> dict[str, Any]:
    """How a comparison with aims went: the cells with an aim, those within, and each cell beyond it."""
    aimed = comp[comp["within"].notna()]
    beyond = aimed[~aimed["within"].astype(bool)]
    return {"cells": len(aimed), "within": int(aimed["within"].astype(bool).sum()),
            "beyond": [{"quantity": r.quantity, "system": r.system, "freq_hz": r.freq_hz, "difference": r.difference,
                        "aim": r.aim} for r in beyond.itertuples()]}


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims: ``holds`` is None when it cannot be evaluated (``detail`` says why)."""

    text: str
    holds: bool | None
    detail: str

    @property
    def status(self) -> str:
        return "cannot be evaluated" if self.holds is None else "checked" if self.holds else "FAILED"


#: The paper's tables whose claims are checked, by the name a spec compares with.
CLAIM_TABLES: dict[str, str] = {"table2": "Table II", "table3": "Table III"}


def claims_skipped(spec: Experiment) -> str | None:
    """Why the paper's claims about its table do not apply to ``spec`` (None when they do): they are
    checked only for a spec that compares with table2 or table3, at the paper's frequencies, with all
    four systems and no swept or drawn parameter."""
    if spec.compare not in CLAIM_TABLES:
        return (f"the spec compares with {spec.compare}, and the claims are about Table II and Table III"
                if spec.compare else "the spec does not compare with the paper's Table II or III (outputs.compare)")
    if spec.varied:
        return f"the spec varies {', '.join(spec.varied)}, and the claims are about one plant"
    if sorted(spec.freqs) != sorted(PAPER_FREQS):
        return "the spec's frequencies are not the paper's (" + ", ".join(f"{f:g}" for f in PAPER_FREQS) + " Hz)"
    if set(spec.systems) != set(ARCHITECTURES):
        return "the spec does not simulate all four systems"
    return None


def _in_paper_layout(table: pd.DataFrame) -> pd.DataFrame | None:
    """``table`` sorted by frequency when it holds every system's F and P at the paper's frequencies."""
    need = ["F_standard"] + [f"F_{_col(s)}" for s in NESTED] + [f"P_{_col(s)}_mm" for s in NESTED]
    if any(c not in table.columns for c in need) or len(table) != len(PAPER_FREQS):
        return None
    t = table.sort_values("freq_hz")
    if not all(math.isclose(a, b) for a, b in zip(t["freq_hz"], PAPER_FREQS, strict=True)):
        return None
    return t


def _shared_claims(t: pd.DataFrame) -> list[Claim]:
    """What Table II and Table III both show: the usable bandwidths, the ranking up to 1.5 Hz and
    P(reduced) < P(observer)."""
    f = list(t["freq_hz"])
    bw = usable_bandwidth(f, list(t["F_standard"]))
    claims = [Claim("with a 95% threshold, the standard system's usable bandwidth is 0.5 Hz",
                    math.isclose(bw, 0.5), f"standard: {bw:g} Hz")]
    bws = {s: usable_bandwidth(f, list(t[f"F_{_col(s)}"])) for s in NESTED}
    claims.append(Claim("every nested variant's usable bandwidth is 1.5 Hz (three-fold)",
                        all(math.isclose(b, 1.5) for b in bws.values()),
                        ", ".join(f"{s}: {b:g} Hz" for s, b in bws.items())))
    low = t[t["freq_hz"] <= 1.5 + 1e-9]
    order = ((low["F_nested_reduced"] >= low["F_nested_observer"])
             & (low["F_nested_observer"] >= low["F_nested_measured"])
             & (low["F_nested_measured"] > low["F_standard"]))
    bad = [f"{x:g} Hz" for x, ok in zip(low["freq_hz"], order, strict=True) if not ok]
    claims.append(Claim("for every frequency up to 1.5 Hz: F(reduced) >= F(observer) >= F(measured) > F(standard)",
                        not bad, "fails at " + ", ".join(bad) if bad else "at every frequency"))
    pbad = [f"{x:g} Hz" for x, a, b in zip(t["freq_hz"], t["P_nested_reduced_mm"], t["P_nested_observer_mm"],
                                           strict=True) if not a < b]
    claims.append(Claim("P(reduced) < P(observer) at every frequency", not pbad,
                        "fails at " + ", ".join(pbad) if pbad else "at every frequency"))
    return claims


def paper_claims(table: pd.DataFrame, runs: pd.DataFrame | None = None, compare: str = "table2") -> list[Claim]:
    """The paper's claims about its ``compare`` table (:data:`CLAIM_TABLES`), checked on a table in its
    layout at the paper's frequencies (an empty list for any other table); Table III's include the
    plant input of Figs. 10 and 11, read from ``runs`` (runs.csv's u_peak_V). A claim that cannot be
    evaluated (a zero peak error to divide by, say) has ``holds = None``."""
    t = _in_paper_layout(table)
    if t is None:
        return []
    label = CLAIM_TABLES[compare]
    if not np.all(np.isfinite(t[[c for c in t.columns if c.startswith(("F_", "P_"))]].to_numpy(dtype=float))):
        return [Claim(f"the paper's claims about {label}", None, "cannot be evaluated: the table has missing cells")]
    if compare == "table3":
        return _hardware_claims(t, runs)
    claims = _shared_claims(t)
    first = t.iloc[0]
    claim = (f"at {first['freq_hz']:g} Hz the reduced-order observer cuts the peak error of x3-measured by at "
             "least 35%")
    measured = float(first["P_nested_measured_mm"])
    if measured > 0:
        cut = 1.0 - float(first["P_nested_reduced_mm"]) / measured
        claims.append(Claim(claim, bool(cut >= 0.35), f"cut by {100 * cut:.1f}%"))
    else:
        claims.append(Claim(claim, None, f"cannot be evaluated: x3-measured's peak error is {measured:g} mm, "
                                        "nothing to cut (a plant without friction?)"))
    return claims


#: Sec. IV's figures at 0.5 Hz (F, %) and how close a model of the rig should come (points).
HARDWARE_F_AT_HALF_HZ: dict[str, tuple[float, float]] = {"standard": (96.67, 0.5), "nested-reduced": (99.97, 0.05)}
#: The plant input's axes in Figs. 10 (standard) and 11 (nested reduced) at 0.5 Hz (V): the input stays within.
HARDWARE_INPUT_AXES: dict[str, float] = {"standard": 0.5, "nested-reduced": 1.0}


def _hardware_claims(t: pd.DataFrame, runs: pd.DataFrame | None) -> list[Claim]:
    """Sec. IV's statements about the hardware: the F of Figs. 10 and 11, the bandwidths, the ranking,
    P(reduced) < P(observer), and the plant input that Figs. 10 and 11 draw."""
    half = t[np.isclose(t["freq_hz"], 0.5)].iloc[0]
    got = {s: float(half[f"F_{_col(s)}"]) for s in HARDWARE_F_AT_HALF_HZ}
    claims = [Claim("at 0.5 Hz, F = 96.67% (standard, Fig. 10) within 0.5 point and 99.97% (nested reduced, "
                    "Fig. 11) within 0.05", all(abs(got[s] - f) <= tol for s, (f, tol) in
                                                HARDWARE_F_AT_HALF_HZ.items()),
                    ", ".join(f"{s}: {got[s]:.2f}%" for s in got))]
    claims += _shared_claims(t)
    text = ("at 0.5 Hz the plant input stays within the axes of Fig. 10 (0.5 V, standard) and Fig. 11 (1 V, "
            "nested reduced)")
    peaks = {} if runs is None or "u_peak_V" not in runs.columns else {
        s: float(runs.loc[(runs["system"] == s) & np.isclose(runs["freq_hz"], 0.5), "u_peak_V"].iloc[0])
        for s in HARDWARE_INPUT_AXES}
    if not peaks:
        claims.append(Claim(text, None, "cannot be evaluated: no peak input in the runs"))
    else:
        claims.append(Claim(text, all(peaks[s] <= v for s, v in HARDWARE_INPUT_AXES.items()),
                            ", ".join(f"{s}: peak {peaks[s]:.2f} V" for s in peaks)))
    return claims


def score_note(spec: Experiment) -> str:
    """The tables' statement of what F and P are scored from, for a spec scored from the measured position
    (``outputs.score: measured``; :func:`nestedctl.analyses.runs.score_words`); empty for the default, the
    true position (the tables have always meant it)."""
    if spec.score != "measured":
        return ""
    sampled = spec.design_period is not None or any(
        v is not None for v in spec.values.get("controller.sample_period", (None,)))
    sides = spec.values.get("plant.belt.measure", ("cart",)) if "plant.belt.f_res" in spec.values else ("cart",)
    words = " / ".join(dict.fromkeys(score_words("measured", sampled, str(side)) for side in sides))
    return (f"Scored from the {words}, as the rig's own log would score it (outputs.score: measured), "
            "not from the true cart position.\n\n")


def table_markdown(table: pd.DataFrame, spec: Experiment) -> str:
    if spec.samples:
        spec_note = f"Medians over {spec.samples} random samples (seed {spec.seed}); see robustness.csv.\n\n"
    else:
        spec_note = ""
    shown = table[[c for c in table.columns if not c.startswith("steady_")
                   and not (c == "freq_hz" and "reference" in table.columns and table[c].isna().all())]]
    unsteady = [c for c in table.columns if c.startswith("steady_") and not table[c].all()]
    note = ""
    if unsteady:
        where = []
        for c in unsteady:
            rows = table.loc[~table[c].astype(bool)]
            freqs = ", ".join(rows["reference"] if "reference" in table.columns else
                              (f"{f:g} Hz" for f in rows["freq_hz"]))
            where.append(f"{c.removeprefix('steady_')} at {freqs}")
        note = ("\nNot periodic (F changes by more than 0.1 point between the last two periods): "
                + ", ".join(where) + ".\n")
    return (f"# {spec.name}: figure of merit F (%) and peak error P (mm)\n\n{spec.description}\n\n"
            + score_note(spec) + spec_note + md(shown) + note)


def comparison_markdown(comp: pd.DataFrame, claims: Sequence[Claim], spec: Experiment) -> str:
    lines = [f"# {spec.name}: ours vs the paper ({spec.compare})", "", spec.description, ""]
    if score_note(spec):
        lines += [score_note(spec).strip(), ""]
    if claims:
        lines += ["## The paper's claims", ""]
        lines += [f"- [{'x' if c.holds else ' '}] {c.text} — "
                  f"{'holds' if c.holds else 'FAILS' if c.holds is False else 'cannot be evaluated'} ({c.detail})"
                  for c in claims]
        lines.append("")
    lines += ["## Cell by cell (difference = ours − paper)", ""]
    for system in dict.fromkeys(comp["system"]):
        sub = comp[comp["system"] == system]
        wide = sub.pivot_table(index="freq_hz", columns="quantity", values=["ours", "paper", "difference"])
        cols = [(k, q) for q in dict.fromkeys(sub["quantity"]) for k in ("ours", "paper", "difference")]
        wide = wide.loc[:, cols]
        wide.columns = [f"{q.replace('_mm', ' (mm)')} {k}" for k, q in cols]
        lines += [f"### {system}", "", md(wide.reset_index())]
    if spec.aims and "within" in comp.columns:
        lines += aims_markdown(comp, spec.aims)
    lines += ["## Largest differences", ""]
    for (system, qty), sub in comp.groupby(["system", "quantity"], sort=False):
        i = sub["difference"].abs().to_numpy().argmax()
        row = sub.iloc[int(i)]
        unit = " mm" if qty == "P_mm" else " points"
        lines.append(f"- {str(qty).removesuffix('_mm')} of {system}: {row['difference']:+.2f}{unit} at "
                     f"{row['freq_hz']:g} Hz ({row['ours']:.2f} vs {row['paper']:.2f})")
    lines.append("")
    return "\n".join(lines)


def aims_markdown(comp: pd.DataFrame, aims: Mapping[str, float]) -> list[str]:
    """The comparison's section on ``outputs.aims``: the aims, how many cells are within, each one beyond."""
    summary = aims_summary(comp)
    unit = {"F": " points", "P_mm": " mm"}
    given = ", ".join(f"{k} {v:g}{unit.get(k, unit['F'] if k.startswith('F_') else unit['P_mm'])}"
                      for k, v in aims.items())
    lines = ["## Against the aims", "",
             f"Aims (outputs.aims; a column's before its quantity's): |ours − paper| within {given}. "
             f"{summary['within']} of {summary['cells']} cells are within their aims.", ""]
    if summary["beyond"]:
        lines += ["Beyond their aims:", ""]
        lines += [f"- {b['quantity'].removesuffix('_mm')} of {b['system']} at {b['freq_hz']:g} Hz: "
                  f"{b['difference']:+.2f}{unit[b['quantity']]} (aim {b['aim']:g})" for b in summary["beyond"]]
        lines.append("")
    return lines


class PaperLayout(Base):
    """runs.csv, the paper's layout (table.csv / .md: the medians of a Monte Carlo spec), merit.png and
    peak_error.png, and, for a spec that compares with a paper's table, comparison.csv / .md with the
    paper's claims (in manifest.json too). Hands back ``table``, ``comparison`` and ``claims``."""

    name = "paper layout"

    def __init__(self, spec: Experiment, options: Options) -> None:
        super().__init__(spec, options)
        self.paper = (load_paper_table(spec.compare, spec.path.parent if spec.path else None)
                      if spec.compare else None)

    @classmethod
    def applies(cls, spec: Experiment, options: Options) -> bool:
        return True

    def finish(self, sweep: Sweep) -> Findings:
        spec, df, paper = self.spec, sweep.runs, self.paper
        params, listed = spec.varied, spec.swept
        med = medians(sweep) if spec.samples else None
        label = {"table2": "Table II", "table3": "Table III"}.get(spec.compare or "", str(spec.compare))
        median = " (median over the samples)" if spec.samples else ""
        charts = sweep_charts(med if med is not None else df, list(listed if med is not None else params),
                              spec.name, median, paper if not params else None, label)
        tab = paper_layout(med, listed) if med is not None else paper_layout(df, params)
        comp = comparison(tab, paper, spec.aims) if paper is not None and not params else None
        claims = paper_claims(tab, df, spec.compare or "table2") if claims_skipped(spec) is None else []
        artifacts = [figure(name, chart) for name, chart in charts]
        artifacts += [table("runs", df), table("table", tab), text("table", table_markdown(tab, spec))]
        if comp is not None:
            artifacts += [table("comparison", comp), text("comparison", comparison_markdown(comp, claims, spec))]
        scored: dict[str, Any] = {"scored_from": score_note(spec).strip()} if score_note(spec) else {}
        if comp is not None and spec.aims:
            scored["aims"] = {"given": dict(spec.aims), **aims_summary(comp)}
        return Findings(artifacts, {"claims": [{"claim": c.text, "holds": c.holds, "detail": c.detail}
                                               for c in claims], **scored},
                        {"table": tab, "comparison": comp, "claims": claims})
