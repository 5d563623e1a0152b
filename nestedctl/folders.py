"""Results folders and files: whole or not at all, and only where nestedctl may write.

Every output folder nestedctl writes holds a marker file, ``.nestedctl``, naming the command that
wrote it (``{"written_by": "nestedctl", "command": "sweep"}``), and a list of the files it wrote,
``.nestedctl-files``. A single file (``friction``'s PNG) carries the same marker in a PNG text
chunk (keyword ``nestedctl``). Writing takes two steps:

1. :func:`reserve` -- called before any computation -- checks the target and locks it. The name
   must be valid for the file system (no NUL byte, short enough, not named like a lock or staging
   copy). A symbolic link given as the target is written through: its target is replaced, the link
   kept. The target must not be the current folder, a parent of it, the home folder, the
   file-system root or a folder holding a ``.git``. An existing folder must be empty or carry the
   marker of the same command (nothing else counts); an existing file must carry the marker, unless
   the caller forces it (``--force``). The parent must be writable (missing parents are created,
   and removed again if nothing is written). The lock is ``fcntl.flock`` (exclusive, non-blocking)
   on ``.NAME.lock`` beside the target: a second run writing the same target is refused at once.
   The lock file records its holder (pid) and every staging or old copy the holder creates, each
   recorded before it is created. Holding the lock, the reservation removes the copies the lock
   file's previous holder recorded (a run that was killed: every writer holds the lock, so none of
   them is in use) -- and only those: entries the user made that are merely named like them stay.
2. :func:`staged_dir` (:func:`staged_file` for one file) gives a fresh ``.NAME.partial-PID-XXXXXXXX``
   beside the target, with the user's umask; the caller writes into it, and only when everything
   is written (and the marker and the list added) is it moved into place, with SIGINT, SIGTERM and
   SIGHUP held meanwhile: the files in the earlier folder that nestedctl did not write (by its
   list; for a folder written before the list existed, those the new results do not hold) are moved
   into the new folder and named in one line on stderr, the earlier result is renamed to
   ``.NAME.old-PID-XXXXXXXX``, the new one renamed into place and the old copy removed. A signal
   that arrives during the move undoes it before it is acted on. Any failure or interrupt (every
   BaseException) removes the staging folder and leaves the earlier result (and the user's files in
   it) untouched; an OSError while writing (a full disk, ...) becomes a one-line :class:`OutputError`.

"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import secrets
import shutil
import stat
import struct
import sys
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from nestedctl import _signals
from nestedctl.errors import OutputError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no advisory locks
    fcntl = None  # type: ignore[assignment]

#: The marker file in every output folder nestedctl writes.
MARKER = ".nestedctl"
#: Beside the marker: the files nestedctl wrote into the folder (relative paths), so that a rerun
#: replaces those and keeps the rest.
FILES = ".nestedctl-files"
_OWN = (MARKER, FILES)
#: The keyword of the PNG text chunk that marks a single file nestedctl wrote.
PNG_KEYWORD = "nestedctl"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Bytes a staging name adds to the target's name: "." + ".partial-" + pid (<= 10) + "-" + 8 random.
_STAGING_EXTRA = 1 + len(".partial-") + 10 + 1 + 8
_NAME_MAX, _PATH_MAX = 255, 4096  # where the file system does not say
#: Names of nestedctl's lock files and staging / old copies (``.NAME.lock``, ``.NAME.partial-*``,
#: ``.NAME.old-*``): a target may not be named so.
_OWN_NAME = re.compile(r"\..+\.(lock|partial-.*|old-\d.*)", re.DOTALL)
_SHOWN_KEPT = 5  # entries named in the note on the files kept


def marker_text(command: str) -> str:
    """The marker file's content for results written by ``nestedctl COMMAND``."""
    return json.dumps({"written_by": "nestedctl", "command": command}) + "\n"


def _read_json(path: Path) -> Any:
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return None
        with path.open(encoding="utf-8") as fh:
            return json.loads(fh.read(1 << 20))
    except (OSError, ValueError):
        return None


