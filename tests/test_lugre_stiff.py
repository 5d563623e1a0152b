"""LuGre at a realistic bristle stiffness: the bristle state's exponential integration (docs/numerics.md).

Where ``h`` times the bristles' relaxation rate ``sigma0 |v| / g`` is beyond RK4's bound, the kernel integrates
the bristle state with ETDRK4 (exact for the relaxation at a frozen rate) and the step check bounds only what
RK4 still integrates: the bristle spring and its damping. The references here are plain RK4 at a step where RK4
can take the relaxation, so they are independent of the scheme under test.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from nestedctl.batch import MAX_H_LAMBDA, Run, driven, simulate
from nestedctl.design import nested_design, standard_design
from nestedctl.errors import SimulationError
from nestedctl.friction import LuGre
from nestedctl.references import Samples
from nestedctl.spec import build_runs, parse_spec

#: The Table II-like curve of configs/lugre.yaml (Fc small: g(v) > 0), with sigma2 its viscous term.
CURVE: dict[str, float] = {"sigma2": 1.31, "Fc": 0.05, "Fs": 0.573, "vs": 0.147, "delta": 3.14}
#: F (points) at the normal 1 ms step against the fine-step reference.
F_TOL = 0.01


def _lugre(sigma0: float, zeta: float) -> LuGre:
    return LuGre(sigma0=sigma0, sigma1=2.0 * zeta * math.sqrt(sigma0), **CURVE)


def _runs(friction: LuGre, steps: tuple[float, ...]) -> list[Run]:
    return [Run(system, standard_design() if system == "standard" else nested_design(), 1.3, 1.3, friction, 1.0,
                0.05, h, 4.0, 2.0) for system in ("standard", "nested-observer") for h in steps]


@pytest.mark.parametrize(("sigma0", "zeta", "ref_step"), [(1e4, 1.0, 1e-5), (1e5, 0.5, 1e-6)])
def test_f_at_the_normal_step_is_within_a_hundredth_of_a_point_of_the_fine_step(
        sigma0: float, zeta: float, ref_step: float) -> None:
    friction = _lugre(sigma0, zeta)
    relax = friction.relaxation(1.3)
    assert 1e-3 * relax > MAX_H_LAMBDA >= ref_step * relax  # 1 ms: exponential; the reference: plain RK4
    res = simulate(_runs(friction, (1e-3, 5e-4, ref_step)))
    for coarse, half, ref in (res[0:3], res[3:6]):
        assert abs(coarse.F - ref.F) < F_TOL, (coarse.run.system, coarse.F, ref.F)
        assert abs(half.F - ref.F) < abs(coarse.F - ref.F)  # it converges
        assert abs(coarse.P_mm - ref.P_mm) < 0.05


def test_stiff_bristles_with_critical_damping_converge_at_a_shorter_step() -> None:
    """sigma0 = 1e5 critically damped (h sigma1 = 0.63 at 1 ms): 0.02 point at 1 ms, within 0.01 at 0.5 ms
    (the error is proportional to sigma1 h: the damping seen by the bristles' fast mode, explicit)."""
    res = simulate(_runs(_lugre(1e5, 1.0), (1e-3, 5e-4, 1e-6))[:3])
    coarse, half, ref = res
    assert abs(coarse.F - ref.F) < 2.5 * F_TOL
    assert abs(half.F - ref.F) < F_TOL


def _open_loop(sigma0: float, force: float, duration: float, step: float = 1e-3) -> Any:
    """The cart pushed from rest by the constant force ``force`` (N per unit mass: beta u) through LuGre
    friction, open loop (the exponential scheme at the normal 1 ms step)."""
    beta = 1.3
    fr = {"model": "lugre", "sigma0": sigma0, "sigma1": math.sqrt(sigma0)} | CURVE
    doc = {"name": "push", "plant": {"alpha": 1.3, "beta": beta, "friction": fr}, "systems": ["standard"],
           "controller": {"sample_period": 0.001}, "simulation": {"step": step}}
    run = build_runs(parse_spec(doc, name="push"))[0]
    t = np.round(np.arange(0.0, duration + 5e-4, 1e-3), 12)
    series = simulate([driven(run, Samples(t, np.full(t.size, force / beta)), duration, hold=1e-3)],
                      record_every=1)[0].series
    assert series is not None
    return series


@pytest.mark.parametrize("sigma0", [1e4, 1e5])
def test_the_steady_sliding_force_is_g_plus_the_viscous_term(sigma0: float) -> None:
    force = 0.8
    s = _open_loop(sigma0, force, 25.0)
    assert 1e-3 * _lugre(sigma0, 0.5).relaxation(1.31) > MAX_H_LAMBDA  # the exponential scheme
    v = (s.y[-1] - s.y[-3]) / (s.t[-1] - s.t[-3])
    m = _lugre(sigma0, 0.5)
    assert float(m.force(np.array([v]), 1.3)[0]) == pytest.approx(force, abs=1e-7)  # sgn(v) g(v) + sigma2 v


@pytest.mark.parametrize("sigma0", [1e4, 1e5])
def test_a_force_below_the_breakaway_level_sticks_without_drift(sigma0: float) -> None:
    force = 0.9 * CURVE["Fs"]
    s = _open_loop(sigma0, force, 3.0)
    settled = np.asarray(s.y)[s.t >= 1.0]
    assert np.ptp(settled) < 1e-12  # at rest: no drift
    ref_step = 1e-5 if sigma0 == 1e4 else 1e-6
    assert ref_step * _lugre(sigma0, 0.5).relaxation(1.31) <= MAX_H_LAMBDA  # the reference: plain RK4
    ref = _open_loop(sigma0, force, 1.0, ref_step)
    assert settled[0] == pytest.approx(ref.y[-1], rel=1e-3)  # the presliding deflection (a few force / sigma0)
    assert force / sigma0 < settled[0] < 10.0 * force / sigma0


def test_the_step_check_bounds_the_spring_and_the_damping_not_the_relaxation() -> None:
    m = _lugre(1e5, 0.5)
    assert m.stiffness(1.31) == pytest.approx(math.sqrt(1e5))  # underdamped: |lambda| = sqrt(sigma0)
    assert m.relaxation(1.31) > 1e6  # sigma0 / min g, beyond any RK4 step of 1 ms
    assert m.exact_stiffness(1.31) == pytest.approx(max(math.sqrt(1e5), 1.4 * (m.sigma1 + 1.31)))


@pytest.mark.parametrize(("sigma0", "sigma1"), [(1e7, 3000.0), (1e5, 2000.0)])
def test_where_the_exponential_scheme_cannot_run_the_step_is_refused(sigma0: float, sigma1: float) -> None:
    """sigma0 = 1e7: the spring (h sqrt(sigma0) = 3.2); sigma1 = 2000: the damping (h sigma1 = 2, where the
    exponential scheme diverges)."""
    runs = [Run("standard", standard_design(), 1.3, 1.3, LuGre(sigma0=sigma0, sigma1=sigma1, **CURVE), 1.0, 0.05,
                1e-3, 4.0, 2.0)]
    with pytest.raises(SimulationError, match=r"step 0.001 s is too large for this model .* RK4 needs step <="):
        simulate(runs)
