"""Typed experiment specs: the top-level :class:`Spec`, its error translation, the JSON Schema and the key table.

A spec document (YAML or Python) is validated by :class:`Spec`, whose sections are the models of
:mod:`nestedctl.sections`; :mod:`nestedctl.spec` then resolves it into runs (sweeps, random draws,
designs) and reads the files it names. Every section forbids unknown keys.
A *sweepable* number is a value, a list of values (the runs are the product of all lists)
or a distribution (``{distribution: uniform, low: ..., high: ...}``; ``normal`` with
``mean``/``std``; ``lognormal`` with ``median``/``sigma``), drawn ``samples`` times.

Errors keep nestedctl's form, one line per problem with its dotted path and value
(``design.tsv: 1.5 must be smaller than design.ts (1)``): :func:`format_errors` turns a
pydantic ``ValidationError`` into those lines, and the validators raise them directly.
Cross-field rules (the run's duration against Ts and the frequencies, the rig's keys against the
step) are checked in the validator of the later field, against the earlier fields that are valid,
so they run even when other fields are wrong. No validator reads a file.
"""

from __future__ import annotations

import json
import types
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, Field, PrivateAttr, ValidationError, ValidationInfo, field_validator, model_validator

from nestedctl.catalog import ARCHITECTURES as SYSTEMS
from nestedctl.catalog import PAPER_AMPLITUDE, PAPER_FREQS
from nestedctl.errors import ConfigError
from nestedctl.fields import (
    DISTRIBUTION_TYPES,
    Strict,
    Uniform,
    choices_of,
    count,
    count_text,
    fail,
    fail_lines,
    name_problem,
    one_or_list,
    pick,
    plain_message,
    seed,
    show,
    values_of,
)
from nestedctl.rules import hardware_errors, timing_errors
from nestedctl.sections import (
    FRICTION_MODELS,
    Actuator,
    Belt,
    Controller,
    Design,
    Executor,
    FrictionSection,
    Model,
    Outputs,
    Plant,
    Reference,
    Sensors,
    Simulation,
)
from nestedctl.specfile import read_yaml

SCHEMA_FILE = "nestedctl.schema.json"

# ----------------------------------------------------------------------------- the spec

#: Largest number of runs one spec may hold (memory: about 2 kB of records a run).
MAX_RUNS = 2_000_000
#: Memory a run's records take while a sweep runs (tracemalloc on the 20,000-run robustness study
#: measured a 1.4 kB peak per run; 2 kB leaves a margin).
BYTES_PER_RUN = 2_000