def _command_of(data: Any) -> str | None:
    ok = isinstance(data, dict) and data.get("written_by") == "nestedctl" and isinstance(data.get("command"), str)
    return str(data["command"]) if ok else None


def written_by(folder: Path) -> str | None:
    """The nestedctl command that wrote ``folder`` (its marker), or None if nestedctl did not write it."""
    return _command_of(_read_json(Path(folder) / MARKER))


def written_files(folder: Path) -> set[str] | None:
    """The files (relative paths) nestedctl wrote into ``folder``, or None where it holds no list
    (results written before the list existed)."""
    data = _read_json(Path(folder) / FILES)
    if not (isinstance(data, dict) and data.get("written_by") == "nestedctl" and isinstance(data.get("files"), list)
            and all(isinstance(f, str) for f in data["files"])):
        return None
    return set(data["files"])


def _png_chunks(head: bytes) -> Iterator[tuple[bytes, bytes]]:
    """The (type, data) of the chunks at the start of a PNG's bytes, up to the image data."""
    pos = len(_PNG_SIGNATURE)
    while pos + 8 <= len(head):
        size, kind = struct.unpack(">I4s", head[pos:pos + 8])
        if kind == b"IDAT" or pos + 12 + size > len(head):
            return
        yield kind, head[pos + 8:pos + 8 + size]
        pos += 12 + size


def file_written_by(path: Path) -> str | None:
    """The nestedctl command that wrote the file ``path`` (the marker in its PNG text chunk), or None."""
    try:
        with open(path, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                return None
            head = fh.read(1 << 16)
    except OSError:
        return None
    if not head.startswith(_PNG_SIGNATURE):
        return None
    for kind, data in _png_chunks(head):
        key, _, text = data.partition(b"\0")
        if kind == b"tEXt" and key == PNG_KEYWORD.encode():
            with contextlib.suppress(ValueError):
                return _command_of(json.loads(text.decode("latin-1")))
    return None


def _stamp_png(path: Path, command: str) -> None:
    """Add the marker of ``nestedctl COMMAND`` to the PNG ``path`` as a text chunk after its header
    (a file that is not a PNG is left as it is)."""
    data = path.read_bytes()
    ihdr_end = len(_PNG_SIGNATURE) + 12 + 13
    if not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
        return
    body = b"tEXt" + PNG_KEYWORD.encode() + b"\0" + marker_text(command).strip().encode("latin-1")
    chunk = struct.pack(">I", len(body) - 4) + body + struct.pack(">I", zlib.crc32(body))
    path.write_bytes(data[:ihdr_end] + chunk + data[ihdr_end:])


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


#: The one line for a working folder that was removed (os.getcwd fails).
NO_WORKING_FOLDER = ("the working folder no longer exists (it was removed or moved); change to an existing "
                     "folder and run the command again")


def _check_name(target: Path, what: str, name_what: str, kind: Literal["dir", "file"]) -> None:
    text = str(target)
    if "\0" in text:
        raise OutputError(f"{name_what if chr(0) in target.name else what}: {text!r} holds a NUL byte")
    try:
        absolute = Path(os.path.abspath(target))
    except FileNotFoundError:
        raise OutputError(f"{what}: {text!r}: {NO_WORKING_FOLDER}") from None
    if _OWN_NAME.fullmatch(target.name):
        shown = target.name if len(target.name) <= 40 else target.name[:40] + "..."
        raise OutputError(f"{name_what}: {shown!r} is named like one of nestedctl's lock files or staging copies "
                          "(.NAME.lock, .NAME.partial-*, .NAME.old-*); choose another name")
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


def _through_link(target: Path, what: str) -> Path:
    """``target``, or where it points if it is a symbolic link (results are written through the link,
    which is kept); a link to nothing is refused."""
    if not os.path.islink(target):
        return target
    real = Path(os.path.realpath(target))
    if not os.path.lexists(real) or os.path.islink(real):
        raise OutputError(f"{what}: {str(target)!r} is a symbolic link to {os.readlink(target)!r}, which does "
                          "not exist; choose another target or fix the link")
    return real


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


def _check_replaceable(target: Path, command: str, what: str, kind: Literal["dir", "file"],
                       force: bool = False, shown: str | None = None) -> None:
    """Refuse a target that exists and may not be replaced by ``nestedctl COMMAND``'s results
    (a file nestedctl did not write only with ``force``). ``shown``: how messages name it."""
    shown = shown or repr(str(target))
    if kind == "file":
        if target.is_dir():
            raise OutputError(f"{what}: {shown} is a folder; give a file name ending in .png")
        if not os.path.lexists(target):
            return
        if not target.is_file():
            raise OutputError(f"{what}: {shown} exists and is not a regular file; choose another file name")
        if not force and file_written_by(target) is None:
            raise OutputError(f"{what}: {shown} exists and was not written by nestedctl; choose another file "
                              "name, or give --force to replace it")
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
            why = (f"{str(d.parent)!r} is not writable ({exc.strerror or exc})"
                   if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOENT) else str(exc.strerror or exc))
            raise OutputError(f"{what}: cannot create {str(folder)!r}: {why}") from None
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
    force: bool = False
    #: The staging and old copies this run recorded in its lock file (names beside the target).
    staging: list[str] = field(default_factory=list)
    #: Those the lock file's previous holder recorded (a run that was killed).
    stale: list[str] = field(default_factory=list)


