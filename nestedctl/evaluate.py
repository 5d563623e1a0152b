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
"""

from __future__ import annotations

import io
import math
import os
import stat
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from nestedctl.design import NestedDesign, TrackingDesign
from nestedctl.errors import ConfigError, NestedCtlError
from nestedctl.metrics import STEADY_TOL, merit_from_integrals
from nestedctl.references import Samples, Signal, Sine, exact_output, signal_of

Array = NDArray[np.float64]

ARCHITECTURES = ("standard", "nested-measured", "nested-observer", "nested-reduced")
#: The columns ``simulate`` writes, and the plain names tried after them.
DEFAULT_COLUMNS = {"t": ("t_s", "t"), "r": ("r_m", "r"), "y": ("y_m", "y"), "u": ("u_V", "u")}
#: Largest log file (bytes).
MAX_LOG_BYTES = 500_000_000
#: A logged r is the spec's signal when they differ by at most this share of r's peak (plus half
#: the resolution of a log in counts).
MATCH_TOL = 1e-6
#: A frequency recovered from r within this relative distance of one of the spec's is that one.
SNAP_TOL = 1e-4
#: r is a clean sine when the least-squares sine leaves at most this share of its rms.
CLEAN_TOL = 1e-3

Hold = Literal["auto", "foh"]


class LogError(NestedCtlError, ValueError):
    """A log cannot be scored (unreadable, a missing or bad column, too short, ...)."""


@dataclass(frozen=True)
class Columns:
    """Which CSV column holds time (s), r and y (m, or counts) and u (V); None: the defaults."""

    t: str | None = None
    r: str | None = None
    y: str | None = None
    u: str | None = None

    @classmethod
    def parse(cls, text: str | None, option: str = "--columns") -> Columns:
        """``t=time,r=ref,y=pos,u=volt`` (any subset)."""
        if not text:
            return cls()
        given: dict[str, str] = {}
        for part in text.split(","):
            key, sep, name = (s.strip() for s in part.partition("="))
            if not sep or key not in DEFAULT_COLUMNS or not name:
                raise LogError(f"{option}: {part.strip()!r} must be KEY=COLUMN with KEY one of t, r, y, u "
                               "(e.g. t=time,r=ref,y=pos,u=volt)")
            if key in given:
                raise LogError(f"{option}: {key} is given twice")
            given[key] = name
        return cls(**given)


@dataclass(frozen=True)
class Log:
    """One logged run: times (s), r and y (m), u (V) or None, and where it came from."""

    path: Path
    t: Array
    r: Array
    y: Array
    u: Array | None
    columns: tuple[str, str, str, str | None]


def _read_text(path: Path, label: str) -> str:
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise LogError(f"{label}: no such file") from None
    except (OSError, ValueError) as exc:
        raise LogError(f"{label}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    if stat.S_ISDIR(info.st_mode):
        raise LogError(f"{label}: is a folder, not a log file")
    if not stat.S_ISREG(info.st_mode):
        raise LogError(f"{label}: is not a regular file; give a CSV log")
    if info.st_size > MAX_LOG_BYTES:
        raise LogError(f"{label}: is {info.st_size / 1e6:.0f} MB, more than the {MAX_LOG_BYTES / 1e6:g} MB a log "
                       "may be")
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise LogError(f"{label}: cannot read: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise LogError(f"{label}: is not a UTF-8 CSV file (byte 0x{data[exc.start]:02x} at position "
                       f"{exc.start})") from None


def read_log(path: Path, columns: Columns = Columns(), units: Literal["m", "counts"] = "m",
             resolution: float | None = None) -> Log:
    """Read a CSV log; r and y in m, or in encoder counts of ``resolution`` m each.

    Raises :class:`LogError` naming the file (and the line and column of a bad value).
    """
    label = str(path)
    text = _read_text(path, label)
    try:
        df = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise LogError(f"{label}: is not a readable CSV file ({str(exc).strip().splitlines()[0]})") from None
    df.columns = [str(c).strip() for c in df.columns]
    names: dict[str, str | None] = {}
    for key, defaults in DEFAULT_COLUMNS.items():
        want = getattr(columns, key)
        if want is not None:
            if want not in df.columns:
                raise LogError(f"{label}: no column {want!r} (--columns {key}={want}); its columns: "
                               f"{', '.join(df.columns)}")
            names[key] = want
            continue
        found = next((c for c in defaults if c in df.columns), None)
        if found is None and key != "u":
            raise LogError(f"{label}: no {key} column ({' or '.join(defaults)}; map another with --columns "
                           f"{key}=NAME); its columns: {', '.join(df.columns)}")
        names[key] = found
    values: dict[str, Array] = {}
    for key, name in names.items():
        if name is None:
            continue
        raw = df[name].str.strip()
        num = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(num))
        if bad.size:
            i = int(bad[0])
            cell = raw.iloc[i]
            what = "is empty" if cell == "" else "is NaN" if cell.lower().lstrip("+-") == "nan" else \
                "is not finite" if np.isinf(num[i]) else "is not a number"
            raise LogError(f"{label}: line {i + 2}, column {name}: {cell!r} {what}")
        values[key] = num
    t = values["t"]
    if len(t) < 2:
        raise LogError(f"{label}: has {len(t)} row(s); a log needs two or more samples")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise LogError(f"{label}: line {i + 2}, column {names['t']}: time {t[i]:g} s does not increase "
                       f"(after {t[i - 1]:g} s)")
    scale = 1.0
    if units == "counts":
        if resolution is None or not (resolution > 0 and math.isfinite(resolution)):
            raise LogError(f"--resolution: {resolution!r} must be the encoder's resolution, > 0 m per count")
        scale = resolution
    return Log(path, t, values["r"] * scale, values["y"] * scale, values.get("u"),
               (str(names["t"]), str(names["r"]), str(names["y"]), names["u"]))


def recover_frequency(t: Array, r: Array) -> float | None:
    """The frequency (Hz) of r if r is a clean sine over at least one period, else None.

    The FFT peak of r resampled on a uniform grid (zero-padded, parabolic refinement), then the
    least-squares sine ``a sin + b cos + c`` refined over the frequency (variable projection).
    """
    from scipy.optimize import minimize_scalar

    n = len(t)
    span = float(t[-1] - t[0])
    if n < 8 or not span > 0 or not np.any(r != r[0]):
        return None
    tu = np.linspace(t[0], t[-1], n)
    ru = np.interp(tu, t, r)
    ru = ru - ru.mean()
    pad = 8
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
    tc = t - t[0]

    def residual(f: float) -> float:
        w = 2.0 * math.pi * f
        basis = np.column_stack([np.sin(w * tc), np.cos(w * tc), np.ones_like(tc)])
        coef, *_ = np.linalg.lstsq(basis, r, rcond=None)
        return float(np.sum((basis @ coef - r) ** 2))

    df = 1.0 / span
    best = minimize_scalar(residual, bounds=(max(f0 - df, 0.5 * f0), f0 + df), method="bounded",
                           options={"xatol": 1e-12 * f0})
    f = float(best.x)
    rms = float(np.sqrt(np.mean((r - r.mean()) ** 2)))
    if rms == 0 or math.sqrt(residual(f) / n) > CLEAN_TOL * rms or f * span < 1.0 - 1e-9:
        return None
    return f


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
        cols: dict[str, Any] = {"t_s": self.log.t, "r_m": self.log.r, "y_m": self.log.y, "yr_m": self.yr,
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


def reference_model(system: str, standard: TrackingDesign, nested: NestedDesign) -> tuple[Array, Array, Array]:
    """``(Ar, br, cr)`` of a system: eq. (7) for the standard one, eq. (11) for the nested ones."""
    d = standard if system == "standard" else nested.outer
    return d.Ar, d.br, d.cr


def _system_of(log: Log, setting: Setting) -> str:
    if setting.system is not None:
        return setting.system
    stem = log.path.stem
    for s in sorted(ARCHITECTURES, key=len, reverse=True):
        if stem == s or stem.startswith((f"{s}_", f"{s}-")):
            return s
    if len(setting.systems) == 1:
        return setting.systems[0]
    raise LogError(f"--system: give the system of {str(log.path)!r} (its name does not begin with one, and the "
                   f"spec has {', '.join(setting.systems)})")


def _matches(signal: Signal, tau: Array, r: Array, slack: float) -> bool:
    expected = signal(tau)
    scale = max(float(np.max(np.abs(expected))), float(np.max(np.abs(r))), 1e-12)
    return bool(np.max(np.abs(expected - r)) <= MATCH_TOL * scale + slack)


def evaluate_log(log: Log, setting: Setting, name: str, slack: float = 0.0) -> Evaluation:
    """Score one log (see the module docstring). ``slack``: how far the logged r may be from the
    spec's signal and still be it (half an encoder count for a log in counts)."""
    label = str(log.path)
    system = _system_of(log, setting)
    tau = log.t - log.t[0]
    duration = float(tau[-1])
    periodic = setting.signal_kind == "sine"
    freq: float | None = None
    source = ""
    if periodic:
        if setting.freq is not None:
            freq, source = setting.freq, "given by --freq"
        elif len(setting.freqs) == 1:
            freq, source = setting.freqs[0], "the spec's"
        else:
            got = recover_frequency(tau, log.r)
            if got is not None:
                near = [f for f in setting.freqs if abs(got - f) <= SNAP_TOL * f]
                freq, source = (near[0], "recovered from r") if near else (got, "recovered from r")
    window = setting.window or setting.spec_window
    if window is None:
        if not periodic:
            signal = signal_of(setting.point, None, setting.base)
            window = signal.default_window(duration)
        elif freq is None:
            raise LogError(f"{label}: cannot recover the reference frequency from column {log.columns[1]} (not a "
                           "clean sine over a whole period); give --freq")
        else:
            if duration < 1.0 / freq - 1e-9 * max(1.0, duration):
                raise LogError(f"{label}: the log spans {duration:g} s, shorter than one period "
                               f"({1.0 / freq:g} s at {freq:g} Hz)")
            window = (duration - 1.0 / freq, duration)
    what = "--window" if setting.window is not None else "reference.window"
    if window[1] > duration * (1 + 1e-9) + 1e-12 or window[0] >= window[1]:
        raise LogError(f"{what}: {window[0]:g}..{window[1]:g} s is not inside the log {label!r} "
                       f"(0..{duration:g} s from its first time)")
    # the signal that drove the run: the spec's, if the logged r is it; else r held linearly
    candidates: list[Signal] = []
    if periodic and freq is not None:
        candidates = [Sine(a, freq) for a in setting.amplitudes]
    elif not periodic:
        candidates = [signal_of(setting.point | {"reference.amplitude": a}, None, setting.base)
                      for a in setting.amplitudes]
    drive: Signal = Samples(tau, log.r, label)
    hold = "r (first-order hold)"
    if setting.hold == "auto":
        for cand in candidates:
            if _matches(cand, tau, log.r, slack):
                drive, hold = cand, "the spec's signal"
                break
    Ar, br, cr = reference_model(system, setting.standard, setting.nested)
    yr = exact_output(Ar, br, cr, drive, tau)
    F, P, u_peak = score(tau, log.y, yr, window, log.u)
    F_prev = P_prev = float("nan")
    if periodic and freq is not None and setting.window is None and setting.spec_window is None \
            and duration >= 2.0 / freq - 1e-9:
        F_prev, P_prev, _ = score(tau, log.y, yr, (duration - 2.0 / freq, duration - 1.0 / freq))
    return Evaluation(log, name, system, freq, source, (float(window[0]), float(window[1])), F, P, F_prev, P_prev,
                      u_peak, hold, tau, yr)


