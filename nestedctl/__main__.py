"""The ``nestedctl`` command (and ``python -m nestedctl``): signal handlers first, then the CLI.

The handlers are installed before Typer, numpy and the rest are imported, so that Ctrl-C at
any moment gives one line and exit code 130 instead of a traceback (see nestedctl._signals).
"""

from __future__ import annotations

import sys

from nestedctl import _signals


def main() -> None:
    """Console-script entry point.

    For ``nestedctl sweep``, the figures' worker process is started here, before Typer and the
    rest are imported (it imports matplotlib on the second core meanwhile: nestedctl.figures);
    a worker the command did not take is stopped when the command ends, or on an interrupt."""
    _signals.install()
    from nestedctl import figures  # the standard library only, after the handlers

    _signals.before_exit.append(figures.stop_early)
    figures.start_early(sys.argv)
    try:
        from nestedctl.cli import main as cli_main

        cli_main()
    finally:
        figures.stop_early()


if __name__ == "__main__":  # pragma: no cover
    main()
