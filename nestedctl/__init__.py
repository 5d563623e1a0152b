"""nestedctl: friction compensation without a friction model (Vaccaro, ACC 2012).

The Python API, :mod:`nestedctl.api`: one function for every command of ``nestedctl``; each
returns objects and writes files only when given ``out=`` (a folder, or a .png for ``friction``;
``out=nestedctl.api.DEFAULT`` writes where the command would). The functions named like a
submodule (``design``, ``export``, ``evaluate``, ``fit``, ``friction``, ``schema``) are called
through ``nestedctl.api``; the others are here as well:

- :func:`nestedctl.api.design` -- the gains and poles of the standard and nested designs (a dict,
  as ``nestedctl design --format json``); continuous, discrete (``sample_period=``) or emulated
  (``method=``);
- :func:`simulate` -- run a spec's runs and get their time series (``{run name: DataFrame}``);
  :func:`simulate_to` -- as ``nestedctl simulate``, writing its CSVs and plots with ``out=``;
- :func:`sweep` -- run a spec, get the runs as a pandas DataFrame; :func:`sweep_to` -- the whole
  ``nestedctl sweep`` (tables, plots, manifest, the paper's claims) into a folder;
- :func:`nestedctl.api.fit`, :func:`fit_friction` -- fit spec parameters (or the friction
  curve's) to a table of F and P (a :class:`nestedctl.api.Fitted`);
- :func:`nestedctl.api.evaluate` -- score logged runs against the spec's reference model (a
  :class:`nestedctl.evaluate.Evaluated`);
- :func:`nestedctl.api.export` -- one system's controller as difference equations (a
  :class:`nestedctl.export.ControllerExport`; json, C or Python files with ``out=``);
- :func:`nestedctl.api.friction` -- a spec's friction curves F(v) (and their plot);
- :func:`validate` -- check a spec and build its runs without running them;
- :func:`nestedctl.api.schema` -- the JSON Schema of specs (or the table of their keys);
- :class:`Spec` -- an experiment spec, built in Python or read with ``Spec.from_yaml(path)``;
  a spec argument may also be a mapping in the YAML layout or the path of a YAML file;
- :func:`standard_design`, :func:`nested_design` -- the designs, records
  (:class:`TrackingDesign`, :class:`NestedDesign`) that carry python-control ``StateSpace``
  objects: both ``reference_model`` (r to y), ``plant`` (the design model, u to y) and
  ``controller()`` ((r, y, v) to u; a nested design's takes the system, default nested-reduced);
  a nested design also ``inner_loop`` (the closed velocity loop, vc to v);
- :class:`ConfigError` and the rest of :mod:`nestedctl.errors`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# _signals: the standard library only; figures: before matplotlib (python-control imports it), to note a
# missing font cache (nestedctl.figures.CACHE_MISSING_AT_IMPORT)
from nestedctl import _signals, figures  # noqa: F401
from nestedctl.catalog import VERSION

__version__ = VERSION

# The engine runs one thread per core; OpenBLAS's threads (idle spinning after each small LAPACK
# call of the set-up) would only compete with them. Set before numpy is first imported (below).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _is_the_command() -> bool:
    """Whether this process is the ``nestedctl`` command: the console script, or ``python -m nestedctl``
    (or ``-m nestedctl.cli``), which imports this package before running its module."""
    argv = getattr(sys, "orig_argv", sys.argv)
    if "-m" in argv[1:]:
        target = argv[argv.index("-m", 1) + 1] if argv.index("-m", 1) + 1 < len(argv) else ""
        return sys.argv[:1] == ["-m"] and target.split(".")[0] == "nestedctl"
    main = sys.modules.get("__main__")
    return bool(sys.argv) and Path(sys.argv[0]).name == "nestedctl" and getattr(main, "__file__", None) == sys.argv[0]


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


if _is_the_command():
    # before the imports below (about 0.3 s idle, numpy, scipy, python-control, pandas, matplotlib): a
    # Ctrl-C (SIGTERM, SIGHUP) while they run is one line and 128 + the signal (nestedctl._signals),
    # and a descriptor closed by the caller is not taken by a file they open
    _signals.install()
    _fill_closed_streams()

# the API, imported after the handlers above
from nestedctl import api  # noqa: E402
from nestedctl.api import fit_friction, identify, simulate, simulate_to, sweep, sweep_to, validate  # noqa: E402
from nestedctl.design import NestedDesign, TrackingDesign, nested_design, standard_design  # noqa: E402
from nestedctl.errors import ConfigError, DesignError, NestedCtlError, SimulationError  # noqa: E402
from nestedctl.schema import Spec  # noqa: E402

__all__ = ["ConfigError", "DesignError", "NestedCtlError", "NestedDesign", "SimulationError", "Spec",
           "TrackingDesign", "__version__", "api", "fit_friction", "identify", "nested_design", "simulate",
           "simulate_to", "standard_design", "sweep", "sweep_to", "validate"]
