"""Fit friction-model parameters to a table of measured or published F and P values.

The table has the paper's layout: ``freq_hz`` and, per system, ``F_<system>`` (%) and
``P_<system>_mm`` (``F_standard``, ``F_nested_reduced``, ``P_nested_reduced_mm``, ...).
Every cell whose system and frequency the spec simulates is a residual:

* F: ``(F_ours - F_table) / min(f_scale + f_rel (100 - F_table), f_max)`` -- an F near 100 %
  is judged by its shortfall from 100, so a relative error there, and a cell far below 100
  (the standard system beyond its bandwidth) by at most ``f_max`` points, so it still counts;
* P: ``(P_ours - P_table) / p_scale``.

By default every cell is used (``min_f = 0``); ``min_f`` leaves out the cells (F and P) where
the table's F is below it, far from the reference model. The fit is
``scipy.optimize.least_squares`` (trust-region reflective) with a soft-L1 loss, so that a few
cells the model cannot reach do not dominate; its cost -- reported by the progress callback
and in :class:`FitResult` alike -- is ``sum(sqrt(1 + r_i^2) - 1)`` over the residuals
``r_i`` above (scipy's ``0.5 sum rho(r_i^2)`` with ``rho(z) = 2 (sqrt(1 + z) - 1)``).

What is fitted, and on which scale:

* the positive scalar parameters on the logarithm of their value, so they stay positive; a
  parameter whose start is 0 (``Fc: 0``, say) starts from :data:`ZERO_START` instead, on the
  same log scale (the fit can then drive it towards 0 again; :attr:`FitResult.notes` says so);
* the crossing width of the sign, when asked for: ``v_eps`` with ``sign: tanh``, ``dv`` with
  ``sign: sat``;
* for ``table`` friction, ``F``: the forces at the table's own velocity points (the grid is
  the spec's ``v``), on a linear scale in units of the largest starting ``|F|``. A table that
  starts odd (a grid symmetric about 0, ``F(-v) = -F(v)``) stays odd: only the forces at
  ``v > 0`` are fitted, each mirrored.

Each Jacobian is one batched simulation of all the perturbed parameter sets together
(forward differences of :data:`FD_STEP`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd
from scipy import optimize

from nestedctl.errors import ConfigError, SimulationError
from nestedctl.friction import PARAMETERS, Stribeck, Table, make_model
from nestedctl.simulate import Run, simulate
from nestedctl.spec import Experiment, build_runs

#: Parameters never fitted (switches and file names) ...
NOT_FITTED = ("sign", "file", "v")
#: ... and those fitted only when asked for: the shape exponent, the sign's crossing width
#: and a table's forces.
NOT_BY_DEFAULT = ("delta", "v_eps", "dv", "F")
#: The crossing-width parameter of each sign treatment that has one worth fitting.
WIDTH_OF_SIGN = {"tanh": "v_eps", "sat": "dv"}
FD_STEP = 1e-3  # forward-difference step, in the fitted coordinates
#: Start of a parameter given as 0 (a log scale cannot start at 0), in the parameter's units.
ZERO_START = 1e-3


@dataclass(frozen=True)
class FitResult:
    params: dict[str, float]  # fitted values; a table's forces as F[0], F[1], ...
    initial: dict[str, float]
    cells: pd.DataFrame  # quantity, system, freq_hz, ours, target, difference, weight_scale
    cost: float  # soft-L1 cost of the final residuals (see the module docstring)
    evaluations: int
    success: bool
    message: str
    notes: tuple[str, ...] = field(default=())
    curve: dict[str, Any] = field(default_factory=dict)  # the fitted parameters as make_model takes them
    start: dict[str, Any] = field(default_factory=dict)  # the starting values, likewise

    def worst(self) -> pd.DataFrame:
        """Per quantity and system, the cell with the largest |difference|."""
        c = self.cells.assign(absdiff=self.cells["difference"].abs())
        idx = c.groupby(["quantity", "system"], sort=False)["absdiff"].idxmax()
        return self.cells.loc[list(idx)].reset_index(drop=True)


def soft_l1_cost(residuals: np.ndarray) -> float:
    """The fit's cost: ``sum(sqrt(1 + r^2) - 1)`` (scipy's soft-L1 ``cost``)."""
    return float(np.sum(np.sqrt(1.0 + residuals**2) - 1.0))


def _sign_of(spec: Experiment, base: dict[str, Any]) -> str | None:
    if "sign" not in PARAMETERS[spec.friction_model]:
        return None
    model = make_model(spec.friction_model, base, "plant.friction")
    return str(model.sign) if isinstance(model, Stribeck) else None


def fit_parameters(spec: Experiment, params: Sequence[str] | None = None) -> list[str]:
    """The parameters to fit: those asked for, or every numeric parameter of the model.

    The sign's crossing width (``v_eps`` for tanh, ``dv`` for sat), the shape exponent ``delta``
    and a table's ``F`` are fitted only when asked for.
    """
    point = next(spec.points())
    base = {k.split(".")[-1]: v for k, v in point.items() if k.startswith("plant.friction.")}
    sign = _sign_of(spec, base)
    width = WIDTH_OF_SIGN.get(sign or "")
    allowed = [p for p in PARAMETERS[spec.friction_model]
               if p not in NOT_FITTED and (p not in ("v_eps", "dv") or p == width)]
    if params is None:
        chosen = [p for p in allowed if p not in NOT_BY_DEFAULT]
        if not chosen:
            asked = f"; ask for one with --params ({', '.join(allowed)})" if allowed else ""
            raise ConfigError(f"plant.friction.model: friction model {spec.friction_model!r} has no parameter "
                              f"fitted by default{asked}")
        return chosen
    if not params:
        raise ConfigError("--params: no parameter given")
    bad = [p for p in params if p not in allowed]
    if bad:
        why = ""
        if bad[0] in ("v_eps", "dv") and bad[0] in PARAMETERS[spec.friction_model]:
            why = f" with sign {sign!r}"
        raise ConfigError(f"--params: {bad[0]!r} cannot be fitted for friction model {spec.friction_model!r}{why} "
                          f"(choose from {', '.join(allowed)})")
    if len(set(params)) != len(params):
        dup = next(p for p in params if list(params).count(p) > 1)
        raise ConfigError(f"--params: {dup!r} is given twice")
    return list(params)


def _simulate_batches(batches: Sequence[list[Run] | None], values: Callable[[Sequence[Any]], np.ndarray],
                      n: int) -> list[np.ndarray]:
    """The cell values of each batch of runs, in one simulation; NaN for a batch that cannot run.

    A parameter set may be invalid (None), or its closed loop unstable or too stiff for the
    step (a SimulationError): then each batch is simulated alone to find which.
    """
    flat = [r for b in batches if b is not None for r in b]
    try:
        results = simulate(flat)
    except SimulationError:
        out = []
        for b in batches:
            try:
                out.append(values(simulate(b)) if b is not None else np.full(n, np.nan))
            except SimulationError:
                out.append(np.full(n, np.nan))
        return out
    out, k = [], 0
    for b in batches:
        if b is None:
            out.append(np.full(n, np.nan))
        else:
            out.append(values(results[k:k + len(b)]))
            k += len(b)
    return out


def _is_odd(v: Sequence[float], f: Sequence[float]) -> bool:
    """Whether a table's grid is symmetric about 0 and its forces odd (to within 1e-12)."""
    n = len(v)
    tol = 1e-12 * max(max(abs(x) for x in v), max(abs(x) for x in f), 1e-300)
    return all(abs(v[i] + v[n - 1 - i]) <= tol and abs(f[i] + f[n - 1 - i]) <= tol for i in range(n))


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
                    continue  # far from the reference model: left out when asked
                if any(math.isclose(f, g) for g in spec.freqs) and np.isfinite(v):
                    cells.append((qty, system, float(f), float(v)))
    if not cells:
        raise ConfigError("--against: the table has no F_<system> / P_<system>_mm cell at the spec's systems "
                          "and frequencies" + (f" with F >= --min-f ({min_f:g})" if min_f > 0 else ""))
    return cells


