"""Discrete-time design (nestedctl.discrete) and ``nestedctl design --sample-period``."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest
from scipy.linalg import expm

import nestedctl.discrete as discrete
from nestedctl.catalog import METHODS
from nestedctl.design import nested_design, sorted_poles, standard_design
from nestedctl.discrete import (
    CONTROLLER_STATES,
    SYSTEMS,
    DiscreteNestedDesign,
    DiscreteTrackingDesign,
    continuous_system_poles,
    discrete_nested_design,
    discrete_standard_design,
    discretized_controller,
    z_poles,
    zoh_closed_loop,
    zoh_plant,
)
from nestedctl.errors import DesignError
from tests.conftest import assert_same_poles, run_cli

#: (alpha, beta, ts, tsv, tso): the paper's design and a different one.
CASES = [(1.3, 1.3, 1.0, 0.25, 0.25 / 3), (2.0, 0.5, 2.0, 0.3, 0.05)]
#: Placed z-poles agree with exp(s T) to this (absolute; |z| <= 1).
Z_TOL = 1e-11
#: The recorded controller's u against the plain controller's: the same A, B and u row, so the
#: same states, but python-control forms y = C x + D w with a 3-row C instead of a 1-row one and
#: BLAS may add the (at most 7) products in another order. That rounds u differently by at most
#: about 7 ulps of the sum of the products' magnitudes; numpy 2.4 gives 1.4e-14 at |u| = 77, 1.7e-16
#: of that sum (one ulp). 1e-14 of the sum (about 45 ulps) leaves room for any BLAS and is still
#: ten orders below what a wrong gain or a wrong row would change.
REORDERED_SUM_RTOL = 1e-14


def designs(case: tuple[float, ...], T: float) -> tuple[DiscreteTrackingDesign, DiscreteNestedDesign]:
    alpha, beta, ts, tsv, tso = case
    return discrete_standard_design(alpha, beta, ts, T), discrete_nested_design(alpha, beta, ts, tsv, tso, T)


def controller_of(system: str, std: DiscreteTrackingDesign, nested: DiscreteNestedDesign) -> control.StateSpace:
    return std.controller() if system == "standard" else nested.controller(system)


def zoh_reference(alpha: float, beta: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact ZOH of model (6) by the matrix exponential of the augmented matrix (independent of discrete.py)."""
    M = np.zeros((3, 3))
    M[0, 1], M[1, 1], M[1, 2] = 1.0, -alpha, beta
    E = expm(M * T)
    return E[:2, :2], E[:2, 2]


def interconnected(ctrl: control.StateSpace, alpha: float, beta: float) -> control.StateSpace:
    """The closed loop by python-control's interconnect: plant sampled by sample_system (zoh)."""
    plant_c = control.ss([[0, 1], [0, -alpha]], [[0], [beta]], np.eye(2), 0, inputs=["u"], outputs=["y", "v"])
    plant = control.sample_system(plant_c, float(ctrl.dt), "zoh")
    return control.interconnect([plant, ctrl], inplist=["r"], outlist=["y"], inputs=["r"], outputs=["y"])


@pytest.mark.parametrize("T", [1e-3, 0.01, 0.05])
@pytest.mark.parametrize("case", CASES, ids=["paper", "other"])
def test_placed_eigenvalues_equal_exp_sT(case: tuple[float, ...], T: float) -> None:
    std, nested = designs(case, T)
    cont_std = standard_design(*case[:3])
    cont = nested_design(*case)
    assert_same_poles(std.achieved_poles, np.exp(cont_std.poles * T), Z_TOL)
    assert_same_poles(nested.inner.achieved_poles, np.exp(cont.inner.poles * T), Z_TOL)
    assert_same_poles(nested.outer.achieved_poles, np.exp(cont.outer.poles * T), Z_TOL)
    assert_same_poles(nested.observer.achieved_poles, np.exp(cont.observer.poles * T), Z_TOL)
    assert nested.reduced.achieved_pole == pytest.approx(np.exp(cont.reduced.pole * T), abs=Z_TOL)
    for system in SYSTEMS:
        ctrl = controller_of(system, std, nested)
        want = np.exp(continuous_system_poles(system, cont_std.poles, cont) * T)
        # the whole loop: ZOH plant + discrete controller, from the controller's StateSpace
        assert_same_poles(np.linalg.eigvals(zoh_closed_loop(ctrl, case[0], case[1]).A), want, Z_TOL)
        assert_same_poles(interconnected(ctrl, case[0], case[1]).poles(), want, 1e-9)


