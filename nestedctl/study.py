"""The study runner: a plan's runs streamed through the executor a block at a time, each block fed to the
analyses that apply (:mod:`nestedctl.analyses.registry`), their findings returned. No file is written
here (:func:`nestedctl.outputs.write_study` writes them)."""

from __future__ import annotations

import collections
import contextlib
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from nestedctl.analyses.base import Analysis, Artifact, Block, Options, Sweep
from nestedctl.analyses.registry import REGISTRY
from nestedctl.analyses.runs import results_frame
from nestedctl.batch import Run
from nestedctl.parallel import execute_blocks
from nestedctl.spec import Experiment, iter_runs

#: Runs built and simulated at a time.
STREAM_BLOCK = 4096


@dataclass
class Study:
    """A plan run: its runs' table, how many runs, and the analyses' artifacts, manifest entries and results."""

    spec: Experiment
    runs: pd.DataFrame
    n_runs: int
    started: float
    artifacts: list[Artifact] = field(default_factory=list)
    manifest: dict[str, Any] = field(default_factory=dict)
    results: dict[str, Any] = field(default_factory=dict)


def run(spec: Experiment, options: Options | None = None, progress: Callable[[int], None] | None = None,
        jobs: int | None = None, scheduler: str | None = None) -> Study:
    """Run every run of ``spec`` (``jobs`` local processes or a Dask ``scheduler``; default: the spec's
    ``executor``), feeding each block to the analyses that apply, and return what they found."""
    started = time.time()
    options = options or Options()
    chosen = [cls(spec, options) for cls in REGISTRY if cls.applies(spec, options)]
    if scheduler is None and jobs is None:
        scheduler = spec.executor.get("dask")
    jobs = jobs if jobs is not None else int(spec.executor.get("jobs", 1))
    record_every = spec.record_every if any(a.series for a in chosen) else None
    runs, n_runs = stream(spec, chosen, progress, jobs, scheduler, record_every)
    study = Study(spec, runs, n_runs, started, manifest={"unsteady_runs": int((~runs["steady"]).sum())})
    sweep = Sweep(spec, runs, n_runs, options)
    for analysis in chosen:
        found = analysis.finish(sweep)
        study.artifacts += found.artifacts
        study.manifest.update(found.manifest)
        study.results.update(found.results)
    return study


def stream(spec: Experiment, analyses: Sequence[Analysis], progress: Callable[[int], None] | None = None,
           jobs: int = 1, scheduler: str | None = None, record_every: int | None = None
           ) -> tuple[pd.DataFrame, int]:
    """The runs' table (:func:`results_frame`, the analyses' extra runs joined in) and the number of runs:
    built, simulated and tabled a block at a time (:data:`STREAM_BLOCK` runs; with ``jobs`` processes or a
    Dask ``scheduler``, the next block is simulated while this one is tabled), each block given to every
    analysis; only the tables are kept. ``progress`` counts the plan's runs (not the extra ones)."""
    handed: collections.deque[tuple[list[Run], list[int]]] = collections.deque()  # runs, extra per analysis
    sizes: list[tuple[int, int]] = []  # (runs, runs + extra runs) of each block

    def blocks() -> Iterator[list[Run]]:
        runs = iter(iter_runs(spec))
        while block := [run for _, run in zip(range(STREAM_BLOCK), runs, strict=False)]:
            extra = [a.extra_runs(block) for a in analyses]
            handed.append((block, [len(e) for e in extra]))
            sizes.append((len(block), len(block) + sum(map(len, extra))))
            yield block + [r for e in extra for r in e]

    frames: list[pd.DataFrame] = []
    done = 0
    counted = None if progress is None else _runs_done(progress, sizes)
    with contextlib.closing(execute_blocks(blocks(), jobs, scheduler, record_every, counted)) as simulated:
        for results in simulated:
            runs, counts = handed.popleft()
            block = Block(runs, results[:len(runs)], results_frame(results[:len(runs)]))
            at = len(runs)
            for analysis, n in zip(analyses, counts, strict=True):
                block.extra[analysis.name] = results[at:at + n]
                block.frame = analysis.join(block.frame, block.extra[analysis.name])
                at += n
            for analysis in analyses:
                analysis.consume(block)
            frames.append(block.frame)
            done += len(runs)
    frames = frames or [results_frame([])]
    return (frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)), done


def _runs_done(progress: Callable[[int], None], sizes: list[tuple[int, int]]) -> Callable[[int], None]:
    """``progress`` in the plan's runs, from the stream's count (which counts the extra runs too)."""

    def done(simulated: int) -> None:
        runs = 0
        for n, total in sizes:
            if simulated < total:
                progress(runs + simulated * n // total)
                return
            runs += n
            simulated -= total
        progress(runs)

    return done
