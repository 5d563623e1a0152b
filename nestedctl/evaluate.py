"""Scoring logged runs the way the paper scored its hardware (Sec. IV, Figs. 10-11, Table III).

A log is a CSV time series of one run: time, the reference r, the position y and, optionally,
the plant input u (``nestedctl simulate`` writes such logs; a rig writes its own, the column
names and units mapped with :class:`Columns`). The reference model's output yr is computed
from the spec's design, driven by the logged r from rest at the log's first time, exactly at
the log's times (:func:`nestedctl.references.exact_output`): when the logged r *is* the spec's
reference signal at every sample (a sine of the spec's amplitude at the run's frequency, the
spec's step, move or trajectory), that signal drives the model -- this is what the rig was
given; otherwise r is taken as linear between the samples (a first-order hold, exact for any
spacing of the samples). F and P (eq. 8) are then taken as the engine takes them -- the
trapezoidal rule on e^2 and yr^2, cut at the window's edges; max |e| at the samples inside --
over the last whole period (frequency given, the spec's single one, or recovered from r) or a
stated window.

A rig's log comes in its own units: time in s, ms or us, r and y in m, mm, um or encoder counts
(:func:`read_log` converts them to s and m). Each log is checked against the spec before it is
scored, and its scores after (:func:`evaluate_log`): a log in the wrong units does not give
wrong scores but one line naming the unit that fits it (the tolerances below).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from nestedctl import _signals
from nestedctl.analyses.paper import comparison, comparison_markdown, paper_layout, table_markdown
from nestedctl.catalog import ARCHITECTURES
from nestedctl.design import NestedDesign, TrackingDesign, nested_design, standard_design
from nestedctl.errors import ConfigError
from nestedctl.logs import (
    POSITION_UNITS,
    Columns,
    Log,
    LogError,
    check_cells,
    check_time_axis,
    read_log,
    system_of,
    time_hint,
    unique_names,
    unit_hint,
)
from nestedctl.metrics import STEADY_TOL, merit_from_integrals
from nestedctl.outputs import plot_three_panels, write_csv
from nestedctl.poles import PoleSource
from nestedctl.references import Samples, Signal, Sine, exact_output, signal_of
from nestedctl.spec import Experiment, design_point
from nestedctl.tables import load_paper_table

Array = NDArray[np.float64]

#: A logged r is the spec's signal when they differ by at most this share of r's peak (plus half
#: the resolution of a log in counts).
MATCH_TOL = 1e-6
#: A frequency recovered from r within this relative distance of one of the spec's is that one.
SNAP_TOL = 1e-4
#: r is a clean sine when the least-squares sine leaves at most this share of its rms.
CLEAN_TOL = 1e-3
#: Largest zero-padded FFT (points) when recovering a frequency (a 5-million-row log is padded less).
MAX_FFT = 1 << 23
#: The least-squares sine of a longer log is fitted to every k-th sample, down to about this many
#: and to no fewer than FIT_SAMPLES_PER_PERIOD per period of r's FFT peak.
FIT_SAMPLES = 50_000
FIT_SAMPLES_PER_PERIOD = 64

# The checks of a log against its spec, before and after scoring (:func:`check_log`). A rig's
# log is jittery (a median spacing, not the first), may start before the reference does (r held
# at 0), may be decimated, quantized (counts) or offset in time; the tolerances leave room for
# that and are far tighter than the factor 1000 between two units.
#: The logged r's frequency (least-squares sine; its strongest one when r is not a clean sine) is
#: the frequency scored at when within this relative distance.
FREQ_TOL = 0.05
#: The logged r's peak (the larger of max |r| and the least-squares sine's amplitude) is the
#: spec's amplitude when within this relative distance (plus half an encoder count).
AMP_TOL = 0.05
#: Fewest samples per period of a sine, and per settling time of the design for a step or a move.
MIN_SAMPLES_PER_PERIOD = 8
#: Fewest samples inside the metric window.
MIN_WINDOW_SAMPLES = 2
#: y anywhere beyond this many times the reference's peak is not a run of that reference.
POSITION_RANGE = 100.0
#: y further than this share of the reference's peak from r at the log's first time is named as a
#: possible offset (an encoder not zeroed) when F or P is refused.
OFFSET_SHARE = 0.1
Hold = Literal["auto", "foh"]


def recover_frequency(t: Array, r: Array) -> float | None:
    """The frequency (Hz) of r if r is a clean sine over at least one period, else None.

    The FFT peak of r resampled on a uniform grid (zero-padded, parabolic refinement), then the
    least-squares sine ``a sin + b cos + c`` refined over the frequency (variable projection).
    """
    fit = fit_sine(t, r)
    return fit[0] if fit is not None and fit[1] else None


def fit_sine(t: Array, r: Array) -> tuple[float, bool, float] | None:
    """``(f, clean, amplitude)``: the least-squares sine of r (see :func:`recover_frequency`),
    whether it is clean (leaves at most :data:`CLEAN_TOL` of r's rms, over a whole period) and its
    amplitude; None when r is constant or has fewer than 8 samples. ``f`` is r's strongest
    frequency even when r is not a clean sine (e.g. held at 0 before the sine starts)."""
    n = len(t)
    span = float(t[-1] - t[0])
    if n < 8 or not span > 0 or not np.any(r != r[0]):
        return None
    tu = np.linspace(t[0], t[-1], n)
    ru = np.interp(tu, t, r)
    ru = ru - ru.mean()
    pad = max(1, min(8, MAX_FFT // n))
    spec = np.abs(np.fft.rfft(ru * np.hanning(n), pad * n))
    spec[0] = 0.0
    k = int(np.argmax(spec))
    if 0 < k < len(spec) - 1:
        a, b, c = spec[k - 1], spec[k], spec[k + 1]
        denom = a - 2 * b + c
        k_f = k + (0.5 * (a - c) / denom if denom != 0 else 0.0)
    else:
        k_f = float(k)
    dt = span / (n - 1)
    f0 = k_f / (pad * n * dt)
    if not f0 > 0:
        return None
    # the least squares on every k-th sample of a long log, k keeping FIT_SAMPLES_PER_PERIOD a period
    k = max(1, min(n // FIT_SAMPLES, int(1.0 / (f0 * dt * FIT_SAMPLES_PER_PERIOD))))
    tc, r = t[::k] - t[0], r[::k]
    n = len(tc)

    def lsq(f: float) -> tuple[float, Array]:
        w = 2.0 * math.pi * f
        basis = np.column_stack([np.sin(w * tc), np.cos(w * tc), np.ones_like(tc)])
        coef, *_ = np.linalg.lstsq(basis, r, rcond=None)
        return float(np.sum((basis @ coef - r) ** 2)), coef

    from scipy.optimize import minimize_scalar  # noqa: PLC0415 - scipy.optimize (with the scipy.linalg it loads) is 0.5 s of every command's start-up, measured with -X importtime; only fits and log scoring use it

    df = 1.0 / span
    best = minimize_scalar(lambda f: lsq(f)[0], bounds=(max(f0 - df, 0.5 * f0), f0 + df), method="bounded",
                           options={"xatol": 1e-12 * f0})
    f = float(best.x)
    res, coef = lsq(f)
    rms = float(np.sqrt(np.mean((r - r.mean()) ** 2)))
    clean = not (rms == 0 or math.sqrt(res / n) > CLEAN_TOL * rms or f * span < 1.0 - 1e-9)
    return f, clean, float(math.hypot(coef[0], coef[1]))


def score(t: Array, y: Array, yr: Array, window: tuple[float, float], u: Array | None = None) \
        -> tuple[float, float, float]:
    """F (%), P (mm) and max |u| (V, NaN without u) over ``window``, as the engine takes them:
    the trapezoidal rule on e^2 and yr^2 over each sample interval cut at the window's edges
    (linear between the samples), the maxima at the samples in (start, end]."""
    w0, w1 = window
    e = yr - y
    t0, t1 = t[:-1], t[1:]
    a = np.maximum(t0, w0)
    c = np.minimum(t1, w1)
    keep = c > a
    dt = t1 - t0
    ta = (a - t0) / dt
    tcut = (c - t0) / dt

    def integral(q: Array) -> float:
        q0, q1 = q[:-1], q[1:]
        part = 0.5 * (c - a) * (2.0 * q0 + (ta + tcut) * (q1 - q0))
        return float(np.sum(part[keep]))

    tol = 1e-9 * max(1.0, abs(w1))
    inside = (t > w0 + tol) & (t <= w1 + tol)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is a non-finite F, refused by the caller
        peak = 1000.0 * float(np.max(np.abs(e[inside]))) if inside.any() else float("nan")
        u_peak = float(np.max(np.abs(u[inside]))) if u is not None and inside.any() else float("nan")
        return merit_from_integrals(integral(e * e), integral(yr * yr)), peak, u_peak


@dataclass(frozen=True)
class Evaluation:
    """The scores of one log: F (%), P (mm) over ``window`` (s from the log's first time); over the
    period before (NaN when not periodic or too short); the series for the plot and CSV."""

    log: Log
    name: str
    system: str
    freq: float | None
    freq_source: str
    window: tuple[float, float]
    F: float
    P_mm: float
    F_prev: float
    P_prev_mm: float
    u_peak: float
    hold: str
    t: Array
    yr: Array

    @property
    def steady(self) -> bool:
        return not math.isfinite(self.F_prev) or abs(self.F - self.F_prev) <= STEADY_TOL

    @property
    def e(self) -> Array:
        return np.asarray(self.yr - self.log.y)

    def series(self) -> pd.DataFrame:
        cols: dict[str, Any] = {"t_s": self.log.t, "r_m": self.log.ref, "y_m": self.log.y, "yr_m": self.yr,
                                "e_m": self.e}
        if self.log.u is not None:
            cols["u_V"] = self.log.u
        return pd.DataFrame(cols)

    def row(self) -> dict[str, Any]:
        return {"log": str(self.log.path), "name": self.name, "system": self.system,
                "freq_hz": self.freq if self.freq is not None else float("nan"), "freq_source": self.freq_source,
                "window_start_s": self.window[0], "window_end_s": self.window[1], "F": self.F, "P_mm": self.P_mm,
                "F_prev": self.F_prev, "P_prev_mm": self.P_prev_mm, "steady": self.steady,
                "u_peak_V": self.u_peak, "yr_from": self.hold}


@dataclass(frozen=True)
class Setting:
    """What the spec and the options say about the logs: the designs, the reference, the choices."""

    standard: TrackingDesign
    nested: NestedDesign
    systems: tuple[str, ...]
    signal_kind: str
    point: dict[str, Any]
    amplitudes: tuple[float, ...]
    freqs: tuple[float, ...]
    base: Path | None
    spec_window: tuple[float, float] | None
    system: str | None = None
    freq: float | None = None
    window: tuple[float, float] | None = None
    hold: Hold = "auto"
    settling: float = 1.0  # the design's settling time ts (s)
    sample_periods: tuple[float, ...] = ()  # the controller's (controller.sample_period), none if continuous
    u_max: float | None = None  # actuator.u_max (V)


def reference_model(system: str, standard: TrackingDesign, nested: NestedDesign) -> tuple[Array, Array, Array]:
    """``(Ar, br, cr)`` of a system: eq. (7) for the standard one, eq. (11) for the nested ones."""
    d = standard if system == "standard" else nested.outer
    return d.Ar, d.br, d.cr


def _matches(signal: Signal, tau: Array, r: Array, slack: float) -> bool:
    expected = signal(tau)
    scale = max(float(np.max(np.abs(expected))), float(np.max(np.abs(r))), 1e-12)
    return bool(np.max(np.abs(expected - r)) <= MATCH_TOL * scale + slack)


def _candidates(setting: Setting, freq: float | None) -> list[Signal]:
    """The spec's signals the log may have been driven by (one per amplitude)."""
    if setting.signal_kind == "sine":
        return [Sine(a, freq) for a in setting.amplitudes] if freq is not None else []
    return [signal_of(setting.point | {"reference.amplitude": a}, None, setting.base) for a in setting.amplitudes]


def reference_peak(setting: Setting) -> float:
    """The largest |r| of the spec's reference (m): a sine's or a step's amplitude, a move's distance."""
    if setting.signal_kind in ("sine", "step"):
        return max(abs(a) for a in setting.amplitudes)
    peaks = []
    for sig in _candidates(setting, None):
        knots = np.asarray(getattr(sig, "breakpoints", [sig.start]), dtype=float)
        peaks.append(float(np.max(np.abs(sig(knots)))))
    return max(peaks)


def _some(values: Sequence[float], unit: str) -> str:
    vs = sorted(set(values))
    if len(vs) > 4:
        return f"{vs[0]:.4g}-{vs[-1]:.4g} {unit}"
    return ", ".join(f"{v:.4g}" for v in vs) + f" {unit}"


def _near(x: float, targets: Sequence[float], tol: float, slack: float = 0.0) -> bool:
    return any(abs(x - t) <= tol * abs(t) + slack for t in targets)


def _frequency(log: Log, tau: Array, dt: float, setting: Setting,
               fit: tuple[float, bool, float] | None) -> tuple[float | None, str]:
    """The frequency to score a sine at and where it comes from, after checking the logged r against
    it (or against the spec's frequencies)."""
    label, rcol, tu = str(log.path), log.columns[1], log.time_unit
    duration = float(tau[-1])
    given = setting.freq
    known = given if given is not None else setting.freqs[0] if len(setting.freqs) == 1 else None
    targets = (known,) if known is not None else setting.freqs
    windowed = setting.window is not None or setting.spec_window is not None
    if known is not None and duration < 1.0 / known - 1e-9 * max(1.0, duration):
        if not windowed:
            hint = time_hint(log, lambda k: duration * k >= 1.0 / known)
            if hint is not None:
                raise LogError(f"{label}: time looks like {hint}: the log spans {duration / log.t_scale:g} in its "
                               f"time unit (read as {tu}), shorter than one period ({1.0 / known:g} s at "
                               f"{known:g} Hz); give --time-unit {hint}")
            raise LogError(f"{label}: the log spans {duration:g} s, shorter than one period "
                           f"({1.0 / known:g} s at {known:g} Hz)")
    elif fit is not None and (known is not None or fit[1] or fit[0] * duration >= 1.0):
        f_log, clean = fit[0], fit[1]
        if not _near(f_log, targets, FREQ_TOL):
            against = f"the {given:g} Hz of --freq ({1.0 / given:g} s)" if given is not None else \
                f"{_some([1.0 / f for f in targets], 's')} in the spec"
            hint = time_hint(log, lambda k: _near(f_log / k, targets, FREQ_TOL))
            if hint is not None:
                raise LogError(f"{label}: time looks like {hint}: the reference's period is "
                               f"{1.0 / f_log / log.t_scale:.4g} in the log's time unit (read as {tu}) against "
                               f"{against}; give --time-unit {hint}")
            r_is = f"the logged r ({rcol}) is a {f_log:.4g} Hz sine" if clean else \
                f"the logged r's ({rcol}) strongest frequency is {f_log:.4g} Hz"
            if given is not None:
                if 1.0 / given < MIN_SAMPLES_PER_PERIOD * dt:
                    raise LogError(f"--freq: {given:g} Hz has a period of {1.0 / given:g} s, shorter than "
                                   f"{MIN_SAMPLES_PER_PERIOD} samples of {label!r} ({dt:g} s apart), and {r_is}; "
                                   "give the run's frequency or leave --freq out")
                raise LogError(f"--freq: {given:g} Hz is not the frequency of {label!r}: {r_is} (period "
                               f"{1.0 / f_log:.4g} s); give the run's frequency or leave --freq out")
            if clean or known is not None:
                raise LogError(f"{label}: {r_is} (period {1.0 / f_log:.4g} s), not the spec's "
                               f"{_some(setting.freqs, 'Hz')}; give --freq {f_log:.4g} to score it at its own "
                               "frequency, or the --config the rig ran")
    if given is not None:
        return given, "given by --freq"
    if known is not None:
        return known, "the spec's"
    if fit is not None and fit[1]:
        near = [f for f in setting.freqs if abs(fit[0] - f) <= SNAP_TOL * f]
        return (near[0] if near else fit[0]), "recovered from r"
    return None, ""


def _check_amplitude(log: Log, tau: Array, setting: Setting, freq: float | None,
                     fit: tuple[float, bool, float] | None, slack: float) -> float | None:
    """The spec's amplitude the logged r has (m), after refusing one that has none of them (with
    the position unit that would give it one); None when the log does not reach the reference."""
    label, rcol = str(log.path), log.columns[1]
    got = float(np.max(np.abs(log.ref)))
    if setting.signal_kind == "sine":
        expected = [abs(a) for a in setting.amplitudes]
        got = max(got, fit[2] if fit is not None and fit[1] and math.isfinite(fit[2]) else 0.0)
    else:
        expected = [e for e in (float(np.max(np.abs(c(tau)))) for c in _candidates(setting, freq)) if e > 0]
        if not expected:
            return None
    match = [e for e in expected if abs(got - e) <= AMP_TOL * e + slack]
    if match:
        return match[0]
    raw = got / log.pos_scale
    what = (f"the reference peaks at {raw:.4g} in the log's position unit (read as {log.units}) against the "
            f"spec's amplitude {_some(expected, 'm')}")
    hint = unit_hint(log.units, POSITION_UNITS, lambda k: _near(got * k, expected, AMP_TOL))
    if hint is not None:
        raise LogError(f"{label}: positions look like {hint}: {what}; give --units {hint}")
    near = min(expected, key=lambda e: abs(math.log(e / got)) if got > 0 else 0.0)
    if got > 0 and log.units == "counts":
        raise LogError(f"{label}: {what} with --resolution {log.resolution:g} m per count; is the encoder's "
                       f"resolution {near / raw:.2g} (give --resolution {near / raw:.2g})? or check --columns r=")
    counts = log.ref / log.pos_scale
    if raw > 1 and bool(np.all(np.abs(counts - np.round(counts)) <= 1e-6)):
        raise LogError(f"{label}: positions look like encoder counts: {what} (whole numbers); give --units counts "
                       f"--resolution {near / raw:.2g} (the encoder's m per count)")
    raise LogError(f"{label}: {what}; check --units and --columns r= (column {rcol}), or give the --config the "
                   "rig ran (reference.amplitude)")


def evaluate_log(log: Log, setting: Setting, name: str, slack: float = 0.0) -> Evaluation:
    """Score one log (see the module docstring). ``slack``: how far the logged r may be from the
    spec's signal and still be it (half an encoder count for a log in counts).

    The log is checked against its spec before it is scored, and its scores after: the sample
    spacing (degenerate, or against the controller's sample period or the design's settling
    time), glitches, the logged r's frequency and amplitude against the spec's (naming the time
    or position unit that would fit), the window's samples, F defined and >= 0, P within the
    reference's peak. A log that fails is refused with one line (:class:`LogError`)."""
    system = system_of(log, setting.systems, setting.system)
    tau = log.t - log.t[0]
    duration = float(tau[-1])
    periodic = setting.signal_kind == "sine"
    dt = check_time_axis(log, tau, setting.sample_periods)
    peak = reference_peak(setting)
    check_cells(log, peak, setting.u_max)
    fit = fit_sine(tau, log.ref) if periodic else None
    freq, source = _checked_frequency(log, tau, dt, setting, fit)
    amplitude = _check_amplitude(log, tau, setting, freq, fit, slack)
    top = amplitude if amplitude is not None else peak
    _check_position(log, top)
    window, what = _window_of(log, setting, duration, freq)
    _check_window(log, tau, dt, window, what, duration)
    drive, hold = _drive(log, setting, tau, freq, slack)
    Ar, br, cr = reference_model(system, setting.standard, setting.nested)
    yr = exact_output(Ar, br, cr, drive, tau)
    F, P, u_peak = score(tau, log.y, yr, window, log.u)
    _check_scores(log, setting, F, P, window, f"{what} {window[0]:g}..{window[1]:g} s", top)
    F_prev = P_prev = float("nan")
    if periodic and freq is not None and setting.window is None and setting.spec_window is None \
            and duration >= 2.0 / freq - 1e-9:
        F_prev, P_prev, _ = score(tau, log.y, yr, (duration - 2.0 / freq, duration - 1.0 / freq))
    return Evaluation(log, name, system, freq, source, (float(window[0]), float(window[1])), F, P, F_prev, P_prev,
                      u_peak, hold, tau, yr)


def _checked_frequency(log: Log, tau: Array, dt: float, setting: Setting,
                       fit: tuple[float, bool, float] | None) -> tuple[float | None, str]:
    """The reference frequency of a sine's log (and where it comes from), checked against the
    samples; for another signal, (None, "") once the samples are dense enough for the settling time."""
    label = str(log.path)
    periodic = setting.signal_kind == "sine"
    if periodic and fit is None and not np.any(log.ref != log.ref[0]):
        raise LogError(f"{label}: column {log.columns[1]} is constant ({log.ref[0] / log.pos_scale:g}): no reference "
                       "was logged (the spec's is a sine); check --columns r=")
    freq, source = _frequency(log, tau, dt, setting, fit) if periodic else (None, "")
    if periodic and freq is None and setting.window is None and setting.spec_window is None:
        raise LogError(f"{label}: cannot recover the reference frequency from column {log.columns[1]} (not a "
                       "clean sine over a whole period); give --freq")
    if freq is not None and 1.0 / freq < MIN_SAMPLES_PER_PERIOD * dt:
        raise LogError(f"{'--freq: ' if setting.freq is not None else ''}{label}: the samples are {dt:g} s apart, "
                       f"{1.0 / (freq * dt):.3g} per period of the {freq:g} Hz reference; scoring needs "
                       f"{MIN_SAMPLES_PER_PERIOD} or more (a denser log)")
    if not periodic and dt > setting.settling / MIN_SAMPLES_PER_PERIOD:
        hint = time_hint(log, lambda k: dt * k <= setting.settling / MIN_SAMPLES_PER_PERIOD)
        what = (f"the samples are {dt / log.t_scale:g} apart in the log's time unit (read as {log.time_unit}) "
                f"against the design's settling time {setting.settling:g} s (design.ts)")
        if hint is not None:
            raise LogError(f"{label}: time looks like {hint}: {what}; give --time-unit {hint}")
        raise LogError(f"{label}: {what}: fewer than {MIN_SAMPLES_PER_PERIOD} samples per settling time, too "
                       "coarse to score; give a denser log (or check --time-unit)")
    return freq, source


def _check_position(log: Log, top: float) -> None:
    """y within a few times the reference's peak ``top`` (m): else not this run's position."""
    i = int(np.argmax(np.abs(log.y)))
    if abs(log.y[i]) > POSITION_RANGE * top:
        raise LogError(f"{log.path}: line {i + 2}, column {log.columns[2]}: y reaches {log.y[i] / log.pos_scale:g} "
                       f"(read as {log.units}), {abs(log.y[i]) / top:.3g} times the reference's peak {top:g} m: not "
                       "the position of this run; check --columns y= and --units")


def _window_of(log: Log, setting: Setting, duration: float, freq: float | None) -> tuple[tuple[float, float], str]:
    """The window of F and P (s from the log's first time) and how messages name it."""
    label = str(log.path)
    window = setting.window or setting.spec_window
    what = "--window" if setting.window is not None else "reference.window" if window is not None else "the window"
    if window is not None:
        return window, what
    if setting.signal_kind != "sine":
        signal = signal_of(setting.point, None, setting.base)
        if duration <= signal.start:
            hint = time_hint(log, lambda k: duration * k > signal.start)
            tail = f"; time looks like {hint}: give --time-unit {hint}" if hint is not None else \
                "; give a --window, or the --config the rig ran"
            raise LogError(f"{label}: the log spans {duration:g} s and ends before the reference starts "
                           f"({signal.start:g} s, reference.start){tail}")
        return signal.default_window(duration), what
    if freq is None:
        raise LogError(f"{label}: cannot recover the reference frequency from column {log.columns[1]} (not a "
                       "clean sine over a whole period); give --freq")
    return (duration - 1.0 / freq, duration), what


def _check_window(log: Log, tau: Array, dt: float, window: tuple[float, float], what: str, duration: float) -> None:
    """The window inside the log, holding enough samples for F and P."""
    label = str(log.path)
    if window[1] > duration * (1 + 1e-9) + 1e-12 or window[0] >= window[1]:
        raise LogError(f"{what}: {window[0]:g}..{window[1]:g} s is not inside the log {label!r} "
                       f"(0..{duration:g} s from its first time)")
    tol = 1e-9 * max(1.0, abs(window[1]))
    inside = int(np.count_nonzero((tau > window[0] + tol) & (tau <= window[1] + tol)))
    if inside < MIN_WINDOW_SAMPLES:
        raise LogError(f"{what}: {window[0]:.17g}..{window[1]:.17g} s holds {inside} sample(s) of {label!r} (they "
                       f"are {dt:g} s apart); F and P need {MIN_WINDOW_SAMPLES} or more: give a wider --window")


def _drive(log: Log, setting: Setting, tau: Array, freq: float | None, slack: float) -> tuple[Signal, str]:
    """The signal that drove the run: the spec's, if the logged r is it; else r held linearly."""
    if setting.hold == "auto":
        for cand in _candidates(setting, freq):
            if _matches(cand, tau, log.ref, slack):
                return cand, "the spec's signal"
    return Samples(tau, log.ref, str(log.path)), "r (first-order hold)"


def _check_scores(log: Log, setting: Setting, F: float, P: float, window: tuple[float, float], span: str,
                  top: float) -> None:
    """F defined and >= 0, P within the reference's amplitude ``top`` (m): else not a run of this reference."""
    label = str(log.path)
    if not math.isfinite(F):
        begins = 0.0 if setting.signal_kind == "sine" else signal_of(setting.point, None, setting.base).start
        start = f" (the reference starts at {begins:g} s)" if begins > window[0] else ""
        raise LogError(f"{label}: F is undefined over {span}: the reference model's output is 0 there{start}; give "
                       "a --window where the reference moves")
    # a run starts from rest where r starts: y away from it there is a position not zeroed
    offset = float(log.y[0] - log.ref[0])
    zero = f" (y starts {offset / log.pos_scale:g} away from r: an encoder not zeroed?)" \
        if abs(offset) > OFFSET_SHARE * top else ""
    if F < 0:
        raise LogError(f"{label}: F = {F:.4g} % over {span} is negative: y is farther from the reference model's "
                       f"output than that is from 0, not a run of this reference{zero}; check --columns y=, y's "
                       "sign, --system and --config")
    if 1000.0 * top < P:
        raise LogError(f"{label}: P = {P:.4g} mm over {span} is larger than the reference's amplitude "
                       f"({1000.0 * top:g} mm): y does not follow r{zero}; check --columns y=, y's sign and unit, "
                       "--system and --config")


#: The stems of the files evaluate writes beside the logs' (scores.csv, table.csv/.md, comparison.csv/.md).
RESERVED_STEMS = ("scores", "table", "comparison")


def scores_frame(evals: Sequence[Evaluation]) -> pd.DataFrame:
    return pd.DataFrame([e.row() for e in evals]).round({"F": 4, "P_mm": 4, "F_prev": 4, "P_prev_mm": 4,
                                                           "u_peak_V": 4})


def table_problem(evals: Sequence[Evaluation]) -> str | None:
    """Why the logs do not make a Table III-style table (None when they do)."""
    seen: set[tuple[str, float]] = set()
    for ev in evals:
        if ev.freq is None:
            return f"{ev.name} has no frequency (the spec's reference is not a sine)"
        key = (ev.system, round(ev.freq, 9))
        if key in seen:
            return f"two logs of {ev.system} at {ev.freq:g} Hz"
        seen.add(key)
    return None


def plot_log(ev: Evaluation, path: Path, title: str) -> None:
    """Figs. 10 and 11 of the paper: plant input; reference model output (dashed) vs position
    (solid); the error between them. The metric window is shaded."""
    plot_three_panels(ev.t, ev.log.u, ev.log.y, ev.yr, ev.window, path,
                      f"{title}\nF = {ev.F:.2f} %, P = {ev.P_mm:.3g} mm (shaded: the metric window)")


def _poles(spec: Experiment) -> PoleSource:
    """The spec's pole source (design.poles), as the designs take it."""
    return cast(PoleSource, spec.poles)


def setting_from_spec(spec: Experiment, system: str | None, freq: float | None, window: tuple[float, float] | None,
                      hold: Hold) -> Setting:
    """The designs and reference of a resolved spec (:class:`nestedctl.spec.Experiment`)."""
    try:
        p = design_point(spec)
    except ConfigError as exc:
        raise ConfigError([e.replace("'design' shows one design", "'evaluate' scores against one design")
                           for e in exc.errors]) from None
    std = standard_design(p["alpha"], p["beta"], p["ts"], _poles(spec))
    nested = nested_design(p["alpha"], p["beta"], p["ts"], p["tsv"], p["tso"], _poles(spec))
    point = next(spec.points())
    kind = str(point.get("reference.signal") or "sine")
    if system is not None and system not in ARCHITECTURES:
        raise LogError(f"--system: {system!r} must be one of {', '.join(ARCHITECTURES)}")
    if freq is not None and not (freq > 0 and math.isfinite(freq)):
        raise LogError(f"--freq: {freq:g} must be a frequency > 0 Hz")
    if freq is not None and kind != "sine":
        raise LogError(f"--freq: the spec's reference is a {kind}, which has no frequency; give --window instead")
    amplitudes = tuple(float(a) for a in spec.values.get("reference.amplitude", (0.05,)))
    spec_window = point.get("reference.window")
    u_max = [float(u) for u in spec.values.get("actuator.u_max", ()) if u is not None]
    return Setting(std, nested, tuple(spec.systems), kind, point, amplitudes, tuple(spec.freqs),
                   spec.path.parent if spec.path else None,
                   tuple(spec_window) if spec_window is not None else None,
                   system, freq, window, hold, float(p["ts"]), spec.controller_periods, max(u_max) if u_max else None)


def parse_window(text: str | None) -> tuple[float, float] | None:
    """``t0,t1`` (s) -> (t0, t1); one-line errors for anything else."""
    if text is None:
        return None
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        a, b = (float(p) for p in parts)
    except ValueError:
        raise LogError(f"--window: {text!r} must be two times t0,t1 in s (e.g. 2,6)") from None
    if not (math.isfinite(a) and math.isfinite(b)) or a < 0 or not b > a:
        raise LogError(f"--window: {text!r} must be 0 <= t0 < t1 (s from the log's first time)")
    return (a, b)


@dataclass(frozen=True)
class Evaluated:
    """What :func:`score_logs` scored: one :class:`Evaluation` per log, their scores (scores.csv), the
    table in the paper's layout (None, and ``problem`` says why, unless there is one log per system
    and frequency), the comparison with the table ``against`` (None without a table to compare
    with), and the folder written (None when nothing was)."""

    evaluations: list[Evaluation]
    scores: pd.DataFrame
    table: pd.DataFrame | None
    comparison: pd.DataFrame | None
    problem: str | None
    against: str | None
    folder: Path | None = None


def compared_table(spec: Experiment, compare: str | None) -> tuple[str | None, pd.DataFrame | None]:
    """The table to compare the scores with (``compare``, else the spec's outputs.compare) and its
    name, or (None, None); errors name --compare when it was given."""
    against = compare if compare is not None else spec.compare
    if against is None:
        return None, None
    try:
        return against, load_paper_table(against, None if compare is not None or spec.path is None
                                         else spec.path.parent)
    except ConfigError as exc:
        raise ConfigError([e.replace("outputs.compare", "--compare") if compare is not None else e
                           for e in exc.errors]) from None


def score_logs(paths: Sequence[Path], setting: Setting, columns: Columns, units: str, resolution: float | None,
               time_unit: str, against: str | None, paper: pd.DataFrame | None,
               aims: Mapping[str, float] | None = None) -> Evaluated:
    """Read and score every log; the table (one log per system and frequency) and its comparison, each
    cell against its aim where ``aims`` (the spec's outputs.aims) gives one."""
    slack = 0.5 * resolution * (1 + 1e-9) if resolution is not None else 0.0
    evals = []
    for path, name in zip(paths, unique_names(paths, RESERVED_STEMS), strict=True):
        _signals.check()
        log = read_log(path, columns, units, resolution, time_unit)
        evals.append(evaluate_log(log, setting, name, slack))
    scores = scores_frame(evals)
    problem = table_problem(evals)
    table = comp = None
    if problem is None:
        table = paper_layout(scores[["system", "freq_hz", "F", "P_mm", "steady"]])
        if paper is not None:
            comp = comparison(table, paper, aims)
    return Evaluated(evals, scores, table, comp, problem, against)


def write_evaluation(evaluated: Evaluated, folder: Path, spec: Experiment) -> None:
    """scores.csv; per log its series (<log>.csv) and plot (<log>.png); table.csv/.md and
    comparison.csv/.md when there are."""
    write_csv(evaluated.scores, folder / "scores.csv")
    for ev in evaluated.evaluations:
        write_csv(ev.series(), folder / f"{ev.name}.csv")
        plot_log(ev, folder / f"{ev.name}.png", f"{spec.name}: {ev.log.path.name} ({ev.system})")
    if evaluated.table is not None:
        write_csv(evaluated.table, folder / "table.csv")
        (folder / "table.md").write_text(table_markdown(evaluated.table, spec))
    comp = evaluated.comparison
    if comp is not None and not comp.empty:
        write_csv(comp, folder / "comparison.csv")
        (folder / "comparison.md").write_text(comparison_markdown(comp, [], dataclasses.replace(
            spec, compare=evaluated.against)))