def test_closed_loop_matches_python_controls_interconnection() -> None:
    std, nested = designs(CASES[0], 0.01)
    r = np.sin(2 * np.pi * 0.5 * 0.01 * np.arange(300))
    for system in SYSTEMS:
        ctrl = controller_of(system, std, nested)
        mine = control.forced_response(zoh_closed_loop(ctrl, 1.3, 1.3), U=r).outputs
        theirs = control.forced_response(interconnected(ctrl, 1.3, 1.3), U=r).outputs
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-12 * np.max(np.abs(theirs)))


@pytest.mark.parametrize("case", CASES, ids=["paper", "other"])
def test_the_discrete_reference_model_is_the_closed_loops_r_to_x1_map(case: tuple[float, ...]) -> None:
    T = 0.005
    std, nested = designs(case, T)
    rng = np.random.default_rng(3)
    r = rng.normal(size=400)
    for system in SYSTEMS:
        ref = std.reference_model if system == "standard" else nested.reference_model
        assert ref.dt == T and ref.state_labels[0] == "x1"
        loop = zoh_closed_loop(controller_of(system, std, nested), case[0], case[1])
        yr = control.forced_response(ref, U=r).outputs
        y = control.forced_response(loop, U=r).outputs
        np.testing.assert_allclose(y, yr, rtol=0, atol=1e-11 * np.max(np.abs(yr)))
        # and the same transfer function (Markov parameters)
        assert_same_poles(sorted_poles(np.linalg.eigvals(ref.A)),
                          sorted_poles(z_poles(continuous_system_poles(
                              "standard" if system == "standard" else "nested-measured", std.s_poles,
                              nested.continuous), T)), Z_TOL)


def test_as_T_tends_to_0_the_discrete_design_tends_to_the_continuous_one() -> None:
    std_c, cont = standard_design(), nested_design()
    t_end = 2.0
    pole_errors: dict[str, list[float]] = {s: [] for s in SYSTEMS}
    step_errors: dict[str, list[float]] = {"standard": [], "nested": []}
    gain_errors: list[float] = []
    Ts = [1e-2, 1e-3, 1e-4]
    for T in Ts:
        std, nested = designs(CASES[0], T)
        for system in SYSTEMS:
            s_ach = np.log(np.linalg.eigvals(zoh_closed_loop(controller_of(system, std, nested), 1.3, 1.3).A)
                           .astype(complex)) / T
            want = continuous_system_poles(system, std_c.poles, cont)
            pole_errors[system].append(float(np.max(np.abs(sorted_poles(s_ach) - want)) / np.max(np.abs(want))))
        k = np.arange(round(t_end / T) + 1)
        for key, ref_d, ref_c in (("standard", std.reference_model, std_c.reference_model),
                                  ("nested", nested.reference_model, cont.reference_model)):
            yd = control.forced_response(ref_d, U=np.ones(k.size)).outputs
            yc = control.step_response(ref_c, T=k * T).outputs.ravel()
            step_errors[key].append(float(np.max(np.abs(yd - yc))))
        gain_errors.append(max(abs(nested.L1v - cont.L1v) / cont.L1v, abs(nested.L2v - cont.L2v) / cont.L2v,
                               float(np.max(np.abs(nested.outer.L1 - cont.outer.L1)) / np.max(np.abs(cont.outer.L1))),
                               abs(std.L2 - std_c.L2) / std_c.L2))
    for system, errs in pole_errors.items():
        # z = exp(s T) is placed exactly: the continuous poles come back at every T
        assert max(errs) < 1e-8, (system, errs)
    for key, errs in step_errors.items():
        # the sampled step response approaches the continuous one at the order of T
        assert errs[0] > errs[1] > errs[2], (key, errs)
        assert errs[2] < 2e-3 and errs[1] < 2e-2 and errs[0] < 0.2, (key, errs)
        assert errs[1] / errs[2] > 5, (key, errs)
    # and so do the gains (relative difference about 15 T here)
    assert gain_errors[0] / gain_errors[1] > 5 and gain_errors[1] / gain_errors[2] > 5, gain_errors
    assert gain_errors[2] < 3e-3, gain_errors


