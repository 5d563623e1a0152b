"""The analysis protocol, the data an analysis sees, and what it returns (artifacts)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np
import pandas as pd

from nestedctl.batch import Run, RunResult
from nestedctl.figures import Chart, Charts
from nestedctl.spec import Experiment

#: A figure: a chart as data, or (a figure matplotlib draws directly) a function drawing it into a path.
Figure = Chart | Charts | Callable[[Path], None]


@dataclass(frozen=True)
class Artifact:
    """One file of a study's results, as data: ``kind`` is ``table`` (a DataFrame), ``text`` (markdown),
    ``figure`` (a :data:`Figure`) or ``record`` (a JSON object); ``name`` is the path in the results
    folder without the kind's suffix (``runs``, ``timeseries/standard_f0.5Hz``)."""

    kind: str
    name: str
    content: Any


def table(name: str, frame: pd.DataFrame) -> Artifact:
    return Artifact("table", name, frame)


def text(name: str, markdown: str) -> Artifact:
    return Artifact("text", name, markdown)


def figure(name: str, chart: Figure) -> Artifact:
    return Artifact("figure", name, chart)


@dataclass(frozen=True)
class Options:
    """How the plan is run: ``timeseries`` (each run's series kept and written)."""

    timeseries: bool = False


@dataclass
class Block:
    """One block of the plan's runs, simulated: the runs, their results and their rows of the runs' table
    (the extra runs' results joined in); ``extra`` holds each analysis' extra runs' results by its name."""

    runs: list[Run]
    results: list[RunResult]
    frame: pd.DataFrame
    extra: dict[str, list[RunResult]] = field(default_factory=dict)


@dataclass
class Sweep:
    """Every block simulated: the plan, the runs' table (:func:`nestedctl.analyses.runs.results_frame`, one
    row per run) and a place for what one analysis computes and a later one reuses (``memo``, through
    :meth:`shared`)."""

    spec: Experiment
    runs: pd.DataFrame
    n_runs: int
    options: Options
    memo: dict[str, Any] = field(default_factory=dict)

    def shared(self, name: str, compute: Callable[[], pd.DataFrame]) -> pd.DataFrame:
        """The table ``name`` that more than one analysis reads, computed by the first that asks."""
        if name not in self.memo:
            self.memo[name] = compute()
        table: pd.DataFrame = self.memo[name]
        return table


@dataclass
class Findings:
    """What an analysis returns: its artifacts, its entries of manifest.json, and results for the caller."""

    artifacts: list[Artifact] = field(default_factory=list)
    manifest: dict[str, Any] = field(default_factory=dict)
    results: dict[str, Any] = field(default_factory=dict)


class Analysis(Protocol):
    """An analysis of a study; one is made per study (``cls(spec, options)``) where ``applies``."""

    name: ClassVar[str]
    #: whether its runs keep their time series (simulated with the spec's ``record_every``)
    series: ClassVar[bool]

    def __init__(self, spec: Experiment, options: Options) -> None: ...

    @classmethod
    def applies(cls, spec: Experiment, options: Options) -> bool: ...

    def extra_runs(self, runs: Sequence[Run]) -> list[Run]:
        """The runs it needs simulated beside ``runs`` (one block of the plan's)."""
        ...

    def join(self, frame: pd.DataFrame, extra: Sequence[RunResult]) -> pd.DataFrame:
        """The block's rows of the runs' table with the extra runs' results joined in."""
        ...

    def consume(self, block: Block) -> None: ...

    def finish(self, sweep: Sweep) -> Findings: ...


class Base:
    """Defaults of :class:`Analysis`: no extra runs, no per-block data, no time series."""

    name: ClassVar[str] = ""
    series: ClassVar[bool] = False

    def __init__(self, spec: Experiment, options: Options) -> None:
        self.spec = spec
        self.options = options

    def extra_runs(self, runs: Sequence[Run]) -> list[Run]:
        return []

    def join(self, frame: pd.DataFrame, extra: Sequence[RunResult]) -> pd.DataFrame:
        return frame

    def consume(self, block: Block) -> None:
        return None


def md(df: pd.DataFrame, floatfmt: str = ".2f", general: Sequence[str] = ()) -> str:
    """A markdown table: numbers with ``floatfmt``, but the frequency, the spec's parameters (dotted
    paths) and the ``general`` columns with ``g``; booleans as yes / **no**."""
    cols = list(df.columns)
    plain = set(general)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---:" for _ in cols) + "|"]
    for _, row in df.iterrows():
        cells = []
        for c in cols:
            v = row[c]
            if isinstance(v, (bool, np.bool_)):
                cells.append("yes" if v else "**no**")
            elif isinstance(v, (float, np.floating)):
                param = c == "freq_hz" or "." in c or c in plain
                cells.append(f"{float(v):g}" if param else format(float(v), floatfmt))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def periodic(runs: pd.DataFrame) -> bool:
    """Whether the runs have frequencies (sine references), which a usable bandwidth needs."""
    return "reference" not in runs.columns
