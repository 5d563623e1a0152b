"""Experiment specs: YAML -> validated :class:`nestedctl.schema.Spec` -> :class:`Experiment` -> runs.

The document's schema is :mod:`nestedctl.schema` (one pydantic model per section; every key is
optional, the defaults are the paper's values; ``nestedctl schema`` prints its JSON Schema and
``nestedctl schema --markdown`` the table of keys). This module resolves a validated document:
lists sweep (the runs are the product of all lists, the systems and the frequencies, each
labelled by the values that vary), distributions are drawn ``samples`` times (the stream of
each parameter depends on the seed and its path only), designs are computed once per point.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import stat
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nestedctl.design import (
    NestedDesign,
    TrackingDesign,
    nested_design,
    standard_design,
)
from nestedctl.errors import ConfigError, DesignError
from nestedctl.friction import FrictionModel, make_model
from nestedctl.schema import (
    BYTES_PER_RUN,
    MAX_RUNS,
    PAPER_AMPLITUDE,
    PAPER_FREQS,
    POLE_SOURCES,
    LogNormal,
    Normal,
    Spec,
    Uniform,
    resolved_tso,
    resolved_tsv,
    timing_errors,
    tso_error,
    tsv_error,
)
from nestedctl.simulate import SETTLE_FACTOR, Run, default_duration

__all__ = ["BYTES_PER_RUN", "MAX_RUNS", "PAPER_AMPLITUDE", "PAPER_FREQS", "POLE_SOURCES", "Experiment", "Spec",
           "build_runs", "design_point", "load_spec", "parse_spec", "read_yaml"]

#: Kind of each sweepable scalar, for the check of drawn values: "pos" (> 0), "ratio" (0 < x < 1).
KINDS: dict[str, str] = {
    "plant.alpha": "pos", "plant.beta": "pos", "model.alpha": "pos", "model.beta": "pos",
    "design.ts": "pos", "design.tsv": "pos", "design.tsv_ratio": "ratio", "design.tso": "pos",
    "design.tso_ratio": "ratio", "reference.amplitude": "pos", "simulation.step": "pos",
    "simulation.duration": "pos",
}
#: A spec file larger than this is not a spec.
MAX_FILE_BYTES = 10_000_000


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

    @property
    def varied(self) -> list[str]:
        """Paths given as lists of more than one value, then the randomly drawn ones."""
        listed = [k for k, v in self.values.items() if len(v) > 1 and k not in self.random]
        return ["sample", *listed, *self.random] if self.samples else listed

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
            "plant": {"alpha": val("plant.alpha"), "beta": val("plant.beta"), "friction": fr},
            "model": {"alpha": val("model.alpha"), "beta": val("model.beta")},
            "design": {"ts": val("design.ts"), "tsv": val("design.tsv"), "tsv_ratio": val("design.tsv_ratio"),
                       "tso": val("design.tso"), "tso_ratio": val("design.tso_ratio"), "poles": self.poles},
            "reference": {"amplitude": val("reference.amplitude"), "freqs": list(self.freqs)},
            "systems": list(self.systems),
            "simulation": {"step": val("simulation.step"), "duration": val("simulation.duration"),
                           "record_every": self.record_every},
            "outputs": {"dir": str(self.out_dir), "compare": self.compare, "timeseries": self.timeseries},
            "samples": self.samples, "seed": self.seed, "executor": self.executor,
        }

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
    arr = np.asarray(drawn)
    bad = np.nonzero(arr <= 0 if kind == "pos" else (arr <= 0) | (arr >= 1))[0]
    if not bad.size:
        return []
    i = int(bad[0])
    allowed = "> 0" if kind == "pos" else "between 0 and 1"
    return [f"{path}: the {dist.distribution} distribution drew {drawn[i]:.4g} (sample {i}), but it must be "
            f"{allowed}; choose a narrower (or lognormal) distribution"]


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, also reading ``1e-3`` and ``1.0e4`` as numbers (YAML 1.2 does; 1.1 reads
    them as strings, a classic trap for step sizes and stiffnesses)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """A spec file's mapping; :class:`ConfigError` for a missing, unreadable or malformed file."""
    p = Path(path)
    where = str(p)
    try:
        info = os.stat(p)
    except FileNotFoundError:
        raise ConfigError(f"{where}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror}") from None
    if stat.S_ISDIR(info.st_mode):
        raise ConfigError(f"{where}: is a folder, not a spec file")
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(f"{where}: is not a regular file (a spec is a YAML file)")
    if info.st_size > MAX_FILE_BYTES:
        raise ConfigError(f"{where}: {info.st_size:,} bytes is too large for a spec (at most {MAX_FILE_BYTES:,})")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{where}: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read: {exc.strerror}") from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{where}: not valid YAML{at}: {problem}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: the top level must be a mapping of sections, got {type(data).__name__}")
    return data


def load_spec(path: str | Path, overrides: dict[str, Any] | None = None) -> Experiment:
    """Read and validate a YAML spec file; raise :class:`ConfigError` listing every problem."""
    p = Path(path)
    return parse_spec(read_yaml(p), name=p.stem, base=p.parent, path=p, overrides=overrides)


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
               path: Path | None = None, overrides: dict[str, Any] | None = None) -> Experiment:
    """Validate a spec (a mapping or a :class:`Spec`) and resolve it; :class:`ConfigError` lists every problem."""
    if isinstance(data, Spec):
        doc = data if not overrides else Spec.validate_document(
            _apply_overrides(data.model_dump(exclude_unset=True), overrides), base)
        raw = doc.model_dump(exclude_unset=True)
    else:
        raw = _apply_overrides(data, overrides)
        doc = Spec.validate_document(raw, base)
    return resolve(doc, raw, name, path)


