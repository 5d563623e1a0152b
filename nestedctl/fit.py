"""Fit spec parameters to a table of measured or published F and P values.

The table has the paper's layout: ``freq_hz`` and, per system, ``F_<system>`` (%) and
``P_<system>_mm`` (``F_standard``, ``F_nested_reduced``, ``P_nested_reduced_mm``, ...).
Every cell whose system and frequency the spec simulates is a residual:

* F: ``(F_ours - F_table) / min(f_scale + f_rel (100 - F_table), f_max)`` -- an F near 100 %
  is judged by its shortfall from 100, so a relative error there, and a cell far below 100
  (the standard system beyond its bandwidth) by at most ``f_max`` points, so it still counts;
* P: ``(P_ours - P_table) / p_scale``.

By default every cell is used (``min_f = 0``); ``min_f`` leaves out the cells (F and P) where
the table's F is below it, far from the reference model. The fit is :func:`nestedctl.fitting.solve`
with a soft-L1 loss, so that a few cells the model cannot reach do not dominate: local
(``scipy.optimize.least_squares`` from the spec's values) or global (differential evolution
over the bounds, then a local polish); its cost -- reported by the progress callback and in
:class:`FitResult` alike -- is ``sum(sqrt(1 + r_i^2) - 1)`` over the residuals ``r_i`` above.

Two entry points share one fit:

* :func:`fit_spec` fits any numeric keys of the spec, named by their dotted paths
  (``plant.friction.Fs``, ``plant.alpha``, ``model.beta``, ``design.tsv``, ...). What is numeric
  is read from the pydantic models of :mod:`nestedctl.schema` (:func:`spec_keys`), so a key
  added there can be fitted without a change here. Each evaluation writes the values into the
  spec's document and resolves it as a sweep point is resolved (``parse_spec``, then
  ``build_runs``), so a parameter that changes the design (``model.*``, ``design.*``, the
  plant's ``alpha``/``beta`` when the model follows the plant) re-designs the controllers.
  Each parameter has bounds, by default ``[x0/10, 10 x0]`` for a start ``x0 > 0``.
* :func:`fit_friction` is the special case of the friction curve's parameters, by their short
  names (``Fs``), unbounded unless given bounds, with a table's forces as well.

What is fitted, and on which scale (:class:`Parameter`):

* a value whose start and lower bound are >= 0 on the logarithm of its value, so it stays
  positive (a negative one on the logarithm of minus its value); any other on a linear scale
  in units of its start (or of its bounds' width). In ``fit_friction`` a parameter whose start
  is 0 (``Fc: 0``, say) starts from :data:`ZERO_START` instead, on the same log scale (the fit
  can then drive it towards 0 again; :attr:`FitResult.notes` says so);
* ``fit_friction`` fits the crossing width of the sign only when asked for: ``v_eps`` with
  ``sign: tanh``, ``dv`` with ``sign: sat``;
* for ``table`` friction, ``F`` (``fit_friction`` only): the forces at the table's own velocity
  points (the grid is the spec's ``v``), on a linear scale in units of the largest starting
  ``|F|``. A table that starts odd (a grid symmetric about 0, ``F(-v) = -F(v)``) stays odd:
  only the forces at ``v > 0`` are fitted, each mirrored.

Each evaluation of the search (a Jacobian's steps, a generation) is one batched simulation of
all its candidates' runs together (:class:`CellResiduals`).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import json
import math
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Union, get_args, get_origin

import numpy as np
import pandas as pd
from pydantic import BaseModel

from nestedctl.batch import Run, simulate
from nestedctl.errors import ConfigError, DesignError, SimulationError
from nestedctl.fields import DISTRIBUTION_TYPES, count_text, show
from nestedctl.fitting import POPSIZE, Parameter, Solution, candidate_bound, check_method, loss_cost, solve
from nestedctl.friction import CROSSING_PARAMETER, PARAMETERS, Stribeck, Table, make_model
from nestedctl.outputs import plot_fit, plot_friction, plot_residuals, write_csv
from nestedctl.schema import Spec
from nestedctl.spec import (
    ENGINE_RATE,
    RUN_STEP_BUDGET,
    VISCOUS_PARAMETER,
    Experiment,
    build_runs,
    design_point,
    duration_text,
    parse_spec,
)

#: Parameters never fitted (switches and file names) ...
NOT_FITTED = ("sign", "file", "v")
#: ... and those fitted only when asked for: the shape exponent, the sign's crossing width
#: and a table's forces.
NOT_BY_DEFAULT = ("delta", "v_eps", "dv", "F")
#: Start of a parameter given as 0 (a log scale cannot start at 0), in the parameter's units.
ZERO_START = 1e-3
#: Default bounds of a parameter starting at x0: [x0 / DEFAULT_RANGE, x0 * DEFAULT_RANGE].
DEFAULT_RANGE = 10.0
#: An input limit's residual is its run's excess peak input over this fraction of the limit (0 within it).
INPUT_LIMIT_SCALE = 0.1
#: The quantity of an input limit's row in a fit's cells.
INPUT_QUANTITY = "u_peak_V"
#: An input limit: (system, frequency in Hz, the largest peak plant input in V).
InputLimit = tuple[str, float, float]


@dataclass(frozen=True)
class FitResult:
    params: dict[str, float]  # fitted values; a table's forces as F[0], F[1], ...
    initial: dict[str, float]
    cells: pd.DataFrame  # quantity, system, freq_hz, start, ours, target, difference, weight_scale
    cost: float  # soft-L1 cost of the final residuals (see the module docstring)
    evaluations: int  # candidate parameter sets evaluated (each a sweep of the spec's runs)
    success: bool
    message: str
    notes: tuple[str, ...] = field(default=())
    curve: dict[str, Any] = field(default_factory=dict)  # the fitted friction parameters as make_model takes them
    start: dict[str, Any] = field(default_factory=dict)  # the starting values, likewise
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)  # per parameter (+-inf: none)
    scales: dict[str, str] = field(default_factory=dict)  # per parameter: log, -log or linear
    start_cost: float = math.nan  # soft-L1 cost at the start
    stderr: dict[str, float] = field(default_factory=dict)  # per parameter, in its units (NaN: not identifiable)
    correlation: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # in the order of params
    batches: int = 0  # batched evaluations (each one simulation of all its candidates' runs)
    wall_s: float = math.nan  # the search's wall time
    method: str = "local"
    seed: int | None = None
    at_bound: tuple[tuple[str, str, float], ...] = ()  # (parameter, lower/upper, bound)

    @property
    def limit_rows(self) -> pd.DataFrame:
        """The rows of ``cells`` that are input limits (quantity ``u_peak_V``), after the table's cells."""
        return self.cells[self.cells["quantity"] == INPUT_QUANTITY]

    def worst(self) -> pd.DataFrame:
        """Per quantity and system, the cell with the largest |difference|."""
        c = self.cells.assign(absdiff=self.cells["difference"].abs())
        idx = c.groupby(["quantity", "system"], sort=False)["absdiff"].idxmax()
        return self.cells.loc[list(idx)].reset_index(drop=True)