def unique_names(paths: Sequence[Path]) -> list[str]:
    """A file stem per log, made unique with -2, -3, ... (two logs of the same name)."""
    out: list[str] = []
    for p in paths:
        stem, k = p.stem or "log", 2
        name = stem
        while name in out or name == "scores":
            name = f"{stem}-{k}"
            k += 1
        out.append(name)
    return out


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
    from nestedctl.outputs import plot_three_panels

    plot_three_panels(ev.t, ev.log.u, ev.log.y, ev.yr, ev.window, path,
                      f"{title}\nF = {ev.F:.2f} %, P = {ev.P_mm:.3g} mm (shaded: the metric window)")


def setting_from_spec(spec: Any, system: str | None, freq: float | None, window: tuple[float, float] | None,
                      hold: Hold) -> Setting:
    """The designs and reference of a resolved spec (:class:`nestedctl.spec.Experiment`)."""
    from nestedctl.design import nested_design, standard_design
    from nestedctl.spec import design_point

    try:
        p = design_point(spec)
    except ConfigError as exc:
        raise ConfigError([e.replace("'design' shows one design", "'evaluate' scores against one design")
                           for e in exc.errors]) from None
    std = standard_design(p["alpha"], p["beta"], p["ts"], spec.poles)
    nested = nested_design(p["alpha"], p["beta"], p["ts"], p["tsv"], p["tso"], spec.poles)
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
    return Setting(std, nested, tuple(spec.systems), kind, point, amplitudes, tuple(spec.freqs),
                   spec.path.parent if spec.path else None,
                   tuple(spec_window) if spec_window is not None else None,
                   system, freq, window, hold)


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
