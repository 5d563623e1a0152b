"""The ``nestedctl`` command (and ``python -m nestedctl``): signal handlers first, then the CLI.

The handlers are installed before Typer, numpy and the rest are imported, so that Ctrl-C at
any moment gives one line and exit code 130 instead of a traceback (see nestedctl._signals).
"""

from __future__ import annotations

import os

from nestedctl import _signals


def main() -> None:
    """Console-script entry point: the handlers, the closed standard descriptors filled, then the command
    line, which ends the process by ``sys.exit`` with the command's status (Click's standalone mode)."""
    _signals.install()
    _fill_closed_streams()
    from nestedctl.cli import main as cli_main

    cli_main()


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


if __name__ == "__main__":  # pragma: no cover
    main()