def _result(out: _Outcome, parameters: Sequence[Parameter], label: Callable[[str], str], notes: Sequence[str],
            curve: dict[str, Any], first: dict[str, Any]) -> FitResult:
    """The FitResult of a fit's outcome, the parameters named by ``label`` (path -> name)."""
    sol = out.solution
    names = [label(p.path) for p in parameters]
    return FitResult(dict(zip(names, out.values, strict=True)), {label(p.path): p.start for p in parameters},
                     out.cells, sol.cost, sol.evaluations, sol.success, sol.message, tuple(notes), curve, first,
                     {label(p.path): (p.low, p.high) for p in parameters}, {label(p.path): p.scale for p in parameters},
                     sol.start_cost, dict(zip(names, (float(e) for e in sol.stderr), strict=True)), sol.correlation,
                     sol.batches, sol.wall_s, sol.method, sol.seed,
                     tuple((label(p), side, b) for p, side, b in sol.at_bound))


def parse_input_limits(text: str) -> list[InputLimit]:
    """``--input-limit`` as (system, Hz, V): ``SYSTEM@FREQ=VOLTS,...``, e.g. ``standard@0.5=0.5``."""
    limits = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        head, eq, volts = item.partition("=")
        system, at, freq = head.partition("@")
        try:
            f, v = float(freq), float(volts)
        except ValueError:
            f = v = math.nan
        if not (eq and at and system.strip() and math.isfinite(f) and math.isfinite(v)):
            raise ConfigError(f"--input-limit: {item!r} must be SYSTEM@FREQ=VOLTS, e.g. standard@0.5=0.5 (the "
                              "peak plant input of the standard system at 0.5 Hz at most 0.5 V)")
        if not v > 0:
            raise ConfigError(f"--input-limit: {item!r}: the limit {v:g} V must be > 0")
        limits.append((system.strip(), f, v))
    return limits


def check_input_limits(spec: Experiment, limits: Sequence[InputLimit]) -> list[InputLimit]:
    """``limits`` at the spec's own frequencies, or a ConfigError naming a system or frequency it does not run."""
    checked = []
    for system, f, v in limits:
        if system not in spec.systems:
            raise ConfigError(f"--input-limit: {system!r} is not one of the spec's systems "
                              f"({', '.join(spec.systems)})")
        at = [g for g in spec.freqs if math.isclose(g, f)]
        if not at:
            raise ConfigError(f"--input-limit: {system}@{f:g}: {f:g} Hz is not one of the spec's frequencies "
                              f"({', '.join(f'{g:g}' for g in spec.freqs)} Hz)")
        checked.append((system, at[0], v))
    return checked


# ----------------------------------------------------------------------------- the spec's keys

@dataclass(frozen=True)
class Key:
    """A key of the spec document, found by walking the schema's models.

    ``numeric``: a number field (its annotation holds ``float``: ``Sweepable``, ``float``, ...),
    what can be fitted. ``section``: a mapping of keys (a sub-model). ``absent``: the section,
    not given in the spec, that the key lies under (``plant.friction`` without a friction model).
    """

    path: str
    value: Any
    numeric: bool
    section: bool
    absent: str | None = None


def _members(annotation: Any) -> list[Any]:
    """The types an annotation allows (unions and Annotated unwrapped)."""
    origin = get_origin(annotation)
    if origin is Annotated:
        return _members(get_args(annotation)[0])
    if origin in (Union, types.UnionType):
        return [m for a in get_args(annotation) for m in _members(a)]
    return [annotation]


def spec_keys(doc: Spec) -> dict[str, Key]:
    """Every key of a validated spec document by dotted path, with its value, from the models.

    A present sub-model (``plant.friction: {model: stribeck}``) is walked through its own
    class; an absent one through every class it may be, its keys marked ``absent``.
    """
    keys: dict[str, Key] = {}

    def walk(model: type[BaseModel], value: BaseModel | None, prefix: str, absent: str | None) -> None:
        for name, info in model.model_fields.items():
            path = f"{prefix}{name}"
            members = _members(info.annotation)
            numeric = float in members
            subs = [] if numeric else [m for m in members if isinstance(m, type) and issubclass(m, BaseModel)]
            current = getattr(value, name) if value is not None else None
            keys.setdefault(path, Key(path, current, numeric, bool(subs), absent))
            if isinstance(current, BaseModel):
                walk(type(current), current, f"{path}.", absent)
            else:
                for sub in subs:
                    walk(sub, None, f"{path}.", absent or path)

    walk(Spec, doc, "", None)
    return keys


def spec_document(spec: Experiment) -> dict[str, Any]:
    """The spec's document as the fit rewrites it: of its outputs only ``score`` (what F and P are
    computed from: the cells a fit matches are scored as the spec's sweep scores them; nothing is
    compared or written per evaluation), a friction table's file replaced by its points (so no file is
    read again)."""
    raw = copy.deepcopy(spec.raw)
    outputs = raw.pop("outputs", None)
    if isinstance(outputs, dict) and "score" in outputs:
        raw["outputs"] = {"score": outputs["score"]}
    fr = (raw.get("plant") or {}).get("friction")
    if isinstance(fr, dict) and "file" in fr:
        del fr["file"]
        fr["v"] = list(spec.values["plant.friction.v"][0])
        fr["F"] = list(spec.values["plant.friction.F"][0])
    return raw


