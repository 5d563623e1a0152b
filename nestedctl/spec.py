"""Experiment specs: YAML -> validated :class:`nestedctl.schema.Spec` -> :class:`Experiment` -> runs.

The document's schema is :mod:`nestedctl.schema` (one pydantic model per section; every key is
optional, the defaults are the paper's values; ``nestedctl schema`` prints its JSON Schema and
``nestedctl schema --markdown`` the table of keys). This module resolves a validated document:
lists sweep (the runs are the product of all lists, the systems and the frequencies, each
labelled by the values that vary), distributions are drawn ``samples`` times (the stream of
each parameter depends on the seed and its path only), designs are computed once per point.

Resolving is also where the files a spec names are read (:func:`read_files`: a friction table's
``file``, a trajectory ``file``, a ``compare`` table; the validators read none) and where the rules
that depend on the resolved values run, point by point (:mod:`nestedctl.rules`: run length, whole
steps, belt resolution, settling times), with the design range and the work budget. Reading a spec
file's YAML is :mod:`nestedctl.specfile`.
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from nestedctl.batch import Run, default_duration, signal_duration
from nestedctl.blocks import IDEAL, Belt, Hardware
from nestedctl.catalog import DEFAULT_STEP, MIN_DURATION, PAPER_TABLES, SETTLE_FACTOR
from nestedctl.design import (
    NestedDesign,
    TrackingDesign,
    design_range_problems,
    nested_designs,
    range_suspects,
    standard_designs,
)
from nestedctl.discrete import discrete_pair
from nestedctl.errors import ConfigError, DesignError
from nestedctl.fields import DISTRIBUTION_TYPES, LogNormal, Normal, Uniform, count_text, name_problem, show
from nestedctl.files import read_text
from nestedctl.friction import MODELS, FrictionBase, FrictionModel, make_model
from nestedctl.friction import Table as FrictionTable
from nestedctl.references import Samples, signal_of
from nestedctl.rules import (
    MAX_STEPS_PER_RUN,
    MAX_TABLED_STEPS,
    NON_PERIODIC,
    hardware_errors,
    outside,
    resolved_tso,
    resolved_tsv,
    run_length,
    timing_errors,
    tso_error,
    tsv_error,
)
from nestedctl.schema import Spec
from nestedctl.sections import FRICTION_WHERE
from nestedctl.specfile import read_yaml
from nestedctl.tables import load_paper_table

__all__ = ["DESIGN_BLOCK", "ENGINE_RATE", "KINDS", "RIG_PREFIXES", "RUN_STEP_BUDGET", "SETUP_PER_RUN",
           "VISCOUS_PARAMETER", "Experiment", "Point", "budget_errors", "build_runs", "design_point", "duration_text",
           "hardware", "iter_runs", "load_spec", "parse_spec", "read_files", "reference_span", "resolve",
           "series_errors"]

#: Kind of each sweepable scalar, for the check of drawn values: "pos" (> 0), "ratio" (0 < x < 1).
KINDS: dict[str, str] = {
    "plant.alpha": "pos", "plant.beta": "pos", "model.alpha": "pos", "model.beta": "pos",
    "design.ts": "pos", "design.tsv": "pos", "design.tsv_ratio": "ratio", "design.tso": "pos",
    "design.tso_ratio": "ratio", "reference.amplitude": "pos", "simulation.step": "pos",
    "simulation.duration": "pos", "controller.sample_period": "pos", "actuator.u_max": "pos",
    "actuator.dac_resolution": "pos", "actuator.lag": "pos",
    "sensors.position_resolution": "pos", "sensors.velocity_filter": "pos",
    "sensors.position_noise": "nonneg", "sensors.velocity_noise": "nonneg", "plant.belt.f_res": "pos",
    "plant.belt.zeta": "nonneg", "plant.belt.mass_ratio": "pos", "plant.belt.friction_split": "unit",
}
#: Total work a spec may ask for without ``--force``: runs x steps ("run-steps"). At the engine's
#: measured rate (:data:`ENGINE_RATE`, the Monte Carlo benchmark of benchmarks/README.md, 2 cores) this is
#: about half an hour.
RUN_STEP_BUDGET = 2e10
#: Engine throughput used for time estimates (run-steps per second).
ENGINE_RATE = 11e6
#: The set-up of one run beside its simulation, for time estimates and the budget (s): its design (in a
#: batch), its Run, its loop's matrices (simulate's staging) and its rows of the tables. Measured on
#: 16,000 Monte Carlo draws after the batching of issue 21 (each draw its own design, one system, one
#: frequency; wall time on the 2 cores where the engine runs near ENGINE_RATE, load about 3): building
#: 0.09 ms, staging 0.52 ms (runs of 200 steps: 0.52 ms a run beyond their integration), tabling
#: 0.03 ms. One-at-a-time designs cost 2.6-4.6 ms more. The budget counts SETUP_PER_RUN * ENGINE_RATE
#: run-steps a run.
SETUP_PER_RUN = 6e-4
#: Time series a command may hold in memory (bytes; 6 channels of 8 bytes per recorded sample).
MAX_SERIES_BYTES = 5e8
SERIES_BYTES_PER_SAMPLE = 6 * 8
#: The friction parameter that gives each model's viscous term (None: the model has none of its own), as
#: each model class says (its ``viscous_param``).
VISCOUS_PARAMETER: dict[str, str | None] = {name: cast("type[FrictionBase]", model).viscous_param
                                            for name, model in MODELS.items()}
_TIMES = ("design.ts", "design.tsv", "design.tsv_ratio", "design.tso", "design.tso_ratio")


@dataclass(frozen=True)
class Experiment:
    """A resolved spec: ``values`` maps each sweepable path to its value(s) (listed or drawn)."""

    name: str
    description: str
    path: Path | None
    values: dict[str, tuple[Any, ...]]
    friction_model: str
    poles: str
    freqs: tuple[float, ...]
    systems: tuple[str, ...]
    record_every: int
    out_dir: Path
    compare: str | None
    timeseries: bool
    raw: dict[str, Any] = field(repr=False)
    samples: int | None = None
    seed: int = 0
    random: tuple[str, ...] = ()
    executor: dict[str, Any] = field(default_factory=dict)
    noise_seed: int = 0
    on_unstable: str = "error"
    design_period: float | None = None  # a discrete design's sample period (design.domain: discrete)
    #: A non-periodic reference's (start, last corner) in s: its step, its move, a file's first and last samples.
    reference_span: tuple[float, float] = (0.0, 0.0)
    #: What F and P are computed from (outputs.score, nestedctl.catalog.SCORES).
    score: str = "exact"
    #: The largest |ours - table| per quantity or column (outputs.aims; nestedctl.catalog.AIM_KEYS).
    aims: dict[str, float] = field(default_factory=dict)

    @property
    def varied(self) -> list[str]:
        """Paths given as lists of more than one value, then the randomly drawn ones."""
        listed = [k for k, v in self.values.items() if len(v) > 1 and k not in self.random]
        return ["sample", *listed, *self.random] if self.samples else listed

    @property
    def controller_periods(self) -> tuple[float, ...]:
        """Every sample period (s) a controller of the spec runs at: ``controller.sample_period``'s values
        and a discrete design's period (none: the controller is continuous)."""
        periods = tuple(float(T) for T in self.values.get("controller.sample_period", ()) if T is not None)
        return periods + ((float(self.design_period),) if self.design_period is not None else ())

    @property
    def swept(self) -> list[str]:
        """The listed (not drawn) parameters that vary."""
        return [k for k in self.varied if k != "sample" and k not in self.random]

    def points(self) -> Iterator[dict[str, Any]]:
        """Every combination of the listed values, times each random sample (systems and frequencies excluded)."""
        keys = [k for k in self.values if k not in self.random]
        for combo in itertools.product(*(self.values[k] for k in keys)):
            point = dict(zip(keys, combo, strict=True))
            if not self.samples:
                yield point
                continue
            for i in range(self.samples):
                yield point | {k: self.values[k][i] for k in self.random} | {"sample": i}

    @property
    def n_points(self) -> int:
        listed = math.prod(len(v) for k, v in self.values.items() if k not in self.random)
        return listed * (self.samples or 1)

    @property
    def n_runs(self) -> int:
        return self.n_points * len(self.systems) * len(self.freqs)

    def sub_points(self, keys: tuple[str, ...]) -> Iterator[tuple[dict[str, Any], int]]:
        """The combinations of the values of ``keys`` only, each with the number of parameter points
        that share it: what a check that depends on those keys needs, without listing every point."""
        listed = [k for k in keys if k not in self.random]
        drawn = [k for k in keys if k in self.random]
        other = math.prod(len(v) for k, v in self.values.items() if k not in self.random and k not in keys)
        weight = other if drawn else other * (self.samples or 1)
        for combo in itertools.product(*(self.values[k] for k in listed)):
            base = dict(zip(listed, combo, strict=True))
            if not drawn:
                yield base, weight
                continue
            for i in range(self.samples or 0):
                yield base | {k: self.values[k][i] for k in drawn}, weight

    def step_points(self) -> Iterator[tuple[dict[str, Any], int]]:
        """The (step, duration, ts) combinations -- what a run's length depends on -- with their weights."""
        return self.sub_points(("simulation.step", "simulation.duration", "design.ts", "reference.window"))

    def run_steps(self, freqs: tuple[float, ...] | None = None, systems: tuple[str, ...] | None = None) -> float:
        """Total work: the sum over the runs of their steps ("run-steps"), optionally for a
        selection of the frequencies and systems."""
        freqs = self.freqs if freqs is None else freqs
        total = 0.0
        for point, weight in self.step_points():
            total += weight * sum(_run_length(point, f, self.reference_span[1])[1] for f in freqs)
        return total * len(self.systems if systems is None else systems)

    def estimate(self) -> str:
        """Runs, run-steps and the time they take at the engine's rate, in words."""
        work, setup = self.run_steps(), self.n_runs * SETUP_PER_RUN
        return (f"{count_text(self.n_runs)} run{'' if self.n_runs == 1 else 's'}, {count_text(work)} run-steps: about "
                f"{duration_text(work / ENGINE_RATE)} of simulation at {ENGINE_RATE / 1e6:g} M run-steps/s "
                f"(the budget without --force: {RUN_STEP_BUDGET:.0e} run-steps), and {duration_text(setup)} to set up "
                f"the runs ({SETUP_PER_RUN * 1e3:g} ms a run: designs, loops, tables): about "
                f"{duration_text(work / ENGINE_RATE + setup)} in all")

    def resolved(self) -> dict[str, Any]:
        """The spec with every default filled in (for manifests and ``validate``)."""
        def val(path: str) -> Any:
            if path in self.random:
                return {"random": True, **self.raw_at(path)}
            v = self.values[path]
            return list(v) if len(v) > 1 else v[0]

        fr = {"model": self.friction_model}
        fr.update({k.split(".")[-1]: val(k) for k in self.values if k.startswith("plant.friction.")})
        return {
            "name": self.name, "description": self.description,
            "plant": {"alpha": val("plant.alpha"), "beta": val("plant.beta"), "friction": fr,
                      **({"belt": {k.split(".")[-1]: val(k) for k in self.values if k.startswith("plant.belt.")}}
                         if "plant.belt.f_res" in self.values else {})},
            "model": {"alpha": val("model.alpha"), "beta": val("model.beta")},
            "design": {"ts": val("design.ts"), "tsv": val("design.tsv"), "tsv_ratio": val("design.tsv_ratio"),
                       "tso": val("design.tso"), "tso_ratio": val("design.tso_ratio"), "poles": self.poles,
                       **({"domain": "discrete", "sample_period": self.design_period}
                          if self.design_period is not None else {})},
            "reference": {"amplitude": val("reference.amplitude"), "freqs": list(self.freqs)},
            "systems": list(self.systems),
            "simulation": {"step": val("simulation.step"), "duration": val("simulation.duration"),
                           "record_every": self.record_every,
                           **({"on_unstable": self.on_unstable} if self.on_unstable != "error" else {})},
            **self._hardware_sections(val),
            "outputs": {"dir": str(self.out_dir), "compare": self.compare, "timeseries": self.timeseries,
                        **({"score": self.score} if self.score != "exact" else {}),
                        **({"aims": dict(self.aims)} if self.aims else {})},
            "samples": self.samples, "seed": self.seed, "executor": self.executor,
        }

    def _hardware_sections(self, val: Callable[[str], Any]) -> dict[str, Any]:
        """The rig's sections (controller, actuator, sensors, plant.belt), only where the spec gives any."""
        out: dict[str, Any] = {}
        for sec in ("controller", "actuator", "sensors"):
            keys = [k for k in self.values if k.startswith(f"{sec}.")]
            if sec in self.raw:
                out[sec] = {k.split(".", 1)[1]: val(k) for k in keys}
                if sec == "sensors":
                    out[sec]["noise_seed"] = self.noise_seed
        return out

    def raw_at(self, path: str) -> dict[str, Any]:
        """The spec's raw mapping at a dotted path (e.g. a parameter's distribution)."""
        node: Any = self.raw
        for part in path.split("."):
            node = node[part]
        return dict(node)


