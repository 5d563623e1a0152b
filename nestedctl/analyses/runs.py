"""The runs' table: one row per run (its varied parameters, system, reference, F, P, ...)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from nestedctl import blocks, references
from nestedctl.batch import Run, RunResult
from nestedctl.metrics import STEADY_TOL

#: Printed precision of runs.csv / table.csv (decimals): F in %, P in mm, u in V.
DECIMALS = {"F": 4, "F_prev": 4, "P_mm": 4, "P_prev_mm": 4, "u_peak_V": 4}


def reference_text(run: Run) -> str:
    """A run's reference in a few words, the key of a run without a frequency in the tables:
    ``step 50 mm at 0.5 s``, ``trapezoid 20 mm (100 mm/s, 500 mm/s²) at 0 s``, ``file path.csv``;
    ``sine 0.5 Hz`` for a sine."""
    sig = run.signal
    if sig is None:
        return f"sine {run.freq:g} Hz"
    if isinstance(sig, references.Step):
        return f"step {1000 * sig.size:g} mm at {sig.start:g} s"
    if isinstance(sig, references.Trapezoid):
        return (f"trapezoid {1000 * sig.distance:g} mm ({1000 * sig.speed:g} mm/s, {1000 * sig.acceleration:g} "
                f"mm/s²) at {sig.start:g} s")
    if isinstance(sig, references.Samples):
        return f"file {Path(sig.source).name}" if sig.source else "trajectory"
    return type(sig).__name__.lower()


def score_words(score: str, sampled: bool, side: str) -> str:
    """What F and P are computed from, in words: ``true position``, or ``measured position (encoder, cart
    side)`` (a sampled controller's encoder on that side), ``(exact, motor side)`` under a continuous one."""
    if score != "measured":
        return "true position"
    return f"measured position ({'encoder' if sampled else 'exact'}, {side} side)"


def score_text(run: Run) -> str:
    """:func:`score_words` of a run (the runs table's ``scored_from``): the side the belt's ``measure`` says,
    the cart's for the rigid cart."""
    hw = run.hardware
    return score_words(run.score, hw.sample_period is not None or blocks.is_discrete(run.design),
                       "cart" if hw.belt is None else hw.belt.measure)


def _freq(run: Run) -> float:
    """The run's frequency in the tables: NaN (an empty cell) for a reference without one."""
    return run.freq if run.signal is None else math.nan


def results_frame(results: Sequence[RunResult]) -> pd.DataFrame:
    """One row per run: the varied parameters, system, frequency, F, P (mm), steady flag, peak input.
    Where a run's reference is not a sine (a step, a move, a file), a ``reference`` column before the
    frequency names each run's reference (:func:`reference_text`) and its frequency is empty. Where a run
    is scored from the measured position (``outputs.score: measured``), a last column ``scored_from``
    says so for every run (:func:`score_text`)."""
    cols = results_columns(results)
    if cols is None:
        # runs with different parameters: one row each, the columns the union (missing values NaN)
        keyed = any(res.run.signal is not None for res in results)
        measured = any(res.run.score == "measured" for res in results)
        rows = []
        for res in results:
            row: dict[str, Any] = {k: _plain(v) for k, v in res.run.label}
            row["system"] = res.run.system
            if keyed:
                row["reference"] = reference_text(res.run)
            row.update({"freq_hz": _freq(res.run), "F": res.F, "P_mm": res.P_mm,
                        "F_prev": res.F_prev, "P_prev_mm": res.P_prev_mm, "steady": res.steady,
                        "u_peak_V": res.u_peak})
            if measured:
                row["scored_from"] = score_text(res.run)
            rows.append(row)
        return pd.DataFrame(rows).round(DECIMALS)
    return pd.DataFrame(cols).round(DECIMALS)


def results_columns(results: Sequence[RunResult]) -> dict[str, Any] | None:
    """The columns of :func:`results_frame` (before its rounding to :data:`DECIMALS`) when every run has
    the same parameters (a spec's runs); None otherwise."""
    names = tuple(k for k, _ in results[0].run.label) if results else ()
    if not results or any(tuple(k for k, _ in res.run.label) != names for res in results):
        return None
    cols: dict[str, Any] = {k: [_plain(res.run.label[j][1]) for res in results] for j, k in enumerate(names)}
    F = np.array([res.F for res in results], dtype=float)
    F_prev = np.array([res.F_prev for res in results], dtype=float)
    cols["system"] = [res.run.system for res in results]
    if any(res.run.signal is not None for res in results):
        cols["reference"] = [reference_text(res.run) for res in results]
    cols.update({"freq_hz": [_freq(res.run) for res in results],
                 "F": F, "P_mm": [res.P_mm for res in results], "F_prev": F_prev,
                 "P_prev_mm": [res.P_prev_mm for res in results], "steady": np.abs(F - F_prev) <= STEADY_TOL,
                 "u_peak_V": [res.u_peak for res in results]})
    if any(res.status != "ok" for res in results):  # runs recorded as unstable (simulation.on_unstable: skip)
        cols["status"] = [res.status for res in results]
        cols["steady"] = cols["steady"] | np.isnan(F)
    if any(res.run.score == "measured" for res in results):  # outputs.score: measured
        cols["scored_from"] = [score_text(res.run) for res in results]
    return cols


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v



def point_keys(runs: Any) -> list[str]:
    """The columns that say which reference a row is for: ``freq_hz``, after ``reference`` where the runs
    are keyed by their reference (:func:`results_frame`)."""
    return ["reference", "freq_hz"] if "reference" in runs.columns else ["freq_hz"]