def _validated(spec: Experiment) -> Spec:
    return Spec.validate_document(spec_document(spec))


def fittable(spec: Experiment) -> list[str]:
    """The dotted paths of the spec's numeric keys: what :func:`fit_spec` can fit."""
    return [k.path for k in spec_keys(_validated(spec)).values() if k.numeric and k.absent is None]


def _set(doc: dict[str, Any], path: str, value: Any) -> None:
    *parents, leaf = path.split(".")
    node = doc
    for part in parents:
        child = node.get(part)
        if not isinstance(child, dict):
            child = {}
            node[part] = child
        node = child
    node[leaf] = value


def _derived_start(spec: Experiment, path: str) -> tuple[float, str] | None:
    """The value an empty key takes from elsewhere, and from where (None: no single value)."""
    point = next(spec.points())
    section, _, name = path.partition(".")
    if path == f"plant.friction.{VISCOUS_PARAMETER.get(spec.friction_model)}":
        return float(point["plant.alpha"]), "plant.alpha"
    if section == "model" and f"plant.{name}" in point:
        return float(point[f"plant.{name}"]), f"plant.{name}"
    if section == "design":
        d = design_point(spec)
        resolved = {"tsv": d["tsv"], "tso": d["tso"], "tsv_ratio": d["tsv"] / d["ts"], "tso_ratio": d["tso"] / d["tsv"]}
        if name in resolved:
            return float(resolved[name]), "the design's resolution"
    return None


def _suggestion(path: str, keys: dict[str, Key]) -> str:
    numeric = [k.path for k in keys.values() if k.numeric and k.absent is None]
    close = difflib.get_close_matches(path, numeric, n=1, cutoff=0.6) or \
        difflib.get_close_matches(path, list(keys), n=1, cutoff=0.6)
    if close:
        return f"; did you mean {close[0]}?"
    return f" (numeric keys: {', '.join(numeric)})"


def parse_bounds(text: str) -> dict[str, tuple[float, float]]:
    """``--bounds`` text, ``PATH=LOW:HIGH[,PATH=LOW:HIGH...]`` (an empty side: unbounded), as a mapping."""
    out: dict[str, tuple[float, float]] = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        path, eq, rng = item.partition("=")
        low_text, colon, high_text = rng.partition(":")
        path = path.strip()
        if not eq or not colon or not path:
            raise ConfigError(f"--bounds: {item!r} must be PATH=LOW:HIGH, e.g. plant.friction.Fs=0.1:1")
        sides = []
        for side, default in ((low_text.strip(), -math.inf), (high_text.strip(), math.inf)):
            try:
                x = float(side) if side else default
            except ValueError:
                x = math.nan
            if math.isnan(x):
                raise ConfigError(f"--bounds: {item!r}: {side!r} is not a number")
            sides.append(x)
        low, high = sides
        if not low < high:
            raise ConfigError(f"--bounds: {item!r}: the low bound {low:g} must be smaller than the high bound {high:g}")
        if path in out:
            raise ConfigError(f"--bounds: {path!r} is given twice")
        out[path] = (low, high)
    if not out:
        raise ConfigError("--bounds: no bound given")
    return out


def spec_parameters(spec: Experiment, paths: Sequence[str],
                    bounds: Mapping[str, tuple[float, float]] | None = None) -> tuple[list[Parameter], list[str]]:
    """The :class:`Parameter` of each dotted path, with its start and bounds, and notes on the starts.

    Every path must be a numeric key of the spec with a single value; the start is that value
    (an empty key: the value it takes from elsewhere, e.g. ``model.beta`` from ``plant.beta``).
    ``bounds`` (path -> (low, high)) must hold the start; a path without bounds gets
    ``[x0/10, 10 x0]`` (``[10 x0, x0/10]`` for x0 < 0); a start of 0 needs bounds.
    Raises :class:`ConfigError` with one line naming the path or option.
    """
    if not paths:
        raise ConfigError("--params: no parameter given")
    dup = next((p for i, p in enumerate(paths) if p in paths[:i]), None)
    if dup is not None:
        raise ConfigError(f"--params: {dup!r} is given twice")
    keys = spec_keys(_validated(spec))
    bounds = dict(bounds or {})
    extra = [p for p in bounds if p not in paths]
    if extra:
        raise ConfigError(f"--bounds: {extra[0]!r} is not among --params ({', '.join(paths)})")
    given = {path: _start_value(path, keys) for path in paths}
    others = [k for k in spec.varied if k != "sample" and k not in paths]
    if others:
        raise ConfigError(f"{others[0]}: fit needs a spec without swept parameters; give it a single value")
    notes: list[str] = []
    parameters = [_parameter(spec, path, value, bounds, notes) for path, value in given.items()]
    return parameters, notes


def _start_value(path: str, keys: dict[str, Key]) -> Any:
    """The spec's single value of the numeric key ``path`` (None: empty), else one line saying why not."""
    key = keys.get(path)
    if key is None:
        raise ConfigError(f"--params: {path!r} is not a key of the spec{_suggestion(path, keys)}")
    if key.section:
        inner = [k.path for k in keys.values() if k.path.startswith(f"{path}.") and k.numeric]
        raise ConfigError(f"--params: {path} is a section, not a number; name one of its keys, e.g. "
                          f"{', '.join(inner[:3]) or path + '.<key>'}")
    if key.absent is not None:
        raise ConfigError(f"--params: {path}: the spec has no {key.absent}; give it (with a starting value "
                          f"for {path.rsplit('.', 1)[-1]}) to fit {path}")
    if not key.numeric:
        if isinstance(key.value, int) and not isinstance(key.value, bool):
            raise ConfigError(f"--params: {path} is a whole number ({key.value}), which a fit cannot vary "
                              "continuously; only numeric keys can be fitted")
        hint = " (fit-friction --params F fits a friction table's forces)" if path == "plant.friction.F" else ""
        raise ConfigError(f"--params: {path} is {show(key.value)}, not a number; only numeric keys can be "
                          f"fitted{hint}")
    value = key.value
    if isinstance(value, DISTRIBUTION_TYPES):
        raise ConfigError(f"{path}: drawn from a {value.distribution} distribution in the spec; a fitted "
                          "parameter needs a single value, its start")
    if isinstance(value, list):
        if len(value) > 1:
            raise ConfigError(f"{path}: swept in the spec ({', '.join(f'{v:g}' for v in value)}); a fitted "
                              "parameter needs a single value, its start")
        value = value[0]
    return value


