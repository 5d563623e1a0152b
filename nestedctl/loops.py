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
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from nestedctl.design import NestedDesign, TrackingDesign
from nestedctl.engine import NX

if TYPE_CHECKING:
    import control

Architecture = Literal["standard", "nested-measured", "nested-observer", "nested-reduced"]
ARCHITECTURES: tuple[str, ...] = get_args(Architecture)
NESTED: tuple[str, ...] = ARCHITECTURES[1:]

IX1, IX2, IXA, IX3, IO1, IO2, IZ = range(NX)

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
    """Closed-loop matrices of ``system`` with the given design, for a plant with input gain ``plant_beta``."""
    if system not in ARCHITECTURES:
        raise ValueError(f"system: {system!r} must be one of {', '.join(ARCHITECTURES)}")
    M = np.zeros((NX, NX))
    n = np.zeros(NX)
    urow = np.zeros(NX)
    M[IX1, IX2] = 1.0  # x1' = x2
    M[IXA, IX1] = -1.0  # xa' = r - x1
    n[IXA] = 1.0
    if system == "standard":
        if not isinstance(design, TrackingDesign):
            raise TypeError("the standard system needs a TrackingDesign")
        urow[IX1], urow[IX2] = -design.L1[0], -design.L1[1]
        urow[IXA] = design.L2
        M[IX2] = plant_beta * urow
        return ClosedLoop(M, n, urow, _unit(IXA), _unit(IXA), design.Ar, design.br, design.cr)

    if not isinstance(design, NestedDesign):
        raise TypeError(f"the {system} system needs a NestedDesign")
    L1, L2 = design.outer.L1, design.outer.L2
    # the x3 fed to the outer loop, as a row over X
    fb = np.zeros(NX)
    if system == "nested-measured":
        fb[IX3] = 1.0
    elif system == "nested-observer":
        fb[IO2] = 1.0
    else:
        fb[IO1] = 1.0
        fb[IX2] = design.reduced.l
    vc = np.zeros(NX)  # vc = -L1 [x1, x2, x3_fb] + L2 xa
    vc[IX1] -= L1[0]
    vc[IX2] -= L1[1]
    vc -= L1[2] * fb
    vc[IXA] += L2
    urow[IX2], urow[IX3] = -design.L1v, design.L2v  # u = -L1v x2 + L2v x3
    M[IX2] = plant_beta * urow
    M[IX3] = vc  # x3' = vc - x2
    M[IX3, IX2] -= 1.0
    if system == "nested-observer":
        obs = design.observer  # z' = (Ao - K co) z + bo vc + K x2  (eq. 13, corrected)
        F = obs.Ao - np.outer(obs.K, obs.co)
        for i, row in enumerate((IO1, IO2)):
            M[row, IO1] += F[i, 0]
            M[row, IO2] += F[i, 1]
            M[row, IX2] += obs.K[i]
            M[row] += obs.bo[i] * vc
    elif system == "nested-reduced":
        red = design.reduced  # w' = (a22 - l a12) x3_fb + (a21 - l a11) x2 + (b2o - l b1o) vc
        (a11, a12), (a21, a22) = red.Ao
        b1o, b2o = red.bo
        M[IO1] += (a22 - red.l * a12) * fb
        M[IO1, IX2] += a21 - red.l * a11
        M[IO1] += (b2o - red.l * b1o) * vc
    ref = design.outer
    return ClosedLoop(M, n, urow, _unit(IX3), fb, ref.Ar, ref.br, ref.cr)


def plant_rows(loop: ClosedLoop, plant_betas: Array) -> Array:
    """``M`` of ``loop`` for each plant input gain in ``plant_betas``, ``(len(plant_betas), NX, NX)``.

    Only the plant's row (``x2' = beta u``) depends on the plant's beta: each matrix is the
    one :func:`closed_loop` builds for that beta, entry for entry, without a loop per beta.
    """
    M = np.repeat(loop.M[None], len(plant_betas), axis=0)
    M[:, IX2, :] = plant_betas[:, None] * loop.urow[None, :]
    return M


#: The controller's states in X, per architecture (the plant's are x1, x2; z is the friction's).
CONTROLLER_STATES: dict[str, tuple[int, ...]] = {
    "standard": (IXA,),
    "nested-measured": (IXA, IX3),
    "nested-observer": (IXA, IX3, IO1, IO2),
    "nested-reduced": (IXA, IX3, IO1),
}
CONTROLLER_STATE_NAMES = {IXA: "xa", IX3: "x3", IO1: "o1", IO2: "o2"}


def controller(system: str, design: TrackingDesign | NestedDesign) -> control.StateSpace:
    """The controller of ``system`` as a python-control ``StateSpace`` from (r, y, v) to u.

    It is read off the closed loop of :func:`closed_loop` (the controller's rows do not depend
    on the plant): ``xc' = Ac xc + Bc [r, y, v]``, ``u = Cc xc + Dc [r, y, v]``, with ``xc`` the
    states of :data:`CONTROLLER_STATES`. Closing it around the design model gives the
    design's poles (``tests/test_design.py``).
    """
    import control

    loop = closed_loop(system, design, 1.0)
    idx = list(CONTROLLER_STATES[system])
    A = loop.M[np.ix_(idx, idx)]
    B = np.column_stack([loop.n[idx], loop.M[idx, IX1], loop.M[idx, IX2]])
    C = loop.urow[idx].reshape(1, -1)
    D = np.array([[0.0, loop.urow[IX1], loop.urow[IX2]]])
    return control.ss(A, B, C, D, inputs=["r", "y", "v"], outputs=["u"],
                      states=[CONTROLLER_STATE_NAMES[i] for i in idx], name=f"{system} controller")


def _unit(i: int) -> Array:
    e = np.zeros(NX)
    e[i] = 1.0
    return e