def _draw(path: str, dist: Uniform | Normal | LogNormal, samples: int, seed: int) -> tuple[float, ...]:
    """``samples`` draws of ``dist``; the stream depends on (seed, path) only."""
    rng = np.random.default_rng([seed, zlib.crc32(path.encode())])
    if isinstance(dist, Uniform):
        x = rng.uniform(dist.low, dist.high, samples)
    elif isinstance(dist, Normal):
        x = rng.normal(dist.mean, dist.std, samples)
    else:
        x = dist.median * np.exp(rng.normal(0.0, dist.sigma, samples))
    return tuple(float(v) for v in x)


def _check_drawn(path: str, dist: Uniform | Normal | LogNormal, drawn: tuple[float, ...]) -> list[str]:
    kind = KINDS.get(path)
    if kind is None:
        return []
    bad = np.nonzero(outside(np.asarray(drawn), kind))[0]
    if not bad.size:
        return []
    i = int(bad[0])
    allowed = {"pos": "> 0", "nonneg": ">= 0", "unit": "between 0 and 1"}.get(kind, "between 0 and 1")
    return [f"{path}: the {dist.distribution} distribution drew {drawn[i]:.4g} (sample {i}), but it must be "
            f"{allowed}; choose a narrower (or lognormal) distribution"]


