"""Writing results: whole or not at all, and only where nestedctl may write.

Every output folder nestedctl writes holds a marker file, ``.nestedctl``, naming the command that
wrote it (``{"written_by": "nestedctl", "command": "sweep"}``). Writing takes two steps:

1. :func:`reserve` -- called before any computation -- checks the target and locks it. The name
   must be valid for the file system (no NUL byte, short enough). The target must not be the
   current folder, a parent of it, the home folder, the file-system root or a folder holding a
   ``.git``. An existing folder must be empty or written by the same command (its marker; results
   written before the marker existed are recognised by their ``manifest.json`` / ``fit.json``).
   The parent must be writable (missing parents are created, and removed again if nothing is
   written). The lock is ``fcntl.flock`` (exclusive, non-blocking) on ``.NAME.lock`` beside the
   target: a second run writing the same target is refused at once. Holding the lock, the
   reservation removes stale staging folders of earlier interrupted runs (``.NAME.partial-*``,
   ``.NAME.old-*``; every writer holds the lock, so none of them is in use).
2. :func:`staged_dir` (:func:`staged_file` for one file) gives a fresh ``.NAME.partial-PID-XXXXXXXX``
   beside the target, with the user's umask; the caller writes into it, and only when everything
   is written (and the marker added) is it moved into place: an earlier result is renamed to
   ``.NAME.old-PID``, the new one renamed into place and the old copy removed. Any failure or
   interrupt (every BaseException) removes the staging folder and leaves the earlier result
   untouched; an OSError while writing (a full disk, ...) becomes a one-line :class:`OutputError`.

Figures are drawn by :mod:`nestedctl.figures` (matplotlib's Figure on the Agg canvas, no pyplot).
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from nestedctl import _signals
from nestedctl._lazy import LazyModule
from nestedctl.errors import OutputError
from nestedctl.figures import Chart, Plotter, draw, save_figure, subplots

if TYPE_CHECKING:
    from typing import TypeAlias

    import pandas as pd

    from nestedctl.simulate import RunResult, Series

    #: A table as columns: a DataFrame, or a mapping of each column's name to its values (equal lengths),
    #: such as a sweep's results before pandas is imported (nestedctl.experiment.results_columns).
    Columns: TypeAlias = pd.DataFrame | Mapping[str, Any]
else:  # imported on first use: a Table II sweep sends its figures before (nestedctl._lazy)
    pd = LazyModule("pandas")

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no advisory locks
    fcntl = None  # type: ignore[assignment]

FLOAT_FORMAT = "%.10g"  # CSV number format (deterministic, full enough for the figures)
#: The marker file in every output folder nestedctl writes.
MARKER = ".nestedctl"
#: Bytes a staging name adds to the target's name: "." + ".partial-" + pid (<= 10) + "-" + 8 random.
_STAGING_EXTRA = 1 + len(".partial-") + 10 + 1 + 8
_NAME_MAX, _PATH_MAX = 255, 4096  # where the file system does not say
_LEGACY = {"manifest.json": ("sweep", {"spec", "spec_sha256", "status"}),
           "fit.json": ("fit-friction", {"model", "fitted", "initial", "against"})}


def marker_text(command: str) -> str:
    """The marker file's content for results written by ``nestedctl COMMAND``."""
    return json.dumps({"written_by": "nestedctl", "command": command}) + "\n"


def _read_json(path: Path) -> Any:
    try:
        with path.open(encoding="utf-8") as fh:
            return json.loads(fh.read(1 << 20))
    except (OSError, ValueError):
        return None


def written_by(folder: Path) -> str | None:
    """The nestedctl command that wrote ``folder``, or None if nestedctl did not write it."""
    folder = Path(folder)
    if os.path.lexists(folder / MARKER):
        data = _read_json(folder / MARKER)
        ok = isinstance(data, dict) and data.get("written_by") == "nestedctl" and isinstance(data.get("command"), str)
        return str(data["command"]) if ok else None
    for name, (command, keys) in _LEGACY.items():  # results written before the marker existed
        data = _read_json(folder / name)
        if isinstance(data, dict) and keys <= data.keys():
            return command
    return None


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _remove(path: Path) -> None:
    """Remove a file or folder of our own, also one left read-only; never raise."""

    def retry(func: Callable[..., Any], name: str, _exc: Any) -> None:
        with contextlib.suppress(OSError):
            os.chmod(os.path.dirname(name), 0o700)
            func(name)

    with contextlib.suppress(OSError):
        if path.is_dir() and not path.is_symlink():
            handler = {"onexc" if sys.version_info >= (3, 12) else "onerror": retry}
            shutil.rmtree(path, **handler)  # type: ignore[arg-type]
        elif os.path.lexists(path):
            path.unlink()