@pytest.mark.parametrize("method", METHODS)
def test_a_sampled_continuous_controller_tends_to_exp_sT_as_T_tends_to_0(method: str) -> None:
    std_c, cont = standard_design(), nested_design()
    errs = []
    for T in (1e-2, 1e-3):
        worst = 0.0
        for system in SYSTEMS:
            ctrl = discretized_controller(std_c if system == "standard" else cont, system, T, method)
            assert ctrl.dt == T and list(ctrl.input_labels) == ["r", "y", "v"]
            z = np.linalg.eigvals(zoh_closed_loop(ctrl, 1.3, 1.3).A)
            want = continuous_system_poles(system, std_c.poles, cont)
            err = np.max(np.abs(sorted_poles(np.log(z.astype(complex)) / T) - want)) / np.max(np.abs(want))
            worst = max(worst, float(err))
        errs.append(worst)
    # emulation: the poles drift by O(|s| T) (euler, backward_diff) or less, relative to |s|
    assert errs[0] / errs[1] > 5 and errs[1] < 0.05, errs


@pytest.mark.parametrize("case", CASES, ids=["paper", "other"])
def test_a_linear_plant_tracks_the_discrete_reference_model_at_the_sample_instants(case: tuple[float, ...]) -> None:
    alpha, beta = case[0], case[1]
    T, n = 0.004, 1500
    std, nested = designs(case, T)
    Phi, Gam = zoh_reference(alpha, beta, T)
    r = 0.1 * np.sin(2 * np.pi * 0.2 * T * np.arange(n))
    for system in SYSTEMS:
        ctrl = controller_of(system, std, nested)
        A, B, C, D = (np.asarray(m) for m in (ctrl.A, ctrl.B, ctrl.C, ctrl.D))
        ref = std if system == "standard" else nested.outer
        x, xc, xr = np.zeros(2), np.zeros(A.shape[0]), np.zeros(ref.Ar.shape[0])
        y, yr = np.empty(n), np.empty(n)
        for k in range(n):  # the difference equations, sample by sample
            w = np.array([r[k], x[0], x[1]])
            u = float(C[0] @ xc + D[0] @ w)
            y[k], yr[k] = x[0], ref.cr @ xr
            x, xc, xr = Phi @ x + Gam * u, A @ xc + B @ w, ref.Ar @ xr + ref.br * r[k]
        assert np.max(np.abs(y - yr)) <= 1e-12 * np.max(np.abs(yr)), system
        assert np.max(np.abs(yr)) > 0.05  # it moved