class Spec(Strict):
    """An experiment spec: the plant, the design model, the controllers, the reference, the runs.

    Every key is optional; the defaults are the paper's experiment (Table II with the linear
    plant unless a friction curve is given). Build one from YAML with :meth:`from_yaml`, or in
    Python with the sections as mappings or models::

        Spec(plant={"friction": {"model": "stribeck"}}, reference={"freqs": [0.5, 1.0]})

    Invalid input raises :class:`nestedctl.errors.ConfigError`, one line per problem.
    """

    # (The docstring is the JSON Schema's description. The files a spec names -- a friction table's
    # file, a trajectory file, a compare table -- are read when it is resolved: nestedctl.spec.read_files.)

    name: str | None = Field(None, description=(
        "Name of the study: results go to <outputs.dir>/<name>/. Default: the spec file's stem."))
    description: str = Field("", description="What the study shows (free text, copied into the tables).")
    plant: Plant = Field(Plant(), description="The simulated plant.")
    model: Model = Field(Model(), description="The linear design model (default: the plant's).")
    design: Design = Field(Design(), description="The controllers' settling times and poles.")
    reference: Reference = Field(Reference(), description=(
        "The reference signal (the paper's sine and its frequencies, a step, a move or a file)."))
    simulation: Simulation = Field(Simulation(), description="The fixed-step integration.")
    controller: Controller = Field(Controller(), description=(
        "Continuous-time (default) or sampled controller: sample period, discretization, delay."))
    actuator: Actuator = Field(Actuator(), description="The amplifier: saturation and DAC resolution.")
    sensors: Sensors = Field(Sensors(), description="The measurements: encoder, velocity estimate, noise.")
    outputs: Outputs = Field(Outputs(), description="Where results go, and the comparison table.")
    systems: list[Literal[SYSTEMS]] = Field(  # type: ignore[valid-type]
        list(SYSTEMS), json_schema_extra=one_or_list, description=(
        "The architectures to run: standard (Sec. II), nested-measured (x3 measured), nested-observer "
        "(full-order observer of x3), nested-reduced (reduced-order observer). Default all four."))
    samples: int | None = Field(None, description=(
        "Monte Carlo: the number of random draws of every parameter given as a distribution."))
    seed: int = Field(0, description="Seed of the random draws (each parameter has its own stream). Default 0.")
    executor: Executor | None = Field(None, description="Where the batches run: {jobs: N} or {dask: ADDRESS}.")
    _source: Path | None = PrivateAttr(None)  # the YAML file it was read from (its stem names the study)

    @property
    def source(self) -> Path | None:
        """The YAML file this spec was read from, if any."""
        return self._source

    def __init__(self, **data: Any) -> None:
        try:
            self.__pydantic_validator__.validate_python(data, self_instance=self)
        except ValidationError as exc:
            raise ConfigError(format_errors(exc)) from None

    @classmethod
    def validate_document(cls, data: dict[str, Any]) -> Spec:
        """Validate a spec mapping (its keys may be anything a YAML mapping holds)."""
        bad = [k for k in data if not isinstance(k, str)]
        if bad:
            raise ConfigError(f"{show(bad[0])}: unknown key (allowed: {', '.join(cls.model_fields)})")
        return cls(**data)

    @classmethod
    def from_yaml(cls, path: str | Path) -> Spec:
        """Read and validate a YAML spec file (see :func:`nestedctl.specfile.read_yaml`); the files it
        names are read from its folder when it is resolved."""
        p = Path(path)
        spec = cls.validate_document(read_yaml(p))
        spec._source = p
        return spec

    @field_validator("name", mode="before")
    @classmethod
    def _name(cls, v: Any) -> Any:
        if v is None:
            return v
        problem = name_problem(v)
        if problem:
            raise fail(problem)
        return v

    @field_validator("description", mode="before")
    @classmethod
    def _description(cls, v: Any) -> Any:
        if not isinstance(v, str):
            raise fail("must be text")
        return v

    @field_validator("plant", "model", "design", "reference", "simulation", "outputs", "controller", "actuator",
                     "sensors", mode="before")
    @classmethod
    def _section(cls, v: Any) -> Any:
        if v is None:
            return {}
        if not isinstance(v, (dict, BaseModel)):
            raise fail(f"must be a mapping, got {show(v)}")
        return v

    @field_validator("simulation", mode="after")
    @classmethod
    def _timing(cls, v: Simulation, info: ValidationInfo) -> Simulation:
        """The run's duration and step against Ts and the frequencies (listed values; draws: later)."""
        design, ref = info.data.get("design"), info.data.get("reference")
        if design is None or ref is None:
            return v
        lines: list[str] = []
        periodic = ref.signal == "sine"
        for ts in values_of(design.ts):
            for step in values_of(v.step):
                durations: list[float | None] = [*values_of(v.duration)] or [None]
                for dur in durations:
                    for path, msg in timing_errors(ts, step, dur, ref.freqs if periodic else []):
                        if f"{path}: {msg}" not in lines:
                            lines.append(f"{path}: {msg}")
        if lines:
            raise fail_lines(lines)
        return v

    @field_validator("systems", mode="before")
    @classmethod
    def _systems(cls, v: Any) -> Any:
        raw = v if isinstance(v, list) else [v]
        if not raw:
            raise fail("an empty list; choose from " + ", ".join(SYSTEMS))
        for s in raw:
            pick(s, SYSTEMS, "a system")
        if len(set(raw)) != len(raw):
            raise fail(f"{show(raw)} lists a system twice")
        return raw

    @field_validator("samples", mode="before")
    @classmethod
    def _samples(cls, v: Any) -> Any:
        return v if v is None else count(v)

    @field_validator("seed", mode="before")
    @classmethod
    def _seed(cls, v: Any) -> Any:
        return seed(v)

    @model_validator(mode="after")
    def _draws(self) -> Spec:
        drawn = self.drawn()
        if drawn and self.samples is None:
            raise fail_lines([f"samples: required when a parameter is drawn from a distribution ({drawn[0]})"])
        if self.samples is not None and not drawn and "samples" in self.model_fields_set:
            raise fail_lines(["samples: given, but no parameter is drawn from a distribution"])
        n = self.n_runs
        if n > MAX_RUNS:  # counted from the lists and samples: nothing has been drawn or built
            raise fail_lines([too_many_runs(n)])
        return self

    @model_validator(mode="after")
    def _hardware(self) -> Spec:
        """The rig's keys against each other and the step (listed values; draws: nestedctl.spec)."""
        lines = hardware_errors(values_of(self.controller.sample_period) if self.controller.sample_period
                                is not None else [None], values_of(self.simulation.step),
                                values_of(self.plant.belt.f_res) if self.plant.belt is not None else [])
        if self.design.domain == "discrete":
            T, Tc = self.design.sample_period, self.controller.sample_period
            if T is None:
                lines.insert(0, "design.sample_period: required with design.domain: discrete (the design's "
                                "sample period, s)")
            elif Tc is not None and values_of(Tc) != [T]:
                lines.insert(0, f"controller.sample_period: {show(Tc)} differs from design.sample_period ({T:g}); "
                                "a discrete design runs at its own period (leave controller.sample_period out)")
            else:
                lines = hardware_errors([T], values_of(self.simulation.step),
                                        values_of(self.plant.belt.f_res) if self.plant.belt is not None else [])
                lines = [x.replace("controller.sample_period:", "design.sample_period:") for x in lines]
            if "method" in self.controller.model_fields_set:
                lines.append("controller.method: a discrete design is not discretized (leave it out)")
        lines.extend(idle_keys(self))
        if lines:
            raise fail_lines(lines)
        return self

    def sweepables(self) -> dict[str, Any]:
        """Every sweepable field by dotted path (value, list or distribution), in the spec's order."""
        out: dict[str, Any] = {}
        for sec in ("plant", "model", "design", "reference", "simulation", "controller", "actuator", "sensors"):
            section = getattr(self, sec)
            for k in type(section).model_fields:
                if k in ("friction", "belt", "poles", "freqs", "record_every", "noise_seed", "on_unstable", "domain",
                         "sample_period") and not (sec == "controller" and k == "sample_period"):
                    continue
                out[f"{sec}.{k}"] = getattr(section, k)
        if self.plant.belt is not None:
            for k in type(self.plant.belt).model_fields:
                out[f"plant.belt.{k}"] = getattr(self.plant.belt, k)
        if self.plant.friction is not None:
            fr = self.plant.friction
            for k in type(fr).model_fields:
                if k in fr.model_fields_set and k not in ("model", "file", "v", "F", "sign"):
                    out[f"plant.friction.{k}"] = getattr(fr, k)
        return out

    def drawn(self) -> list[str]:
        """The paths drawn from a distribution."""
        return [k for k, v in self.sweepables().items() if isinstance(v, DISTRIBUTION_TYPES)]

    @property
    def n_runs(self) -> int:
        """Runs = product of the list lengths x samples x systems x frequencies (counted, nothing built)."""
        samples = self.samples if self.samples and self.drawn() else 1
        n = len(self.systems) * (len(self.reference.freqs) if self.reference.signal == "sine" else 1) * samples
        for v in self.sweepables().values():
            n *= max(1, len(v)) if isinstance(v, list) else 1
        fr = self.plant.friction
        sign = getattr(fr, "sign", None) if fr is not None else None
        return n * (len(sign) if isinstance(sign, list) else 1)