def _limits(path: Path) -> tuple[int, int]:
    """NAME_MAX and PATH_MAX of the file system holding ``path`` (its nearest existing ancestor)."""
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    limits = []
    for key, default in (("PC_NAME_MAX", _NAME_MAX), ("PC_PATH_MAX", _PATH_MAX)):
        try:
            limits.append(int(os.pathconf(probe, key)))
        except (OSError, ValueError, AttributeError):
            limits.append(default)
    return limits[0], limits[1]


def _check_name(target: Path, what: str, name_what: str, kind: Literal["dir", "file"]) -> None:
    text = str(target)
    if "\0" in text:
        raise OutputError(f"{name_what if chr(0) in target.name else what}: {text!r} holds a NUL byte")
    absolute = Path(os.path.abspath(target))
    name_max, path_max = _limits(absolute)
    for part in absolute.parts[1:-1]:
        if len(os.fsencode(part)) > name_max:
            raise OutputError(f"{what}: the folder name {part[:24]!r}... is too long for the file system "
                              f"({len(os.fsencode(part))} bytes; at most {name_max})")
    suffix = len(os.fsencode(target.suffix)) if kind == "file" else 0  # a staging file keeps the suffix
    size, most = len(os.fsencode(target.name)), name_max - _STAGING_EXTRA - suffix
    if size > most:
        shown = target.name if len(target.name) <= 24 else target.name[:24] + "..."
        raise OutputError(f"{name_what}: the name {shown!r} is too long for the file system ({size} bytes; at most "
                          f"{most} here, leaving room for the staging folder beside it)")
    if len(os.fsencode(absolute)) + _STAGING_EXTRA > path_max:
        raise OutputError(f"{what}: {text[:40]!r}... is too long a path for the file system (at most "
                          f"{path_max - _STAGING_EXTRA} bytes)")


def _protected(target: Path) -> str | None:
    """Why ``target`` may never be replaced by results, or None."""
    real = Path(os.path.realpath(target))
    if real == Path(real.anchor):
        return "is the root of the file system"
    with contextlib.suppress(RuntimeError, KeyError, OSError):
        if real == Path(os.path.realpath(Path.home())):
            return "is the home folder"
    with contextlib.suppress(OSError):
        cwd = Path(os.path.realpath(os.getcwd()))
        if real == cwd:
            return "is the current folder"
        if cwd.is_relative_to(real):
            return "is a parent of the current folder"
    if os.path.lexists(real / ".git"):
        return "holds a .git (a repository)"
    return None


def _check_replaceable(target: Path, command: str, what: str, kind: Literal["dir", "file"]) -> None:
    """Refuse a target that exists and may not be replaced by ``nestedctl COMMAND``'s results."""
    shown = repr(str(target))
    if kind == "file":
        if target.is_dir():
            raise OutputError(f"{what}: {shown} is a folder; give a file name ending in .png")
        return
    if os.path.lexists(target) and not target.is_dir():
        raise OutputError(f"{what}: {shown} exists and is not a folder; choose a new folder or remove it")
    if not target.is_dir():
        return
    try:
        empty = next(iter(os.scandir(target)), None) is None
    except OSError as exc:
        raise OutputError(f"{what}: cannot read {shown}: {exc.strerror or exc}") from None
    if not empty:
        owner = written_by(target)
        if owner is None:
            raise OutputError(f"{what}: {shown} exists and was not written by nestedctl; "
                              "choose a new folder or remove it")
        if owner != command:
            raise OutputError(f"{what}: {shown} holds the results of 'nestedctl {owner}', which "
                              f"'nestedctl {command}' does not replace; choose another folder")
    if not os.access(target, os.W_OK | os.X_OK):
        raise OutputError(f"{what}: {shown} is not writable")