def duration_text(seconds: float) -> str:
    """A wall-time estimate in words: 0.02 s, 40 s, 12 min, 3.1 h, 9 days, 2e+290 years."""
    if seconds < 100:
        return f"{seconds:.2g} s" if seconds < 10 else f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 172800:
        return f"{seconds / 3600:.1f} h"
    if seconds < 3.2e7 * 3:
        return f"{seconds / 86400:.0f} days"
    return f"{seconds / 3.156e7:.2g} years"


def load_spec(path: str | Path, overrides: dict[str, Any] | None = None, force: bool = False) -> Experiment:
    """Read and validate a YAML spec file; raise :class:`ConfigError` listing every problem.

    ``force`` lifts the work budget (:data:`RUN_STEP_BUDGET`), not the other limits.
    """
    p = Path(path)
    return parse_spec(read_yaml(p), name=p.stem, base=p.parent, path=p, overrides=overrides, force=force)


def _apply_overrides(data: dict[str, Any], overrides: dict[str, Any] | None) -> dict[str, Any]:
    data = dict(data)
    for key, value in (overrides or {}).items():  # dotted-path overrides, e.g. from the CLI
        sec, _, leaf = key.partition(".")
        if leaf:
            section = data.get(sec) or {}
            if isinstance(section, dict):
                data[sec] = {**section, leaf: value}
        else:
            data[sec] = value
    return data


def parse_spec(data: dict[str, Any] | Spec, name: str = "experiment", base: Path | None = None,
               path: Path | None = None, overrides: dict[str, Any] | None = None, force: bool = False) -> Experiment:
    """Validate a spec (a mapping or a :class:`Spec`) and resolve it; :class:`ConfigError` lists every problem.

    The size of the spec (runs) is counted from the list lengths and ``samples`` before any
    value is drawn or checked; ``force`` lifts the work budget :data:`RUN_STEP_BUDGET` only.
    """
    if isinstance(data, Spec):
        if base is None and data.source is not None:  # read the files it names from its own folder
            base = data.source.parent
        doc = data if not overrides else Spec.validate_document(
            _apply_overrides(data.model_dump(exclude_unset=True), overrides))
        raw = doc.model_dump(exclude_unset=True)
    else:
        raw = _apply_overrides(data, overrides)
        doc = Spec.validate_document(raw)
    return resolve(doc, raw, name, path, force, base)