NEEDS_SAMPLED = "a sampled controller (set controller.sample_period)"


def _differs(value: Any, default: Any) -> bool:
    """A key's value is not its default (a distribution always differs; ``[zoh]`` is ``zoh``)."""
    return isinstance(value, DISTRIBUTION_TYPES) or choices_of(value) != choices_of(default)


def idle_keys(spec: Spec) -> list[str]:
    """``<key>: needs <what>`` for each key given (with a value other than its default) that does nothing
    without another: a continuous controller has no discretization, delay, DAC or sensors; a belt splits
    its friction only with ``friction_on: both``; only a sine has frequencies, only a sine or a step an amplitude."""
    c, a, s, belt, ref = spec.controller, spec.actuator, spec.sensors, spec.plant.belt, spec.reference
    sampled = c.sample_period is not None or spec.design.domain == "discrete"
    both = belt is None or belt.friction_on == "both"
    rules: list[tuple[str, Any, Any, bool, str]] = [  # (key, value, default, whether it acts, what it needs)
        ("controller.method", c.method, "zoh", sampled, NEEDS_SAMPLED),
        ("controller.delay", c.delay, 0, sampled, NEEDS_SAMPLED),
        ("actuator.dac_resolution", a.dac_resolution, None, sampled, NEEDS_SAMPLED),
        ("sensors.position_resolution", s.position_resolution, None, sampled, NEEDS_SAMPLED),
        ("sensors.velocity", s.velocity, "ideal", sampled, NEEDS_SAMPLED),
        ("sensors.position_noise", s.position_noise, 0.0, sampled, NEEDS_SAMPLED),
        ("sensors.velocity_noise", s.velocity_noise, 0.0, sampled, NEEDS_SAMPLED),
        ("plant.belt.friction_split", None if belt is None else belt.friction_split, 0.5, both,
         "plant.belt.friction_on: both (the split of the friction between motor and cart)"),
        ("reference.freqs", ref.freqs, list(PAPER_FREQS), ref.signal == "sine",
         f"reference.signal: sine (a {ref.signal} reference has no frequency: one run per system)"),
        ("reference.amplitude", ref.amplitude, PAPER_AMPLITUDE, ref.signal in ("sine", "step"),
         "reference.signal: sine or step (a move's size is its distance; a file gives r itself)"),
    ]
    return [f"{key}: needs {needs}" for key, value, default, acts, needs in rules
            if not acts and _differs(value, default)]