#: Targets this process holds, by absolute path: staged_dir / staged_file write under them.
_HELD: dict[Path, Reservation] = {}


def _key(target: Path) -> Path:
    target = Path(target)
    if os.path.islink(target):
        return Path(os.path.realpath(target))
    return Path(os.path.realpath(target.parent)) / target.name


def _own_copy(name: str, target: Path) -> bool:
    """Whether ``name`` is the name of a staging or old copy of ``target`` (as this module makes them)."""
    return "/" not in name and name.startswith((f".{target.name}.partial-", f".{target.name}.old-"))


def _lock_record(res: Reservation) -> bytes:
    return (json.dumps({"written_by": "nestedctl", "pid": os.getpid(), "staging": res.staging}) + "\n").encode()


def _write_record(res: Reservation) -> None:
    """Write the lock file's record (this run's pid and staging copies); OSError as one line."""
    if res.fd < 0:
        return
    data = _lock_record(res)
    try:
        os.ftruncate(res.fd, 0)
        if os.pwrite(res.fd, data, 0) != len(data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    except OSError as exc:
        raise OutputError(f"{res.what}: cannot write the lock file {str(res.lock_path)!r}: {exc.strerror or exc}; "
                          "nothing was written") from None


def _previous_record(res: Reservation, fd: int) -> list[str] | None:
    """The staging copies the lock file's previous holder recorded ([] for an empty lock file), or None
    if the file is not a lock file of nestedctl's."""
    try:
        data = os.pread(fd, 1 << 20, 0)
    except OSError:
        return None
    if not data.strip():
        return []  # just created, or left by a version that wrote nothing into it
    try:
        record = json.loads(data.decode("utf-8"))
    except ValueError:
        return None
    if not (isinstance(record, dict) and record.get("written_by") == "nestedctl"):
        return None
    staging = record.get("staging")
    return [s for s in staging if isinstance(s, str)] if isinstance(staging, list) else []


def _lock(res: Reservation) -> None:
    busy = (f"{res.what}: another nestedctl run is writing {str(res.target)!r}; wait for it to finish "
            "or choose another folder")
    if fcntl is None:  # pragma: no cover
        return
    shown, where = repr(str(res.target)), str(res.lock_path.parent)
    foreign = (f"{res.what}: {str(res.lock_path)!r}, beside {shown}, is named like nestedctl's lock file but "
               "was not written by it; move it away or choose another target")
    for _ in range(10):
        try:
            fd = os.open(res.lock_path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
                         | getattr(os, "O_CLOEXEC", 0), 0o666)
        except OSError as exc:
            if exc.errno == errno.ELOOP or os.path.islink(res.lock_path):
                raise OutputError(foreign) from None
            doing = "replace" if os.path.lexists(res.target) else "create"
            raise OutputError(f"{res.what}: cannot {doing} {shown}: {where!r} is not writable "
                              f"({exc.strerror or exc})") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise OutputError(foreign)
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
        if not same:
            os.close(fd)
            continue
        previous = _previous_record(res, fd)
        if previous is None:
            os.close(fd)  # the user's file: neither written nor removed
            raise OutputError(foreign)
        res.fd, res.stale = fd, previous
        try:
            _write_record(res)
        except OutputError:
            _unlock(res)
            raise
        return
    raise OutputError(busy)


def _unlock(res: Reservation) -> None:
    if res.fd < 0:
        return
    left = [s for s in res.staging if os.path.lexists(res.lock_path.parent / s)]
    if not left:  # else the record stays, for the next run to remove what could not be removed here
        with contextlib.suppress(OSError):
            os.unlink(res.lock_path)  # before unlocking, so that a waiting run retries on a fresh file
    os.close(res.fd)
    res.fd = -1


def _remove_stale(res: Reservation) -> None:
    """Remove the staging and old copies the lock file's previous holder recorded (we hold the lock,
    and every run writing the target holds it, so none of them is in use); nothing else.

    A run killed in the middle of its move left the earlier result as its old copy (renamed back
    into place here) and perhaps the user's files in its staging folder (moved back here: those
    its list of nestedctl's files does not name)."""
    parent = res.lock_path.parent
    names = [n for n in res.stale if _own_copy(n, res.target) and os.path.lexists(parent / n)]
    if not os.path.lexists(res.target):
        for name in names:
            if name.startswith(f".{res.target.name}.old-") and written_by(parent / name) == res.command:
                with contextlib.suppress(OSError):
                    (parent / name).rename(res.target)
                break
    for name in names:
        path = parent / name
        if not os.path.lexists(path):
            continue
        if res.kind == "dir" and path.is_dir() and not path.is_symlink() and written_files(path) is not None:
            theirs, _ = _theirs(path, path)
            if theirs and not _move_back(path, theirs, res.target):
                continue  # the user's files stay where they are
        _remove(path)


def _move_back(folder: Path, theirs: list[str], target: Path) -> bool:
    """Move the entries ``theirs`` of ``folder`` into the folder ``target``; whether all went."""
    if not target.is_dir():
        return False
    ok = True
    for rel in theirs:
        try:
            if os.path.lexists(target / rel):
                raise FileExistsError(rel)
            (target / rel).parent.mkdir(parents=True, exist_ok=True)
            os.rename(folder / rel, target / rel)
        except OSError:
            ok = False
    return ok


def _fresh(res: Reservation, label: str, suffix: str = "", make: Literal["dir", "file"] | None = None) -> Path:
    """A new name ``.NAME.LABEL-PID-XXXXXXXX[SUFFIX]`` beside the target, recorded in the lock file
    before it is created (``make``: as a folder or an empty file; None: only named)."""
    parent = res.lock_path.parent
    for _ in range(100):
        name = f".{res.target.name}.{label}-{os.getpid()}-{secrets.token_hex(4)}{suffix}"
        path = parent / name
        if os.path.lexists(path):
            continue
        res.staging.append(name)
        _write_record(res)
        try:
            if make == "dir":
                os.mkdir(path, 0o700)
            elif make == "file":
                os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o600))
        except FileExistsError:
            res.staging.remove(name)
            continue
        except OSError as exc:
            res.staging.remove(name)
            raise OutputError(f"{res.what}: cannot write in {str(parent)!r}: {exc.strerror or exc}") from None
        return path
    raise OutputError(f"{res.what}: cannot find a free staging name in {str(parent)!r}")


