"""The time series of every run (``sweep --timeseries``): timeseries/<run>.csv and .png."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from nestedctl.analyses.base import Base, Block, Findings, Options, Sweep, figure, table
from nestedctl.batch import Run, RunResult
from nestedctl.charts import plot_timeseries
from nestedctl.errors import ConfigError
from nestedctl.spec import Experiment

if TYPE_CHECKING:
    from nestedctl.batch import Series

#: sweep --timeseries writes a CSV and a PNG per run: refuse beyond this many runs.
MAX_TIMESERIES_RUNS = 500


def run_name(run: Run) -> str:
    """The file stem of a run: system, frequency and the varied values."""
    what = f"f{run.freq:g}Hz" if run.signal is None else type(run.signal).__name__.lower()
    parts = [run.system, what] + [f"{k.split('.')[-1]}{v:g}" for k, v in run.label
                                                if isinstance(v, float)]
    return "_".join(parts)


def series_frame(series: Series) -> pd.DataFrame:
    """The series as a table; ``ymeas_m`` (the measured position) only where it is not ``y`` itself."""
    df = pd.DataFrame({"t_s": series.t, "r_m": series.r, "y_m": series.y, "yr_m": series.yr,
                       "e_m": series.e, "u_V": series.u, "x3": series.x3, "x3_fb": series.x3fb})
    if series.y_meas is not None and not np.array_equal(series.y_meas, series.y):
        df["ymeas_m"] = series.y_meas
    return df


def series_artifacts(results: list[RunResult], title_prefix: str, folder: str = "") -> Findings:
    """Each run's time series table and its three-panel figure (named by :func:`run_name`, in ``folder``)."""
    found = Findings()
    for res in results:
        name = folder + run_name(res.run)
        assert res.series is not None
        title = f"{title_prefix}: {res.run.describe()}"
        found.artifacts += [table(name, series_frame(res.series)),
                            figure(name, functools.partial(plot_timeseries, res, title=title))]
    return found


class TimeSeries(Base):
    """Every run's series (simulated with the spec's ``record_every``), for ``options.timeseries``."""

    name = "time series"
    series = True

    def __init__(self, spec: Experiment, options: Options) -> None:
        super().__init__(spec, options)
        if spec.n_runs > MAX_TIMESERIES_RUNS:
            raise ConfigError(f"--timeseries: the spec has {spec.n_runs:,} runs, which would write "
                              f"{2 * spec.n_runs:,} files (at most {MAX_TIMESERIES_RUNS} runs); use 'nestedctl "
                              "simulate --system --freq' for the runs you want to see")
        self.results: list[RunResult] = []

    @classmethod
    def applies(cls, spec: Experiment, options: Options) -> bool:
        return options.timeseries

    def consume(self, block: Block) -> None:
        self.results += block.results

    def finish(self, sweep: Sweep) -> Findings:
        return series_artifacts(self.results, self.spec.name, "timeseries/")