def _make_parents(folder: Path, what: str) -> list[Path]:
    """Create ``folder`` and its missing parents; return those created (outermost first)."""
    missing = []
    probe = folder
    while not os.path.lexists(probe):
        missing.append(probe)
        probe = probe.parent
    if not probe.is_dir():
        why = "a file of that name exists" if probe == folder else f"{str(probe)!r} is not a folder"
        raise OutputError(f"{what}: cannot create {str(folder)!r}: {why}")
    created: list[Path] = []
    for d in reversed(missing):
        try:
            d.mkdir()
        except FileExistsError:
            continue
        except OSError as exc:
            _remove_created(created)
            raise OutputError(f"{what}: cannot create {str(folder)!r}: {exc.strerror or exc}") from None
        created.append(d)
    if not os.access(folder, os.W_OK | os.X_OK):
        _remove_created(created)
        raise OutputError(f"{what}: {str(folder)!r} is not writable")
    return created


def _remove_created(created: list[Path]) -> None:
    for d in reversed(created):
        try:
            d.rmdir()
        except OSError:
            break


@dataclass
class Reservation:
    """A checked and locked output target (see :func:`reserve`)."""

    target: Path
    command: str
    what: str
    kind: Literal["dir", "file"]
    lock_path: Path
    fd: int = -1
    created: list[Path] = field(default_factory=list)


#: Targets this process holds, by absolute path: staged_dir / staged_file write under them.
_HELD: dict[Path, Reservation] = {}


def _key(target: Path) -> Path:
    return Path(os.path.realpath(Path(target).parent)) / Path(target).name