def resolve(doc: Spec, raw: dict[str, Any], name: str = "experiment", path: Path | None = None,
            force: bool = False, base: Path | None = None) -> Experiment:
    """Lists and draws of a validated document, checked point by point where draws are involved.

    The files the document names are read first (:func:`read_files`, relative to ``base``). Each
    check looks at the combinations of the values it depends on, not at every point.
    """
    table = read_files(doc, base)
    if doc.name is None:  # the spec file's stem names the study: it must be a folder name too
        problem = name_problem(name)
        if problem:
            raise ConfigError(f"name: {problem} (the spec file's name)")
    samples = doc.samples if doc.drawn() else None
    values, random, errors = _values(doc, raw, samples, table)
    if errors:
        raise ConfigError(errors)
    exp = Experiment(doc.name or name, doc.description, path, values, doc.plant.friction.kind if doc.plant.friction
                     else "viscous", doc.design.poles,
                     tuple(doc.reference.freqs) if doc.reference.signal == "sine" else (NON_PERIODIC,),
                     tuple(doc.systems), doc.simulation.record_every,
                     Path(doc.outputs.dir), doc.outputs.compare, doc.outputs.timeseries, raw, samples, doc.seed,
                     tuple(random), doc.executor.model_dump(exclude_none=True) if doc.executor else {},
                     doc.sensors.noise_seed, doc.simulation.on_unstable,
                     doc.design.sample_period if doc.design.domain == "discrete" else None,
                     reference_span(doc, base if base is not None else path.parent if path is not None else None),
                     doc.outputs.score, dict(doc.outputs.aims or {}))
    errors = _point_checks(exp, force)
    if errors:
        raise ConfigError(errors)
    return exp


def _point_checks(exp: Experiment, force: bool) -> list[str]:
    """The checks of a resolved spec, each only when those before it found nothing (but the first two)."""
    errors = [*_alpha_checks(exp), *_design_checks(exp)]
    if not errors:
        errors.extend(_length_checks(exp))
    if not errors:
        errors.extend(_reference_checks(exp))
    if not errors and not force:
        errors.extend(budget_errors(exp))
    if not errors and exp.random:
        errors.extend(_cross_checks(exp))
    return errors


#: A friction table's points (v, F).
Points = tuple[tuple[float, ...], tuple[float, ...]]


def _values(doc: Spec, raw: dict[str, Any], samples: int | None, table: Points | None
            ) -> tuple[dict[str, tuple[Any, ...]], list[str], list[str]]:
    """(values, the drawn paths, problems of the draws): each sweepable path's listed or drawn values,
    the friction parameters in the order the spec gives them (labels and tables follow it)."""
    errors: list[str] = []
    values: dict[str, tuple[Any, ...]] = {}
    random: list[str] = []
    for key, v in doc.sweepables().items():
        if isinstance(v, DISTRIBUTION_TYPES):
            assert samples is not None
            values[key] = _draw(key, v, samples, doc.seed)
            errors.extend(_check_drawn(key, v, values[key]))
            random.append(key)
        else:
            values[key] = tuple(v) if isinstance(v, list) else (v,)
    fr = doc.plant.friction
    if fr is None:
        return values, random, errors
    plain = {k: getattr(fr, k) for k in ("v", "F", "sign") if k in fr.model_fields_set}
    if table is not None:  # read from the table's file (nestedctl.spec.read_files)
        plain["v"], plain["F"] = table
    if "sign" in plain:
        sign = plain["sign"]
        values["plant.friction.sign"] = tuple(sign) if isinstance(sign, list) else (sign,)
    if fr.kind == "table":
        values["plant.friction.v"] = (tuple(plain.get("v") or ()),)
        values["plant.friction.F"] = (tuple(plain.get("F") or ()),)
    given = [k for k in (raw.get("plant") or {}).get("friction") or {} if f"plant.friction.{k}" in values]
    fkeys = [k for k in values if k.startswith("plant.friction.")]
    rest = {k: values.pop(k) for k in fkeys}
    for k in given:
        values[f"plant.friction.{k}"] = rest.pop(f"plant.friction.{k}")
    values.update(rest)
    return values, random, errors


# ----------------------------------------------------------------------------- the files a spec names

def _beside(file: str, base: Path | None) -> Path:
    """A file a spec names: a relative path is read from ``base`` (the spec's folder)."""
    path = Path(file)
    return base / path if not path.is_absolute() and base is not None else path


def _friction_table(file: str, base: Path | None) -> Points:
    """The points (v, F) of a friction table's ``file``, checked as inline points are (nestedctl.sections)."""
    path = _beside(file, base)
    read_text(path, f"{FRICTION_WHERE}.file: {str(path)!r}")  # a regular UTF-8 file of at most 10 MB
    pts, forces = FrictionTable.read_csv(path, FRICTION_WHERE)
    bad = [f"{FRICTION_WHERE}.{key}: must be a list of finite numbers" for key, vals in (("v", pts), ("F", forces))
           if not all(math.isfinite(x) for x in vals)]
    if bad:
        raise ConfigError(bad)
    make_model("table", {"v": pts, "F": forces}, FRICTION_WHERE)
    return pts, forces


def read_files(doc: Spec, base: Path | None) -> Points | None:
    """Read and check the files a validated spec names, in the spec's order: a friction table's ``file``
    (its points are returned), a trajectory ``file`` and a ``compare`` table; :class:`ConfigError` with
    every problem. A relative path is read from ``base``."""
    errors: list[str] = []

    def attempt(read: Callable[[], Any]) -> Any:
        try:
            return read()
        except ConfigError as exc:
            errors.extend(e for e in exc.errors if e not in errors)
            return None

    file, ref, compare = getattr(doc.plant.friction, "file", None), doc.reference, doc.outputs.compare
    table = None if file is None else attempt(lambda: _friction_table(file, base))
    if ref.signal == "file" and ref.file is not None:
        trajectory = ref.file
        attempt(lambda: Samples.from_csv(_beside(trajectory, base)))
    if compare is not None and compare not in PAPER_TABLES:
        attempt(lambda: load_paper_table(compare, base))
    if errors:
        raise ConfigError(errors)
    return table


