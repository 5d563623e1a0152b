"""The usable bandwidth (F >= 95 %) of each system at each parameter point of a swept spec."""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from nestedctl.analyses.base import Base, Findings, Options, Sweep, figure, periodic, table
from nestedctl.charts import THRESHOLD, chart_versus_parameter
from nestedctl.spec import Experiment


def usable_bandwidth(freqs: Sequence[float], merit: Sequence[float], threshold: float = THRESHOLD) -> float:
    """Highest tested frequency up to which every F is >= threshold (0 if the first is below; a run with
    no F, an unstable loop, ends it too)."""
    bw = 0.0
    for f, m in sorted(zip(freqs, merit, strict=True)):
        if not m >= threshold:
            break
        bw = f
    return bw


def bandwidth_frame(runs: pd.DataFrame, params: Sequence[str]) -> pd.DataFrame:
    """Usable bandwidth (Hz, 95 % threshold) of each system at each parameter point."""
    rows = []
    keys = [*params, "system"]
    for key, sub in runs.groupby(keys, sort=False):
        vals = key if isinstance(key, tuple) else (key,)
        rows.append({**dict(zip(keys, vals, strict=True)),
                     "bandwidth_hz": usable_bandwidth(list(sub["freq_hz"]), list(sub["F"]))})
    return pd.DataFrame(rows)




def frame_of(sweep: Sweep) -> pd.DataFrame:
    """:func:`bandwidth_frame` of the sweep at its varied parameters (computed once)."""
    return sweep.shared("bandwidth", lambda: bandwidth_frame(sweep.runs, sweep.spec.varied))


class Bandwidth(Base):
    """bandwidth.csv (:func:`bandwidth_frame`) of a spec that varies parameters (sine references, no
    samples), and bandwidth.png against the parameter when there is one."""

    name = "bandwidth"

    @classmethod
    def applies(cls, spec: Experiment, options: Options) -> bool:
        return bool(spec.varied) and not spec.samples

    def finish(self, sweep: Sweep) -> Findings:
        if not periodic(sweep.runs):  # a usable bandwidth needs frequencies
            return Findings()
        bw, params = frame_of(sweep), self.spec.varied
        found = Findings([table("bandwidth", bw)])
        if len(params) == 1:
            found.artifacts.append(figure("bandwidth", chart_versus_parameter(
                bw, params[0], "bandwidth_hz", "Usable bandwidth (Hz), F >= 95 %",
                f"{self.spec.name}: usable bandwidth against {params[0]}")))
        return found
