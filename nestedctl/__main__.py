"""The ``nestedctl`` command (and ``python -m nestedctl``): signal handlers first, then the CLI.

The handlers are installed before Typer, numpy and the rest are imported, so that Ctrl-C at
any moment gives one line and exit code 130 instead of a traceback (see nestedctl._signals).
"""

from __future__ import annotations

import atexit
import os
import sys

from nestedctl import _signals


def main() -> None:
    """Console-script entry point.

    For ``nestedctl sweep``, the figures' worker process is started here, before Typer and the
    rest are imported (it imports matplotlib on the second core meanwhile: nestedctl.figures);
    a worker the command did not take is stopped when the command ends, or on an interrupt.
    The process then ends by :func:`leave`, not by the interpreter's tear-down."""
    _signals.install()
    _fill_closed_streams()
    from nestedctl import figures  # the standard library only, after the handlers

    _signals.before_exit.append(figures.stop_early)
    figures.start_early(sys.argv)
    try:
        from nestedctl.cli import main as cli_main

        cli_main()
        code: str | int | None = 0
    except SystemExit as done:  # how the command line ends (Click's standalone mode)
        code = done.code
    finally:
        figures.stop_early()
    leave(code)


def _fill_closed_streams() -> None:
    """Put /dev/null on a standard descriptor that was closed at the start (``nestedctl design >&-``).

    Python then leaves ``sys.stdout`` None (nothing is printed), but the next file opened would take
    descriptor 1, and the worker processes, which inherit 0-2, would write their stdout into it."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            try:
                null = os.open(os.devnull, os.O_RDWR)
            except OSError:  # pragma: no cover
                return
            if null != fd:
                os.dup2(null, fd)
                os.close(null)


def leave(code: str | int | None) -> None:
    """End the process as ``sys.exit(code)`` would, without tearing the interpreter down.

    The command has finished by now: its files are written and closed, its output folder moved
    into place, its worker processes stopped. What the interpreter's shutdown would still do is
    run the ``atexit`` functions (run here), flush the standard streams (here) and then free
    every module and object one by one: 0.1-0.2 s with numpy, pandas, pydantic and Typer loaded,
    which every command waited for. Without ``atexit``'s runner (not CPython), it exits the
    usual way. A standard stream closed from the start (``>&-``: ``sys.stdout`` is None) is skipped;
    a reader gone from stdout's pipe (``| head``) leaves the status as it is (see
    nestedctl.cli._output_failed: the output a reader did not want is no failure of the command).
    """
    run_exit_functions = getattr(atexit, "_run_exitfuncs", None)
    if run_exit_functions is None:  # pragma: no cover
        sys.exit(code)
    if code is not None and not isinstance(code, int):  # a message: printed, status 1 (as Python does)
        print(code, file=sys.stderr)
        code = 1
    run_exit_functions()
    for stream in (sys.stdout, sys.stderr):
        if stream is None:  # started with the stream closed (nestedctl design >&-): nothing to flush
            continue
        try:
            stream.flush()
        except BrokenPipeError:  # the reader went (nestedctl ... | head): not the command's failure
            pass
        except (OSError, ValueError):  # a full disk, say: Python's 120
            code = code or 120
    os._exit(code or 0)


if __name__ == "__main__":  # pragma: no cover
    main()