def _resolved_times(point: dict[str, Any]) -> tuple[float, float, float]:
    ts = float(point["design.ts"])
    tsv = resolved_tsv(ts, point["design.tsv"], point["design.tsv_ratio"])
    return ts, float(tsv), float(resolved_tso(tsv, point["design.tso"], point["design.tso_ratio"]))


def _cross_checks(spec: Experiment) -> list[str]:
    """The cross-field rules at every combination of the values they depend on (needed where values are drawn)."""
    errors: list[str] = []
    for point, _ in spec.sub_points((*_TIMES, "simulation.step", "simulation.duration")):
        ts, tsv, _ = _resolved_times(point)
        found = [tsv_error(ts, point["design.tsv"], point["design.tsv_ratio"]), tso_error(tsv, point["design.tso"]),
                 *timing_errors(ts, point["simulation.step"], point["simulation.duration"],
                                [f for f in spec.freqs if f != NON_PERIODIC])]
        for err in found:
            if err is not None and f"{err[0]}: {err[1]}" not in errors:
                errors.append(f"{err[0]}: {err[1]}")
    rig = tuple(k for k in ("controller.sample_period", "simulation.step", "plant.belt.f_res") if k in spec.values)
    if any(k in spec.random for k in rig):
        for point, _ in spec.sub_points(rig):
            f_res = point.get("plant.belt.f_res")
            for line in hardware_errors([point.get("controller.sample_period")], [point["simulation.step"]],
                                        [] if f_res is None else [f_res]):
                if line not in errors:
                    errors.append(line)
    return errors


def _alpha_checks(spec: Experiment) -> list[str]:
    """``plant.alpha`` is the viscous coefficient only of friction models that take none of their own
    (and the default of ``model.alpha``); varying it under a model with its own viscous term would
    change nothing in the plant, so that is refused, naming the parameter to vary."""
    if "plant.alpha" not in spec.varied:
        return []
    model = spec.friction_model
    own = VISCOUS_PARAMETER.get(model)
    hint = " (model.alpha varies the design model)"
    if own is None:
        return [f"plant.alpha: varied, but the friction table gives the whole curve F(v), so plant.alpha does "
                f"not change the plant; vary the table{hint}"]
    key = f"plant.friction.{own}"
    vals = spec.values.get(key)
    if model in ("stribeck", "coulomb-viscous") and vals is None:
        vals = (MODELS[model].sigma,)  # type: ignore[attr-defined]  # the model's default, 1.31
    if not vals or all(v is None for v in vals):
        return []
    shown = f"{vals[0]:g}" if len(vals) == 1 and isinstance(vals[0], float) else "its own value"
    return [f"plant.alpha: varied, but under friction model {model!r} the plant's viscous term is {key} "
            f"({shown}), so plant.alpha does not change the plant; vary {key} instead, or set it to null "
            f"to take plant.alpha{hint}"]




def _run_length(point: dict[str, Any], freq: float, end: float = 0.0) -> tuple[float, float]:
    """(duration s, steps) of one run of a parameter point (:func:`nestedctl.rules.run_length`)."""
    return run_length(point["simulation.step"], point["simulation.duration"], point["design.ts"], freq, end,
                      point.get("reference.window"))


def reference_span(spec: Spec, base: Path | None) -> tuple[float, float]:
    """(start, last corner) of a validated spec's non-periodic reference (s): a step's time, a move's start
    and end, a trajectory file's first and last samples (the file read again); (0, 0) for a sine."""
    ref = spec.reference
    if ref.signal == "sine":
        return 0.0, 0.0
    values = {f"reference.{k}": getattr(ref, k) for k in ("signal", "start", "distance", "speed", "acceleration",
                                                           "file")}
    signal = signal_of(values | {"reference.amplitude": 1.0}, None, base)
    corners = getattr(signal, "breakpoints", ())
    return float(signal.start), float(np.max(corners)) if len(corners) else float(signal.start)


def _first(spec: Experiment, key: str) -> Any:
    return spec.values[key][0] if key in spec.values else None


def _too_long(spec: Experiment, point: dict[str, Any], f: float, dur: float, n: float, cap: float,
              tail: str) -> str:
    """The key that makes the longest run too long (``n`` steps of ``dur`` s, beyond ``cap``), in a message."""
    step, ts = point["simulation.step"], point["design.ts"]
    start, end = spec.reference_span
    signal = _first(spec, "reference.signal")
    how = f"so a run lasts {dur:.3g} s, {n:.3g} steps of {step:g} s, {tail}"
    if dur <= cap * DEFAULT_STEP:  # an ordinary length: the step is too small
        return f"simulation.step: {step:g} s makes a run of {dur:g} s take {n:.3g} steps, {tail}"
    if point["simulation.duration"] is not None:
        return f"simulation.duration: a run of {dur:g} s at step {step:g} s takes {n:.3g} steps, {tail}"
    if f == NON_PERIODIC and end > SETTLE_FACTOR * ts:
        if signal == "file":
            return f"reference.file: {_first(spec, 'reference.file')!r} ends at t = {end:.3g} s, {how}"
        if signal == "trapezoid" and end - start > start:
            d, a = abs(_first(spec, "reference.distance")), _first(spec, "reference.acceleration")
            v = _first(spec, "reference.speed")
            key, value = ("reference.speed", f"{v:g} m/s") if v < math.sqrt(d * a) else \
                ("reference.acceleration", f"{a:g} m/s^2")
            return f"{key}: {value} makes the move last {end - start:.3g} s, {how}"
        return f"reference.start: the {signal} starts at {start:g} s, {how}"
    if f == NON_PERIODIC:
        return (f"design.ts: {ts:g} s makes a run last {dur:.3g} s ({SETTLE_FACTOR:g} Ts after the reference's "
                f"last change), {n:.3g} steps of {step:g} s, {tail}")
    if 2.0 / f > max(MIN_DURATION, SETTLE_FACTOR * ts):
        return (f"reference.freqs: {f:g} Hz makes a run last {dur:.3g} s (the settling time plus two "
                f"periods), {n:.3g} steps of {step:g} s, {tail}")
    return (f"design.ts: {ts:g} s makes a run last {dur:.3g} s ({SETTLE_FACTOR:g} Ts plus two "
            f"periods), {n:.3g} steps of {step:g} s, {tail}")


