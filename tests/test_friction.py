"""Friction models: curves, sign treatments, the table model, bad parameters."""

from __future__ import annotations

import itertools
import re
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from nestedctl import friction as friction_module
from nestedctl.batch import Run, default_duration, simulate
from nestedctl.design import nested_design, standard_design
from nestedctl.engine import _friction, bump_table
from nestedctl.errors import ConfigError, SimulationError
from nestedctl.friction import CoulombViscous, LuGre, Stribeck, Table, Viscous, make_model, stiffness

V = np.linspace(-0.5, 0.5, 1001)


def test_viscous_is_the_linear_plant() -> None:
    np.testing.assert_allclose(Viscous().force(V, 1.3), 1.3 * V)
    np.testing.assert_allclose(Viscous(alpha=2.0).force(V, 1.3), 2.0 * V)


def test_stribeck_curve_shape() -> None:
    m = Stribeck(Fc=0.3, Fs=0.5, vs=0.05, sigma=1.0, sign="exact")
    f = m.force(np.array([1e-9, 0.05, 0.5, -0.5]), 1.3)
    np.testing.assert_allclose(f, [0.5, 0.3 + 0.2 * np.exp(-1) + 0.05, 0.3 + 0.2 * np.exp(-100) + 0.5,
                                   -(0.3 + 0.2 * np.exp(-100) + 0.5)], rtol=1e-8)
    np.testing.assert_allclose(m.force(-V, 1.3), -m.force(V, 1.3))  # odd


def test_coulomb_viscous_is_stribeck_with_fs_equal_fc() -> None:
    cv = CoulombViscous(Fc=0.4, sigma=0.7)
    assert cv.Fs == 0.4
    np.testing.assert_allclose(cv.force(V, 1.3), Stribeck(Fc=0.4, Fs=0.4, sigma=0.7).force(V, 1.3))


def test_table_interpolates_and_extends_linearly() -> None:
    t = Table(v=(-1.0, 0.0, 1.0), F=(-2.0, 0.0, 1.0))
    np.testing.assert_allclose(t.force(np.array([-2.0, -0.5, 0.5, 3.0]), 1.3), [-4.0, -1.0, 0.5, 3.0])


def test_table_from_csv(tmp_path: Path) -> None:
    (tmp_path / "curve.csv").write_text("v,F\n-0.5,-1\n0,0\n0.5,1\n")
    v, f = Table.read_csv(tmp_path / "curve.csv", "plant.friction")
    assert v == (-0.5, 0.0, 0.5) and f == (-1.0, 0.0, 1.0)


def test_lugre_steady_state_is_the_stribeck_curve() -> None:
    m = LuGre(sigma0=1e4, sigma1=100.0, sigma2=1.3, Fc=0.3, Fs=0.5, vs=0.05, delta=2.5)
    v = np.array([0.01, 0.1, 0.4])
    s = Stribeck(Fc=0.3, Fs=0.5, vs=0.05, delta=2.5, sigma=1.3, sign="exact")
    np.testing.assert_allclose(m.force(v, 1.3), s.force(v, 1.3))


def _cart_at_rest(friction: Stribeck, force: float, duration: float = 1.0, step: float = 1e-4) -> float:
    """Velocity after ``duration`` of a cart at rest pushed by a constant ``force`` (open loop).

    Integrates ``v' = force - F(v)`` with the engine's own friction kernel (explicit Euler;
    the property is the kernel's, not the integrator's).
    """
    code, p = friction.kernel(1.3)
    tv = np.zeros(2)
    bt, bm = bump_table(friction.delta)
    v = 0.0
    for _ in range(int(duration / step)):
        f, _ = _friction(code, p, tv, tv, 0, bt, bm, v, force, 0.0)
        v += step * (force - f)
    return v


def test_karnopp_cart_at_rest_below_static_level_stays_at_rest() -> None:
    m = Stribeck(Fc=0.3, Fs=0.5, vs=0.05, sign="karnopp", dv=1e-4)
    assert _cart_at_rest(m, 0.45) == 0.0
    assert _cart_at_rest(m, -0.49) == 0.0
    assert _cart_at_rest(m, 0.55) > 0.01  # above the breakaway level it slides


