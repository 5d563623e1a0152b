"""Robustness: the distribution of F and P over a Monte Carlo spec's samples (``samples:``)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from nestedctl.analyses.base import Base, Findings, Options, Sweep, figure, table
from nestedctl.analyses.runs import point_keys
from nestedctl.charts import THRESHOLD, plot_robustness
from nestedctl.spec import Experiment

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def robustness_frame(runs: pd.DataFrame, params: Sequence[str]) -> pd.DataFrame:
    """Per system and frequency (and listed parameter), the distribution of F and P over the samples."""
    keys = [*params, "system", *point_keys(runs)]
    grouped = runs.groupby(keys, sort=False, dropna=False)  # (a reference without a frequency: NaN)
    out = grouped.size().rename("samples").reset_index()
    for col, name in (("F", "F"), ("P_mm", "P_mm")):
        stats = grouped[col].agg(["min", "mean", "max"]).reset_index(drop=True)
        out[f"{name}_min"], out[f"{name}_mean"], out[f"{name}_max"] = stats["min"], stats["mean"], stats["max"]
        q = grouped[col].quantile(np.array(QUANTILES)).unstack().reset_index(drop=True)
        for p in QUANTILES:
            out[f"{name}_q{round(100 * p):02d}"] = q[p].to_numpy()
    out["share_F_ge_95"] = grouped["F"].apply(lambda s: float((s >= THRESHOLD).mean())).to_numpy()
    return out.round(4)




def medians(sweep: Sweep) -> pd.DataFrame:
    """The runs' table of a Monte Carlo spec's medians (F and P at each point: their medians over the
    samples; steady where every sample is), for the paper's layout and the figures."""
    robust = summary(sweep)
    df, listed = sweep.runs, sweep.spec.swept
    med = robust.rename(columns={"F_q50": "F", "P_mm_q50": "P_mm"})
    med["steady"] = df.groupby([*listed, "system", *point_keys(df)], sort=False,
                               dropna=False)["steady"].all().to_numpy()
    return med


def summary(sweep: Sweep) -> pd.DataFrame:
    """:func:`robustness_frame` of the sweep (computed once)."""
    return sweep.shared("robustness", lambda: robustness_frame(sweep.runs, sweep.spec.swept))


class Robustness(Base):
    """robustness.csv (:func:`robustness_frame`) and robustness.png, for a spec with ``samples``."""

    name = "robustness"

    @classmethod
    def applies(cls, spec: Experiment, options: Options) -> bool:
        return bool(spec.samples)

    def finish(self, sweep: Sweep) -> Findings:
        runs, title = sweep.runs, f"{self.spec.name}: F over {self.spec.samples} samples"
        return Findings([table("robustness", summary(sweep)),
                         figure("robustness", lambda path: plot_robustness(runs, path, title))])