def _length_checks(spec: Experiment) -> list[str]:
    """No run may take more than :data:`MAX_STEPS_PER_RUN` steps (a tabulated reference's: :data:`MAX_TABLED_STEPS`),
    counting a non-periodic reference's own length; ``record_every`` must fit in a run."""
    errors: list[str] = []
    longest: tuple[float, dict[str, Any], float, float] | None = None
    shortest = math.inf
    for point, _ in spec.step_points():
        for f in spec.freqs:
            dur, n = _run_length(point, f, spec.reference_span[1])
            if longest is None or n > longest[0]:
                longest = (n, point, f, dur)
            shortest = min(shortest, n)
    assert longest is not None
    n, point, f, dur = longest
    tabled = f == NON_PERIODIC or spec.design_period is not None
    if not n <= MAX_STEPS_PER_RUN:
        errors.append(_too_long(spec, point, f, dur, n, MAX_STEPS_PER_RUN,
                                f"more than the {MAX_STEPS_PER_RUN:.0e} steps one run may take"))
    elif tabled and n > MAX_TABLED_STEPS:
        what = "a discrete design's" if f != NON_PERIODIC else f"a {_first(spec, 'reference.signal')}"
        errors.append(_too_long(spec, point, f, dur, n, MAX_TABLED_STEPS,
                                f"more than the {MAX_TABLED_STEPS:.0e} steps a run with {what} reference may take "
                                "(its r and yr are tabulated at every step, in memory)"))
    elif spec.record_every > shortest:
        errors.append(f"simulation.record_every: {show(spec.record_every)} is more than the "
                      f"{count_text(shortest)} steps of the shortest run, so the series would hold only "
                      "its first sample")
    return errors




def _reference_checks(spec: Experiment) -> list[str]:
    """A non-periodic reference whose window would hold nothing: it starts at or after the end of the run, or
    ``reference.window`` reaches beyond the run or ends before the reference starts (F and P would be empty)."""
    if spec.freqs != (NON_PERIODIC,):
        return []
    errors: list[str] = []
    signal = _first(spec, "reference.signal")
    start = spec.reference_span[0]
    for point, _ in spec.step_points():
        full = dict(point, **{"reference.window": None})
        dur = _run_length(full, NON_PERIODIC, spec.reference_span[1])[0]
        given = "simulation.duration" if point["simulation.duration"] is not None else "its default length"
        window = point["reference.window"]
        if window is not None and window[1] > dur * (1 + 1e-9) + 1e-12:
            line = (f"reference.window: {window[0]:g}..{window[1]:g} s is not inside the run (0..{dur:g} s, {given}); "
                    "give a window inside it or a longer simulation.duration")
        elif window is not None and window[1] <= start:
            line = (f"reference.window: {window[0]:g}..{window[1]:g} s ends before the {signal} starts ({start:g} s), "
                    "so F would be undefined; give a window after it")
        elif window is None and start >= dur * (1 - 1e-12):
            key, what = ("reference.file", f"{_first(spec, 'reference.file')!r} starts at t = {start:g} s") \
                if signal == "file" else ("reference.start", f"the {signal} starts at {start:g} s")
            line = (f"{key}: {what}, at or after the end of the run ({dur:g} s, {given}), so F and P would have no "
                    "window; start it earlier or give a longer simulation.duration")
        else:
            continue
        if line not in errors:
            errors.append(line)
    return errors


def series_errors(spec: Experiment, freqs: tuple[float, ...] | None = None,
                  systems: tuple[str, ...] | None = None) -> list[str]:
    """Refuse time series beyond :data:`MAX_SERIES_BYTES` in memory (``simulate``, ``--timeseries``)."""
    samples = spec.run_steps(freqs, systems) / spec.record_every
    size = samples * SERIES_BYTES_PER_SAMPLE
    if size <= MAX_SERIES_BYTES:
        return []
    return [f"simulation.record_every: {spec.record_every} records {count_text(samples)} samples in all, about "
            f"{size / 1e9:.3g} GB of time series (at most {MAX_SERIES_BYTES / 1e9:g} GB); record less often "
            "(a larger simulation.record_every) or select fewer runs"]