def fit_friction(spec: Experiment, table: pd.DataFrame, params: Sequence[str] | None = None,
                 f_scale: float = 0.01, p_scale: float = 0.2, f_rel: float = 0.2, min_f: float = 0.0,
                 max_evals: int = 60, f_max: float = 1.0,
                 progress: Callable[[int, float], None] | None = None) -> FitResult:
    """Fit the spec's friction parameters so that the simulated F and P match ``table``."""
    if spec.varied:
        raise ConfigError(f"{spec.varied[0]}: fit-friction needs a spec without swept parameters")
    names = fit_parameters(spec, params)
    point = next(spec.points())
    base = {k.split(".")[-1]: v for k, v in point.items() if k.startswith("plant.friction.")}
    default = make_model(spec.friction_model, base, "plant.friction")
    notes: list[str] = []
    odd = False
    # the fitted coordinates: (label, parameter, index in a table or -1, log scale?, unit)
    coords: list[tuple[str, str, int, bool, float]] = []
    initial: dict[str, float] = {}
    for n in names:
        v = getattr(default, n)
        if n == "F" and isinstance(default, Table):
            forces = [float(x) for x in v]
            unit = max((abs(x) for x in forces), default=0.0) or 1.0
            odd = _is_odd(default.v, forces)
            if odd:
                notes.append(f"plant.friction.F: the table is odd (F(-v) = -F(v) on a symmetric grid), so only "
                             f"its {sum(x > 0 for x in default.v)} forces at v > 0 are fitted "
                             f"and the curve stays odd")
            for i, fi in enumerate(forces):
                if not odd or default.v[i] > 0:
                    coords.append((f"F[{i}]", "F", i, False, unit))
                    initial[f"F[{i}]"] = fi
            continue
        start = float(point["plant.alpha"] if v is None else v)
        if start <= 0:
            notes.append(f"plant.friction.{n}: starting from {ZERO_START:g} instead of {start:g} "
                         f"(the fit works on the logarithm of a positive value)")
            start = ZERO_START
        coords.append((n, n, -1, True, 1.0))
        initial[n] = start
    template = build_runs(spec)
    cells = _targets(spec, table, min_f)
    index = {(r.system, r.freq): i for i, r in enumerate(template)}
    target = np.array([c[3] for c in cells])
    scale = np.array([min(f_scale + f_rel * (100.0 - c[3]), f_max) if c[0] == "F" else p_scale for c in cells])

    def curve_for(x: np.ndarray) -> dict[str, Any]:
        kw: dict[str, Any] = dict(base)
        forces = list(kw.get("F", ()))
        for (_, n, i, log, unit), xi in zip(coords, x, strict=True):
            if i >= 0:
                forces[i] = float(xi * unit)
                if odd:
                    forces[len(forces) - 1 - i] = -forces[i]
            else:
                kw[n] = float(math.exp(xi)) if log else float(xi * unit)
        if "F" in names:
            kw["F"] = tuple(forces)
        return kw

    def runs_for(x: np.ndarray) -> list[Run] | None:
        try:
            model = make_model(spec.friction_model, curve_for(x), "plant.friction")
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
        vals = _simulate_batches(batches, values, len(cells))
        r0 = (vals[0] - target) / scale
        if not np.all(np.isfinite(r0)):
            r0 = np.full(len(cells), 1e3)
        jac = np.column_stack([((v - target) / scale - r0) / FD_STEP if np.all(np.isfinite(v)) else
                               np.zeros(len(cells)) for v in vals[1:]])
        evals[0] += 1
        if progress is not None:
            progress(evals[0], soft_l1_cost(r0))
        cache.clear()
        cache[key] = (r0, jac)
        return r0, jac

    x0 = np.array([math.log(initial[c[0]]) if c[3] else initial[c[0]] / c[4] for c in coords])
    simulate(runs_for(x0) or [])  # a start that cannot run (too stiff for the step, say) says why, first
    sol = optimize.least_squares(lambda x: both(x)[0], x0, jac=lambda x: both(x)[1], loss="soft_l1",
                                 method="trf", max_nfev=max_evals, x_scale=1.0)
    curve, first = curve_for(sol.x), curve_for(x0)
    fitted = {c[0]: (float(curve[c[1]][c[2]]) if c[2] >= 0 else float(curve[c[1]])) for c in coords}
    final_runs = runs_for(sol.x)
    assert final_runs is not None
    ours = values(simulate(final_runs))
    frame = pd.DataFrame({"quantity": [c[0] for c in cells], "system": [c[1] for c in cells],
                          "freq_hz": [c[2] for c in cells], "ours": ours, "target": target,
                          "difference": ours - target, "weight_scale": scale})
    cost = soft_l1_cost((ours - target) / scale)
    return FitResult(fitted, initial, frame, cost, evals[0], bool(sol.success), str(sol.message), tuple(notes),
                     {k: curve[k] for k in names}, {k: first[k] for k in names})