@contextlib.contextmanager
def reserve(target: Path, command: str, what: str = "output folder", name_what: str | None = None,
            kind: Literal["dir", "file"] = "dir", force: bool = False) -> Iterator[Reservation]:
    """Check ``target`` can take ``nestedctl COMMAND``'s results and lock it; release on exit.

    Call it before the computation, so that nothing is found wrong only afterwards. ``what`` names
    the target in messages (``--out``, ``outputs.dir``), ``name_what`` its last component (``name``).
    ``force`` (files only) lets an existing file that nestedctl did not write be replaced. A symbolic
    link is written through (the file or folder it points to is replaced; the link stays).
    Raises :class:`OutputError` with one line saying what is wrong.
    """
    target = Path(target)
    _check_name(target, what, name_what or what, kind)
    given, target = target, _through_link(target, what)
    shown = f"{str(given)!r} (a link to {str(target)!r})" if given != target else None
    if kind == "dir":
        reason = _protected(target)
        if reason is not None:
            raise OutputError(f"{what}: {str(target)!r} {reason}; choose a new folder for the results")
    _check_replaceable(target, command, what, kind, force, shown)
    created = _make_parents(target.parent, what)
    key = _key(target)
    res = Reservation(target, command, what, kind, key.with_name(f".{target.name}.lock"), created=created,
                      force=force)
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