def budget_errors(spec: Experiment, freqs: tuple[float, ...] | None = None,
                  systems: tuple[str, ...] | None = None) -> list[str]:
    """The work budget: refuse (unless ``--force``) a spec of more than :data:`RUN_STEP_BUDGET`
    run-steps, with the estimate. ``freqs`` / ``systems`` restrict it to a selection of the runs."""
    work = spec.run_steps(freqs, systems)
    setup = spec.n_runs * SETUP_PER_RUN * ENGINE_RATE  # every run of the spec is built, a selection or not
    if work + setup <= RUN_STEP_BUDGET:
        return []
    n = spec.n_points * len(spec.systems if systems is None else systems) * len(spec.freqs if freqs is None
                                                                                  else freqs)
    named = (f" and the set-up of {count_text(spec.n_runs)} runs ({SETUP_PER_RUN * 1e3:g} ms each, as much as "
             f"{count_text(setup)} run-steps)" if setup >= 0.01 * work else "")  # named where it shows
    return [f"the spec asks for {count_text(work)} run-steps ({count_text(n)} run{'' if n == 1 else 's'}){named}, "
            f"about {duration_text((work + setup) / ENGINE_RATE)} at the engine's {ENGINE_RATE / 1e6:g} M run-steps/s: "
            f"beyond the budget of {RUN_STEP_BUDGET:.0e} run-steps (about "
            f"{duration_text(RUN_STEP_BUDGET / ENGINE_RATE)}); use fewer runs or a larger simulation.step, or pass "
            "--force to run it anyway"]




def _design_checks(spec: Experiment) -> list[str]:
    """Each point's design within the range pole placement handles (the first problem of each)."""
    errors: list[str] = []
    seen: set[tuple[Any, ...]] = set()
    # the design depends on the plant's alpha and beta only where the model does not give its own
    keys = [k for k in ("model.alpha", "model.beta") if spec.values[k] != (None,)]
    keys += [f"plant.{k[6:]}" for k in ("model.alpha", "model.beta") if spec.values[k] == (None,)]
    fixed = {k: None for k in ("model.alpha", "model.beta") if k not in keys}
    rows: list[tuple[dict[str, Any], tuple[Any, ...]]] = []
    for sub, _ in spec.sub_points((*keys, *_TIMES)):
        point = fixed | sub
        key = _design_key(point)
        ts, tsv, tso = key[2:]
        if not tso < tsv < ts or key in seen:
            continue  # the order of the settling times is checked in _cross_checks
        seen.add(key)
        rows.append((point, key))
    cols = [[key[i] for _, key in rows] for i in range(5)]  # alpha, beta, ts, tsv, tso
    suspects = range_suspects(cols[0], cols[1], cols[2], cols[3], cols[4], spec.poles).tolist()  # type: ignore[arg-type]
    for (point, key), suspect in zip(rows, suspects, strict=True):
        if not suspect:  # only the designs that the vectorized test suspects need the messages
            continue
        alpha, beta, ts, tsv, tso = key
        names = {"ts": "design.ts", "tsv": "design.tsv", "tso": "design.tso",
                 "alpha": "model.alpha" if point["model.alpha"] is not None else "plant.alpha",
                 "beta": "model.beta" if point["model.beta"] is not None else "plant.beta"}
        for t in ("tsv", "tso"):  # name the ratio the user gave
            if point[f"design.{t}"] is None and point[f"design.{t}_ratio"] is not None:
                names[t] = f"design.{t}_ratio"
        problems = design_range_problems(alpha, ts, tsv, tso, spec.poles, beta)  # type: ignore[arg-type]
        for quantity, what in problems[:1]:
            if names[quantity].endswith("_ratio"):  # "0.001 makes tsv 0.00025 s, too short: ..."
                head, _, reason = what.partition(": ")
                what = f"{point[names[quantity]]:g} makes {quantity} {head.replace(' is ', ', ', 1)}: {reason}"
            msg = f"{names[quantity]}: {what}"
            if msg not in errors:
                errors.append(msg)
    return errors




@dataclass(frozen=True)
class Point:
    """One combination of the swept values, resolved to designs and a friction model."""

    values: dict[str, Any]
    label: tuple[tuple[str, Any], ...]
    standard: TrackingDesign
    nested: NestedDesign
    friction: FrictionModel


def build_runs(spec: Experiment) -> list[Run]:
    """Every run of the spec: points x systems x frequencies (in that nesting order)."""
    return list(iter_runs(spec))


def iter_runs(spec: Experiment) -> Iterator[Run]:
    """The runs of :func:`build_runs`, one at a time (a sweep can simulate them block by block).

    The points are taken :data:`DESIGN_BLOCK` at a time and the designs of a block made in one batch
    (:func:`_designs`); consecutive points with the same friction parameters share their model."""
    designs: dict[tuple[Any, ...], Any] = {}
    varied = spec.varied
    fkeys: list[tuple[str, str]] | None = None  # (path, name) of the friction parameters: the same at every point
    hardwares: dict[tuple[Any, ...], Hardware] = {}
    hkeys: list[str] | None = None  # the rig's keys: the same at every point
    friction: FrictionModel | None = None
    fparams: dict[str, Any] | None = None
    points = spec.points()
    while block := list(itertools.islice(points, DESIGN_BLOCK)):
        keys = [_design_key(point) for point in block]
        designs = _designs(spec, keys, designs)
        for point, key in zip(block, keys, strict=True):
            ts = key[2]
            got = designs[key]
            if isinstance(got, DesignError):
                raise ConfigError(f"design ({_label_text(point, varied)}): {got}")
            std, nested = got
            if fkeys is None:
                fkeys = [(k, k.split(".")[-1]) for k in point if k.startswith("plant.friction.")]
            params = {name: point[k] for k, name in fkeys}
            if friction is None or params != fparams:
                try:
                    friction = make_model(spec.friction_model, params, "plant.friction")
                except ConfigError as exc:
                    raise ConfigError([f"{e} ({_label_text(point, varied)})" for e in exc.errors]) from None
                fparams = params
            label = tuple((k, point[k]) for k in varied)
            if spec.design_period is not None:
                point = point | {"controller.sample_period": spec.design_period}
            if hkeys is None:
                hkeys = [k for k in point if k.startswith(RIG_PREFIXES)]
            hw = hardware(point, spec.noise_seed, hardwares, hkeys)
            step, duration = point["simulation.step"], point["simulation.duration"]
            p_alpha, p_beta, amp = point["plant.alpha"], point["plant.beta"], point["reference.amplitude"]
            settling = SETTLE_FACTOR * ts
            for system in spec.systems:
                design = std if system == "standard" else nested
                for f in spec.freqs:
                    signal, window = None, None
                    if f == NON_PERIODIC:
                        signal = signal_of(point, None, spec.path.parent if spec.path else None)
                        window = point.get("reference.window")
                    dur = duration or (default_duration(f, ts, step) if signal is None else
                                       signal_duration(signal, ts, step))
                    yield Run(system, design, p_alpha, p_beta, friction, f, amp, step, dur, settling, label, hw,
                              spec.on_unstable, signal, None if window is None else tuple(window), spec.score)


