"""nestedctl.fitting.solve: the fitting core (local least squares, global differential evolution
with a polish, batched residuals, standard errors from the Jacobian), on problems with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nestedctl.errors import ConfigError
from nestedctl.fitting import FALLBACK, Parameter, loss_cost, solve, uncertainty

#: The optimum of a linear problem, found by least squares with forward differences, against the
#: normal equations (the differences are exact for a linear function but for round-off).
LINEAR_TOL = 1e-7
#: Standard errors from the finite-difference Jacobian against the analytic covariance.
STDERR_TOL = 1e-6

_RNG = np.random.default_rng(7)
A = np.column_stack([np.ones(12), np.linspace(0.0, 1.0, 12), np.linspace(0.0, 1.0, 12) ** 2])
B = A @ np.array([0.5, -1.5, 2.0]) + 0.05 * _RNG.standard_normal(12)


def linear(V: np.ndarray) -> np.ndarray:
    return np.asarray(V @ A.T - B)


def linear_parameters() -> list[Parameter]:
    # low < 0: a linear scale in units of the start, so the residuals are linear in the fitted coordinates
    return [Parameter(f"p{i}", 1.0, low=-100.0, high=100.0) for i in range(3)]


def test_linear_least_squares_matches_the_normal_equations_with_the_analytic_covariance() -> None:
    sol = solve(linear_parameters(), linear, loss="linear")
    best, *_ = np.linalg.lstsq(A, B, rcond=None)
    np.testing.assert_allclose(sol.values, best, rtol=LINEAR_TOL, atol=LINEAR_TOL)
    r = A @ best - B
    s2 = float(r @ r) / (len(B) - 3)
    cov = s2 * np.linalg.inv(A.T @ A)
    se = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(sol.stderr, se, rtol=STDERR_TOL)
    np.testing.assert_allclose(sol.correlation, cov / np.outer(se, se), rtol=STDERR_TOL, atol=STDERR_TOL)
    np.testing.assert_allclose(sol.jacobian, A, rtol=STDERR_TOL, atol=STDERR_TOL)
    assert sol.cost == pytest.approx(0.5 * float(r @ r), rel=1e-9)
    assert sol.start_cost == pytest.approx(loss_cost(linear(np.ones((1, 3)))[0], "linear"))
    assert sol.method == "local" and sol.success and not sol.at_bound and not sol.dead


def test_standard_errors_are_in_parameter_units_on_a_log_scale() -> None:
    """r = log(v) - b on a log scale: d r / d v = 1 / v at the optimum, so the error in v is v times that in x."""
    b = np.array([0.1, 0.3, -0.2, 0.05])

    def logres(V: np.ndarray) -> np.ndarray:
        return np.asarray(np.log(V[:, :1]) - b)

    sol = solve([Parameter("a", 2.0, low=0.01, high=100.0)], logres, loss="linear")
    v = math.exp(float(np.mean(b)))
    assert sol.values[0] == pytest.approx(v, rel=LINEAR_TOL)
    se_x = math.sqrt(float(np.sum((np.log(v) - b) ** 2)) / 3 / 4)  # s^2 / (J^T J), J = 1 per row
    assert sol.stderr[0] == pytest.approx(v * se_x, rel=1e-4)  # the forward difference of log: O(FD_STEP / 2)
    np.testing.assert_allclose(sol.jacobian[:, 0], 1.0 / v, rtol=1e-3)


def test_a_parameter_the_residuals_do_not_see_is_dead_and_has_no_standard_error() -> None:
    def res(V: np.ndarray) -> np.ndarray:
        return np.asarray(V[:, :1] * A[:, 1] - B)

    sol = solve([Parameter("seen", 1.0, low=-10, high=10), Parameter("unseen", 1.0, low=-10, high=10)], res)
    assert sol.dead == ["unseen"]
    assert math.isfinite(sol.stderr[0]) and math.isnan(sol.stderr[1])
    assert np.all(np.isnan(sol.correlation[1])) and np.all(np.isnan(sol.correlation[:, 1]))


def test_uncertainty_with_no_more_residuals_than_parameters_is_nan() -> None:
    se, corr = uncertainty(np.eye(2), np.zeros(2), np.ones(2))
    assert np.all(np.isnan(se)) and np.all(np.isnan(corr))


def test_each_local_evaluation_is_one_batch_of_the_point_and_its_steps() -> None:
    shapes: list[tuple[int, ...]] = []

    def res(V: np.ndarray) -> np.ndarray:
        shapes.append(V.shape)
        return linear(V)

    sol = solve(linear_parameters(), res, loss="linear", max_evals=5)
    assert set(shapes) == {(4, 3)}
    assert sol.batches == len(shapes) and sol.evaluations == 4 * len(shapes)


def test_an_optimum_at_a_bound_is_reported() -> None:
    sol = solve([Parameter("p0", 1.0, low=-100.0, high=100.0), Parameter("p1", 1.0, low=-1.0, high=100.0),
                 Parameter("p2", 1.0, low=-100.0, high=100.0)], linear, loss="linear")
    assert sol.at_bound == [("p1", "lower", -1.0)]
    assert sol.values[1] == pytest.approx(-1.0)


def rastrigin(V: np.ndarray) -> np.ndarray:
    """A residual form of Rastrigin's function: many local minima, the global one at 0."""
    return np.hstack([V, np.sqrt(10.0 * (1.0 - np.cos(2 * np.pi * V)))])