def _listing(folder: Path) -> list[str]:
    """Every file (and link) under ``folder`` (not following links), as relative POSIX paths, sorted;
    the marker and the list left out."""
    found = []
    for dirpath, dirnames, filenames in os.walk(folder):
        rel = Path(dirpath).relative_to(folder)
        dirnames.sort()
        for name in filenames + [d for d in dirnames if os.path.islink(os.path.join(dirpath, d))]:
            path = (rel / name).as_posix()
            if path not in _OWN:
                found.append(path)
    return sorted(found)


def _theirs(old: Path, new: Path) -> tuple[list[str], bool]:
    """The entries in the earlier folder ``old`` that nestedctl did not write (by its list; without
    one, those that the new results ``new`` do not hold), each as a relative path (a folder of the
    user's whole); and whether ``old`` had a list."""
    listed = written_files(old)
    had_list = listed is not None
    ours = listed if listed is not None else set(_listing(new))
    ours_dirs = {p.rsplit("/", 1)[0] for p in ours if "/" in p}
    ours_dirs |= {d.rsplit("/", i)[0] for d in list(ours_dirs) for i in range(1, d.count("/") + 1)}
    theirs: list[str] = []

    def walk(rel: str) -> None:
        for entry in sorted(os.scandir(old / rel if rel else old), key=lambda e: e.name):
            path = f"{rel}/{entry.name}" if rel else entry.name
            if not rel and entry.name in _OWN:
                continue
            if entry.is_dir(follow_symlinks=False) and path in ours_dirs:
                walk(path)
            elif path not in ours or entry.is_dir(follow_symlinks=False):
                theirs.append(path)

    walk("")
    return theirs, had_list


def _swap(tmp: Path, target: Path, res: Reservation) -> tuple[list[str], bool]:
    """Move ``tmp`` into place as ``target`` (see the module's docstring); return the entries of the
    user's moved over from the earlier folder, and whether it listed nestedctl's files."""
    theirs, had_list = _theirs(target, tmp) if target.is_dir() else ([], True)
    for rel in theirs:
        clash = next((p for p in [*Path(rel).parents][:-1][::-1] if os.path.lexists(tmp / p)
                      and not (tmp / p).is_dir()), None)
        if clash is not None or os.path.lexists(tmp / rel):
            raise OutputError(f"{res.what}: {str(target / rel)!r} was not written by nestedctl, and the new results "
                              "hold a file of that name; move it away and run again; nothing was written (earlier "
                              "results there are untouched)")
    old = _fresh(res, "old") if os.path.lexists(target) else None
    moved: list[str] = []
    made: list[Path] = []
    swapped = False

    def undo() -> None:
        nonlocal swapped
        if swapped:
            target.rename(tmp)
            swapped = False
        if old is not None and os.path.lexists(old) and not os.path.lexists(target):
            old.rename(target)
        while moved:
            rel = moved[-1]
            os.rename(tmp / rel, target / rel)
            moved.pop()

    with _signals.held() as got:
        try:
            for rel in theirs:
                for p in [*Path(rel).parents][:-1][::-1]:
                    if not (tmp / p).is_dir():
                        (tmp / p).mkdir()
                        made.append(tmp / p)
                os.rename(target / rel, tmp / rel)
                moved.append(rel)
            if old is not None:
                target.rename(old)
            tmp.rename(target)
            swapped = True
            if got:  # an interrupt during the move: undone before it is acted on
                undo()
        except BaseException as exc:
            try:
                undo()
            except OSError as again:  # the user's files are kept where they are now: never removed
                with contextlib.suppress(ValueError):
                    res.staging.remove(tmp.name)
                with contextlib.suppress(OutputError):
                    _write_record(res)
                raise OutputError(f"{res.what}: cannot move the results into {str(target)!r} ({exc}), nor move "
                                  f"back the files that nestedctl did not write ({again.strerror or again}); they "
                                  f"are in {str(tmp)!r}") from None
            if isinstance(exc, OSError):
                raise OutputError(f"{res.what}: cannot move the results into {str(target)!r}: "
                                  f"{exc.strerror or exc}") from None
            raise
    if old is not None:
        _remove(old)
    return theirs, had_list


