"""The analyses a sweep makes, in order (their artifacts, manifest entries and results in this order)."""

from __future__ import annotations

from nestedctl.analyses.actuator_limit import ActuatorLimit
from nestedctl.analyses.bandwidth import Bandwidth
from nestedctl.analyses.base import Analysis
from nestedctl.analyses.belt_modes import BeltModes
from nestedctl.analyses.paper import PaperLayout
from nestedctl.analyses.robustness import Robustness
from nestedctl.analyses.sampling import Sampling
from nestedctl.analyses.timeseries import TimeSeries

#: Each a class of :class:`nestedctl.analyses.base.Analysis`, made once per study where it applies.
REGISTRY: tuple[type[Analysis], ...] = (PaperLayout, Bandwidth, Robustness, Sampling, BeltModes, TimeSeries,
                                           ActuatorLimit)