@pytest.mark.parametrize(("alpha", "T"), [(1.3, 1e-3), (1.3, 0.5), (1e-6, 0.01), (2e3, 0.1), (50.0, 1e-7)])
def test_zoh_plant_is_the_exact_discretization(alpha: float, T: float) -> None:
    Phi, Gam = zoh_plant(alpha, 0.7, T)
    Phi_r, Gam_r = zoh_reference(alpha, 0.7, T)
    np.testing.assert_allclose(Phi, Phi_r, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(Gam, Gam_r, rtol=1e-12, atol=0)


def test_controllers_are_discrete_statespaces_with_named_states() -> None:
    std, nested = designs(CASES[0], 0.001)
    for system in SYSTEMS:
        ctrl = controller_of(system, std, nested)
        assert ctrl.dt == 0.001
        assert list(ctrl.input_labels) == ["r", "y", "v"] and list(ctrl.output_labels) == ["u"]
        assert tuple(ctrl.state_labels) == CONTROLLER_STATES[system]
        assert ctrl.D[0, 0] == 0.0  # r does not feed through
    assert std.controller().D[0, 1] == -std.L1[0] and std.controller().D[0, 2] == -std.L1[1]
    assert nested.controller("nested-measured").D[0, 2] == -nested.L1v
    with pytest.raises(DesignError, match=r"^system: 'standard' must be one of nested-measured"):
        nested.controller("standard")
    with pytest.raises(DesignError, match=r"^system: 'nested-reduced' is not the standard system"):
        std.controller("nested-reduced")


@pytest.mark.parametrize(
    ("T", "message"),
    [(0.0, "sample_period: 0.0 must be a positive finite number of seconds"),
     (-1e-3, "sample_period: -0.001 must be a positive finite number of seconds"),
     (float("nan"), "sample_period: nan must be a positive finite number of seconds"),
     (float("inf"), "sample_period: inf must be a positive finite number of seconds")],
)
def test_a_bad_sample_period_is_refused(T: float, message: str) -> None:
    for design in (lambda: discrete_standard_design(T=T), lambda: discrete_nested_design(T=T)):
        with pytest.raises(DesignError) as err:
            design()
        assert str(err.value) == message


def test_a_sample_period_too_long_for_the_poles_is_refused() -> None:
    # the observers' s2/Tso = -48.6 +- 28.1j: |Im(s)| T reaches pi at T = 0.112 s
    discrete_nested_design(T=0.11)
    with pytest.raises(DesignError) as err:
        discrete_nested_design(T=0.12)
    assert str(err.value).startswith("sample_period: 0.12 s is too long for the observer's poles: ")
    assert "(sample_period < 0.112 s)" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(DesignError, match=r"^sample_period: 1 s is too long for the standard loop's poles"):
        discrete_standard_design(T=1.0)


def test_the_continuous_designs_refusals_are_kept() -> None:
    with pytest.raises(DesignError, match=r"^tsv: 1.5 must be smaller than ts \(1\)"):
        discrete_nested_design(tsv=1.5, T=0.01)
    with pytest.raises(DesignError, match=r"^alpha: "):
        discrete_standard_design(alpha=-1.0, T=0.01)


# --- nestedctl design --sample-period ---------------------------------------------------------------

def test_design_prints_the_discrete_gains_and_z_poles() -> None:
    code, out, _ = run_cli("design", "--sample-period", "0.001")
    assert code == 0
    std, nested = designs(CASES[0], 0.001)
    for value in (*std.L1, std.L2, nested.L1v, nested.L2v, *nested.outer.L1, nested.outer.L2, *nested.observer.K,
                  nested.reduced.l):
        assert f"{value:.6g}" in out
    assert "requested z = exp(sT)" in out and "|z| achieved" in out and "sample period T = 0.001 s" in out
    z = np.exp(-55.44 * 0.001)
    assert f"{z:.6f}" in out  # the reduced-order observer's pole


def test_design_json_holds_requested_and_achieved_z_poles() -> None:
    code, out, _ = run_cli("design", "--sample-period", "0.01", "--format", "json")
    assert code == 0
    data = json.loads(out)
    assert data["domain"] == "discrete" and data["sample_period_s"] == 0.01
    nested = discrete_nested_design(T=0.01)
    assert data["inner"]["L1v"] == nested.L1v and data["outer"]["L1"] == list(nested.outer.L1)
    for key in ("standard", "inner", "outer", "observer", "reduced_observer", *(f"closed_loops.{s}" for s in SYSTEMS)):
        sec = data
        for part in key.split("."):
            sec = sec[part]
        req = np.array([complex(*p) for p in sec["requested_poles"]])
        ach = np.array([complex(*p) for p in sec["achieved_poles"]])
        np.testing.assert_allclose(ach, req, atol=1e-11)
        np.testing.assert_allclose(sec["achieved_abs"], np.abs(ach), rtol=1e-15)
        assert np.all(np.abs(req) < 1)


def test_design_with_method_discretizes_the_continuous_controller() -> None:
    code, out, _ = run_cli("design", "--sample-period", "0.01", "--method", "tustin", "--format", "json")
    assert code == 0
    data = json.loads(out)
    assert data["domain"] == "continuous, sampled" and data["method"] == "tustin"
    assert data["inner"]["L1v"] == nested_design().L1v  # the continuous gains
    std_c, cont = standard_design(), nested_design()
    for system in SYSTEMS:
        ctrl = discretized_controller(std_c if system == "standard" else cont, system, 0.01, "tustin")
        want = sorted_poles(np.linalg.eigvals(zoh_closed_loop(ctrl, 1.3, 1.3).A))
        got = np.array([complex(*p) for p in data["closed_loops"][system]["achieved_poles"]])
        np.testing.assert_allclose(got, want, atol=1e-14)
    code, out, _ = run_cli("design", "--sample-period", "0.01", "--method", "zoh")
    assert code == 0 and "discretized by zoh (not a discrete design)" in out


def test_design_without_sample_period_is_unchanged() -> None:
    code, out, _ = run_cli("design", "--format", "json")
    assert code == 0 and "closed_loops" not in json.loads(out)


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--sample-period", "0"], "error: --sample-period: 0.0 must be > 0"),
     (["--sample-period", "-0.01"], "error: --sample-period: -0.01 must be > 0"),
     (["--sample-period", "nan"], "error: --sample-period: nan must be a finite number"),
     (["--sample-period", "0.5"], "error: --sample-period: 0.5 s is too long for the outer loop's poles: "
                                  "s = -16.21-9.36j 1/s has |Im(s)| T = 4.68 >= pi, so z = exp(s T) would stand "
                                  "for a slower pole (sample_period < 0.336 s)"),
     (["--method", "zoh"], "error: --method: needs --sample-period (the period to discretize at)"),
     (["--sample-period", "0.01", "--method", "magic"],
      "error: --method: 'magic' must be one of zoh, foh, tustin, euler, backward_diff"),
     (["--sample-period", "0.01", "--tsv", "2"], "error: design.tsv: 2 must be smaller than design.ts (1)")],
    ids=lambda x: " ".join(x) if isinstance(x, list) else "",
)
def test_design_bad_sample_options_exit_1_with_one_line(args: list[str], message: str) -> None:
    code, out, err = run_cli("design", *args)
    assert (code, out, err.strip()) == (1, "", message)