def _parameter(spec: Experiment, path: str, value: Any, bounds: Mapping[str, tuple[float, float]],
               notes: list[str]) -> Parameter:
    """The :class:`Parameter` of ``path`` from its start ``value`` (None: derived, with a note) and bounds."""
    origin = f"the spec's {path}"
    if value is None:
        derived = _derived_start(spec, path)
        if derived is None:
            raise ConfigError(f"{path}: empty in the spec, so the fit has no start; give it a starting value "
                              "in the spec")
        value, source = derived
        origin = f"from {source}"
        notes.append(f"{path}: empty in the spec; the fit starts from {value:.6g} (from {source})")
    x0 = float(value)
    if path in bounds:
        low, high = bounds[path]
        if not low <= x0 <= high:
            raise ConfigError(f"--bounds: {path}={low:g}:{high:g} does not hold the start {x0:g} ({origin})")
    elif x0 > 0:
        low, high = x0 / DEFAULT_RANGE, x0 * DEFAULT_RANGE
    elif x0 < 0:
        low, high = x0 * DEFAULT_RANGE, x0 / DEFAULT_RANGE
    else:
        raise ConfigError(f"{path}: starts at 0, so it has no default bounds (x0/{DEFAULT_RANGE:g} to "
                          f"{DEFAULT_RANGE:g} x0); give them with --bounds {path}=LOW:HIGH")
    return Parameter(path, x0, low, high)


# ----------------------------------------------------------------------------- the friction curve's parameters

def _sign_of(spec: Experiment, base: dict[str, Any]) -> str | None:
    if "sign" not in PARAMETERS[spec.friction_model]:
        return None
    model = make_model(spec.friction_model, base, "plant.friction")
    return str(model.sign) if isinstance(model, Stribeck) else None


def fit_parameters(spec: Experiment, params: Sequence[str] | None = None) -> list[str]:
    """The friction parameters to fit: those asked for, or every numeric parameter of the model.

    The sign's crossing width (``v_eps`` for tanh, ``dv`` for sat), the shape exponent ``delta``
    and a table's ``F`` are fitted only when asked for.
    """
    point = next(spec.points())
    base = {k.split(".")[-1]: v for k, v in point.items() if k.startswith("plant.friction.")}
    sign = _sign_of(spec, base)
    width = CROSSING_PARAMETER.get(sign or "")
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


def _is_odd(v: Sequence[float], f: Sequence[float]) -> bool:
    """Whether a table's grid is symmetric about 0 and its forces odd (to within 1e-12)."""
    n = len(v)
    tol = 1e-12 * max(max(abs(x) for x in v), max(abs(x) for x in f), 1e-300)
    return all(abs(v[i] + v[n - 1 - i]) <= tol and abs(f[i] + f[n - 1 - i]) <= tol for i in range(n))


def friction_parameters(spec: Experiment, params: Sequence[str] | None = None,
                        bounds: Mapping[str, tuple[float, float]] | None = None) -> tuple[list[Parameter], list[str]]:
    """fit-friction's fitted coordinates (a table force each, its other parameters one each) and notes,
    every name checked."""
    if spec.varied:
        raise ConfigError(f"{spec.varied[0]}: fit-friction needs a spec without swept parameters")
    return _friction_parameters(spec, fit_parameters(spec, params), bounds)


def _friction_bounds(parameters: list[Parameter],
                     bounds: Mapping[str, tuple[float, float]] | None) -> list[Parameter]:
    """The parameters with the bounds given by short name (Fs, F[2]) or path (plant.friction.Fs)."""
    given = {k if k.startswith("plant.friction.") else f"plant.friction.{k}": v for k, v in (bounds or {}).items()}
    paths = {p.path for p in parameters}
    extra = [k for k in given if k not in paths]
    if extra:
        raise ConfigError(f"--bounds: {extra[0].removeprefix('plant.friction.')!r} is not among the fitted "
                          f"parameters ({', '.join(p.path.removeprefix('plant.friction.') for p in parameters)})")
    out = []
    for p in parameters:
        if p.path in given:
            low, high = given[p.path]
            if not low <= p.start <= high:
                raise ConfigError(f"--bounds: {p.path.removeprefix('plant.friction.')}={low:g}:{high:g} does not "
                                  f"hold the start {p.start:g}")
            p = dataclasses.replace(p, low=low, high=high)
        out.append(p)
    return out


def _friction_parameters(spec: Experiment, names: Sequence[str],
                         bounds: Mapping[str, tuple[float, float]] | None = None) -> tuple[list[Parameter], list[str]]:
    """fit-friction's parameters: log scale (a zero start moved to ZERO_START), unbounded but for
    ``bounds``; a table's forces."""
    point = next(spec.points())
    base = {k.split(".")[-1]: v for k, v in point.items() if k.startswith("plant.friction.")}
    default = make_model(spec.friction_model, base, "plant.friction")
    notes: list[str] = []
    parameters: list[Parameter] = []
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
                    parameters.append(Parameter(f"plant.friction.F[{i}]", fi, index=i,
                                                mirror=len(forces) - 1 - i if odd else -1, unit=unit))
            continue
        start = float(point["plant.alpha"] if v is None else v)
        if start <= 0:
            notes.append(f"plant.friction.{n}: starting from {ZERO_START:g} instead of {start:g} "
                         f"(the fit works on the logarithm of a positive value)")
            start = ZERO_START
        parameters.append(Parameter(f"plant.friction.{n}", start, low=0.0))
    return _friction_bounds(parameters, bounds), notes


# ----------------------------------------------------------------------------- the fit