def resolve(doc: Spec, raw: dict[str, Any], name: str = "experiment", path: Path | None = None) -> Experiment:
    """Lists and draws of a validated document, checked point by point where draws are involved."""
    errors: list[str] = []
    samples = doc.samples if doc.drawn() else None
    values: dict[str, tuple[Any, ...]] = {}
    random: list[str] = []
    for key, v in doc.sweepables().items():
        if isinstance(v, (Uniform, Normal, LogNormal)):
            assert samples is not None
            values[key] = _draw(key, v, samples, doc.seed)
            errors.extend(_check_drawn(key, v, values[key]))
            random.append(key)
        else:
            values[key] = tuple(v) if isinstance(v, list) else (v,)
    fr = doc.plant.friction
    model = "viscous"
    if fr is not None:
        model = fr.kind
        plain = {k: getattr(fr, k) for k in ("v", "F", "sign") if k in fr.model_fields_set}
        if "sign" in plain:
            sign = plain["sign"]
            values["plant.friction.sign"] = tuple(sign) if isinstance(sign, list) else (sign,)
        if model == "table":
            values["plant.friction.v"] = (tuple(plain.get("v") or ()),)
            values["plant.friction.F"] = (tuple(plain.get("F") or ()),)
        # keep the order in which the parameters were given (labels and tables follow it)
        given = [k for k in (raw.get("plant") or {}).get("friction") or {} if f"plant.friction.{k}" in values]
        order = [f"plant.friction.{k}" for k in given]
        fkeys = [k for k in values if k.startswith("plant.friction.")]
        rest = {k: values.pop(k) for k in fkeys}
        for k in order:
            values[k] = rest.pop(k)
        values.update(rest)
    if errors:
        raise ConfigError(errors)
    exp = Experiment(doc.name or name, doc.description, path, values, model, doc.design.poles,
                     tuple(doc.reference.freqs), tuple(doc.systems), doc.simulation.record_every,
                     Path(doc.outputs.dir), doc.outputs.compare, doc.outputs.timeseries, raw, samples, doc.seed,
                     tuple(random), doc.executor.model_dump(exclude_none=True) if doc.executor else {})
    if random:
        errors.extend(_cross_checks(exp))
    if errors:
        raise ConfigError(errors)
    return exp


def _resolved_times(point: dict[str, Any]) -> tuple[float, float, float]:
    ts = float(point["design.ts"])
    tsv = resolved_tsv(ts, point["design.tsv"], point["design.tsv_ratio"])
    return ts, float(tsv), float(resolved_tso(tsv, point["design.tso"], point["design.tso_ratio"]))


def _cross_checks(spec: Experiment) -> list[str]:
    """The cross-field rules at every point (needed where values are drawn)."""
    errors: list[str] = []
    for point in spec.points():
        ts, tsv, _ = _resolved_times(point)
        found = [tsv_error(ts, point["design.tsv"], point["design.tsv_ratio"]), tso_error(tsv, point["design.tso"]),
                 *timing_errors(ts, point["simulation.step"], point["simulation.duration"], spec.freqs)]
        for err in found:
            if err is not None and f"{err[0]}: {err[1]}" not in errors:
                errors.append(f"{err[0]}: {err[1]}")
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
    runs: list[Run] = []
    designs: dict[tuple[Any, ...], tuple[TrackingDesign, NestedDesign]] = {}
    varied = spec.varied
    for point in spec.points():
        ts, tsv, tso = _resolved_times(point)
        alpha = point["model.alpha"] if point["model.alpha"] is not None else point["plant.alpha"]
        beta = point["model.beta"] if point["model.beta"] is not None else point["plant.beta"]
        key = (alpha, beta, ts, tsv, tso)
        if key not in designs:
            try:
                designs[key] = (standard_design(alpha, beta, ts, spec.poles),  # type: ignore[arg-type]
                                nested_design(alpha, beta, ts, tsv, tso, spec.poles))  # type: ignore[arg-type]
            except DesignError as exc:
                raise ConfigError(f"design ({_label_text(point, varied)}): {exc}") from None
        std, nested = designs[key]
        fparams = {k.split(".")[-1]: v for k, v in point.items() if k.startswith("plant.friction.")}
        try:
            friction = make_model(spec.friction_model, fparams, "plant.friction")
        except ConfigError as exc:
            raise ConfigError([f"{e} ({_label_text(point, varied)})" for e in exc.errors]) from None
        label = tuple((k, point[k]) for k in varied)
        for system in spec.systems:
            for f in spec.freqs:
                step = point["simulation.step"]
                dur = point["simulation.duration"] or default_duration(f, ts, step)
                runs.append(Run(system, std if system == "standard" else nested, point["plant.alpha"],
                                point["plant.beta"], friction, f, point["reference.amplitude"], step, dur,
                                SETTLE_FACTOR * ts, label))
    return runs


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
