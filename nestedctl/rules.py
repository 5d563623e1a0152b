"""The rules a run must meet before it runs, each written once, as pure functions (no pydantic, no I/O).

The spec's validators (:mod:`nestedctl.sections`, :mod:`nestedctl.schema`), its resolver
(:mod:`nestedctl.spec`) and the batch (:mod:`nestedctl.batch`) apply the same rules, each in its
own words where a message names the spec's keys:

- the run length: a run's default duration (the settling time plus two periods, or plus a
  non-periodic reference's last corner, at least :data:`~nestedctl.catalog.MIN_DURATION`), the
  shortest a run may be (the settling time plus one period) and the step count caps;
- the whole step: a duration or a sample period that must be a whole number of steps, and a
  step fine enough for the highest frequency;
- the belt resolution: :data:`~nestedctl.catalog.STEPS_PER_RESONANCE` steps a belt period;
- the settling times: Tsv (or its ratio) below Ts, Tso below Tsv.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from nestedctl.catalog import MIN_DURATION, PAPER_TSO_RATIO, PAPER_TSV_RATIO, SETTLE_FACTOR, STEPS_PER_RESONANCE

#: One run may take at most this many steps, --force or not (a step count must stay exact in
#: double precision and an int64 kernel counter; 1e12 steps is a day of one core).
MAX_STEPS_PER_RUN = 1e12
#: A run whose reference is tabulated -- a step, a move or a file, or a discrete design's sine -- holds r at
#: the RK4 stages and yr at every step (32 bytes a step, and about 100 while they are computed): at most
#: this many steps (about 2 GB at the peak; 5.6 h of simulated time at the default step).
MAX_TABLED_STEPS = 2e7
#: The fewest steps a period of the highest reference frequency may take.
MIN_STEPS_PER_PERIOD = 20
#: The "frequency" of the runs of a non-periodic reference (a step, a move, a file): one run per system.
NON_PERIODIC = 0.0


# ----------------------------------------------------------------------------- kinds of numbers

#: What a number of each kind must be, in words (``any``: finite, checked before).
KIND_WORDS = {"pos": "> 0", "nonneg": ">= 0", "unit": "between 0 and 1", "ratio": "between 0 and 1 (exclusive)"}


def outside(x: Any, kind: str) -> Any:
    """Whether ``x`` (a number, or an array elementwise) is not of ``kind``: ``pos`` (> 0), ``nonneg``
    (>= 0), ``unit`` (0 <= x <= 1), ``ratio`` (0 < x < 1); ``any`` takes every finite number."""
    if kind == "pos":
        return x <= 0
    if kind == "nonneg":
        return x < 0
    if kind == "unit":
        return (x < 0) | (x > 1)
    if kind == "ratio":
        return (x <= 0) | (x >= 1)
    return False


# ----------------------------------------------------------------------------- run length

def default_length(ts: float, freq: float) -> float:
    """A sine run's default duration (s): max(8, 3 Ts + 2/f), the settling time plus two periods."""
    return max(MIN_DURATION, SETTLE_FACTOR * ts + 2.0 / freq)


def signal_length(ts: float, end: float) -> float:
    """A non-periodic run's default duration (s): max(8, its last corner ``end`` + 3 Ts)."""
    return max(MIN_DURATION, SETTLE_FACTOR * ts + end)


def shortest_duration(ts: float, freq: float) -> float:
    """The shortest a sine run may be (s): the settling time 3 Ts plus one period."""
    return SETTLE_FACTOR * ts + 1.0 / freq


def too_short(duration: Any, need: Any) -> Any:
    """``duration`` is shorter than ``need`` (beyond rounding; numbers, or arrays elementwise)."""
    return duration < need - 1e-9


def whole_steps_up(t: float, step: float) -> float:
    """``t`` rounded up to a whole number of steps (what a default duration becomes)."""
    return math.ceil(t / step - 1e-9) * step


def run_length(step: float, duration: float | None, ts: float, freq: float, end: float = 0.0,
               window: tuple[float, float] | None = None) -> tuple[float, float]:
    """(duration s, steps) of one run, in floats (a tiny step or frequency must not overflow). ``freq``
    :data:`NON_PERIODIC`: a non-periodic reference whose last corner is ``end``, which its default length
    follows; a ``window`` that ends earlier ends such a run there."""
    if duration is None:
        duration = signal_length(ts, end) if freq == NON_PERIODIC else default_length(ts, freq)
    if freq == NON_PERIODIC and window is not None:
        duration = min(duration, window[1])
    return duration, duration / step


# ----------------------------------------------------------------------------- whole steps

