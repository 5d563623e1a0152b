"""A module imported on its first use.

pandas takes 0.2 s to import on the 2-core machine. A Table II sweep needs it only to make and
write its tables, after the runs, so the modules on the sweep's path (experiment, outputs, studies)
refer to it through :class:`LazyModule`: the figures are sent to their worker before pandas is
imported, and the import then overlaps their drawing. Type checkers see the real module
(``if TYPE_CHECKING: import pandas as pd``).
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any


class LazyModule:
    """Stands for the module ``name`` and imports it on the first attribute looked up."""

    def __init__(self, name: str) -> None:
        self._name = name
        self._module: ModuleType | None = None

    def __getattr__(self, attr: str) -> Any:
        module = self._module
        if module is None:
            module = self._module = importlib.import_module(self._name)
        return getattr(module, attr)

    def __repr__(self) -> str:
        return f"<module {self._name!r}, imported on first use>"
