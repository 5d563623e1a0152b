"""Ctrl-C and SIGTERM for the command line: one line and exit 130 (143), at any moment.

While a command runs (:func:`running`), a signal raises ``KeyboardInterrupt`` so that every
clean-up runs (a half-written output folder is removed, worker processes are stopped) and
the command prints its own one line. Before a command starts (interpreter start-up, imports,
option parsing) and after it has finished, there is nothing to clean up: the handler prints
one line itself and exits at once, instead of letting a traceback or Click's 'Aborted!' out.
Only the standard library is imported here, so the handler is in place before anything slow.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Callable, Iterator
from types import FrameType

#: The signals received, in order.
received: list[int] = []
#: "starting" (before the command), "running" or "finished".
phase = "starting"
#: Called (in order) before the handler exits at once outside a command's body: stop what was
#: started before the command (the figures' worker started early, nestedctl.figures).
before_exit: list[Callable[[], None]] = []


def _handler(signum: int, frame: FrameType | None) -> None:
    received.append(signum)
    if phase == "running":
        raise KeyboardInterrupt
    name = signal.Signals(signum).name
    tail = "; nothing was written" if phase == "starting" else " after the command had finished"
    os.write(2, f"error: interrupted ({name}){tail}\n".encode())
    for stop in before_exit:
        with contextlib.suppress(Exception):
            stop()
    os._exit(128 + signum)


def install() -> None:
    """Handle SIGINT and SIGTERM (unless the caller set them to be ignored)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) in (signal.SIG_DFL, signal.default_int_handler, _handler):
            signal.signal(sig, _handler)


@contextlib.contextmanager
def running() -> Iterator[None]:
    """The span of a command's body: signals raise KeyboardInterrupt there."""
    global phase
    phase = "running"
    try:
        yield
    finally:
        phase = "finished"


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a signal arrived while the command runs.

    The handler's own ``KeyboardInterrupt`` can be swallowed by code that catches every
    exception (a bare ``except:`` in a library, a finalizer); the engine's slice loop and the
    move of results into place call this, so that a signal still stops the command and
    nothing is moved into place after it. Outside the command line (no handler), a no-op.
    """
    if phase == "running" and received:
        raise KeyboardInterrupt