def fit_budget_errors(spec: Experiment, n_params: int, max_evals: int, method: str = "local") -> list[str]:
    """The work budget of a fit (:data:`nestedctl.spec.RUN_STEP_BUDGET` run-steps in all, as for a sweep):
    refuse (unless ``--force``) a fit whose sweeps (one per candidate,
    :func:`nestedctl.fitting.candidate_bound`) ask for more, with the estimate."""
    per_sweep = spec.run_steps()
    sweeps = candidate_bound(n_params, max_evals, method)
    work = per_sweep * sweeps
    if work <= RUN_STEP_BUDGET:
        return []
    s = "" if n_params == 1 else "s"
    what = f"--max-evals {max_evals} x ({n_params} parameter{s} + 1), the start and the end"
    if method == "global":
        what = (f"--method global: --max-evals {max_evals} generations x {POPSIZE * n_params} candidates "
                f"({POPSIZE} x {n_params} parameter{s}), then a polish of --max-evals {max_evals} x "
                f"({n_params} + 1), the start and the end")
    return [f"the fit may take {count_text(work)} run-steps: up to {count_text(sweeps)} sweeps ({what}) of "
            f"{count_text(per_sweep)} run-steps ({count_text(spec.n_runs)} run{'' if spec.n_runs == 1 else 's'}), "
            f"about {duration_text(work / ENGINE_RATE)} at the engine's {ENGINE_RATE / 1e6:g} M run-steps/s: beyond "
            f"the budget of {RUN_STEP_BUDGET:.0e} run-steps (about {duration_text(RUN_STEP_BUDGET / ENGINE_RATE)}); "
            "lower --max-evals, fit fewer parameters, use fewer runs or a larger simulation.step, or pass --force "
            "to run it anyway"]


def _simulate_batches(batches: Sequence[list[Run] | None], values: Callable[[Sequence[Any]], np.ndarray],
                      n: int) -> list[np.ndarray]:
    """The cell values of each batch of runs, in one simulation; NaN for a batch that cannot run.

    A parameter set may be invalid (None), or its closed loop unstable or diverging: its runs are
    simulated with ``on_unstable: skip``, so that the others in the simulation go on, and a batch
    with a run skipped that its spec would have stopped at has NaN values. A run too stiff for the
    step stops any simulation (a SimulationError): then each batch is simulated alone to find which.
    """
    flat = [r for b in batches if b is not None for r in b]
    strict = [r.on_unstable != "skip" for r in flat]
    try:
        results = simulate([dataclasses.replace(r, on_unstable="skip") if s else r
                            for r, s in zip(flat, strict, strict=True)])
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
        m = 0 if b is None else len(b)
        ran = b is not None and not any(s and r.status != "ok" for r, s in zip(results[k:k + m], strict[k:k + m],
                                                                                 strict=True))
        out.append(values(results[k:k + m]) if ran else np.full(n, np.nan))
        k += m
    return out


def _targets(spec: Experiment, table: pd.DataFrame, min_f: float,
             what: str = "--compare") -> list[tuple[str, str, float, float]]:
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
        raise ConfigError(f"{what}: the table has no F_<system> / P_<system>_mm cell at the spec's systems "
                          "and frequencies" + (f" with F >= --min-f ({min_f:g})" if min_f > 0 else ""))
    return cells


@dataclass(frozen=True)
class _Outcome:
    values: list[float]  # the fitted value of each parameter
    forces: tuple[float, ...]  # a friction table's forces at the end (() without a table force)
    start_forces: tuple[float, ...]
    cells: pd.DataFrame
    solution: Solution


@dataclass(frozen=True)
class RunsAt:
    """The spec's document and the parameters varied in it: the runs at any parameter values.

    When every parameter is one of the friction curve's (``plant.friction.*``), or ``plant.beta`` /
    ``plant.alpha`` under a design model of its own (``model.beta`` / ``model.alpha`` given), the runs
    differ from the start's only in their friction model, plant gain and viscous term: ``runs_at``
    then builds that model and puts it in the start's runs (``dataclasses.replace``) instead of
    resolving the whole document again; the runs are the same (tests/test_fit.py and
    tests/test_identify.py check it). ``identify`` replays logs with these runs."""

    spec: Experiment
    parameters: Sequence[Parameter]
    doc: dict[str, Any]
    table_forces: tuple[float, ...]  # a friction table's forces at the start (() without a table force)
    start_runs: list[Run] | None = None  # the runs at the start, where only the friction model changes
    friction: dict[str, Any] = field(default_factory=dict)  # the start's friction parameters, as make_model takes them

    def forces_at(self, values: Sequence[float]) -> tuple[float, ...]:
        forces = list(self.table_forces)
        for p, v in zip(self.parameters, values, strict=True):
            if p.index >= 0:
                forces[p.index] = float(v)
                if p.mirror >= 0:
                    forces[p.mirror] = -float(v)
        return tuple(forces)

    def runs_at(self, values: Sequence[float]) -> list[Run] | ConfigError | DesignError:
        if self.start_runs is not None:
            return self._friction_runs(values)
        return self.resolved_runs(values)

    def document_at(self, values: Sequence[float]) -> dict[str, Any]:
        """The spec's document with the parameters at ``values``."""
        d = copy.deepcopy(self.doc)
        for p, v in zip(self.parameters, values, strict=True):
            if p.index < 0:
                _set(d, p.path, float(v))
        if self.table_forces:
            _set(d, "plant.friction.F", list(self.forces_at(values)))
        return d

    def resolved_runs(self, values: Sequence[float]) -> list[Run] | ConfigError | DesignError:
        """The runs at ``values``, the document rewritten and resolved as a sweep point is."""
        try:
            return build_runs(parse_spec(self.document_at(values), name=self.spec.name, path=self.spec.path,
                                         force=True))
        except (ConfigError, DesignError) as exc:
            return exc

    def _friction_runs(self, values: Sequence[float]) -> list[Run] | ConfigError:
        assert self.start_runs is not None
        params = dict(self.friction)
        beta = alpha = None
        for p, v in zip(self.parameters, values, strict=True):
            if p.path == "plant.beta":
                beta = float(v)
            elif p.path == "plant.alpha":
                alpha = float(v)
            elif p.index < 0:
                params[p.path.removeprefix("plant.friction.")] = float(v)
        if self.table_forces:
            params["F"] = self.forces_at(values)
        if beta is not None and not beta > 0:  # as the spec checks it
            return ConfigError(f"plant.beta: {beta:g} must be > 0")
        if alpha is not None and not alpha >= 0:
            return ConfigError(f"plant.alpha: {alpha:g} must be >= 0")
        try:
            model = make_model(self.spec.friction_model, params, "plant.friction")
        except ConfigError as exc:
            return exc
        return [dataclasses.replace(r, friction=model, plant_beta=r.plant_beta if beta is None else beta,
                                    plant_alpha=r.plant_alpha if alpha is None else alpha)
                for r in self.start_runs]