def divides(step: Any, duration: Any) -> Any:
    """``duration`` is a whole number of steps ``step`` (numbers, or arrays elementwise; NaN divides nothing)."""
    n = duration / step
    return bool(abs(n - np.round(n)) <= 1e-6) if np.ndim(n) == 0 else np.abs(n - np.round(n)) <= 1e-6


def whole_steps(period: float, step: float) -> bool:
    """A sample period of one or more whole steps."""
    return not step * (1 - 1e-9) > period and divides(step, period)


def too_coarse(step: float, freqs: Sequence[float]) -> bool:
    """Fewer than :data:`MIN_STEPS_PER_PERIOD` steps a period of the highest frequency."""
    return step >= min(1.0 / g for g in freqs) / MIN_STEPS_PER_PERIOD


# ----------------------------------------------------------------------------- belt resolution

def belt_step_limit(f_res: float) -> float:
    """The largest step that resolves a belt resonance of ``f_res`` Hz (STEPS_PER_RESONANCE steps a period)."""
    return 1.0 / (STEPS_PER_RESONANCE * f_res)


def resolves_belt(step: float, f_res: float) -> bool:
    return not step > belt_step_limit(f_res) * (1 + 1e-9)


# ----------------------------------------------------------------------------- settling times

def resolved_tsv(ts: float, tsv: float | None, tsv_ratio: float | None) -> float:
    """Tsv given, or tsv_ratio Ts, or Ts / 4."""
    return tsv if tsv is not None else ts * (tsv_ratio or PAPER_TSV_RATIO)


def resolved_tso(tsv: float, tso: float | None, tso_ratio: float | None) -> float:
    """Tso given, or tso_ratio Tsv, or Tsv / 3."""
    return tso if tso is not None else tsv * (tso_ratio or PAPER_TSO_RATIO)


# ----------------------------------------------------------------------------- in a spec's words

def tsv_error(ts: float, tsv: float | None, tsv_ratio: float | None) -> tuple[str, str] | None:
    """(path, message) when the resolved Tsv is not below Ts."""
    t = resolved_tsv(ts, tsv, tsv_ratio)
    if t < ts:
        return None
    if tsv is not None:
        return "design.tsv", f"{tsv:g} must be smaller than design.ts ({ts:g})"
    return "design.tsv_ratio", f"{tsv_ratio:g} makes tsv {t:g} >= design.ts ({ts:g})"


def tso_error(tsv: float, tso: float | None) -> tuple[str, str] | None:
    if tso is not None and tso >= tsv:
        return "design.tso", f"{tso:g} must be smaller than design.tsv ({tsv:g})"
    return None


def _not_divided(step: float, duration: float) -> tuple[str, str]:
    return "simulation.step", f"{step:g} s does not divide simulation.duration ({duration:g} s)"


def timing_errors(ts: float, step: float, duration: float | None, freqs: Sequence[float]) -> list[tuple[str, str]]:
    """(path, message) for a duration too short, a step that does not divide it, or a step too coarse."""
    errs: list[tuple[str, str]] = []
    freqs = [g for g in freqs if g > 0]  # a non-periodic reference has none
    if not freqs:
        if duration is not None and not divides(step, duration):
            errs.append(_not_divided(step, duration))
        return errs
    f = min(freqs)  # the lowest frequency needs the longest run
    need = shortest_duration(ts, f)
    if duration is not None and too_short(duration, need):
        errs.append(("simulation.duration", f"{duration:g} s is shorter than the settling time plus one period "
                                            f"at {f:g} Hz ({need:g} s)"))
    if duration is not None and not divides(step, duration):
        errs.append(_not_divided(step, duration))
    if too_coarse(step, freqs):
        errs.append(("simulation.step", f"{step:g} s is too coarse for {max(freqs):g} Hz "
                                        f"({MIN_STEPS_PER_PERIOD} steps a period at least)"))
    return errs


def hardware_errors(periods: Sequence[float | None], steps: Sequence[float], f_res: Sequence[float]) -> list[str]:
    """One line per problem of the rig's keys: a sample period that is not a whole number of steps, a
    belt resonance the step cannot resolve (keys that need a sampled controller: nestedctl.schema.idle_keys)."""
    lines: list[str] = []
    for T in periods:
        for h in steps:
            if T is not None and not whole_steps(T, h):
                line = (f"controller.sample_period: {T:g} s is not a whole number of simulation steps "
                        f"({h:g} s)")
                if line not in lines:
                    lines.append(line)
    for f in f_res:
        for h in steps:
            if not resolves_belt(h, f):
                line = (f"plant.belt.f_res: the step {h:g} s cannot resolve a {f:g} Hz resonance "
                        f"(simulation.step <= {belt_step_limit(f):.3g} s: {STEPS_PER_RESONANCE} steps a period)")
                if line not in lines:
                    lines.append(line)
    return lines
