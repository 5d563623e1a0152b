"""Fit friction-model parameters to a table of measured or published F and P values.

The table has the paper's layout: ``freq_hz`` and, per system, ``F_<system>`` (%) and
``P_<system>_mm`` (``F_standard``, ``F_nested_reduced``, ``P_nested_reduced_mm``, ...).
Every cell whose system and frequency the spec simulates is a residual:
``(F_ours - F_table) / (f_scale + f_rel (100 - F_table))`` -- an F near 100 % is judged by
its shortfall from 100, so a relative error there -- and ``(P_ours - P_table) / p_scale``.
Cells where the table's F is below ``min_f`` (default 50 %) are left out: there the system
is far from its reference model, and in simulation its response need not even be periodic,
so such a number says little about the friction curve. The fit is
``scipy.optimize.least_squares`` (trust-region reflective) on the logarithms of the
(positive) parameters, with a soft-L1 loss so that a few cells the model cannot reach (the
standard system far beyond its bandwidth, say) do not dominate. Each Jacobian is one
batched simulation of all the perturbed parameter sets together.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd
from scipy import optimize

from nestedctl.errors import ConfigError
from nestedctl.friction import PARAMETERS, make_model
from nestedctl.simulate import Run, simulate
from nestedctl.spec import Experiment, build_runs

#: Parameters never fitted (switches, numerical settings, table points) ...
NOT_FITTED = ("sign", "v_eps", "dv", "file", "v", "F")
#: ... and shape parameters fitted only when asked for.
NOT_BY_DEFAULT = ("delta",)
FD_STEP = 1e-3  # relative finite-difference step (in log-parameter space)


@dataclass(frozen=True)
class FitResult:
    params: dict[str, float]
    initial: dict[str, float]
    cells: pd.DataFrame  # quantity, system, freq_hz, ours, target, difference
    cost: float
    evaluations: int
    success: bool
    message: str


def fit_parameters(spec: Experiment, params: Sequence[str] | None = None) -> list[str]:
    """The parameters to fit: those asked for, or every numeric parameter of the model."""
    allowed = [p for p in PARAMETERS[spec.friction_model] if p not in NOT_FITTED]
    if params is None:
        return [p for p in allowed if p not in NOT_BY_DEFAULT]
    bad = [p for p in params if p not in allowed]
    if bad:
        raise ConfigError(f"--params: {bad[0]!r} cannot be fitted for friction model {spec.friction_model!r} "
                          f"(choose from {', '.join(allowed)})")
    return list(params)


def _targets(spec: Experiment, table: pd.DataFrame, min_f: float) -> list[tuple[str, str, float, float]]:
    cells = []
    for system in spec.systems:
        col = system.replace("-", "_")
        fcol = table[f"F_{col}"] if f"F_{col}" in table.columns else None
        for qty, name in (("F", f"F_{col}"), ("P_mm", f"P_{col}_mm")):
            if name not in table.columns:
                continue
            for i, (f, v) in enumerate(zip(table["freq_hz"], table[name], strict=True)):
                if fcol is not None and float(fcol.iloc[i]) < min_f:
                    continue  # far from the reference model: not a cell a curve should be fitted to
                if any(math.isclose(f, g) for g in spec.freqs) and np.isfinite(v):
                    cells.append((qty, system, float(f), float(v)))
    if not cells:
        raise ConfigError("--against: the table has no F_<system> / P_<system>_mm cell at the spec's systems "
                          "and frequencies")
    return cells


def fit_friction(spec: Experiment, table: pd.DataFrame, params: Sequence[str] | None = None,
                 f_scale: float = 0.01, p_scale: float = 0.2, f_rel: float = 0.2, min_f: float = 50.0,
                 max_evals: int = 60,
                 progress: Callable[[int, float], None] | None = None) -> FitResult:
    """Fit the spec's friction parameters so that the simulated F and P match ``table``."""
    if spec.varied:
        raise ConfigError(f"{spec.varied[0]}: fit-friction needs a spec without swept parameters")
    names = fit_parameters(spec, params)
    point = next(spec.points())
    base = {k.split(".")[-1]: v for k, v in point.items() if k.startswith("plant.friction.")}
    default = make_model(spec.friction_model, base, "plant.friction")
    initial: dict[str, float] = {}
    for n in names:
        v = getattr(default, n)
        initial[n] = float(point["plant.alpha"] if v is None else v)
        if initial[n] <= 0:
            raise ConfigError(f"plant.friction.{n}: the fit works on positive values; start from one > 0")
    template = build_runs(spec)
    cells = _targets(spec, table, min_f)
    index = {(r.system, r.freq): i for i, r in enumerate(template)}
    target = np.array([c[3] for c in cells])
    scale = np.array([f_scale + f_rel * (100.0 - c[3]) if c[0] == "F" else p_scale for c in cells])

    def runs_for(x: np.ndarray) -> list[Run] | None:
        kw = dict(base) | {n: float(math.exp(v)) for n, v in zip(names, x, strict=True)}
        try:
            model = make_model(spec.friction_model, kw, "plant.friction")
        except ConfigError:
            return None
        return [replace(r, friction=model) for r in template]

    def values(results: Sequence[Any]) -> np.ndarray:
        out = []
        for qty, system, f, _ in cells:
            res = results[index[(system, next(g for g in spec.freqs if math.isclose(g, f)))]]
            out.append(res.F if qty == "F" else res.P_mm)
        return np.array(out)

    evals = [0]
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def both(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes()
        if key in cache:
            return cache[key]
        xs = [x] + [x + FD_STEP * np.eye(len(x))[i] for i in range(len(x))]
        batches = [runs_for(xi) for xi in xs]
        flat = [r for b in batches if b is not None for r in b]
        results = simulate(flat)
        vals, k = [], 0
        for b in batches:
            if b is None:
                vals.append(np.full(len(cells), np.nan))
            else:
                vals.append(values(results[k:k + len(b)]))
                k += len(b)
        r0 = (vals[0] - target) / scale
        if not np.all(np.isfinite(r0)):
            r0 = np.full(len(cells), 1e3)
        jac = np.column_stack([((v - target) / scale - r0) / FD_STEP if np.all(np.isfinite(v)) else
                               np.zeros(len(cells)) for v in vals[1:]])
        evals[0] += 1
        if progress is not None:
            progress(evals[0], float(0.5 * np.sum(r0**2)))
        cache.clear()
        cache[key] = (r0, jac)
        return r0, jac

    x0 = np.log([initial[n] for n in names])
    sol = optimize.least_squares(lambda x: both(x)[0], x0, jac=lambda x: both(x)[1], loss="soft_l1",
                                 method="trf", max_nfev=max_evals, x_scale=1.0)
    fitted = {n: float(math.exp(v)) for n, v in zip(names, sol.x, strict=True)}
    final_runs = runs_for(sol.x)
    assert final_runs is not None
    ours = values(simulate(final_runs))
    frame = pd.DataFrame({"quantity": [c[0] for c in cells], "system": [c[1] for c in cells],
                          "freq_hz": [c[2] for c in cells], "ours": ours, "target": target,
                          "difference": ours - target})
    return FitResult(fitted, initial, frame, float(sol.cost), evals[0], bool(sol.success), str(sol.message))