#: Parameter points designed in one batch by :func:`iter_runs` (the designs of a block are dropped with it).
DESIGN_BLOCK = 4096


def _design_key(point: dict[str, Any]) -> tuple[float, float, float, float, float]:
    """What a point's design depends on: the model's (alpha, beta) and the settling times (ts, tsv, tso)."""
    alpha = point["model.alpha"] if point["model.alpha"] is not None else point["plant.alpha"]
    beta = point["model.beta"] if point["model.beta"] is not None else point["plant.beta"]
    return (alpha, beta, *_resolved_times(point))


def _designs(spec: Experiment, block: list[tuple[Any, ...]], known: dict[tuple[Any, ...], Any]
             ) -> dict[tuple[Any, ...], Any]:
    """The (standard, nested) designs of a block of :func:`_design_key` keys (a DesignError for a
    point that cannot be designed; None for a design that no system of the spec runs): those of
    ``known`` kept, the others made in one batch for each set of settling times
    (nestedctl.design.standard_designs, nested_designs), the same as one at a time."""
    out: dict[tuple[Any, ...], Any] = {}
    todo: dict[tuple[float, float, float], list[tuple[Any, ...]]] = {}
    for key in block:
        if key not in out:
            out[key] = known.get(key)
            if out[key] is None:
                todo.setdefault(key[2:], []).append(key)
    for (ts, tsv, tso), keys in todo.items():
        alphas, betas = [k[0] for k in keys], [k[1] for k in keys]
        none: list[Any] = [None] * len(keys)  # a design no system of the spec runs is not made
        poles: Any = spec.poles
        std = standard_designs(alphas, betas, ts, poles) if "standard" in spec.systems else none
        nested = nested_designs(alphas, betas, ts, tsv, tso, poles) if set(spec.systems) - {"standard"} else none
        for key, s, n in zip(keys, std, nested, strict=True):
            if spec.design_period is None:
                out[key] = s if isinstance(s, DesignError) else n if isinstance(n, DesignError) else (s, n)
                continue
            try:  # designed in discrete time (nestedctl.discrete)
                out[key] = discrete_pair(s, n, key[0], key[1], spec.design_period, poles)
            except DesignError as exc:
                out[key] = exc
    return out


RIG_PREFIXES = ("plant.belt.", "controller.", "actuator.", "sensors.")


def hardware(point: dict[str, Any], noise_seed: int = 0,
             cache: dict[tuple[Any, ...], Hardware] | None = None, keys: list[str] | None = None) -> Hardware:
    """The rig of a parameter point (:class:`nestedctl.blocks.Hardware`); the ideal loop when nothing is given.

    ``keys``: the point's rig keys (those starting with :data:`RIG_PREFIXES`), when the caller knows them
    (every point of a spec has the same keys)."""
    if keys is None:
        keys = [k for k in point if k.startswith(RIG_PREFIXES)]
    sig = (*(point[k] for k in keys), noise_seed)
    if cache is not None and sig in cache:
        return cache[sig]
    get = point.get
    belt = None
    if get("plant.belt.f_res") is not None:
        belt = Belt(float(point["plant.belt.f_res"]), float(point["plant.belt.zeta"]),
                    float(point["plant.belt.mass_ratio"]), str(point["plant.belt.friction_on"]),
                    float(point["plant.belt.friction_split"]), str(point["plant.belt.measure"]))
    T = get("controller.sample_period")
    hw = Hardware(belt=belt, sample_period=None if T is None else float(T), method=str(get("controller.method", "zoh")),
                  delay=int(get("controller.delay", 0)), u_max=get("actuator.u_max"),
                  dac=get("actuator.dac_resolution"), lag=get("actuator.lag"),
                  position_resolution=get("sensors.position_resolution"),
                  velocity=str(get("sensors.velocity", "ideal")), velocity_tau=get("sensors.velocity_filter"),
                  noise_position=float(get("sensors.position_noise", 0.0)),
                  noise_velocity=float(get("sensors.velocity_noise", 0.0)), seed=noise_seed)
    if hw == IDEAL:
        hw = IDEAL
    if cache is not None:
        cache[sig] = hw
    return hw


def _label_text(point: dict[str, Any], varied: list[str]) -> str:
    return ", ".join(f"{k} = {point[k]}" for k in varied) or "the spec's values"


def design_point(spec: Experiment) -> dict[str, float]:
    """The single design of a spec (for ``nestedctl design --config``); refuse a swept design."""
    swept = [k for k in spec.varied if k.startswith(("design.", "model.", "plant.alpha", "plant.beta"))]
    if swept:
        raise ConfigError(f"{swept[0]}: the spec sweeps it; 'design' shows one design, give a single value")
    point = next(spec.points())
    ts, tsv, tso = _resolved_times(point)
    alpha = point["model.alpha"] if point["model.alpha"] is not None else point["plant.alpha"]
    beta = point["model.beta"] if point["model.beta"] is not None else point["plant.beta"]
    return {"alpha": alpha, "beta": beta, "ts": ts, "tsv": tsv, "tso": tso}