def too_many_runs(n: int) -> str:
    try:
        gb = f"about {n * BYTES_PER_RUN / 1e9:,.0f} GB"
    except OverflowError:
        gb = "more memory than exists"
    return (f"the spec resolves to {count_text(n)} runs ({gb} of run records in memory), more than the "
            f"{MAX_RUNS:,} one sweep may hold; split the sweep")


#: The top-level sections, for the key table (:func:`section_model` finds any section's model).
SECTIONS: dict[str, type[BaseModel]] = {"plant": Plant, "model": Model, "design": Design, "reference": Reference,
                                        "simulation": Simulation, "outputs": Outputs, "executor": Executor,
                                        "controller": Controller, "actuator": Actuator, "sensors": Sensors}


def _model_in(ann: Any) -> type[BaseModel] | None:
    """The model a field's annotation holds (through ``Annotated``, ``| None`` and unions), if one."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    members = [a for a in get_args(ann) if a is not type(None)]
    if get_origin(ann) is Annotated:
        members = members[:1]
    found = [m for m in map(_model_in, members) if m is not None]
    return found[0] if len(found) == 1 else None


def section_model(loc: Sequence[str]) -> type[BaseModel]:
    """The model of the section at ``loc`` (``["plant", "belt"]`` -> :class:`Belt`; ``[]`` -> :class:`Spec`),
    whose keys an 'unknown key' message lists."""
    model: type[BaseModel] = Spec
    for part in loc:
        field = model.model_fields.get(part)
        inner = None if field is None else _model_in(field.annotation)
        if inner is None:
            break
        model = inner
    return model


def format_errors(exc: ValidationError) -> list[str]:
    """One ``path: message`` line per problem, in nestedctl's words (no pydantic jargon)."""
    out: list[str] = []
    found = exc.errors(include_url=False)
    found.sort(key=lambda e: e["type"] != "extra_forbidden")  # unknown keys first (a typo explains the rest)
    for e in found:
        loc = [str(p) for p in e["loc"] if not isinstance(p, int)]
        t = e["type"]
        friction = loc[:2] == ["plant", "friction"]
        tag = None
        if friction and len(loc) > 2 and loc[2] in FRICTION_MODELS:
            tag = loc.pop(2)
        path = ".".join(loc)
        if t == "nestedctl_lines":
            lines = str(e["ctx"]["msg"]).split("\n")
        elif t == "nestedctl":
            sub = e["ctx"].get("sub")
            lines = [f"{path}.{sub}: {e['ctx']['msg']}" if sub else f"{path}: {e['ctx']['msg']}"]
        elif t == "extra_forbidden":
            parent, key = loc[:-1], loc[-1]
            if friction and tag is not None:
                allowed = [k for k in FRICTION_MODELS[tag].model_fields if k != "model"]
                lines = [f"{path}: unknown parameter for friction model {tag!r} (allowed: {', '.join(allowed)})"]
            else:
                lines = [f"{path}: unknown key (allowed: {', '.join(section_model(parent).model_fields)})"]
                del key
        elif t == "union_tag_not_found":
            lines = [f"{path}.model: missing; choose one of {', '.join(FRICTION_MODELS)}"]
        elif t == "union_tag_invalid":
            given = e["input"].get("model") if isinstance(e.get("input"), dict) else e["ctx"]["tag"]
            lines = [f"{path}.model: unknown friction model {show(given)}; "
                     f"choose one of {', '.join(FRICTION_MODELS)}"]
        elif t == "model_attributes_type" and friction and len(loc) == 2:
            lines = [f"{path}: must be a mapping with a 'model' key, got {show(e.get('input'))}"]
        else:
            lines = [f"{path}: {plain_message(e)}" if path else plain_message(e)]
        out.extend(line for line in lines if line not in out)
    return out