def runs_problem(spec: Experiment, parameters: Sequence[Parameter], reuse: bool = True) -> RunsAt:
    """The runs of ``spec`` at any values of ``parameters``; ``reuse``: the start's runs with only the
    plant side changed, where every parameter is (see :class:`RunsAt`)."""
    table_forces: tuple[float, ...] = ()
    if any(p.index >= 0 for p in parameters):
        table_forces = tuple(float(x) for x in spec.values["plant.friction.F"][0])
    prob = RunsAt(spec, parameters, spec_document(spec), table_forces)
    point = next(spec.points())
    plant_side = [p.path.startswith("plant.friction.") or (p.path in ("plant.beta", "plant.alpha") and
                                                          point[f"model.{p.path.split('.')[1]}"] is not None)
                  for p in parameters]
    if not reuse or not parameters or not all(plant_side):
        return prob
    start = prob.resolved_runs([p.start for p in parameters])
    if not isinstance(start, list):
        return prob  # the start itself is invalid: _fit says why
    friction = {k.split(".")[-1]: v for k, v in point.items() if k.startswith("plant.friction.")}
    return dataclasses.replace(prob, start_runs=start, friction=friction)


@dataclass(frozen=True)
class CellResiduals:
    """The scaled residuals of a table's cells (see the module docstring) at candidate parameter values:
    a :data:`nestedctl.fitting.ResidualBatch`, every candidate's runs simulated in one batch."""

    problem: RunsAt
    cells: list[tuple[str, str, float, float]]  # (quantity, system, freq_hz, table value)
    target: np.ndarray
    scale: np.ndarray
    index: dict[tuple[str, float], int]  # (system, the spec's frequency) -> the run's place in a sweep
    at_freq: dict[float, float]  # the table's frequency -> the spec's
    start_runs: list[Run]
    limits: tuple[InputLimit, ...] = ()  # after the cells: each run's peak input, one-sided (0 within)

    def values(self, results: Sequence[Any]) -> np.ndarray:
        """The cells' F and P values from one sweep's results, then the limited runs' peak inputs."""
        cells = [(lambda r: r.F if qty == "F" else r.P_mm)(results[self.index[(system, self.at_freq[f])]])
                 for qty, system, f, _ in self.cells]
        return np.array(cells + [results[self.index[(system, f)]].u_peak for system, f, _ in self.limits])

    def scaled(self, values: np.ndarray) -> np.ndarray:
        """The residuals of ``values`` (:meth:`values`, a row per candidate): a cell's difference over its
        scale; an input limit's excess over its scale, 0 within the limit."""
        r = (values - self.target) / self.scale
        r[..., len(self.cells):] = np.maximum(r[..., len(self.cells):], 0.0)
        return np.asarray(r)

    def __call__(self, V: np.ndarray) -> np.ndarray:
        batches = [self.problem.runs_at(list(v)) for v in V]
        n = len(self.cells) + len(self.limits)
        vals = _simulate_batches([b if isinstance(b, list) else None for b in batches], self.values, n)
        return self.scaled(np.array(vals).reshape(len(V), n))


def cell_residuals(spec: Experiment, table: pd.DataFrame, parameters: Sequence[Parameter],
                   weights: Mapping[str, float], what: str = "--compare", reuse: bool = True,
                   limits: Sequence[InputLimit] = ()) -> CellResiduals:
    """The residuals of fitting ``parameters`` to ``table``; ``weights``: f_scale, p_scale, f_rel, f_max
    and min_f; ``reuse``: the start's runs where only plant-side keys change (:class:`RunsAt`);
    ``limits``: input limits at the spec's frequencies (:func:`check_input_limits`), each a residual
    after the cells. Raises the reason the start cannot be resolved, if it cannot."""
    w = weights
    prob = runs_problem(spec, parameters, reuse)
    cells = _targets(spec, table, w["min_f"], what)
    scale = np.array([min(w["f_scale"] + w["f_rel"] * (100.0 - c[3]), w["f_max"]) if c[0] == "F" else w["p_scale"]
                      for c in cells])
    start_runs = prob.runs_at([p.start for p in parameters])
    if not isinstance(start_runs, list):
        raise start_runs  # the start itself is not a valid spec: say why
    index = {(r.system, r.freq): i for i, r in enumerate(start_runs)}
    at_freq = {c[2]: next(g for g in spec.freqs if math.isclose(g, c[2])) for c in cells}
    target = np.array([c[3] for c in cells] + [v for _, _, v in limits])
    scale = np.concatenate([scale, [INPUT_LIMIT_SCALE * v for _, _, v in limits]])
    return CellResiduals(prob, cells, target, scale, index, at_freq, start_runs, tuple(limits))


def _fit(spec: Experiment, table: pd.DataFrame, parameters: Sequence[Parameter], weights: Mapping[str, float],
         search: Mapping[str, Any], progress: Callable[[int, float], None] | None, what: str,
         limits: Sequence[InputLimit] = ()) -> _Outcome:
    """The fit of ``parameters`` (:func:`nestedctl.fitting.solve`) to the cells of ``table`` (and to
    ``limits``, after them)."""
    res = cell_residuals(spec, table, parameters, weights, what, limits=limits)
    prob, target, scale = res.problem, res.target, res.scale
    cells = [*res.cells, *((INPUT_QUANTITY, system, f, v) for system, f, v in limits)]
    start_ours = res.values(simulate(res.start_runs))  # a start that cannot run (too stiff for the step, say) says why
    sol = solve(parameters, res, progress=progress, **search)
    fitted = [float(v) for v in sol.values]
    final_runs = prob.runs_at(fitted)
    if not isinstance(final_runs, list):  # pragma: no cover - the optimizer keeps to evaluated, valid points
        raise final_runs
    ours = res.values(simulate(final_runs))
    frame = pd.DataFrame({"quantity": [c[0] for c in cells], "system": [c[1] for c in cells],
                          "freq_hz": [c[2] for c in cells], "start": start_ours, "ours": ours, "target": target,
                          "difference": ours - target, "weight_scale": scale})
    sol = dataclasses.replace(sol, cost=loss_cost(res.scaled(ours)), start_cost=loss_cost(res.scaled(start_ours)))
    return _Outcome(fitted, prob.forces_at(fitted) if prob.table_forces else (), prob.table_forces, frame, sol)


