"""Ctrl-C, SIGTERM and SIGHUP for the command line: one line and exit 130 (143, 129), at any moment.

While a command runs (:func:`running`), the first such signal raises ``KeyboardInterrupt`` so that
every clean-up runs (a half-written output folder is removed, worker processes are stopped, the
output's lock is released) and the command prints its own one line. A signal that comes while the
process is already stopping for an earlier one is noted and otherwise ignored: the clean-up it
would cut short is what leaves nothing behind, and it takes a second or two at most. Within
:func:`held` (the lock's taking and release), a signal waits for the end of the section.

Before a command starts (interpreter start-up, imports, option parsing) and after it has finished
(its output folder in place, its lock released: :func:`running` ends after both), there is nothing
to clean up: the handler prints one line itself and exits at once, instead of letting a traceback
or Click's 'Aborted!' out.
SIGHUP (a closed terminal, a dropped ssh session) is SIGTERM's twin: the same line, exit 129;
if the terminal is gone the line is lost, the clean-up is not.

Only the standard library is imported here, so the handler is in place before anything slow.
:func:`die_with_parent` is for worker processes: they end when the process that started them does.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from types import FrameType
from typing import Any

#: The signals that stop a command: Ctrl-C, SIGTERM (kill, a service manager) and SIGHUP (the terminal).
STOPS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM) + (
    (signal.SIGHUP,) if hasattr(signal, "SIGHUP") else ())

#: The signals received, in order (the first is the one acted upon).
received: list[int] = []
#: "starting" (before the command), "running" or "finished".
phase = "starting"

_acted = False  # the first signal's KeyboardInterrupt raised, or its exit under way
_holding = 0  # depth of held() sections
_notes: list[list[int]] = []  # the lists of the held() sections open now


def _act(signum: int) -> None:
    global _acted
    _acted = True
    if phase == "running":
        raise KeyboardInterrupt
    name = signal.Signals(signum).name
    tail = "; nothing was written" if phase == "starting" else " after the command had finished"
    with contextlib.suppress(OSError):  # no terminal any more (SIGHUP): the clean-up still runs
        os.write(2, f"error: interrupted ({name}){tail}\n".encode())
    os._exit(128 + signum)


def _handler(signum: int, frame: FrameType | None) -> None:
    received.append(signum)
    for got in _notes:
        got.append(signum)
    if _acted or _holding:  # already stopping (or, held, acted upon at the section's end)
        return
    _act(signum)


def install() -> None:
    """Handle SIGINT, SIGTERM and SIGHUP (unless the caller set them to be ignored)."""
    for sig in STOPS:
        if signal.getsignal(sig) in (signal.SIG_DFL, signal.default_int_handler, _handler):
            signal.signal(sig, _handler)


@contextlib.contextmanager
def running() -> Iterator[None]:
    """The span of a command's body: signals raise KeyboardInterrupt there."""
    global phase, _acted
    phase = "running"
    received.clear()  # in-process use: an earlier command's signals are not this one's
    _acted = False
    try:
        yield
    finally:
        phase = "finished"


@contextlib.contextmanager
def held() -> Iterator[list[int]]:
    """A section that a signal must not cut in two (taking or releasing an output's lock, moving
    results into place). Yields the list of the signals that arrive within it (the body may look,
    e.g. to undo a move); each is acted upon when the section ends: under the command line's
    handler as it would have been (``KeyboardInterrupt`` while running), elsewhere (library use) by
    the handler that was in place, which the section stands in for meanwhile (signals only reach
    the main thread: in another thread the section holds nothing)."""
    global _holding
    got: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield got
        return

    def note(signum: int, frame: FrameType | None) -> None:
        got.append(signum)

    saved: dict[int, Any] = {}
    for sig in STOPS:
        old = signal.getsignal(sig)
        if old is not _handler and old not in (signal.SIG_IGN, None):  # None: set outside Python
            saved[sig] = old
            signal.signal(sig, note)
    _holding += 1
    _notes.append(got)
    try:
        yield got
    finally:
        _holding -= 1
        _notes.remove(got)
        for held_sig, old in saved.items():
            signal.signal(held_sig, old)
        for num in [n for n in got if n in saved]:  # held from another handler: handed to it now
            if callable(handler := saved[num]):
                handler(num, None)
            else:
                signal.raise_signal(num)
        if not _holding and received and not _acted:
            _act(received[0])


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a signal arrived while the command runs.

    The handler's own ``KeyboardInterrupt`` can be swallowed by code that catches every
    exception (a bare ``except:`` in a library, a finalizer); the engine's slice loop and the
    move of results into place call this, so that a signal still stops the command and
    nothing is moved into place after it. Outside the command line (no handler), a no-op.
    """
    if phase == "running" and received:
        raise KeyboardInterrupt


#: prctl's option that has the kernel send a signal to the process when its parent thread ends.
_PR_SET_PDEATHSIG = 1
#: Seconds between looks at the parent where the kernel cannot be asked to tell (not Linux).
PARENT_POLL = 0.5


def die_with_parent(parent: int, parent_is_main_thread: bool = True) -> None:
    """End this (worker) process when ``parent`` -- the process that started it -- ends, even by SIGKILL.

    On Linux the kernel kills it (``prctl(PR_SET_PDEATHSIG, SIGKILL)``); that fires when the *thread*
    that started this process ends, so it is used only where that thread was the parent's main
    thread (``parent_is_main_thread``), which ends only with the process. Elsewhere (and if prctl
    fails), a daemon thread looks at the parent every :data:`PARENT_POLL` s (it runs beside the
    compiled loop, which releases the GIL). If the parent has already gone (reparented: the race
    before prctl), this process ends at once.
    """
    armed = False
    if parent_is_main_thread and sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent:
        os._exit(1)
    if armed:
        return

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(1)

    threading.Thread(target=watch, name="nestedctl-parent-watch", daemon=True).start()
