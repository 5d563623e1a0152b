"""A sweep: a spec's plan run by the study runner (:mod:`nestedctl.study`), its artifacts written by the
writers (:mod:`nestedctl.outputs`) into a results folder (:mod:`nestedctl.folders`).

:func:`run_sweep` is what the API calls.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from nestedctl import study as _study
from nestedctl.analyses.base import Options
from nestedctl.analyses.paper import Claim
from nestedctl.figures import Plotter
from nestedctl.folders import reserve, staged_dir
from nestedctl.outputs import write_study
from nestedctl.spec import Experiment


@dataclass(frozen=True)
class SweepOutcome:
    folder: Path
    runs: pd.DataFrame
    table: pd.DataFrame
    comparison: pd.DataFrame | None
    claims: list[Claim]
    unsteady: int


def run_sweep(spec: Experiment, out: Path, timeseries: bool = False,
              progress: Callable[[int], None] | None = None, jobs: int | None = None,
              scheduler: str | None = None, what: str = "outputs.dir", name_what: str = "name",
              plotter: Plotter | None = None) -> SweepOutcome:
    """Run every run of ``spec``; write runs.csv, table.csv/.md, plots, comparison, manifest into ``out``.

    ``jobs`` / ``scheduler`` (default: the spec's ``executor``) say where the batches run. ``out`` is
    checked and locked before the first run (:func:`nestedctl.folders.reserve`); ``what`` /
    ``name_what`` name it in messages (``--out`` when the user gave it). ``plotter`` draws the
    charts (a :class:`nestedctl.figures.Plotter`, by default one that is not quiet).
    """
    with reserve(out, "sweep", what, name_what):
        done = _study.run(spec, Options(timeseries=timeseries), progress, jobs, scheduler)
        with staged_dir(out, command="sweep") as tmp:
            write_study(done, tmp, plotter or Plotter())
    found = done.results
    return SweepOutcome(out, done.runs, found["table"], found["comparison"], found["claims"],
                        int(done.manifest["unsteady_runs"]))
