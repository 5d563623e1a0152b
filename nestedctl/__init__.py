"""nestedctl: friction compensation without a friction model (Vaccaro, ACC 2012).

The public Python API (imported lazily, so that ``import nestedctl`` stays cheap):

- :class:`Spec` -- an experiment spec, built in Python or read with ``Spec.from_yaml(path)``;
- :func:`sweep` -- run a spec, get the runs as a pandas DataFrame (files only when asked);
- :func:`simulate` -- run a spec's runs and get their time series (the batched simulator
  underneath is the module :mod:`nestedctl.batch`);
- :func:`standard_design`, :func:`nested_design` -- the designs, records
  (:class:`TrackingDesign`, :class:`NestedDesign`) that carry python-control ``StateSpace``
  objects: both ``reference_model`` (r to y), ``plant`` (the design model, u to y) and
  ``controller()`` ((r, y, v) to u; a nested design's takes the system, default nested-reduced);
  a nested design also ``inner_loop`` (the closed velocity loop, vc to v);
- :class:`ConfigError` and the rest of :mod:`nestedctl.errors`.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from nestedctl.api import simulate, sweep
    from nestedctl.design import NestedDesign, TrackingDesign, nested_design, standard_design
    from nestedctl.errors import ConfigError, DesignError, NestedCtlError, SimulationError
    from nestedctl.schema import Spec

_LAZY = {
    "Spec": "nestedctl.schema",
    "sweep": "nestedctl.api",
    "simulate": "nestedctl.api",
    "standard_design": "nestedctl.design",
    "nested_design": "nestedctl.design",
    "TrackingDesign": "nestedctl.design",
    "NestedDesign": "nestedctl.design",
    "ConfigError": "nestedctl.errors",
    "DesignError": "nestedctl.errors",
    "NestedCtlError": "nestedctl.errors",
    "SimulationError": "nestedctl.errors",
}

__all__ = ["ConfigError", "DesignError", "NestedCtlError", "NestedDesign", "SimulationError", "Spec",
           "TrackingDesign", "__version__", "nested_design", "simulate", "standard_design", "sweep"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'nestedctl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)