def test_a_sample_period_too_short_for_double_precision_is_refused() -> None:
    discrete_nested_design(T=1e-8)
    with pytest.raises(DesignError) as err:
        discrete_nested_design(T=1e-10)
    assert str(err.value) == ("sample_period: 1e-10 s is too short for the outer loop's poles: the slowest, "
                              "|s| = 4.68 1/s, has |s| T = 4.68e-10 < 1e-09, so z = exp(s T) is 1 to double "
                              "precision (sample_period >= 2.14e-10 s)")


def test_a_placement_the_sample_period_does_not_allow_names_it(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object) -> None:
        raise DesignError("inner velocity loop: the design model is not controllable, so its poles cannot be placed")

    monkeypatch.setattr(discrete, "integral_tracking", refuse)
    with pytest.raises(DesignError) as err:
        discrete_nested_design(T=0.01)
    assert str(err.value) == ("sample_period: 0.01 s does not allow the inner velocity loop design: inner velocity "
                              "loop: the design model is not controllable, so its poles cannot be placed")
    code, _, stderr = run_cli("design", "--sample-period", "0.01")
    assert code == 1 and stderr.strip() == "error: --sample-period: 0.01 s does not allow the standard loop " \
        "design: inner velocity loop: the design model is not controllable, so its poles cannot be placed"


def test_recorded_controllers_also_output_x3_and_the_x3_fed_back() -> None:
    std, nested = designs(CASES[0], 0.01)
    w = np.random.default_rng(5).normal(size=(200, 3))
    for system in SYSTEMS:
        plain = controller_of(system, std, nested)
        rec = std.controller(recorded=True) if system == "standard" else nested.controller(system, recorded=True)
        assert list(rec.output_labels) == ["u", "x3", "x3fb"]
        res = control.forced_response(rec, U=w.T, return_x=True)
        u = np.ravel(control.forced_response(plain, U=w.T).outputs)
        C, D = np.asarray(rec.C)[0], np.asarray(rec.D)[0]
        sizes = np.abs(C) @ np.abs(res.states) + np.abs(D) @ np.abs(w.T)  # sum of |products| per sample
        assert np.all(np.abs(res.outputs[0] - u) <= REORDERED_SUM_RTOL * sizes), system
        names = list(rec.state_labels)
        x3 = res.states[names.index("xa" if system == "standard" else "x3")]
        if system == "nested-observer":
            fb = res.states[names.index("o2")]
        elif system == "nested-reduced":
            fb = res.states[names.index("o1")] + nested.reduced.l * w[:, 2]
        else:
            fb = x3
        np.testing.assert_allclose(res.outputs[1], x3, rtol=0, atol=1e-14)
        np.testing.assert_allclose(res.outputs[2], fb, rtol=0, atol=1e-14)

