"""The belt study: the least damped mode of each linearized loop on a belt (belt_modes.csv, .png) and the
fastest stable inner loop on each belt (belt_summary.csv, .md)."""

from __future__ import annotations

from typing import Any

import pandas as pd

from nestedctl import studies
from nestedctl.analyses import bandwidth
from nestedctl.analyses.base import Base, Block, Findings, Options, Sweep, figure, md, periodic, table, text
from nestedctl.spec import Experiment


class BeltModes(Base):
    """The loops' modes of the runs on a belt (:func:`nestedctl.studies.belt_modes`), a block at a time, for
    a spec on the rig without samples."""

    name = "belt modes"

    def __init__(self, spec: Experiment, options: Options) -> None:
        super().__init__(spec, options)
        self.seen: set[tuple[Any, ...]] = set()
        self.modes: list[pd.DataFrame] = []

    @classmethod
    def applies(cls, spec: Experiment, options: Options) -> bool:
        return studies.on_the_rig(spec) and not spec.samples

    def consume(self, block: Block) -> None:
        if any(r.hardware.belt is not None for r in block.runs):
            self.modes.append(studies.belt_modes(block.runs, block.frame, self.spec.varied, self.seen))

    def finish(self, sweep: Sweep) -> Findings:
        if not self.modes:
            return Findings()
        spec, params = self.spec, self.spec.varied
        modes = self.modes[0] if len(self.modes) == 1 else pd.concat(self.modes, ignore_index=True)
        found = Findings([table("belt_modes", modes)])
        belt = studies.belt_summary(modes, bandwidth.frame_of(sweep) if params and periodic(sweep.runs) else None)
        if not belt.empty:
            found.artifacts += [table("belt_summary", belt), text("belt_summary", (
                f"# {spec.name}: the fastest stable inner loop on each belt\n\n"
                "fastest_stable_tsv: the smallest swept design.tsv whose linearized loop is stable; the "
                "least damping ratio of that loop and its usable bandwidth (F >= 95 %).\n\n"
                + md(belt, general=list(belt.columns))))]
        numeric = [p for p in params if pd.api.types.is_numeric_dtype(modes[p])]
        if 1 <= len(numeric) <= 2:  # against the parameter with the most values, styled by the other
            x = max(numeric, key=lambda p: modes[p].nunique())
            other = next((p for p in numeric if p != x), None)
            title = f"{spec.name}: the least damped mode of each loop"
            found.artifacts.append(figure("belt_modes", lambda path: studies.plot_belt_modes(
                modes, x, path, title, other)))
        return found