def _say_kept(theirs: list[str], had_list: bool, target: Path, what: str) -> None:
    if not theirs:
        return
    shown = ", ".join(theirs[:_SHOWN_KEPT]) + (f" and {len(theirs) - _SHOWN_KEPT} more" if len(theirs) > _SHOWN_KEPT
                                               else "")
    why = "that nestedctl did not write" if had_list else "that this run did not write"
    noun = "entry" if len(theirs) == 1 else "entries"
    print(f"note: {what}: kept {len(theirs)} {noun} in {str(target)!r} {why}: {shown}", file=sys.stderr, flush=True)


@contextlib.contextmanager
def staged_dir(target: Path, what: str = "output folder", command: str = "sweep") -> Iterator[Path]:
    """Yield a fresh staging folder; when the body completes it replaces ``target`` whole (the files
    of the earlier folder that nestedctl did not write are moved over into it, and named on stderr).

    Under the caller's :func:`reserve` of ``target`` if there is one (its ``what`` and command
    are used), else under one taken here.
    """
    target = Path(target)
    held = _held(target)
    if held is None:
        with reserve(target, command, what), staged_dir(target, what, command) as tmp:
            yield tmp
        return
    target = held.target
    tmp = _fresh(held, "partial", make="dir")
    try:
        try:
            os.chmod(tmp, 0o777 & ~_umask())
            yield tmp
            (tmp / MARKER).write_text(marker_text(held.command))
            listing = {"written_by": "nestedctl", "files": _listing(tmp)}
            (tmp / FILES).write_text(json.dumps(listing, indent=1) + "\n")
        except OutputError:
            raise
        except OSError as exc:
            raise _write_error(exc, target, held.what) from None
        _signals.check()  # an interrupt that a library swallowed: nothing is moved into place
        _check_replaceable(target, held.command, held.what, "dir")  # still ours, just before replacing it
        theirs, had_list = _swap(tmp, target, held)
        _say_kept(theirs, had_list, target, held.what)
    finally:
        if tmp.name in held.staging:
            _remove(tmp)


@contextlib.contextmanager
def staged_file(target: Path, what: str = "output file", command: str = "friction",
                force: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; when the body completes it replaces ``target``
    (a PNG gets nestedctl's marker in a text chunk). ``force``: replace a file nestedctl did not write."""
    target = Path(target)
    held = _held(target)
    if held is None:
        with reserve(target, command, what, kind="file", force=force), \
                staged_file(target, what, command) as tmp:
            yield tmp
        return
    target = held.target
    tmp = _fresh(held, "partial", target.suffix, make="file")
    try:
        try:
            os.chmod(tmp, 0o666 & ~_umask())
            yield tmp
            if target.suffix.lower() == ".png":
                _stamp_png(tmp, held.command)
        except OutputError:
            raise
        except OSError as exc:
            raise _write_error(exc, target, held.what) from None
        _signals.check()
        _check_replaceable(target, held.command, held.what, "file", held.force)
        try:
            tmp.replace(target)
        except OSError as exc:
            raise OutputError(f"{held.what}: cannot move the results into {str(target)!r}: "
                              f"{exc.strerror or exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
