"""The ``nestedctl`` command (and ``python -m nestedctl``): the command line of :mod:`nestedctl.cli`.

Importing the package first (which Python does before this module) has already installed the
signal handlers and filled any closed standard descriptor, before numpy and the rest are
imported, so that Ctrl-C at any moment gives one line and exit code 130 instead of a traceback
(see ``nestedctl._is_the_command`` and nestedctl._signals).
"""

from __future__ import annotations

from nestedctl import _signals
from nestedctl.cli import main as cli_main


def main() -> None:
    """Console-script entry point: the handlers (again, for a caller that imported the package
    first), then the command line, which ends the process by ``sys.exit`` with the command's status
    (Click's standalone mode)."""
    _signals.install()
    cli_main()


if __name__ == "__main__":  # pragma: no cover
    main()
