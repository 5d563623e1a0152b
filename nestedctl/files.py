"""Reading the files a user names: a spec, a table, a reference or friction file, a rig's log.

One reader for all of them (:func:`read_text`): a regular file (a FIFO would block forever,
``/dev/zero`` would fill the memory), of at most a size, read without following a swap between the
check and the open, and decoded as UTF-8. Each failure is one line, ``<label>: <what is wrong>``,
raised as the caller's error class (a spec's :class:`ConfigError`, a log's ``LogError``).
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path

from nestedctl.errors import ConfigError, NestedCtlError

#: The largest spec, table, reference or friction file (bytes).
MAX_FILE_BYTES = 10_000_000


@dataclass(frozen=True)
class Kind:
    """What is read, for the messages: the error raised, the size limit, how the size is shown, what
    such a file is called and what the user should give instead of a folder or a device."""

    error: type[NestedCtlError] = ConfigError
    max_bytes: int = MAX_FILE_BYTES
    size_digits: int = 1  # the size in MB is shown with this many decimals
    called: str = "a spec or table file"  # "... more than the 10 MB <called> may be"
    folder: str = "a file"  # "is a folder, not <folder>"
    give: str = "a file"  # "is a FIFO, not a regular file; give <give>"
    kinds: bool = True  # name the kind of a non-regular file (a FIFO, a device)
    text: str = "UTF-8 text"  # "is not <text> (byte ...)"
    nul: str | None = None  # refuse a NUL byte, saying "is not <nul> (a NUL byte at ...)"


SPEC = Kind()


def check_file(path: Path, label: str, kind: Kind = SPEC) -> int:
    """Check that ``path`` names a regular file of at most ``kind.max_bytes`` before opening it;
    return its size. Raise ``kind.error`` as ``<label>: <what is wrong>``."""
    err = kind.error
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise err(f"{label}: no such file") from None
    except ValueError:  # embedded NUL byte
        raise err(f"{label}: not a usable file name (it holds a NUL byte)") from None
    except OSError as exc:
        raise err(f"{label}: cannot read: {exc.strerror}") from None
    if stat.S_ISDIR(info.st_mode):
        raise err(f"{label}: is a folder, not {kind.folder}")
    if not stat.S_ISREG(info.st_mode):
        if not kind.kinds:
            raise err(f"{label}: is not a regular file; give {kind.give}")
        what = "a FIFO" if stat.S_ISFIFO(info.st_mode) else \
            "a device" if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode) else "not a regular file"
        raise err(f"{label}: is {what}, not a regular file; give {kind.give}")
    if info.st_size > kind.max_bytes:
        raise err(f"{label}: is {info.st_size / 1e6:.{kind.size_digits}f} MB, more than the "
                  f"{kind.max_bytes / 1e6:g} MB {kind.called} may be")
    return int(info.st_size)


def read_text(path: Path, label: str, kind: Kind = SPEC) -> str:
    """The text of a regular UTF-8 file of at most ``kind.max_bytes`` (see :func:`check_file`)."""
    err = kind.error
    check_file(path, label, kind)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise err(f"{label}: cannot read: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):  # replaced since the check
                raise err(f"{label}: is not a regular file; give {kind.give}")
            data = fh.read(kind.max_bytes + 1)
    except OSError as exc:
        raise err(f"{label}: cannot read: {exc.strerror or exc}") from None
    if len(data) > kind.max_bytes:
        raise err(f"{label}: is more than the {kind.max_bytes / 1e6:g} MB {kind.called} may be")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise err(f"{label}: is not {kind.text} (byte 0x{data[exc.start]:02x} at position {exc.start})") from None
    if kind.nul is not None:
        nul = data.find(b"\0")
        if nul >= 0:
            line = data.count(b"\n", 0, nul) + 1
            raise err(f"{label}: is not {kind.nul} (a NUL byte at position {nul}, line {line})")
    return text
