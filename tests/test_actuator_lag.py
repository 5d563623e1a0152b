"""The actuator's lag (actuator.lag, issue 24): the input reaches the cart through a first-order lag.

Against the analytic response of the lagged linear cart (open loop, through the pass-through block),
the loop's linearization against python-control's interconnection, and its spec key's checks.
"""

from __future__ import annotations

from typing import Any

import control
import numpy as np
import pytest

from nestedctl import blocks
from nestedctl.batch import driven, simulate
from nestedctl.controllers import controller_block
from nestedctl.design import nested_design
from nestedctl.errors import ConfigError, SimulationError
from nestedctl.references import Samples
from nestedctl.spec import build_runs, parse_spec

#: The lagged cart's step response, RK4 at 1 ms against the closed form (m; RK4's error is ~(h/tau)^4).
ANALYTIC_TOL = 1e-9
#: Eigenvalues of two realizations of one loop (relative).
EIG_TOL = 1e-9


def _doc(lag: float | None, **extra: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {"name": "lag", "plant": {"alpha": 2.0, "beta": 1.5, "friction": {"model": "viscous"}},
                           "systems": ["standard"], "controller": {"sample_period": 0.001}}
    if lag is not None:
        doc["actuator"] = {"lag": lag}
    return {**doc, **extra}


def _open_loop_step(doc: dict[str, Any], t0: float = 0.2, duration: float = 2.0) -> Any:
    run = build_runs(parse_spec(doc, name="lag"))[0]
    t = np.round(np.arange(0.0, duration + 5e-4, 1e-3), 12)
    series = simulate([driven(run, Samples(t, 1.0 * (t >= t0)), duration, hold=1e-3)], record_every=1)[0].series
    assert series is not None
    return series


@pytest.mark.parametrize("tau", [0.005, 0.02, 0.1])
def test_a_unit_step_through_the_lag_is_the_analytic_response(tau: float) -> None:
    """Y(s) = beta / (s^2 (s + alpha) (tau s + 1)) for a unit step: partial fractions."""
    a, b, p = 2.0, 1.5, 1.0 / tau
    s = _open_loop_step(_doc(tau))
    t = np.clip(s.t - 0.2, 0.0, None)
    y = (b / a) * t - b * (a + p) / (a * a * p) + b * p / (a * a * (p - a)) * np.exp(-a * t) \
        - b / (p * (p - a)) * np.exp(-p * t)
    np.testing.assert_allclose(s.y, np.where(s.t >= 0.2, y, 0.0), rtol=0, atol=ANALYTIC_TOL)


def test_without_a_lag_the_input_acts_at_once() -> None:
    """The default (no lag) and a lag that tends to 0 converge to the same response."""
    base = _open_loop_step(_doc(None)).y
    errors = [float(np.max(np.abs(_open_loop_step(_doc(tau)).y - base))) for tau in (0.04, 0.02, 0.01)]
    assert errors[0] > errors[1] > errors[2] > 0  # first order in tau: the delay it adds is about tau
    assert errors[1] / errors[2] == pytest.approx(2.0, rel=0.1)


def test_the_lagged_loop_is_python_controls_interconnection() -> None:
    """The continuous nested loop on the lagged cart: the engine's linearization against control.feedback."""
    alpha, beta, tau = 1.3, 1.3, 0.01
    design = nested_design(alpha, beta, 1.0, 0.25)
    plant = blocks.plant_block(beta, None, tau)
    ctrl = controller_block("nested-reduced", design)
    ours = np.sort_complex(blocks.loop_eigenvalues(plant, np.array([alpha]), ctrl))
    cart = control.ss([[0, 1, 0], [0, -alpha, beta], [0, 0, -1 / tau]], [[0], [0], [1 / tau]],
                      [[1, 0, 0], [0, 1, 0]], [[0], [0]])
    c = ctrl.statespace()  # inputs r, y, v
    loop = control.feedback(cart, control.ss(c.A, c.B[:, 1:], -c.C, -c.D[:, 1:]), sign=-1)
    theirs = np.sort_complex(np.linalg.eigvals(loop.A))
    np.testing.assert_allclose(ours, theirs, rtol=EIG_TOL)


def test_the_lag_is_a_sweepable_key_that_changes_f() -> None:
    doc = _doc(None, systems=["nested-reduced"], reference={"freqs": [1.0]})
    doc["actuator"] = {"lag": [0.002, 0.02]}
    runs = build_runs(parse_spec(doc, name="lag"))
    fast, slow = (r.F for r in simulate(runs))
    assert fast > slow  # a slower actuator tracks worse


def test_a_bad_lag_is_named() -> None:
    with pytest.raises(ConfigError, match=r"actuator\.lag: -0\.01 must be > 0"):
        parse_spec(_doc(-0.01), name="lag")


def test_a_lag_too_fast_for_the_step_is_refused_before_the_run() -> None:
    doc = _doc(1e-4, reference={"freqs": [1.0]})
    with pytest.raises(SimulationError, match="too large for this model"):
        simulate(build_runs(parse_spec(doc, name="lag")))