def fit_spec(spec: Experiment, table: pd.DataFrame, params: Sequence[str],
             bounds: Mapping[str, tuple[float, float]] | None = None, f_scale: float = 0.01, p_scale: float = 0.2,
             f_rel: float = 0.2, min_f: float = 0.0, max_evals: int = 60, f_max: float = 1.0,
             progress: Callable[[int, float], None] | None = None, what: str = "--compare",
             force: bool = False, method: str = "local", seed: int | None = 0,
             input_limits: Sequence[InputLimit] = ()) -> FitResult:
    """Fit numeric keys of the spec, by dotted path, so that the simulated F and P match ``table``
    (and the peak plant input stays within ``input_limits``).

    Parameters
    ----------
    spec : a resolved spec without swept or drawn values.
    table : the table to match (the paper's layout; see the module docstring).
    params : dotted paths of numeric keys (:func:`fittable`), e.g. ``plant.friction.Fs``, ``model.beta``.
    bounds : path -> (low, high) in the parameter's units; default ``[x0/10, 10 x0]``.
    f_scale, p_scale, f_rel, min_f, f_max : the residuals' weights and the cells used.
    max_evals : most batched evaluations of each stage (:func:`nestedctl.fitting.solve`).
    progress : called with (batches, cost) after each.
    what : how messages name the table (``--compare`` or ``outputs.compare``).
    force : run beyond the work budget (:func:`fit_budget_errors`).
    method, seed : local or global (:func:`nestedctl.fitting.solve`), and the global method's seed.
    input_limits : (system, Hz, V): the run's peak plant input at most V, a one-sided residual
        ``max(0, u_peak - V) / (INPUT_LIMIT_SCALE V)`` after the cells (a rig's scope, say, or the
        paper's Figs. 10 and 11); their rows in ``cells`` have the quantity ``u_peak_V``.

    Returns a :class:`FitResult`: ``params`` and ``initial`` by path; ``curve`` / ``start`` the fitted
    friction parameters by short name (empty when none is fitted); ``notes`` on the starts, on
    parameters that change no cell and on those that end at a bound.
    """
    check_method(method, max_evals=max_evals, seed=seed)
    limits = check_input_limits(spec, input_limits)
    parameters, notes = spec_parameters(spec, list(params), bounds)
    problems = [] if force else fit_budget_errors(spec, len(parameters), max_evals, method)
    if problems:
        raise ConfigError(problems)
    if "plant.alpha" in params:
        own = VISCOUS_PARAMETER.get(spec.friction_model)
        point = next(spec.points())
        if own is not None and own != "alpha":
            viscous = getattr(make_model(spec.friction_model, {k.split(".")[-1]: v for k, v in point.items()
                                                               if k.startswith("plant.friction.")},
                                         "plant.friction"), own)
            if viscous is not None:
                notes.append(f"plant.alpha: under friction model {spec.friction_model!r} the plant's viscous term "
                             f"is plant.friction.{own} ({viscous:g}), so plant.alpha changes the plant only where "
                             "the design model follows it")
    weights = {"f_scale": f_scale, "p_scale": p_scale, "f_rel": f_rel, "min_f": min_f, "f_max": f_max}
    out = _fit(spec, table, parameters, weights, {"method": method, "seed": seed, "max_evals": max_evals}, progress,
               what, limits)
    notes += _outcome_notes(out, lambda s: s)
    if "plant.beta" in out.solution.dead and next(spec.points())["model.beta"] is None:
        notes.append("plant.beta: the design model follows the plant (model.beta is empty), so each value "
                     "re-designs the controllers for it; give model.beta to fit the plant's gain under one design")
    friction = {p.path.removeprefix("plant.friction."): (v, p.start) for p, v in zip(parameters, out.values,
                                                                                      strict=True)
                if p.path.startswith("plant.friction.")}
    return _result(out, parameters, lambda s: s, notes, {k: v[0] for k, v in friction.items()},
                   {k: v[1] for k, v in friction.items()})


def _outcome_notes(out: _Outcome, label: Callable[[str], str]) -> list[str]:
    sol = out.solution
    return [f"{label(p)}: changes no cell of the table at the start, so the table cannot fit it" for p in sol.dead] + \
        [f"{label(p)}: ended at its {side} bound {b:.6g}; widen --bounds if the optimum may lie beyond"
         for p, side, b in sol.at_bound]


def fit_friction(spec: Experiment, table: pd.DataFrame, params: Sequence[str] | None = None,
                 f_scale: float = 0.01, p_scale: float = 0.2, f_rel: float = 0.2, min_f: float = 0.0,
                 max_evals: int = 60, f_max: float = 1.0,
                 progress: Callable[[int, float], None] | None = None, force: bool = False,
                 bounds: Mapping[str, tuple[float, float]] | None = None, method: str = "local",
                 seed: int | None = 0) -> FitResult:
    """Fit the spec's friction parameters (short names: ``Fs``, ``F`` for a table's forces) so that
    the simulated F and P match ``table``: :func:`fit_spec`'s fit, on log scales, unbounded but for
    ``bounds`` (by short name, ``Fs``, or path, ``plant.friction.Fs``; a table force ``F[2]``).
    ``force``: run beyond the work budget (:func:`fit_budget_errors`)."""
    check_method(method, max_evals=max_evals, seed=seed)
    if spec.varied:
        raise ConfigError(f"{spec.varied[0]}: fit-friction needs a spec without swept parameters")
    names = fit_parameters(spec, params)
    parameters, notes = _friction_parameters(spec, names, bounds)
    problems = [] if force else fit_budget_errors(spec, len(parameters), max_evals, method)
    if problems:
        raise ConfigError(problems)
    weights = {"f_scale": f_scale, "p_scale": p_scale, "f_rel": f_rel, "min_f": min_f, "f_max": f_max}
    out = _fit(spec, table, parameters, weights, {"method": method, "seed": seed, "max_evals": max_evals}, progress,
               "--compare")

    def label(path: str) -> str:
        return path.removeprefix("plant.friction.")

    notes += _outcome_notes(out, label)
    fitted = {label(p.path): v for p, v in zip(parameters, out.values, strict=True)}
    curve: dict[str, Any] = {}
    first: dict[str, Any] = {}
    for n in names:
        if n == "F":
            curve["F"], first["F"] = out.forces, out.start_forces
        else:
            curve[n], first[n] = fitted[n], next(p.start for p in parameters if label(p.path) == n)
    return _result(out, parameters, label, notes, curve, first)


