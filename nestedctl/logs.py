"""Reading a logged run: a CSV time series in a rig's own columns and units, checked as a log.

A log holds time, the position y and the reference r and/or the plant input u (``nestedctl
simulate`` writes such logs; a rig writes its own, the column names mapped with :class:`Columns`).
Time comes in s, ms or us, r and y in m, mm, um or encoder counts (:func:`read_log` converts them
to s and m). ``nestedctl evaluate`` (which scores closed-loop logs) and ``nestedctl identify``
(which fits a model to closed- and open-loop logs) read them here, with the same checks of the
time axis against the controller's sample period and of glitches (:func:`check_time_axis`,
:func:`check_cells`), whose messages name the unit that fits a log read in the wrong one.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from nestedctl.catalog import ARCHITECTURES
from nestedctl.errors import NestedCtlError
from nestedctl.files import Kind, read_text

Array = NDArray[np.float64]

#: The columns ``simulate`` writes, and the plain names tried after them.
DEFAULT_COLUMNS = {"t": ("t_s", "t"), "r": ("r_m", "r"), "y": ("y_m", "y"), "u": ("u_V", "u")}
#: Largest log file (bytes).
MAX_LOG_BYTES = 500_000_000
#: Time units of a log (--time-unit) and their length in s.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
#: Position units of a log (--units) and their length in m; ``counts`` are ``resolution`` m each.
POSITION_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6}
UNITS = (*POSITION_UNITS, "counts")

#: The log's median sample spacing is at least this share of the controller's sample period (a
#: logger faster than the controller) and at most this many times it (a decimated log). A log in
#: ms read as s is at least 1000 times it; one in s read as ms at most 1/1000 of its decimation.
SAMPLE_RATIO_MIN = 0.01
SAMPLE_RATIO_MAX = 300.0
#: A median sample spacing below this (s) is a degenerate time axis, not a logger.
MIN_SAMPLE_SPACING = 1e-9
#: A cell of r, y or u beyond this many times its column's 99th percentile of |x| (and the
#: reference's peak, or 1 V / actuator.u_max for u) is a glitch, refused with its line.
OUTLIER_FACTOR = 1000.0
#: Longest column list quoted in a message (characters).
MAX_COLUMNS_TEXT = 200


class LogError(NestedCtlError, ValueError):
    """A log cannot be scored (unreadable, a missing or bad column, too short, ...)."""


#: How a log is read (:func:`nestedctl.files.read_text`) and named in its messages.
LOG_FILE = Kind(error=LogError, max_bytes=MAX_LOG_BYTES, size_digits=0, called="a log", folder="a log file",
                give="a CSV log", kinds=False, text="a UTF-8 CSV file", nul="a text CSV file")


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
    """One logged run: times (s), r and y (m), u (V) or None, and where it came from; the log's
    own units (``time_unit``, ``units``, ``resolution``: what the file holds, converted here)."""

    path: Path
    t: Array
    r: Array | None
    y: Array
    u: Array | None
    columns: tuple[str, str, str, str | None]
    time_unit: str = "s"
    units: str = "m"
    resolution: float | None = None

    @property
    def ref(self) -> Array:
        """The logged reference r (m); a log read without one (an open-loop log) has none."""
        if self.r is None:
            raise LogError(f"{self.path}: has no reference column r (an open-loop log: t, u, y)")
        return self.r

    @property
    def t_scale(self) -> float:
        """s per unit of the log's time column."""
        return TIME_UNITS[self.time_unit]

    @property
    def pos_scale(self) -> float:
        """m per unit of the log's r and y columns."""
        return self.resolution if self.units == "counts" and self.resolution else POSITION_UNITS.get(self.units, 1.0)


