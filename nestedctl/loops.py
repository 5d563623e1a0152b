"""The four architectures of Table II as one closed-loop form for the engine.

``closed_loop(system, design, plant_beta)`` writes the controller, observer and linear
part of the plant as ``X' = M X + n r`` (the friction term is added by the engine), with
``X = [x1, x2, xa, x3, o1, o2, z]``. Only the design differs between the architectures:

- ``standard``: ``u = -L1 [x1, x2] + L2 xa``, ``xa' = r - x1`` (Sec. II).
- nested: ``u = -L1v x2 + L2v x3``, ``x3' = vc - x2``, ``vc = -L1 [x1, x2, x3_fb] + L2 xa``,
  ``xa' = r - x1`` (Sec. III), where ``x3_fb`` is
  ``x3`` (``nested-measured``), the full-order observer's ``o2`` (``nested-observer``,
  eq. 13 with ``K co``), or ``o1 + l x2`` (``nested-reduced``, ``o1 = w``).

The observers use the design's *linear* model; the plant input always uses the true x3.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from nestedctl.blocks import interconnect, rigid_plant
from nestedctl.catalog import CONTROLLER_STATES as STATE_NAMES
from nestedctl.controllers import controller_block
from nestedctl.design import NestedDesign, TrackingDesign

if TYPE_CHECKING:
    import control


#: The rigid continuous loop's state: the cart, the four controller slots, the LuGre bristle state.
NX_RIGID = 7
IX1, IX2, IXA, IX3, IO1, IO2, IZ = range(NX_RIGID)

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ClosedLoop:
    """Linear part of one closed loop, ready for the engine, and its reference model."""

    M: Array
    n: Array
    urow: Array  # plant input u = urow . X
    x3row: Array  # velocity-integrator state (nested) or position integrator (standard)
    fbrow: Array  # the x3 fed to the outer loop (nested); = x3row for the standard system
    Ar: Array  # reference model (eq. 7 or 11)
    br: Array
    cr: Array


def closed_loop(system: str, design: TrackingDesign | NestedDesign, plant_beta: float) -> ClosedLoop:
    """Closed-loop matrices of ``system`` with the given design, for the rigid cart with input gain ``plant_beta``.

    The interconnection (:func:`nestedctl.blocks.interconnect`) of the rigid plant block and the
    architecture's continuous controller block (:func:`nestedctl.controllers.controller_block`).
    """
    ctrl = controller_block(system, design)
    loop = interconnect(rigid_plant(plant_beta), ctrl, NX_RIGID)
    ref = design if isinstance(design, TrackingDesign) else design.outer
    return ClosedLoop(loop.M, loop.n, loop.urow, loop.x3row, loop.fbrow, ref.Ar, ref.br, ref.cr)


def plant_rows(loop: ClosedLoop, plant_betas: Array) -> Array:
    """``M`` of ``loop`` for each plant input gain in ``plant_betas``, ``(len(plant_betas), NX, NX)``.

    Only the plant's row (``x2' = beta u``) depends on the plant's beta: each matrix is the
    one :func:`closed_loop` builds for that beta, entry for entry, without a loop per beta.
    """
    M = np.repeat(loop.M[None], len(plant_betas), axis=0)
    M[:, IX2, :] = plant_betas[:, None] * loop.urow[None, :]
    return M


#: The controller's states in X, per architecture (the plant's are x1, x2; z is the friction's).
CONTROLLER_STATE_NAMES = {IXA: "xa", IX3: "x3", IO1: "o1", IO2: "o2"}
_INDEX = {name: i for i, name in CONTROLLER_STATE_NAMES.items()}
CONTROLLER_STATES: dict[str, tuple[int, ...]] = {s: tuple(_INDEX[n] for n in names) for s, names in STATE_NAMES.items()}


def controller(system: str, design: TrackingDesign | NestedDesign) -> control.StateSpace:
    """The controller of ``system`` as a python-control ``StateSpace`` from (r, y, v) to u.

    ``xc' = Ac xc + Bc [r, y, v]``, ``u = Cc xc + Dc [r, y, v]``, with ``xc`` the states of
    :data:`CONTROLLER_STATES` (:func:`nestedctl.controllers.controller_block`). Closing it around the
    design model gives the design's poles (``tests/test_design.py``).
    """
    return controller_block(system, design).statespace()