def _lock(res: Reservation) -> None:
    busy = (f"{res.what}: another nestedctl run is writing {str(res.target)!r}; wait for it to finish "
            "or choose another folder")
    if fcntl is None:  # pragma: no cover
        return
    for _ in range(10):
        try:
            fd = os.open(res.lock_path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise OutputError(f"{res.what}: cannot lock {str(res.lock_path)!r}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputError(busy) from None
            raise OutputError(f"{res.what}: cannot lock {str(res.lock_path)!r}: {exc.strerror or exc}") from None
        # the run that held it may have removed the lock file just before: hold the one in place
        try:
            here, there = os.fstat(fd), os.stat(res.lock_path)
            same = (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)
        except OSError:
            same = False
        if same:
            res.fd = fd
            return
        os.close(fd)
    raise OutputError(busy)


def _unlock(res: Reservation) -> None:
    if res.fd < 0:
        return
    with contextlib.suppress(OSError):
        os.unlink(res.lock_path)  # before unlocking, so that a waiting run retries on a fresh file
    os.close(res.fd)
    res.fd = -1


def _stale_pattern(target: Path, kind: Literal["dir", "file"]) -> re.Pattern[str]:
    """Names of the staging and old copies of ``target``: ``.NAME.partial-PID-XXXX``, ``.NAME.old-PID``
    (and ``.NAME.partial-XXXXXXXX`` from versions before the pid was in the name)."""
    suffix = re.escape(target.suffix) if kind == "file" else ""
    return re.compile(rf"\.{re.escape(target.name)}\.(partial-(\d+-\w+|[a-z0-9_]{{8}}){suffix}|old-\d+)")


def _remove_stale(res: Reservation) -> None:
    """Remove the staging and old copies interrupted runs left beside the target (we hold its lock,
    and every run writing the target holds it, so none of them is in use)."""
    pattern = _stale_pattern(res.target, res.kind)
    with contextlib.suppress(OSError):
        for entry in os.scandir(res.lock_path.parent):
            if pattern.fullmatch(entry.name):
                _remove(Path(entry.path))


@contextlib.contextmanager
def reserve(target: Path, command: str, what: str = "output folder", name_what: str | None = None,
            kind: Literal["dir", "file"] = "dir") -> Iterator[Reservation]:
    """Check ``target`` can take ``nestedctl COMMAND``'s results and lock it; release on exit.

    Call it before the computation, so that nothing is found wrong only afterwards. ``what`` names
    the target in messages (``--out``, ``outputs.dir``), ``name_what`` its last component (``name``).
    Raises :class:`OutputError` with one line saying what is wrong.
    """
    target = Path(target)
    _check_name(target, what, name_what or what, kind)
    if kind == "dir":
        reason = _protected(target)
        if reason is not None:
            raise OutputError(f"{what}: {str(target)!r} {reason}; choose a new folder for the results")
    _check_replaceable(target, command, what, kind)
    created = _make_parents(target.parent, what)
    res = Reservation(target, command, what, kind, _key(target).with_name(f".{target.name}.lock"), created=created)
    key = _key(target)
    try:
        if key in _HELD:
            raise OutputError(f"{what}: another nestedctl run is writing {str(target)!r}; wait for it to "
                              "finish or choose another folder")
        _lock(res)
        _HELD[key] = res
        _remove_stale(res)
        yield res
    finally:
        if _HELD.get(key) is res:
            del _HELD[key]
        _unlock(res)
        _remove_created(created)


def _write_error(exc: OSError, target: Path, what: str) -> OutputError:
    kept = " (earlier results there are untouched)" if os.path.lexists(target) else ""
    where = f": {exc.filename!r}" if exc.filename and exc.errno == errno.ENAMETOOLONG else ""
    return OutputError(f"{what}: cannot write the results into {str(target)!r}: {exc.strerror or exc}{where}; "
                       f"nothing was written{kept}")


def _held(target: Path) -> Reservation | None:
    return _HELD.get(_key(target))


def _move_into_place(tmp: Path, target: Path, what: str) -> None:
    """Replace ``target`` by ``tmp``: two renames; the old copy is removed afterwards."""
    old = None
    try:
        if os.path.lexists(target):
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            _remove(old)
            target.rename(old)
        tmp.rename(target)
    except BaseException as exc:
        if old is not None and os.path.lexists(old) and not os.path.lexists(target):
            with contextlib.suppress(OSError):
                old.rename(target)
        if isinstance(exc, OSError):
            raise OutputError(f"{what}: cannot move the results into {str(target)!r}: "
                              f"{exc.strerror or exc}") from None
        raise
    finally:
        if old is not None and os.path.lexists(target):
            _remove(old)


@contextlib.contextmanager
def staged_dir(target: Path, what: str = "output folder", command: str = "sweep") -> Iterator[Path]:
    """Yield a fresh staging folder; when the body completes it replaces ``target`` whole.

    Under the caller's :func:`reserve` of ``target`` if there is one (its ``what`` and command
    are used), else under one taken here.
    """
    target = Path(target)
    held = _held(target)
    if held is None:
        with reserve(target, command, what), staged_dir(target, what, command) as tmp:
            yield tmp
        return
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-{os.getpid()}-", dir=target.parent))
    except OSError as exc:
        raise OutputError(f"{held.what}: cannot write in {str(target.parent)!r}: {exc.strerror or exc}") from None
    try:
        try:
            os.chmod(tmp, 0o777 & ~_umask())
            yield tmp
            (tmp / MARKER).write_text(marker_text(held.command))
        except OutputError:
            raise
        except OSError as exc:
            raise _write_error(exc, target, held.what) from None
        _signals.check()  # an interrupt that a library swallowed: nothing is moved into place
        _check_replaceable(target, held.command, held.what, "dir")  # still ours, just before replacing it
        _move_into_place(tmp, target, held.what)
    finally:
        _remove(tmp)


@contextlib.contextmanager
def staged_file(target: Path, what: str = "output file", command: str = "friction") -> Iterator[Path]:
    """Yield a temporary path beside ``target``; when the body completes it replaces ``target``."""
    target = Path(target)
    held = _held(target)
    if held is None:
        with reserve(target, command, what, kind="file"), staged_file(target, what, command) as tmp:
            yield tmp
        return
    try:
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.partial-{os.getpid()}-", suffix=target.suffix,
                                    dir=target.parent)
    except OSError as exc:
        raise OutputError(f"{held.what}: cannot write in {str(target.parent)!r}: {exc.strerror or exc}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        try:
            os.chmod(tmp, 0o666 & ~_umask())
            yield tmp
        except OutputError:
            raise
        except OSError as exc:
            raise _write_error(exc, target, held.what) from None
        _signals.check()
        _check_replaceable(target, held.command, held.what, "file")
        try:
            tmp.replace(target)
        except OSError as exc:
            raise OutputError(f"{held.what}: cannot move the results into {str(target)!r}: "
                              f"{exc.strerror or exc}") from None
    finally:
        tmp.unlink(missing_ok=True)


def write_csv(df: pd.DataFrame, path: Path) -> None:
    """``df`` as CSV: floats as :data:`FLOAT_FORMAT`, NaN as an empty field, no index.

    Byte for byte what ``df.to_csv(path, index=False, float_format=FLOAT_FORMAT)`` writes, about four
    times faster (a 10,000-run table: 0.24 -> 0.07 s) for tables of numbers, booleans and strings,
    the tables nestedctl writes; any other column type goes through pandas itself."""
    cols = _csv_columns(df)
    if cols is None:
        df.to_csv(path, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")
        return
    import csv

    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([str(c) for c in df.columns])
        w.writerows(zip(*cols, strict=True))


def _csv_columns(df: pd.DataFrame) -> list[list[str]] | None:
    """Each column's fields as pandas writes them, or None where a column is not plain numbers, booleans
    or strings (or the table has fewer than two columns: csv quotes a lone empty field, pandas does not)."""
    if df.shape[1] < 2 or not df.columns.is_unique:
        return None
    out: list[list[str]] = []
    for _, col in df.items():
        kind = col.dtype.kind
        if kind == "f":
            out.append([FLOAT_FORMAT % x if x == x else "" for x in col.to_numpy().tolist()])
        elif kind in "iub":
            out.append([str(x) for x in col.to_numpy().tolist()])
        else:
            vals = col.tolist()
            if not all(type(v) is str for v in vals):
                return None
            out.append(vals)
    return out


def series_frame(series: Series) -> pd.DataFrame:
    """The series as a table; ``ymeas_m`` (the measured position) only where it is not ``y`` itself."""
    df = pd.DataFrame({"t_s": series.t, "r_m": series.r, "y_m": series.y, "yr_m": series.yr,
                       "e_m": series.e, "u_V": series.u, "x3": series.x3, "x3_fb": series.x3fb})
    if series.y_meas is not None and not np.array_equal(series.y_meas, series.y):
        df["ymeas_m"] = series.y_meas
    return df


class _Agg:
    """The two calls of pyplot the plots use (:func:`subplots`, and ``close``, which only clears)."""

    subplots = staticmethod(subplots)

    @staticmethod
    def close(fig: Any) -> None:
        fig.clear()


def _pyplot() -> Any:
    return _Agg


def plot_timeseries(result: RunResult, path: Path, title: str) -> None:
    """The layout of the paper's Figs. 4, 5 and 8: plant input; yr (dashed) vs y (solid); error."""
    plt = _pyplot()
    s = result.series
    assert s is not None
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    axes[0].plot(s.t, s.u, color="C0", lw=1)
    axes[0].set_title("Plant Input (V)")
    axes[1].plot(s.t, s.yr, "--", color="C1", lw=1.2, label="reference model $y_r$")
    axes[1].plot(s.t, s.y, "-", color="C0", lw=1, label="position $y$")
    axes[1].set_title("Reference Model Output (dashed) vs. Actual Position (solid) (m)")
    axes[1].legend(loc="upper right", fontsize=8)
    axes[2].plot(s.t, s.e, color="C3", lw=1)
    axes[2].set_title("Error Between Reference Model Output and Actual Position (m)")
    axes[2].set_xlabel("Time (sec.)")
    run = result.run
    if run.signal is None:
        w0 = s.t[-1] - 1.0 / run.freq
    else:
        w0 = run.window[0] if run.window is not None else run.signal.default_window(run.duration)[0]
    for ax in axes:
        ax.axvspan(w0, s.t[-1], color="0.92", zorder=0)
        ax.grid(True, lw=0.3)
    fig.suptitle(f"{title}\nF = {result.F:.2f} %, P = {result.P_mm:.3g} mm (shaded: the metric window)",
                 fontsize=10)
    save_figure(fig, path)
    plt.close(fig)


def plot_three_panels(t: np.ndarray, u: np.ndarray | None, y: np.ndarray, yr: np.ndarray,
                      window: tuple[float, float], path: Path, title: str) -> None:
    """The layout of the paper's Figs. 10 and 11 for a logged run: plant input (when logged); yr
    (dashed) vs y (solid); the error yr - y. ``window`` (shaded) is the metric window."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    if u is not None:
        axes[0].plot(t, u, color="C0", lw=1)
    else:
        axes[0].text(0.5, 0.5, "plant input not logged", ha="center", va="center", transform=axes[0].transAxes)
    axes[0].set_title("Plant Input (V)")
    axes[1].plot(t, yr, "--", color="C1", lw=1.2, label="reference model $y_r$")
    axes[1].plot(t, y, "-", color="C0", lw=1, label="position $y$")
    axes[1].set_title("Reference Model Output (dashed) vs. Actual Position (solid) (m)")
    axes[1].legend(loc="upper right", fontsize=8)
    axes[2].plot(t, yr - y, color="C3", lw=1)
    axes[2].set_title("Error Between Reference Model Output and Actual Position (m)")
    axes[2].set_xlabel("Time (sec.) from the log's first sample")
    for ax in axes:
        ax.axvspan(window[0], window[1], color="0.92", zorder=0)
        ax.grid(True, lw=0.3)
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path)
    plt.close(fig)


def _missing(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def groups(table: Columns, by: Sequence[str]) -> list[tuple[tuple[Any, ...], NDArray[np.int64]]]:
    """The rows (their positions) of each distinct combination of the ``by`` columns, in the order the
    combinations first appear, rows in order: ``DataFrame.groupby(by, sort=False)``, without pandas
    (a row with a missing key is left out, as groupby's ``dropna`` does)."""
    rows: dict[tuple[Any, ...], list[int]] = {}
    for i, key in enumerate(zip(*(list(table[c]) for c in by), strict=True)):
        if not any(_missing(k) for k in key):
            rows.setdefault(key, []).append(i)
    return [(key, np.array(idx, dtype=np.int64)) for key, idx in rows.items()]


def sorted_rows(values: Any) -> NDArray[np.int64]:
    """The order ``sort_values`` puts ``values`` in (numpy's quicksort, missing values last)."""
    v = np.asarray(values, dtype=float)
    nan = np.isnan(v)
    idx = np.arange(len(v))
    return np.concatenate([idx[~nan][v[~nan].argsort(kind="quicksort")], idx[nan]])


def chart_versus_frequency(df: Columns, value: str, ylabel: str, title: str, threshold: float | None = None,
                           paper: Columns | None = None, group: Sequence[str] = ("system",),
                           paper_label: str = "Table II") -> Chart:
    """``value`` against frequency, one line per group (in the order they appear, each sorted by frequency);
    optionally the paper's points and a threshold. ``df`` and ``paper`` are tables as columns."""
    chart = Chart("Reference frequency (Hz)", ylabel, title, size=(7, 4.5))
    freq = np.asarray(df["freq_hz"], dtype=float)
    values = np.asarray(df[value], dtype=float)
    for i, (key, rows) in enumerate(groups(df, list(group))):
        name = ", ".join(str(k) for k in key)
        rows = rows[sorted_rows(freq[rows])]
        chart.plot(freq[rows], values[rows], "o-", color=f"C{i % 10}", label=name, lw=1.3, ms=4)
        if paper is not None and len(group) == 1:
            sysname = key[0]
            col = f"{value.split('_')[0]}_{str(sysname).replace('-', '_')}"
            if value == "P_mm":
                col = f"P_{str(sysname).replace('-', '_')}_mm"
            if col in paper:
                chart.plot(paper["freq_hz"], paper[col], "x", color=f"C{i % 10}", ms=7, mew=1.5)
    if threshold is not None:
        chart.axhline(threshold, color="k", ls=":", lw=1, label=f"{threshold:g} % threshold")
    if paper is not None:
        chart.plot([], [], "kx", label=f"paper ({paper_label})")
    return chart


def plot_versus_frequency(df: Columns, value: str, path: Path, ylabel: str, title: str,
                          threshold: float | None = None, paper: Columns | None = None,
                          group: Sequence[str] = ("system",), paper_label: str = "Table II",
                          plotter: Plotter | None = None) -> None:
    """Draw :func:`chart_versus_frequency` into ``path`` (by ``plotter``, else here and now)."""
    chart = chart_versus_frequency(df, value, ylabel, title, threshold, paper, group, paper_label)
    (plotter or Plotter()).draw(chart, path)


def plot_parameter(df: pd.DataFrame, param: str, value: str, path: Path, ylabel: str, title: str,
                   plotter: Plotter | None = None) -> None:
    """``value`` against a swept parameter, one line per system."""
    chart = Chart(param, ylabel, title, size=(7, 4.5))
    for i, (system, sub) in enumerate(df.groupby("system", sort=False)):
        sub = sub.sort_values(param)
        chart.plot(sub[param], sub[value], "o-", color=f"C{i % 10}", label=str(system), lw=1.3, ms=4)
    (plotter or Plotter()).draw(chart, path)


def _box_labels(labels: list[str]) -> dict[str, list[str]]:
    """``boxplot``'s keyword for the boxes' tick labels: ``tick_labels`` from matplotlib 3.9 (which
    deprecates ``labels``), ``labels`` before."""
    import matplotlib

    return {"tick_labels" if matplotlib.__version_info__ >= (3, 9) else "labels": labels}


def plot_robustness(runs: pd.DataFrame, path: Path, title: str) -> None:
    """Distribution of F per system at each frequency: boxes 25-75 %, whiskers 5-95 %."""
    plt = _pyplot()
    systems = list(dict.fromkeys(runs["system"]))
    freqs = sorted(set(runs["freq_hz"]))
    fig, axes = plt.subplots(1, len(systems), figsize=(3.2 * len(systems) + 1, 4.5), sharey=True, squeeze=False)
    for ax, system in zip(axes[0], systems, strict=True):
        sub = runs[runs["system"] == system]
        data = [sub.loc[sub["freq_hz"] == f, "F"].to_numpy() for f in freqs]
        ax.boxplot(data, whis=(5, 95), showfliers=False, **_box_labels([f"{f:g}" for f in freqs]))
        ax.axhline(95.0, color="k", ls=":", lw=1)
        ax.set_title(system, fontsize=10)
        ax.set_xlabel("frequency (Hz)")
        ax.grid(True, lw=0.3)
    axes[0][0].set_ylabel("Figure of merit F (%)")
    fig.suptitle(title + " (boxes 25-75 %, whiskers 5-95 %, dotted: 95 %)", fontsize=10)
    save_figure(fig, path)
    plt.close(fig)


def plot_friction(curves: Sequence[tuple[str, np.ndarray, np.ndarray]], path: Path, title: str) -> None:
    """Force against velocity, like the paper's Fig. 3."""
    chart = Chart("Velocity (m/s)", "Force (N)", title, size=(6.5, 4.5), legend=len(curves) > 1)
    for i, (label, v, f) in enumerate(curves):
        chart.plot(v, f, "-", color=f"C{i % 10}", lw=1.5, label=label)
    chart.axhline(0, color="k", lw=0.5)
    chart.axvline(0, color="k", lw=0.5)
    draw(chart, path)


def plot_fit(cells: pd.DataFrame, path: Path, title: str) -> None:
    """A fit's cells against frequency, one colour per system: the table (crosses), the start
    (dotted) and the fit (solid). F as its shortfall 100 - F on a log axis (so 99.9 and 57 %
    are both readable), P in mm."""
    from matplotlib.lines import Line2D

    plt = _pyplot()
    quantities = [q for q in ("F", "P_mm") if q in set(cells["quantity"])]
    systems = list(dict.fromkeys(cells["system"]))
    colour = {s: f"C{i % 10}" for i, s in enumerate(systems)}
    fig, axes = plt.subplots(1, len(quantities), figsize=(5.4 * len(quantities) + 0.4, 4.6), squeeze=False)
    for ax, q in zip(axes[0], quantities, strict=True):
        sub = cells[cells["quantity"] == q]

        def shown(column: pd.Series, q: str = q) -> np.ndarray:
            y = column.to_numpy(dtype=float)
            return np.maximum(100.0 - y, 1e-3) if q == "F" else y

        for s in systems:
            c = sub[sub["system"] == s].sort_values("freq_hz")
            if c.empty:
                continue
            ax.plot(c["freq_hz"], shown(c["start"]), ":", color=colour[s], lw=1.3)
            ax.plot(c["freq_hz"], shown(c["ours"]), "o-", color=colour[s], lw=1.4, ms=4, label=s)
            ax.plot(c["freq_hz"], shown(c["target"]), "x", color=colour[s], ms=8, mew=1.6)
        if q == "F":
            ax.set_yscale("log")
        ax.set_xlabel("Reference frequency (Hz)")
        ax.set_ylabel("Shortfall 100 - F (%), log scale" if q == "F" else "Peak error P (mm)")
        ax.grid(True, lw=0.3, which="both" if q == "F" else "major")
    axes[0][0].legend(fontsize=8, loc="best")  # the systems' colours, the same in every panel
    key = [Line2D([], [], color="k", ls="", marker="x", ms=7, mew=1.5, label="table"),
           Line2D([], [], color="k", ls=":", lw=1.3, label="start"),
           Line2D([], [], color="k", ls="-", marker="o", ms=4, lw=1.4, label="fitted")]
    fig.legend(handles=key, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path, rect=(0, 0.05, 1, 1))
    plt.close(fig)