def test_smooth_sign_creeps_below_static_level() -> None:
    # the regularized sign cannot hold the cart exactly: it creeps at about v_eps * atanh(F/Fs)
    m = Stribeck(Fc=0.3, Fs=0.5, vs=0.05, sign="tanh", v_eps=1e-3, sigma=0.0)
    v = _cart_at_rest(m, 0.45)
    assert 0 < v < 1e-3 * np.arctanh(0.45 / 0.5) * 1.01


def test_sat_sign_is_a_linear_ramp_through_zero() -> None:
    m = Stribeck(Fc=0.3, Fs=0.5, vs=0.05, delta=2.0, sigma=1.0, sign="sat", dv=0.01)
    v = np.array([-0.2, -0.01, -0.004, 0.0, 0.002, 0.01, 0.03])
    level = 0.3 + 0.2 * np.exp(-((v / 0.05) ** 2))
    np.testing.assert_allclose(m.force(v, 1.3), np.clip(v / 0.01, -1, 1) * level + v, rtol=1e-12)
    # continuous: no jump at 0 or at the ends of the ramp
    fine = np.linspace(-0.02, 0.02, 40001)
    assert np.max(np.abs(np.diff(m.force(fine, 1.3)))) < 1e-3 * 0.6 / 10


@pytest.mark.parametrize("sign", ["tanh", "sat", "exact"])
def test_engine_kernel_is_the_python_curve(sign: str) -> None:
    m = Stribeck(Fc=0.2, Fs=0.55, vs=0.1, delta=3.0, sigma=1.2, sign=sign, v_eps=2e-3, dv=8e-3)  # type: ignore[arg-type]
    code, p = m.kernel(1.3)
    tv = np.zeros(2)
    bt, bm = bump_table(m.delta)
    v = np.concatenate([np.linspace(-0.5, 0.5, 1001), np.linspace(-0.02, 0.02, 401)])
    kernel = np.array([_friction(code, p, tv, tv, 0, bt, bm, x, 0.0, 0.0)[0] for x in v])
    np.testing.assert_allclose(kernel, m.force(v, 1.3), rtol=0, atol=1e-9)


def test_sat_sign_holds_a_cart_below_the_static_level_on_its_ramp() -> None:
    # inside the ramp the friction is the linear force level v / dv + sigma v: a push below the
    # static level settles at the velocity where that balances it (a heavily damped plant)
    m = Stribeck(Fc=0.5, Fs=0.5, vs=0.05, sign="sat", dv=1e-2, sigma=0.0)
    v = _cart_at_rest(m, 0.3, duration=1.0, step=1e-4)
    assert v == pytest.approx(0.3 / 0.5 * 1e-2, rel=1e-6)


def test_sat_sign_refuses_a_step_too_large_for_its_ramp() -> None:
    runs = [Run("standard", standard_design(), 1.3, 1.3, Stribeck(sign="sat", dv=1e-4), 0.5, 0.05, 1e-3, 8.0, 3.0)]
    with pytest.raises(SimulationError, match=r"step 0.001 s is too large for this model"):
        simulate(runs)


def _table2_runs(friction: Stribeck, step: float) -> list[Run]:
    std, nd = standard_design(), nested_design()
    return [Run(s, std if s == "standard" else nd, 1.3, 1.3, friction, f, 0.05, step,
                default_duration(f, 1.0, step), 3.0)
            for s in ("standard", "nested-observer") for f in (0.5, 1.0)]