def rastrigin_parameters() -> list[Parameter]:
    return [Parameter(f"x{i}", 2.9, low=-5.12, high=5.12) for i in range(2)]


def test_global_finds_the_minimum_that_local_misses_and_counts_its_batches() -> None:
    shapes: list[int] = []

    def res(V: np.ndarray) -> np.ndarray:
        shapes.append(len(V))
        return rastrigin(V)

    local = solve(rastrigin_parameters(), rastrigin, loss="linear")
    glob = solve(rastrigin_parameters(), res, method="global", loss="linear", seed=3, max_evals=40, popsize=10)
    assert local.cost > 1.0  # stuck in the local minimum near the start
    assert glob.cost < 1e-6 and np.allclose(glob.values, 0.0, atol=1e-4)
    assert glob.batches == len(shapes) and glob.evaluations == sum(shapes)
    assert shapes[0] == 3 and shapes[1] == 20  # the start and its steps, then the population: popsize x n
    assert glob.method == "global" and glob.seed == 3 and "differential evolution" in glob.message


def test_global_is_reproducible_with_the_same_seed() -> None:
    runs = [solve(rastrigin_parameters(), rastrigin, method="global", seed=11, max_evals=8, popsize=6)
            for _ in range(2)]
    assert np.array_equal(runs[0].values, runs[1].values)
    assert runs[0].cost == runs[1].cost and runs[0].evaluations == runs[1].evaluations


def test_candidates_that_cannot_run_are_penalised_not_fatal() -> None:
    """Beyond x0 > 1 the candidate 'cannot run' (an all-NaN row): DE costs it as the fallback, and the
    local search steps around it; both end at the optimum inside (x0 = 0.5)."""

    def res(V: np.ndarray) -> np.ndarray:
        out = np.column_stack([V[:, 0] - 0.5, V[:, 1] - 0.2, 0.1 * (V[:, 0] + V[:, 1])])
        out[V[:, 0] > 1.0] = np.nan
        return out

    ps = [Parameter("a", 0.9, low=0.01, high=10.0), Parameter("b", 0.9, low=0.01, high=10.0)]
    for method in ("local", "global"):
        sol = solve(ps, res, method=method, seed=0, max_evals=30, popsize=8)
        assert np.all(np.isfinite(sol.residuals)) and sol.values[0] < 1.0
        assert sol.cost < loss_cost(np.full(3, FALLBACK))


def test_global_needs_a_finite_bound_on_every_parameter() -> None:
    ps = [Parameter("plant.beta", 1.3, low=0.5, high=2.0), Parameter("plant.friction.Fs", 0.5, low=0.0)]
    with pytest.raises(ConfigError) as exc:
        solve(ps, linear, method="global")
    assert str(exc.value) == ("--method global: plant.friction.Fs has no upper bound; give --bounds "
                              "plant.friction.Fs=LOW:HIGH")
    ps[1] = Parameter("plant.friction.Fs", 0.5, low=0.0, high=2.0)
    with pytest.raises(ConfigError) as exc:
        solve(ps, linear, method="global")
    assert str(exc.value) == ("--method global: plant.friction.Fs has no lower bound above 0 (it is fitted on a "
                              "log scale); give --bounds plant.friction.Fs=LOW:HIGH")
    with pytest.raises(ConfigError) as exc:
        solve([Parameter("x", -1.0, high=1.0)], linear, method="global")
    assert str(exc.value) == "--method global: x has no lower bound; give --bounds x=LOW:HIGH"


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"method": "newton"}, "--method: 'newton' is not a fit method; choose local or global"),
    ({"loss": "huber"}, "loss: 'huber' is not a loss; choose linear or soft_l1"),
    ({"max_evals": 0}, "--max-evals: 0 must be a whole number >= 1"),
])
def test_bad_options_say_what_is_wrong(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError) as exc:
        solve(linear_parameters(), linear, **kwargs)  # type: ignore[arg-type]
    assert str(exc.value) == message
