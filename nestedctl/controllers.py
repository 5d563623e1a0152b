"""Controller realizations: each architecture's controller as a linear block, continuous or sampled.

A **controller** is a linear system from ``(r, y_meas, v_meas)`` to ``u`` (:class:`ControllerBlock`,
``xc' = A xc + B [r, y, v]``, ``u = C[0] xc + D[0] [r, y, v]``); each of the four architectures is
one realization built from its design (:func:`controller_block`). Two more outputs ride along
for the recorded series: the velocity integrator ``x3`` (the position integrator ``xa`` for the
standard system) and the ``x3`` the outer loop is fed (``x3fb``). The controller runs in
continuous time, integrated with the plant, or is **sampled** at a period ``T``
(:func:`sampled_controller`: the discretization of python-control's ``sample_system`` with a chosen
method, ``u`` held between samples). :meth:`ControllerBlock.statespace` is its python-control form.

This module is in the design layer, below :mod:`nestedctl.design` (whose designs' ``controller()``
returns :func:`controller_block`'s ``statespace()``): it reads a design's gains by attribute and imports
the design classes for type checking only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import NDArray

from nestedctl._expm import expm
from nestedctl.catalog import ARCHITECTURES, CONTROLLER_STATES, METHODS

if TYPE_CHECKING:
    import control

    from nestedctl.design import NestedDesign, TrackingDesign

Array = NDArray[np.float64]

#: Controller outputs: the plant input, then the two recorded channels.
OUT_U, OUT_X3, OUT_X3FB = range(3)

# the controller's local coordinates while it is built: measured y, v, then its four possible states
_LY, _LV, _LXA, _LX3, _LO1, _LO2 = range(6)
_STATE_NAMES = {_LXA: "xa", _LX3: "x3", _LO1: "o1", _LO2: "o2"}


@dataclass(frozen=True)
class ControllerBlock:
    """``xc' = A xc + B w``, ``[u, x3, x3fb] = C xc + D w`` with ``w = [r, y_meas, v_meas]``.

    In continuous time (``dt = 0``) or sampled (``dt = T``: ``xc[k+1] = A xc[k] + B w[k]``).
    ``slots`` gives each state's place among the four of :data:`MAX_CONTROLLER_STATES`
    (xa, x3, o1, o2), so that a continuous loop keeps one layout for every architecture.
    """

    system: str
    A: Array
    B: Array
    C: Array
    D: Array
    states: tuple[str, ...]
    slots: tuple[int, ...]
    dt: float = 0.0
    method: str | None = None
    closes_loop: bool = True  # False: the plant alone, driven by r (:func:`pass_through`); no loop to check

    def statespace(self) -> control.StateSpace:
        """The controller as a python-control ``StateSpace`` from (r, y, v) to u."""
        import control  # noqa: PLC0415 - python-control costs more start-up than numpy, pandas and matplotlib together

        return control.ss(self.A, self.B, self.C[:1], self.D[:1], self.dt or None, inputs=["r", "y", "v"],
                          outputs=["u"], states=list(self.states), name=f"{self.system} controller")


def controller_block(system: str, design: TrackingDesign | NestedDesign) -> ControllerBlock:
    """The continuous-time controller of ``system``, built from its design (Secs. II and III).

    - ``standard``: ``u = -L1 [y, v] + L2 xa``, ``xa' = r - y``.
    - nested: ``u = -L1v v + L2v x3``, ``x3' = vc - v``, ``vc = -L1 [y, v, x3_fb] + L2 xa``,
      ``xa' = r - y``, where ``x3_fb`` is ``x3`` (``nested-measured``), the full-order
      observer's ``o2`` (``nested-observer``, eq. 13 with ``K co``: ``o' = (Ao - K co) o + bo vc
      + K v``), or ``o1 + l v`` (``nested-reduced``: ``o1' = (a22 - l a12) x3_fb + (a21 - l a11) v
      + (b2o - l b1o) vc``).

    The observers use the design's linear model; the plant input uses the controller's own x3.
    """

    if system not in ARCHITECTURES:
        raise ValueError(f"system: {system!r} must be one of {', '.join(ARCHITECTURES)}")
    n = 6
    R = np.zeros((n, n))  # state derivatives as rows over the local coordinates
    rin = np.zeros(n)  # ... and their r input
    u = np.zeros(n)
    R[_LXA, _LY] = -1.0  # xa' = r - y
    rin[_LXA] = 1.0
    if system == "standard":
        if hasattr(design, "outer"):  # a NestedDesign (duck-typed: this module is below nestedctl.design)
            raise TypeError("the standard system needs a TrackingDesign")
        u[_LY], u[_LV] = -design.L1[0], -design.L1[1]
        u[_LXA] = design.L2
        return _read_off(system, R, rin, u, _unit(_LXA), _unit(_LXA))
    if not hasattr(design, "outer"):
        raise TypeError(f"the {system} system needs a NestedDesign")
    design = cast("NestedDesign", design)
    L1, L2 = design.outer.L1, design.outer.L2
    fb = np.zeros(n)  # the x3 fed to the outer loop
    if system == "nested-measured":
        fb[_LX3] = 1.0
    elif system == "nested-observer":
        fb[_LO2] = 1.0
    else:
        fb[_LO1] = 1.0
        fb[_LV] = design.reduced.l
    vc = np.zeros(n)  # vc = -L1 [y, v, x3_fb] + L2 xa
    vc[_LY] -= L1[0]
    vc[_LV] -= L1[1]
    vc -= L1[2] * fb
    vc[_LXA] += L2
    u[_LV], u[_LX3] = -design.L1v, design.L2v  # u = -L1v v + L2v x3
    R[_LX3] = vc  # x3' = vc - v
    R[_LX3, _LV] -= 1.0
    if system == "nested-observer":
        obs = design.observer
        F = obs.Ao - np.outer(obs.K, obs.co)
        for i, row in enumerate((_LO1, _LO2)):
            R[row, _LO1] += F[i, 0]
            R[row, _LO2] += F[i, 1]
            R[row, _LV] += obs.K[i]
            R[row] += obs.bo[i] * vc
    elif system == "nested-reduced":
        red = design.reduced
        (a11, a12), (a21, a22) = red.Ao
        b1o, b2o = red.bo
        R[_LO1] += (a22 - red.l * a12) * fb
        R[_LO1, _LV] += a21 - red.l * a11
        R[_LO1] += (b2o - red.l * b1o) * vc
    return _read_off(system, R, rin, u, _unit(_LX3), fb)


def _read_off(system: str, R: Array, rin: Array, u: Array, x3: Array, fb: Array) -> ControllerBlock:
    names = CONTROLLER_STATES[system]
    idx = [k for k, v in _STATE_NAMES.items() if v in names]
    A = R[np.ix_(idx, idx)]
    B = np.column_stack([rin[idx], R[idx, _LY], R[idx, _LV]])
    out = np.vstack([u, x3, fb])
    C = out[:, idx]
    D = np.column_stack([np.zeros(3), out[:, _LY], out[:, _LV]])
    return ControllerBlock(system, A, B, C, D, names, tuple(i - _LXA for i in idx))


def discretize(A: Array, B: Array, C: Array, D: Array, T: float, method: str = "zoh") -> tuple[Array, ...]:
    """``(Ad, Bd, Cd, Dd)`` of ``(A, B, C, D)`` sampled at ``T``: the formulas of scipy's ``cont2discrete``,
    which python-control's ``sample_system`` calls (``tests/test_blocks.py`` checks they agree), without
    importing either (both take seconds to import on a cold start), the exponential from
    :func:`nestedctl._expm.expm`."""
    n, m = B.shape
    if method == "zoh":
        em = np.zeros((n + m, n + m))
        em[:n, :n], em[:n, n:] = A, B
        ms = expm(T * em)[:n]
        return ms[:, :n], ms[:, n:], C.copy(), D.copy()
    if method == "foh":
        em = np.zeros((n + 2 * m, n + 2 * m))
        em[:n, :n], em[:n, n:n + m] = A * T, B * T
        em[n:n + m, n + m:] = np.eye(m)
        ms = expm(em)
        ms11, ms12, ms13 = ms[:n, :n], ms[:n, n:n + m], ms[:n, n + m:]
        return ms11, ms12 - ms13 + ms11 @ ms13, C.copy(), D + C @ ms13
    alpha = {"tustin": 0.5, "euler": 0.0, "backward_diff": 1.0}.get(method)
    if alpha is None:
        raise ValueError(f"method: {method!r} must be one of {', '.join(METHODS)}")
    ima = np.eye(n) - alpha * T * A
    ad = np.asarray(np.linalg.solve(ima, np.eye(n) + (1.0 - alpha) * T * A), dtype=np.float64)
    bd = np.asarray(np.linalg.solve(ima, T * B), dtype=np.float64)
    cd = np.asarray(np.linalg.solve(ima.transpose(), C.transpose()).transpose(), dtype=np.float64)
    return ad, bd, cd, D + alpha * np.dot(C, bd)


def sampled_controller(block: ControllerBlock, T: float, method: str = "zoh") -> ControllerBlock:
    """``block`` sampled at period ``T`` (all three outputs), as python-control's ``sample_system`` does."""
    if block.dt:
        raise ValueError("the controller is already discrete")
    if method not in METHODS:
        raise ValueError(f"method: {method!r} must be one of {', '.join(METHODS)}")
    Ad, Bd, Cd, Dd = discretize(block.A, block.B, block.C, block.D, T, method)
    return ControllerBlock(block.system, np.asarray(Ad, float), np.asarray(Bd, float), np.asarray(Cd, float),
                           np.asarray(Dd, float), block.states, block.slots, float(T), method)


def pass_through(system: str, T: float) -> ControllerBlock:
    """The plant alone, driven by the reference as its input: ``u = r``, sampled at ``T`` and held (a
    logged input replayed through the actuator; no state, no feedback, so no closed loop to check)."""
    return ControllerBlock(system, np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)),
                           np.diag([1.0, 0.0, 0.0]), (), (), float(T), "pass-through", closes_loop=False)


def _unit(i: int) -> Array:
    e = np.zeros(6)
    e[i] = 1.0
    return e