def check_units(units: str, resolution: float | None, time_unit: str = "s", cli: bool = True) -> None:
    """Refuse a unit that is none of :data:`UNITS` / :data:`TIME_UNITS`, or a bad resolution (the
    messages name the CLI's options, or the Python arguments with ``cli=False``)."""
    u, res, tu = ("--units", "--resolution", "--time-unit") if cli else ("units", "resolution", "time_unit")
    if time_unit not in TIME_UNITS:
        raise LogError(f"{tu}: {time_unit!r} is not a time unit; give one of {', '.join(TIME_UNITS)}")
    if units not in UNITS:
        raise LogError(f"{u}: {units!r} is not a position unit; give one of {', '.join(UNITS)} (counts with "
                       f"{res}, m per count)")
    if units == "counts" and resolution is None:
        raise LogError(f"{res}: required with {u} counts (the encoder's m per count)")
    if units != "counts" and resolution is not None:
        raise LogError(f"{res}: only with {u} counts")
    if resolution is not None and not (isinstance(resolution, (int, float)) and 0 < resolution < math.inf):
        raise LogError(f"{res}: {resolution!r} must be > 0 m per count" if not isinstance(resolution, (int, float))
                       else f"{res}: {resolution:g} must be > 0 m per count")


def _column_list(columns: Sequence[str]) -> str:
    """The log's columns for a message, cut to :data:`MAX_COLUMNS_TEXT` characters."""
    parts: list[str] = []
    size = 0
    for i, c in enumerate(columns):
        name = "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in (c if len(c) <= 40 else f"{c[:37]}..."))
        if size + len(name) > MAX_COLUMNS_TEXT:
            parts.append(f"... ({len(columns) - i} more)")
            break
        parts.append(name)
        size += len(name) + 2
    return ", ".join(parts) + (f" ({len(columns)} columns)" if len(columns) > 10 else "")


def read_log(path: Path, columns: Columns = Columns(), units: str = "m", resolution: float | None = None,
             time_unit: str = "s", open_loop: bool = False) -> Log:
    """Read a CSV log; time in ``time_unit`` (s, ms, us), r and y in ``units`` (m, mm, um, or
    encoder counts of ``resolution`` m each); the :class:`Log` holds s and m. With ``open_loop``
    a log may have no r column (t, u, y: the plant driven by its logged input), then needs u.

    Raises :class:`LogError` naming the file (and the line and column of a bad value), or the
    argument of a unit that is none of these.
    """
    check_units(units, resolution, time_unit, cli=False)
    label = str(path)
    text = read_text(path, label, LOG_FILE)
    try:
        df = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise LogError(f"{label}: is not a readable CSV file ({str(exc).strip().splitlines()[0]})") from None
    df.columns = [str(c).strip() for c in df.columns]
    names: dict[str, str | None] = {}  # the column of each of t, r, y, u (None: absent)
    for key, defaults in DEFAULT_COLUMNS.items():
        want = getattr(columns, key)
        if want is not None and key == "r" and open_loop and want not in df.columns:
            names[key] = None  # an open-loop log among closed-loop ones (it needs u: checked below)
            continue
        if want is not None:
            if want not in df.columns:
                raise LogError(f"{label}: no column {want!r} (--columns {key}={want}); its columns: "
                               f"{_column_list(list(df.columns))}")
            names[key] = want
            continue
        found = next((c for c in defaults if c in df.columns), None)
        if found is None and key == "r" and open_loop:
            names[key] = None
            continue
        if found is None and key != "u":
            raise LogError(f"{label}: no {key} column ({' or '.join(defaults)}; map another with --columns "
                           f"{key}=NAME); its columns: {_column_list(list(df.columns))}")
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
    if "r" not in values and "u" not in values:
        raise LogError(f"{label}: has neither an r column (a closed-loop log: t, r, y) nor a u column (an open-loop "
                       f"log: t, u, y); map one with --columns r= or u=; its columns: "
                       f"{_column_list(list(df.columns))}")
    t = values["t"]
    if len(t) < 2:
        raise LogError(f"{label}: has {len(t)} row(s); a log needs two or more samples")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise LogError(f"{label}: line {i + 2}, column {names['t']}: time {t[i]:g} {time_unit} does not increase "
                       f"(after {t[i - 1]:g} {time_unit})")
    scale = resolution if units == "counts" and resolution is not None else POSITION_UNITS[units]
    ts = TIME_UNITS[time_unit]
    r = values["r"] * scale if "r" in values else None
    return Log(path, t * ts if ts != 1.0 else t, r, values["y"] * scale, values.get("u"),
               (str(names["t"]), str(names["r"]), str(names["y"]), names["u"]), time_unit, units, resolution)