# -- the files 'fit' and 'fit-friction' write -----------------------------------------------------------

COST_DEFINITION = "soft-L1: sum(sqrt(1 + r^2) - 1) over the scaled residuals r"


def _json_bound(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _worst_rows(worst: pd.DataFrame) -> list[dict[str, Any]]:
    return [{"quantity": r.quantity, "system": r.system, "freq_hz": r.freq_hz, "difference": r.difference}
            for r in worst.itertuples()]


def _friction_curves(spec: Experiment, result: FitResult, alphas: tuple[float, float]) -> list[tuple[str, Any, Any]]:
    """The starting and the fitted friction curve over -0.5..0.5 m/s (viscous slopes from ``alphas``)."""
    point = next(spec.points())
    base = {k.split(".")[-1]: v for k, v in point.items() if k.startswith("plant.friction.")}
    v = np.linspace(-0.5, 0.5, 2001)
    start = make_model(spec.friction_model, base | result.start, "plant.friction")
    fitted = make_model(spec.friction_model, base | result.curve, "plant.friction")
    return [("start", v, start.force(v, alphas[0])), ("fitted", v, fitted.force(v, alphas[1]))]


def fit_summary(result: FitResult, compare: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """What every fit reports in fit.json: the table and weights (``options``: f_scale, f_rel, f_max,
    p_scale, min_f, max_evals), the bounds, the search, the cost before and after, the standard errors
    and correlations at the optimum, the parameters at a bound, the work, the wall time and the notes."""
    o, cells = options, result.cells
    return {
        "bounds": {k: [_json_bound(lo), _json_bound(hi)] for k, (lo, hi) in result.bounds.items()},
        "compare": compare, **{k: o[k] for k in ("f_scale", "f_rel", "f_max", "p_scale", "min_f", "max_evals")},
        "cells": len(cells) - len(result.limit_rows),
        "input_limits": [{"system": r.system, "freq_hz": r.freq_hz, "volts": r.target}
                         for r in result.limit_rows.itertuples()],
        "method": result.method, "seed": result.seed,
        "cost": result.cost, "start_cost": result.start_cost, "cost_definition": COST_DEFINITION,
        "stderr": {k: _json_bound(v) for k, v in result.stderr.items()},
        "correlation": {"params": list(result.params), "matrix": [[_json_bound(float(x)) for x in row]
                                                                  for row in result.correlation]},
        "at_bound": [{"param": p, "side": side, "bound": b} for p, side, b in result.at_bound],
        "evaluations": result.evaluations, "batches": result.batches, "wall_s": result.wall_s,
        "success": result.success, "message": result.message, "worst": _worst_rows(result.worst()),
        "notes": list(result.notes),
    }


def _residual_plot(result: FitResult, folder: Path, spec: Experiment, what: str) -> None:
    plot_residuals(result.cells, folder / "residuals.png",
                   f"{spec.name}: scaled residual of each cell, {what} ({result.method} fit)\n"
                   f"soft-L1 cost {result.start_cost:.4g} at the start, {result.cost:.4g} fitted")


def write_fit(result: FitResult, folder: Path, spec: Experiment, params: Sequence[str], compare: str,
              options: Mapping[str, Any]) -> None:
    """What 'fit' writes: residuals.csv, fit.json, fit.png, residuals.png and, with friction parameters,
    friction.png. ``options``: the weights and limits (:func:`fit_summary`)."""
    write_csv(result.cells, folder / "residuals.csv")
    (folder / "fit.json").write_text(json.dumps({
        "params": list(params), "fitted": result.params, "initial": result.initial, "scale": result.scales,
        **fit_summary(result, compare, options), "residuals": result.cells.to_dict(orient="records"),
    }, indent=2) + "\n")
    plot_fit(result.cells, folder / "fit.png", f"{spec.name}: fit of {', '.join(params)} to {compare}\n"
             f"soft-L1 cost {result.start_cost:.4g} at the start, {result.cost:.4g} fitted")
    _residual_plot(result, folder, spec, f"fit to {compare}")
    if result.curve:
        alpha = next(spec.points())["plant.alpha"]
        curves = _friction_curves(spec, result, (alpha, result.params.get("plant.alpha", alpha)))
        plot_friction(curves, folder / "friction.png", f"{spec.name}: fitted friction curve ({spec.friction_model})")


def write_fit_friction(result: FitResult, folder: Path, spec: Experiment, compare: str,
                       options: Mapping[str, Any]) -> None:
    """What 'fit-friction' writes: residuals.csv, fit.json, residuals.png and friction.png."""
    write_csv(result.cells.drop(columns="start"), folder / "residuals.csv")
    (folder / "fit.json").write_text(json.dumps({
        "model": spec.friction_model, "fitted": result.params, "initial": result.initial,
        **fit_summary(result, compare, options)}, indent=2) + "\n")
    _residual_plot(result, folder, spec, f"friction fit to {compare}")
    alpha = next(spec.points())["plant.alpha"]
    plot_friction(_friction_curves(spec, result, (alpha, alpha)), folder / "friction.png",
                  f"{spec.name}: fitted friction curve ({spec.friction_model})")