def test_smooth_sign_results_converge_as_the_velocity_scale_shrinks() -> None:
    merits = []
    for v_eps in (4e-3, 2e-3, 1e-3, 5e-4):
        res = simulate(_table2_runs(Stribeck(sign="tanh", v_eps=v_eps), step=min(2e-4, v_eps / 5)))
        merits.append(np.array([r.F for r in res]))
    diffs = [float(np.max(np.abs(a - b))) for a, b in itertools.pairwise(merits)]
    # first-order convergence: halving the scale (at least) nearly halves the change
    assert all(d1 <= 0.6 * d0 for d0, d1 in itertools.pairwise(diffs))
    # so the default v_eps = 1e-3 is within about diffs[-1] of the sharp-sign limit, which is
    # small for the nested system (the standard system at 1 Hz moves most)
    nested = np.array([m[2:] for m in merits])
    assert np.ptp(nested[2:], axis=0).max() < 0.005


def test_karnopp_runs_close_to_the_smooth_sign() -> None:
    smooth = simulate(_table2_runs(Stribeck(sign="tanh", v_eps=2e-4), step=2e-5))
    karnopp = simulate(_table2_runs(Stribeck(sign="karnopp", dv=1e-4), step=2e-5))
    for a, b in zip(smooth, karnopp, strict=True):
        assert abs(a.F - b.F) < 0.1


@pytest.mark.parametrize("model", [Stribeck(Fc=0.3, Fs=0.5, vs=0.05, delta=2.0, v_eps=1e-3, sigma=1.3),
                                   Stribeck(), Stribeck(Fc=0.0, Fs=0.6, vs=0.01, delta=1.0, v_eps=2e-3),
                                   Stribeck(Fc=0.1, Fs=0.6, vs=0.1, delta=0.7, v_eps=1e-3),
                                   Stribeck(Fc=0.35, Fs=0.59, vs=0.12, delta=7.9, sigma=0.42, sign="sat", dv=0.011),
                                   Stribeck(Fc=0.1, Fs=0.6, vs=0.1, delta=0.7, sign="sat", dv=2e-3)],
                         ids=["delta2", "default", "delta1", "delta0.7", "sat", "sat-delta0.7"])
def test_stiffness_bounds_the_steepest_slope_closely(model: Stribeck) -> None:
    v = np.linspace(-0.5, 0.5, 2_000_001)
    f = model.force(v, 1.3)
    steepest = float(np.max(np.abs(np.diff(f) / np.diff(v))))
    assert 0.99 * steepest <= stiffness(model, 1.3) <= 1.25 * steepest  # a bound, or a fine-grid estimate


def test_lugre_refuses_too_large_a_step() -> None:
    """The bristle spring itself too stiff for the step (h sqrt(sigma0) = 3.2; the relaxation, integrated
    exactly, sets no step: tests/test_lugre_stiff.py)."""
    runs = [Run("standard", standard_design(), 1.3, 1.3, LuGre(sigma0=1e7, sigma1=300.0), 0.5, 0.05, 1e-3, 8.0,
                3.0)]
    with pytest.raises(SimulationError, match=r"step 0.001 s is too large for this model .* RK4 needs step <="):
        simulate(runs)


@pytest.mark.parametrize(
    ("name", "params", "message"),
    [
        ("stribek", {}, "plant.friction.model: unknown friction model 'stribek'; choose one of viscous, stribeck"),
        ("stribeck", {"Fk": 0.3}, "plant.friction.Fk: unknown parameter for friction model 'stribeck'"),
        ("stribeck", {"Fc": -0.1}, "plant.friction.Fc: -0.1 must be >= 0 (friction coefficients are not negative)"),
        ("stribeck", {"Fc": 0.5, "Fs": 0.3}, "plant.friction.Fs: 0.3 must be >= Fc (0.5)"),
        ("stribeck", {"vs": 0.0}, "plant.friction.vs: 0.0 must be > 0"),
        ("stribeck", {"sign": "abs"}, "plant.friction.sign: 'abs' must be one of tanh, karnopp, exact, sat"),
        ("coulomb-viscous", {"sigma": -1.0}, "plant.friction.sigma: -1.0 must be >= 0"),
        ("viscous", {"alpha": -1.3}, "plant.friction.alpha: -1.3 must be >= 0"),
        ("lugre", {"sigma0": 0.0}, "plant.friction.sigma0: 0.0 must be > 0"),
        ("table", {"v": [0.0, 1.0], "F": [0.0, 1.0]},
         "plant.friction: a friction table needs at least 3 points, got 2"),
        ("table", {"v": [0.0, 1.0, 0.5], "F": [0.0, 1.0, 2.0]},
         "plant.friction.v: velocities must be strictly increasing, but v[2] = 0.5 follows v[1] = 1"),
        ("table", {"v": [0.0, 1.0, 2.0], "F": [0.0, 1.0]}, "plant.friction: v has 3 points but F has 2"),
    ],
    ids=lambda x: x if isinstance(x, str) and len(x) < 20 else "",
)
def test_bad_friction_parameters(name: str, params: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)):
        make_model(name, params, "plant.friction")


