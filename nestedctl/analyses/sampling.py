"""The sampling study: beside each sampled run, the same loop under the continuous controller (its F and
the loss in runs.csv), and, where the spec sweeps ``controller.sample_period``, the sample period at which
each system loses F (sampling.csv, sampling_summary.csv, sampling.md and the figures)."""

from __future__ import annotations

import collections
from collections.abc import Sequence

import pandas as pd

from nestedctl import studies
from nestedctl.analyses.base import Base, Findings, Options, Sweep, figure, md, table, text
from nestedctl.batch import Run, RunResult
from nestedctl.spec import Experiment


class Sampling(Base):
    """The continuous twins (:func:`nestedctl.studies.continuous_twins`) of a spec on the rig, and the
    sampling tables of one that sweeps the sample period (no samples)."""

    name = "sampling"

    def __init__(self, spec: Experiment, options: Options) -> None:
        super().__init__(spec, options)
        self.of: collections.deque[list[int]] = collections.deque()  # per block handed out: its twins' indices

    @classmethod
    def applies(cls, spec: Experiment, options: Options) -> bool:
        return studies.on_the_rig(spec)

    def extra_runs(self, runs: Sequence[Run]) -> list[Run]:
        twins, of = studies.continuous_twins(runs)
        self.of.append(of if twins else [])
        return twins

    def join(self, frame: pd.DataFrame, extra: Sequence[RunResult]) -> pd.DataFrame:
        of = self.of.popleft()
        return studies.with_continuous(frame, extra, of) if of else frame

    def finish(self, sweep: Sweep) -> Findings:
        spec, df = self.spec, sweep.runs
        if studies.PERIOD not in spec.swept or spec.samples:
            return Findings()
        samp = studies.sampling_frame(df, spec.swept)
        summary = studies.sampling_summary(samp)
        losses = " and ".join(f"{x:g}" for x in studies.LOSSES)
        report = (f"# {spec.name}: the first sample period at which any system loses F\n\n"
                  "Over the systems and frequencies of the spec; inf: not within the swept periods.\n\n"
                  + md(summary, general=list(summary.columns))
                  + f"\n## {spec.name}: the sample period at which F loses {losses} point\n\n"
                  "F_continuous: the same loop under the continuous controller; worst_loss: the largest loss over "
                  "the stable swept periods (negative: sampling raised F); inf: not reached in the grid; "
                  "T_unstable_ms: the first swept period at which the loop is unstable.\n\n"
                  + md(samp, general=[c for c in samp.columns if c.startswith("T_")]))
        return Findings([table("sampling", samp), table("sampling_summary", summary), text("sampling", report),
                         *(figure(name, draw) for name, draw in studies.sampling_figures(df, spec.swept, spec.name))])