def unit_hint(current: str, scales: dict[str, float], fits: Any) -> str | None:
    """The unit of ``scales`` other than ``current``, nearest first, for which ``fits(k)`` holds;
    ``k``: how many times longer the log's unit would be."""
    mine = scales.get(current)
    if mine is None:
        return None
    for unit, k in sorted(scales.items(), key=lambda kv: abs(math.log(kv[1] / mine))):
        if unit != current and fits(k / mine):
            return unit
    return None


def time_hint(log: Log, fits: Any) -> str | None:
    return unit_hint(log.time_unit, TIME_UNITS, fits)


def check_time_axis(log: Log, tau: Array, sample_periods: Sequence[float]) -> float:
    """The log's median sample spacing (s), after refusing a degenerate axis or one that does not
    fit the spec's controller."""
    label, tu = str(log.path), log.time_unit
    dt = float(np.median(np.diff(tau)))
    raw = dt / log.t_scale
    if not dt >= MIN_SAMPLE_SPACING:
        raise LogError(f"{label}: column {log.columns[0]}: the samples are {raw:g} {tu} apart (median), less than "
                       f"{MIN_SAMPLE_SPACING:g} s: a degenerate time axis, not a logger's; check --columns t= and "
                       "--time-unit")

    def fits(x: float) -> bool:
        return any(SAMPLE_RATIO_MIN <= x / T <= SAMPLE_RATIO_MAX for T in sample_periods)

    if sample_periods and not fits(dt):
        T = min(sample_periods, key=lambda v: abs(math.log(dt / v)))
        what = (f"the samples are {raw:g} apart in the log's time unit (read as {tu}) against the controller's "
                f"sample period {T:g} s (controller.sample_period)")
        hint = time_hint(log, lambda k: fits(dt * k))
        if hint is not None:
            raise LogError(f"{label}: time looks like {hint}: {what}; give --time-unit {hint}")
        raise LogError(f"{label}: {what}, {dt / T:.3g} times it, not within {SAMPLE_RATIO_MIN:g} to "
                       f"{SAMPLE_RATIO_MAX:g} times as a log of this controller is; check --time-unit and "
                       "--columns t=, or give the --config the rig ran")
    return dt


def check_cells(log: Log, peak: float, u_max: float | None) -> None:
    """Refuse a glitch: a cell far beyond its column's other values and the reference's peak."""
    label = str(log.path)
    for name, values, floor, scale, what in (
            (log.columns[1], log.r, peak, log.pos_scale, "a reference"),
            (log.columns[2], log.y, peak, log.pos_scale, "a position"),
            (log.columns[3], log.u, u_max or 1.0, 1.0, "a plant input")):
        if values is None:
            continue
        mag = np.abs(values)
        limit = OUTLIER_FACTOR * max(float(np.quantile(mag, 0.99)), floor)
        bad = np.flatnonzero(mag > limit)
        if bad.size:
            i = int(bad[0])
            raise LogError(f"{label}: line {i + 2}, column {name}: {values[i] / scale:g} is more than "
                           f"{OUTLIER_FACTOR:g} times the column's other values and the reference's peak, not "
                           f"{what}: a glitch? fix or drop that line")




def system_of(log: Log, systems: Sequence[str], given: str | None = None) -> str:
    """The architecture a closed-loop log ran: ``given`` (--system), else the one its file name begins
    with, else the spec's only one."""
    if given is not None:
        return given
    stem = log.path.stem
    for s in sorted(ARCHITECTURES, key=len, reverse=True):
        if stem == s or stem.startswith((f"{s}_", f"{s}-")):
            return s
    if len(systems) == 1:
        return systems[0]
    raise LogError(f"--system: give the system of {str(log.path)!r} (its name does not begin with one, and the "
                   f"spec has {', '.join(systems)})")


def unique_names(paths: Sequence[Path], reserved: Sequence[str] = ()) -> list[str]:
    """A file stem per log, made unique with -2, -3, ... (two logs of the same name, or one named like a
    file the command writes beside the logs', ``reserved``), ignoring case (a file system may)."""
    out: list[str] = []
    taken = {r.casefold() for r in reserved}
    for p in paths:
        stem, k = p.stem or "log", 2
        name = stem
        while name.casefold() in taken:
            name = f"{stem}-{k}"
            k += 1
        out.append(name)
        taken.add(name.casefold())
    return out
