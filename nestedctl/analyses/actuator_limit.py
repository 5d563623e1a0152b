"""The actuator limit: over a swept ``actuator.u_max``, the largest limit at which F has dropped by
:data:`DROP` point from the same loop without a limit (actuator_limit.csv, .md)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from nestedctl.analyses.base import Base, Block, Findings, Options, Sweep, md, table, text
from nestedctl.analyses.runs import point_keys
from nestedctl.batch import Run
from nestedctl.blocks import IDEAL
from nestedctl.spec import Experiment

KEY = "actuator.u_max"
#: The drop of F (points) from the unlimited loop that marks the limit.
DROP = 1.0


def unlimited(run: Run) -> Run:
    """``run`` without the actuator's limit (its label without ``actuator.u_max``)."""
    hw = dataclasses.replace(run.hardware, u_max=None)
    return dataclasses.replace(run, hardware=IDEAL if hw == IDEAL else hw,
                               label=tuple((k, v) for k, v in run.label if k != KEY))


def limit_frame(runs: pd.DataFrame, params: Sequence[str]) -> pd.DataFrame:
    """Per system, reference and the other varied values: F without a limit, the largest swept u_max (V)
    whose F is at least :data:`DROP` point below it (NaN: none; an unstable run, F empty, counts as a
    drop) and F there."""
    keys = [*(p for p in params if p != KEY), "system", *point_keys(runs)]
    rows = []
    for key, sub in runs.groupby(keys, sort=False, dropna=False):
        sub = sub.sort_values(KEY, ascending=False)
        row: dict[str, Any] = dict(zip(keys, key if isinstance(key, tuple) else (key,), strict=True))
        row["F_unlimited"] = float(sub["F_unlimited"].iloc[0])
        dropped = sub[~(sub["F"] > row["F_unlimited"] - DROP)]
        row["u_max_limit_V"] = float(dropped[KEY].iloc[0]) if not dropped.empty else math.nan
        row["F_at_limit"] = float(dropped["F"].iloc[0]) if not dropped.empty else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


class ActuatorLimit(Base):
    """For a spec that sweeps ``actuator.u_max`` (no samples): each run's unlimited twin simulated beside
    it, and the limit table (:func:`limit_frame`)."""

    name = "actuator limit"

    def __init__(self, spec: Experiment, options: Options) -> None:
        super().__init__(spec, options)
        self.of: list[list[int]] = []  # per block handed out: each run's twin
        self.f_unlimited: list[np.ndarray] = []  # per block consumed: each run's twin's F

    @classmethod
    def applies(cls, spec: Experiment, options: Options) -> bool:
        return KEY in spec.varied and not spec.samples

    def extra_runs(self, runs: Sequence[Run]) -> list[Run]:
        twins: list[Run] = []
        index: dict[tuple[Any, ...], int] = {}
        of = []
        for run in runs:  # the runs that differ only in u_max share one twin
            twin = unlimited(run)
            key = (id(run.design), id(run.friction), id(run.signal), run.system, run.plant_alpha, run.plant_beta,
                   run.freq, run.amplitude, run.step, run.duration, run.settling, run.window, run.on_unstable,
                   twin.hardware, twin.label)
            if key not in index:
                index[key] = len(twins)
                twins.append(twin)
            of.append(index[key])
        self.of.append(of)
        return twins

    def consume(self, block: Block) -> None:
        twins, of = block.extra[self.name], self.of.pop(0)
        self.f_unlimited.append(np.array([twins[i].F for i in of], dtype=float))

    def finish(self, sweep: Sweep) -> Findings:
        runs = sweep.runs.assign(F_unlimited=np.round(np.concatenate(self.f_unlimited), 4))
        limits = limit_frame(runs, self.spec.varied)
        report = (f"# {self.spec.name}: the actuator limit at which F drops by {DROP:g} point\n\n"
                  f"F_unlimited: the same loop without a limit; u_max_limit_V: the largest swept {KEY} whose F "
                  f"is at least {DROP:g} point below it (nan: none; an unstable loop counts); F_at_limit: F "
                  "there.\n\n" + md(limits, general=["u_max_limit_V"]))
        return Findings([table("actuator_limit", limits), text("actuator_limit", report)],
                        results={"actuator_limit": limits})