def test_every_model_carries_its_compiled_force() -> None:
    """A model is added in friction.py only: its CODE and C_FORCE, which setup.py compiles into the kernel
    (nestedctl/_friction_models.h); the code is the one its kernel() hands the engine."""
    header = (Path(friction_module.__file__).parent / "_friction_models.h").read_text()
    for name, cls in friction_module.MODELS.items():
        model = cls() if name != "table" else cls(v=(-1.0, 1.0), F=(-1.0, 1.0))  # type: ignore[call-arg]
        code, _ = model.kernel(1.3)
        assert code == cls.CODE, name
        assert f"case {code}: return friction_" in header and cls.C_FORCE.strip().splitlines()[-1].strip() in header


def _each_model() -> list[object]:
    return [cls() if name != "table" else cls(v=(-1.0, 0.0, 1.0), F=(-2.0, 0.0, 1.0))  # type: ignore[call-arg]
            for name, cls in friction_module.MODELS.items()]


@pytest.mark.parametrize("model", _each_model(), ids=lambda m: type(m).__name__)
def test_capabilities_agree_with_the_compiled_force_and_the_parameter_row(model: object) -> None:
    """What a model says of itself (the batch reads only that) agrees with its kernel force and row."""
    assert isinstance(model, friction_module.FrictionBase)
    _, p = model.kernel(1.3)
    body = type(model).C_FORCE
    assert model.uses_bump == ("bump(" in body)
    assert model.has_state == ("*dz" in body)
    if model.uses_bump:
        assert model.bump_exponent == p[friction_module.P_DELTA]
    else:
        assert model.bump_exponent is None
    assert (model.points is not None) == ("table_force" in body)
    names = [f.name for f in fields(model)]  # type: ignore[arg-type]
    if model.viscous_param is None:
        assert model.points is not None  # the table gives the whole curve
    else:
        assert model.viscous_param in names
        assert model.viscous(1.3) == p[friction_module.P_SIGMA] == model.viscous_slope(1.3)


def test_viscous_parameter_or_the_plant_alpha() -> None:
    assert Viscous().viscous(1.3) == 1.3 and Viscous(alpha=2.0).viscous(1.3) == 2.0
    assert Stribeck(sigma=None).viscous(1.3) == 1.3 and Stribeck(sigma=0.7).viscous(1.3) == 0.7
    assert LuGre(sigma2=None).viscous(1.3) == 1.3 and LuGre(sigma2=0.4).viscous(1.3) == 0.4
    assert Table(v=(-1.0, 0.0, 1.0), F=(-2.0, 0.0, 1.0)).viscous_slope(1.3) == 1.5  # the end segments' mean


@pytest.mark.parametrize("sign, width", [("tanh", 2e-3), ("sat", 8e-3), ("karnopp", None), ("exact", None)])
def test_crossing_width_of_each_sign(sign: str, width: float | None) -> None:
    m = Stribeck(sign=sign, v_eps=2e-3, dv=8e-3)  # type: ignore[arg-type]
    assert m.crossing_width == width
    assert CoulombViscous(sign=sign, v_eps=2e-3, dv=8e-3).crossing_width == width  # type: ignore[arg-type]
    if width is None:  # a jump is no dynamics: the step check sees the viscous slope
        assert stiffness(m, 1.3) == m.viscous(1.3)
    else:
        assert stiffness(m, 1.3) >= m.Fs / width
