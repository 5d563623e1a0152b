"""The fitting core: bounded least squares over named parameters, local or global, in batches.

:func:`solve` knows nothing of specs or tables: it takes the fitted :class:`Parameter` s and a
function that maps a batch of candidate parameter *values* (``(k, n)``, one row per candidate)
to their scaled residuals (``(k, m)``, a row all-NaN where a candidate cannot run), so that each
call can be one batch through the kernel. Two methods:

* ``local``: ``scipy.optimize.least_squares`` (trust-region reflective) from the parameters'
  starts, on the fitted coordinates (:meth:`Parameter.to_x`: the logarithm of a positive value,
  else the value in units of its start), within their bounds. Each evaluation is one batch: the
  point and its ``n`` forward-difference steps of :data:`FD_STEP` (backward at an upper bound),
  the Jacobian's columns.
* ``global``: ``scipy.optimize.differential_evolution`` over the bounds (every one finite), each
  generation of the population one batch (``vectorized=True, updating="deferred"``), the
  population seeded with the start; then a local ``least_squares`` polish from its best member.

A candidate that cannot run costs the optimizer what a residual of :data:`FALLBACK` in every
cell costs (in the local method its Jacobian column is 0: the step is not taken that way).

The cost is the loss's: ``soft_l1``: ``sum(sqrt(1 + r^2) - 1)`` (scipy's ``0.5 sum rho(r^2)``,
``rho(z) = 2 (sqrt(1 + z) - 1)``); ``linear``: ``0.5 sum r^2``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from nestedctl.errors import ConfigError

FD_STEP = 1e-3  # forward-difference step, in the fitted coordinates
#: A fitted coordinate this close to a finite bound (in the fitted coordinates) is "at the bound".
AT_BOUND = 1e-6
#: A parameter whose step moves no residual by more than this (relative, and at least absolute in
#: residual units) changes nothing the residuals show.
NO_EFFECT = 1e-9
#: The residual of every cell of a candidate that cannot run (invalid, unstable, diverging).
FALLBACK = 1e3
#: differential_evolution's population per parameter (scipy's default; the population is popsize x n).
POPSIZE = 15
#: Largest exponent of a log-scale coordinate (beyond it exp overflows).
_MAX_EXP = 700.0
Scale = Literal["log", "-log", "linear"]
Method = Literal["local", "global"]
Loss = Literal["linear", "soft_l1"]
METHODS: tuple[str, ...] = ("local", "global")
LOSSES: tuple[str, ...] = ("linear", "soft_l1")
ResidualBatch = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Parameter:
    """One fitted coordinate: a numeric key of the spec, or one force of a friction table.

    ``path`` is the dotted key (``plant.alpha``); a table force is ``plant.friction.F[i]`` with
    ``index`` i, and ``mirror`` the index set to minus it in an odd table. The fit works on
    ``log(value)`` when the start and the lower bound are >= 0 (``log(-value)`` when the start
    and the upper bound are <= 0), else on ``value / unit`` (``unit``: given, else ``|start|``,
    else the bounds' width, else 1).
    """

    path: str
    start: float
    low: float = -math.inf
    high: float = math.inf
    index: int = -1
    mirror: int = -1
    unit: float = 0.0

    @property
    def scale(self) -> Scale:
        if self.index < 0 and self.start > 0 and self.low >= 0:
            return "log"
        if self.index < 0 and self.start < 0 and self.high <= 0:
            return "-log"
        return "linear"

    @property
    def linear_unit(self) -> float:
        if self.unit > 0:
            return self.unit
        if self.start != 0:
            return abs(self.start)
        width = self.high - self.low
        return width if math.isfinite(width) and width > 0 else 1.0

    def to_x(self, value: float) -> float:
        """The fitted coordinate of ``value`` (-inf for 0 on a log scale)."""
        if self.scale == "log":
            return math.log(value) if value > 0 else -math.inf
        if self.scale == "-log":
            return math.log(-value) if value < 0 else -math.inf
        return value / self.linear_unit

    def from_x(self, x: float) -> float:
        """The value at the fitted coordinate ``x``."""
        if self.scale == "log":
            return math.exp(min(x, _MAX_EXP))
        if self.scale == "-log":
            return -math.exp(min(x, _MAX_EXP))
        return x * self.linear_unit

    def x_bounds(self) -> tuple[float, float]:
        """The bounds in the fitted coordinates."""
        if self.scale == "-log":
            return self.to_x(self.high), self.to_x(self.low)
        return self.to_x(self.low), self.to_x(self.high)


@dataclass(frozen=True)
class Solution:
    """What :func:`solve` found. Residuals are the scaled ones ``residuals()`` returns."""

    values: np.ndarray  # (n,) fitted parameter values
    start_residuals: np.ndarray  # (m,) at the start (NaN where the start cannot run)
    residuals: np.ndarray  # (m,) at the optimum
    cost: float  # by the loss (see the module docstring)
    start_cost: float
    stderr: np.ndarray  # (n,) standard errors in parameter units (NaN: not identifiable)
    correlation: np.ndarray  # (n, n)
    jacobian: np.ndarray  # (m, n) d residual / d value at the optimum
    evaluations: int  # candidate residual vectors evaluated
    batches: int  # calls of residuals()
    wall_s: float
    at_bound: list[tuple[str, str, float]]  # (path, "lower"/"upper", bound value)
    dead: list[str]  # parameters that move no residual at the start
    success: bool
    message: str
    method: str
    seed: int | None


def loss_cost(residuals: np.ndarray, loss: Loss = "soft_l1") -> float:
    """The cost of a residual vector by ``loss``: soft-L1 ``sum(sqrt(1 + r^2) - 1)``, linear ``0.5 sum r^2``."""
    return float(_costs(np.atleast_2d(residuals), loss)[0])


def _costs(rows: np.ndarray, loss: str) -> np.ndarray:
    if loss == "linear":
        return np.asarray(0.5 * np.sum(rows**2, axis=1))
    return np.asarray(np.sum(np.sqrt(1.0 + rows**2) - 1.0, axis=1))


def global_bounds_error(parameters: Sequence[Parameter]) -> str | None:
    """Why the global method cannot search these parameters (one without a finite bound), else None."""
    for p in parameters:
        lo, hi = p.x_bounds()
        if math.isfinite(lo) and math.isfinite(hi):
            continue
        if not math.isfinite(hi):  # the value's bounds (a log scale's 0 is a bound of the value)
            side = "no upper bound" if math.isfinite(p.low) or math.isfinite(lo) else "no bounds"
        else:
            side = "no lower bound above 0 (it is fitted on a log scale)" if p.scale == "log" and p.low == 0 \
                else "no lower bound"
        return f"--method global: {p.path} has {side}; give --bounds {p.path}=LOW:HIGH"
    return None


def check_method(method: str, loss: str = "soft_l1", max_evals: int = 1, seed: int | None = None) -> None:
    """One line saying what is wrong with the method, the loss, the budget or the seed, else nothing."""
    if method not in METHODS:
        raise ConfigError(f"--method: {method!r} is not a fit method; choose local or global")
    if loss not in LOSSES:
        raise ConfigError(f"loss: {loss!r} is not a loss; choose {' or '.join(LOSSES)}")
    if isinstance(max_evals, bool) or not isinstance(max_evals, int) or max_evals < 1:
        raise ConfigError(f"--max-evals: {max_evals!r} must be a whole number >= 1")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32):
        raise ConfigError(f"--seed: {seed!r} must be a whole number from 0 to {2**32 - 1}")


class _Evaluator:
    """The residuals of points in the fitted coordinates, counted; each call one batch."""

    def __init__(self, parameters: Sequence[Parameter], residuals: ResidualBatch, ub: np.ndarray,
                 loss: Loss, progress: Callable[[int, float], None] | None) -> None:
        self.parameters, self.call, self.ub, self.loss, self.progress = parameters, residuals, ub, loss, progress
        self.evaluations = 0
        self.batches = 0
        self.m = -1
        self.cache: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.first: np.ndarray | None = None  # the first batch's residual rows (the start and its steps)
        self.best = math.inf  # the global search's best cost so far

    def values(self, xs: np.ndarray) -> np.ndarray:
        return np.array([[p.from_x(float(xi)) for p, xi in zip(self.parameters, x, strict=True)] for x in xs])

    def rows(self, xs: np.ndarray) -> np.ndarray:
        """The residual rows of the points ``xs`` (k, n), in one call."""
        out = np.asarray(self.call(self.values(xs)), dtype=float)
        if out.ndim != 2 or out.shape[0] != len(xs) or (self.m >= 0 and out.shape[1] != self.m):
            raise ValueError(f"residuals(): {len(xs)} candidates gave an array of shape {out.shape}")
        self.m = out.shape[1]
        self.evaluations += len(xs)
        self.batches += 1
        return out

    def both(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The residuals at x (the fallback where x cannot run) and their Jacobian in the fitted coordinates."""
        key = x.tobytes()
        if key in self.cache:
            return self.cache[key][:2]
        steps = np.where(x + FD_STEP <= self.ub, FD_STEP, -FD_STEP)  # backward at an upper bound
        rows = self.rows(np.vstack([x, x + np.diag(steps)]))
        if self.first is None:
            self.first = rows
        r0 = rows[0] if np.all(np.isfinite(rows[0])) else np.full(self.m, FALLBACK)
        jac = np.column_stack([(r - r0) / s if np.all(np.isfinite(r)) else np.zeros(self.m)
                               for r, s in zip(rows[1:], steps, strict=True)]) if len(x) else np.zeros((self.m, 0))
        if self.progress is not None:
            self.progress(self.batches, loss_cost(r0, self.loss))
        self.cache[key] = (r0, jac, rows[0])  # every point kept: the optimum's Jacobian is never evaluated twice
        return r0, jac

    def raw(self, x: np.ndarray) -> np.ndarray:
        """The residuals at x as residuals() gave them (NaN where x cannot run)."""
        self.both(x)
        return self.cache[x.tobytes()][2]

    def population(self, xt: np.ndarray) -> np.ndarray:
        """differential_evolution's costs of its population ``xt`` (n, S), in one call."""
        rows = self.rows(np.atleast_2d(xt.T))
        costs = _costs(np.where(np.isfinite(rows), rows, FALLBACK), self.loss)
        costs[~np.all(np.isfinite(rows), axis=1)] = _costs(np.full((1, self.m), FALLBACK), self.loss)[0]
        self.best = min(self.best, float(np.min(costs)))
        if self.progress is not None:
            self.progress(self.batches, self.best)
        return costs


def _dead(parameters: Sequence[Parameter], rows: np.ndarray) -> list[str]:
    """The parameters whose step at the start moves no residual beyond round-off."""
    r0 = rows[0]
    tol = NO_EFFECT * np.maximum(1.0, np.abs(r0))
    return [p.path for p, r in zip(parameters, rows[1:], strict=True)
            if np.all(np.isfinite(r)) and np.all(np.isfinite(r0)) and np.all(np.abs(r - r0) <= tol)]


def _at_bounds(parameters: Sequence[Parameter], x: np.ndarray, lb: np.ndarray,
               ub: np.ndarray) -> list[tuple[str, str, float]]:
    """The parameters that ended at a bound: (path, lower/upper, bound)."""
    at_bound = []
    for p, xi, lo, hi in zip(parameters, x, lb, ub, strict=True):
        for side, b in (("lower", lo), ("upper", hi)):
            if math.isfinite(b) and abs(xi - b) <= AT_BOUND * max(1.0, abs(b)):
                at_bound.append((p.path, side, p.from_x(float(b))))
    return at_bound


def _dvalue_dx(p: Parameter, value: float) -> float:
    """d value / d x of the fitted coordinate at ``value`` (the chain rule's factor)."""
    return value if p.scale in ("log", "-log") else p.linear_unit


def uncertainty(jac_x: np.ndarray, residuals: np.ndarray, dvalue_dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Standard errors and correlations of the parameters from the Jacobian ``jac_x`` (m, n) in the
    fitted coordinates at the optimum, the residuals there and each coordinate's ``d value / d x``.

    ``cov = s^2 (J^T J)^+`` with ``s^2 = sum r^2 / (m - n)``, in the fitted coordinates (the better
    conditioned) and then in parameter units by the chain rule, ``J_value = J_x / (d value / d x)``
    (the same matrix where ``J^T J`` has full rank). A parameter with weight in a direction that the
    residuals do not see (a singular value below 1e-8 of the largest) is not identifiable: NaN.
    With fewer residuals than parameters, or none, every error is NaN.
    """
    m, n = jac_x.shape
    if n == 0:
        return np.zeros(0), np.zeros((0, 0))
    nan = np.full(n, math.nan), np.full((n, n), math.nan)
    if m <= n or not np.all(np.isfinite(jac_x)) or not np.all(np.isfinite(residuals)):
        return nan
    _, sv, vt = np.linalg.svd(jac_x, full_matrices=False)
    if sv[0] == 0:
        return nan
    keep = sv > sv[0] * 1e-8
    s2 = float(np.sum(residuals**2)) / (m - n)
    cov_x = (vt[keep].T / sv[keep] ** 2) @ vt[keep] * s2
    cov = cov_x * np.outer(dvalue_dx, dvalue_dx)
    stderr = np.sqrt(np.diag(cov))
    hidden = np.sum(vt[~keep] ** 2, axis=0) > 1e-6 if np.any(~keep) else np.zeros(n, dtype=bool)
    stderr[hidden] = math.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = cov / np.outer(stderr, stderr)
    correlation[hidden, :] = math.nan
    correlation[:, hidden] = math.nan
    return stderr, correlation


def _global_start(ev: _Evaluator, x0: np.ndarray, lb: np.ndarray, ub: np.ndarray, seed: int | None,
                  max_evals: int, popsize: int, optimize: Any) -> tuple[np.ndarray, str]:
    """differential_evolution's best member (the population seeded with the start) and its message."""
    de = optimize.differential_evolution(
        lambda xt: ev.population(xt), list(zip(lb, ub, strict=True)), maxiter=max(max_evals - 1, 0),
        popsize=popsize, seed=seed, polish=False, vectorized=True, updating="deferred",
        x0=np.clip(x0, lb, ub))
    return np.clip(np.asarray(de.x, dtype=float), lb, ub), f"differential evolution: {de.message}"


def solve(parameters: Sequence[Parameter], residuals: ResidualBatch, *, method: Method = "local",
          loss: Loss = "soft_l1", seed: int | None = None, max_evals: int = 60,
          progress: Callable[[int, float], None] | None = None, popsize: int = POPSIZE) -> Solution:
    """Fit ``parameters`` so that ``residuals`` (see :data:`ResidualBatch`) become small.

    ``method``: ``local`` (least squares from the starts) or ``global`` (differential evolution
    over the bounds, every one finite, then a local polish); see the module docstring.
    ``max_evals`` counts batches, calls of ``residuals()``: the local search (and the global
    method's polish) makes at most ``max_evals`` least-squares evaluations, each one batch of
    ``n + 1`` candidates (the point and its Jacobian's steps); the global search at most
    ``max_evals`` generations (the first the initial population), each one batch of
    ``popsize x n`` candidates. Before the search, the start and its steps are one batch (the
    start's residuals and the parameters that move none: :attr:`Solution.dead`; the local method's
    first evaluation); the optimum's Jacobian is the one the search evaluated there (every point is
    kept, none evaluated twice).
    ``seed``: the global method's random generator (None: fresh entropy, not reproducible).
    ``progress(batches, cost)``: after each least-squares evaluation (its cost) and each generation
    (the best cost so far).

    The standard errors (:func:`uncertainty`) are those of ordinary least squares linearised at the
    optimum: with the soft-L1 loss they ignore its down-weighting of large residuals, so a cell the
    model cannot reach inflates ``s^2`` and every error with it (conservative, not tighter).
    """
    check_method(method, loss, max_evals, seed)
    t0 = time.perf_counter()
    n = len(parameters)
    lb = np.array([p.x_bounds()[0] for p in parameters], dtype=float)
    ub = np.array([p.x_bounds()[1] for p in parameters], dtype=float)
    if method == "global":
        problem = global_bounds_error(parameters)
        if problem is not None:
            raise ConfigError(problem)
    from scipy import optimize  # noqa: PLC0415 - scipy.optimize (with the scipy.linalg it loads) is 0.5 s of every command's start-up, measured with -X importtime; only fits and log scoring use it

    ev = _Evaluator(parameters, residuals, ub, loss, progress)
    x0 = np.array([p.to_x(p.start) for p in parameters], dtype=float)
    start = np.clip(x0, lb, ub) if n else x0
    ev.both(start)
    assert ev.first is not None
    start_residuals = ev.first[0]
    dead = _dead(parameters, ev.first)
    messages = []
    if method == "global":
        start, message = _global_start(ev, start, lb, ub, seed, max_evals, popsize, optimize)
        messages.append(message)
    if n:
        sol = optimize.least_squares(lambda x: ev.both(x)[0], start, jac=lambda x: ev.both(x)[1], loss=loss,
                                     method="trf", max_nfev=max_evals, x_scale=1.0, bounds=(lb, ub))
        x, success = np.asarray(sol.x, dtype=float), bool(sol.success)
        messages.append(("polish: " if method == "global" else "") + str(sol.message))
    else:
        x, success = start, True
        messages.append("no parameter to fit")
    jac_x = ev.both(x)[1]
    final = ev.raw(x)
    values = ev.values(x[None, :])[0] if n else np.zeros(0)
    dvdx = np.array([_dvalue_dx(p, float(v)) for p, v in zip(parameters, values, strict=True)])
    stderr, correlation = uncertainty(jac_x, final, dvdx)
    return Solution(values, start_residuals, final, loss_cost(final, loss), loss_cost(start_residuals, loss),
                    stderr, correlation, jac_x / dvdx if n else jac_x, ev.evaluations, ev.batches,
                    time.perf_counter() - t0, _at_bounds(parameters, x, lb, ub), dead, success,
                    "; ".join(m.rstrip(".") for m in messages), method, seed)


def candidate_bound(n: int, max_evals: int, method: str = "local", popsize: int = POPSIZE) -> int:
    """The most candidates :func:`solve` evaluates for ``n`` parameters (what a work budget counts): the
    start, then at most ``max_evals`` least-squares evaluations of ``n + 1`` candidates each (the point
    and its Jacobian's steps, one batch), then the end; the global method adds its first batch (the
    start and its steps) and ``max_evals`` generations of ``popsize x n`` candidates before its polish."""
    local = max_evals * (n + 1) + 2
    if method != "global":
        return local
    return local + (n + 1) + max_evals * popsize * n