# ----------------------------------------------------------------------------- published forms

def json_schema() -> dict[str, Any]:
    """The JSON Schema of a spec (what editors use to check and complete a YAML spec)."""
    schema = Spec.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "nestedctl experiment spec"
    return schema


def json_schema_text() -> str:
    return json.dumps(json_schema(), indent=2, sort_keys=True) + "\n"


def _type_text(ann: Any) -> str:
    """A field's type in words (no '|': the text goes into a Markdown table)."""
    origin, args = get_origin(ann), get_args(ann)
    if origin is Annotated:
        return _type_text(args[0])
    if origin in (Union, types.UnionType):
        members = [a for a in args if a is not type(None)]
        optional = " (or empty)" if len(members) < len(args) else ""
        if Uniform in members and float in members:
            return "number, list or distribution" + optional
        if all(isinstance(a, type) and issubclass(a, FrictionSection) for a in members):
            return "mapping: model " + ", ".join(f"`{a.kind}`" for a in members) + optional
        texts = list(dict.fromkeys(_type_text(a) for a in members))
        return " or ".join(texts) + optional
    if origin is Literal:
        return "one of " + ", ".join(f"`{a}`" for a in args)
    if origin is list:
        return "list of " + _type_text(args[0])
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return "mapping"
    return {float: "number", int: "whole number", str: "text", bool: "true or false"}.get(ann, str(ann))


def _rows(prefix: str, model: type[BaseModel]) -> list[tuple[str, str, str]]:
    rows = []
    for k, f in model.model_fields.items():
        rows.append((f"{prefix}{k}", _type_text(f.annotation), f.description or ""))
    return rows


def markdown_table() -> str:
    """The table of spec keys (path, type, description with unit and default), from the models."""
    rows: list[tuple[str, str, str]] = []
    for k, f in Spec.model_fields.items():
        if k in SECTIONS:
            rows.extend(_rows(f"{k}.", SECTIONS[k]))
        else:
            rows.append((k, _type_text(f.annotation), f.description or ""))
        if k == "plant":
            for name, model in FRICTION_MODELS.items():
                for key, ff in model.model_fields.items():
                    if key != "model":
                        rows.append((f"plant.friction.{key} ({name})", _type_text(ff.annotation),
                                     ff.description or ""))
            rows.extend(_rows("plant.belt.", Belt))
    lines = ["| key | type | meaning (unit); default |", "|---|---|---|"]
    lines += [f"| `{p}` | {t} | {d.replace('|', '/')} |" for p, t, d in rows]
    return "\n".join(lines) + "\n"
