"""The ``nestedctl`` command (and ``python -m nestedctl``): signal handlers first, then the CLI.

The handlers are installed before Typer, numpy and the rest are imported, so that Ctrl-C at
any moment gives one line and exit code 130 instead of a traceback (see nestedctl._signals).
"""

from __future__ import annotations

from nestedctl import _signals


def main() -> None:
    """Console-script entry point."""
    _signals.install()
    from nestedctl.cli import main as cli_main

    cli_main()


if __name__ == "__main__":  # pragma: no cover
    main()
