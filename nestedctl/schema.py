"""Typed experiment specs: one pydantic model per section, the JSON Schema and the key table.

A spec document (YAML or Python) is validated by :class:`Spec`; :mod:`nestedctl.spec` then
resolves it into runs (sweeps, random draws, designs). Every section forbids unknown keys.
A *sweepable* number is a value, a list of values (the runs are the product of all lists)
or a distribution (``{distribution: uniform, low: ..., high: ...}``; ``normal`` with
``mean``/``std``; ``lognormal`` with ``median``/``sigma``), drawn ``samples`` times.

Errors keep nestedctl's form, one line per problem with its dotted path and value
(``design.tsv: 1.5 must be smaller than design.ts (1)``): :func:`format_errors` turns a
pydantic ``ValidationError`` into those lines, and the validators raise them directly.
Cross-field rules (Tsv < Ts, Tso < Tsv, one of ``tsv``/``tsv_ratio``, the run's duration
against Ts and the frequencies) are checked in the validator of the later field, against the
earlier fields that are valid, so they run even when other fields are wrong.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import operator
import os
import reprlib
import types
from collections.abc import Sequence
from contextvars import ContextVar
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal, Union, get_args, get_origin

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from nestedctl.catalog import (
    ARCHITECTURES as SYSTEMS,
)
from nestedctl.catalog import (
    DEFAULT_STEP,
    FRICTION_SITES,
    MEASURE_AT,
    METHODS,
    PAPER_ALPHA,
    PAPER_AMPLITUDE,
    PAPER_BETA,
    PAPER_FREQS,
    PAPER_TABLES,
    PAPER_TS,
    PAPER_TSO_RATIO,
    PAPER_TSV_RATIO,
    POLE_SOURCES,
    SETTLE_FACTOR,
    STEPS_PER_RESONANCE,
    VELOCITY_MODES,
)
from nestedctl.errors import ConfigError

#: The longest ``name`` (bytes): a file name may have 255, and the staging folders
#: (``.NAME.partial-PID-XXXXXXXX``) and fit-friction's ``NAME-fit`` add to it.
MAX_NAME_BYTES = 200
#: Longest path component and path (bytes) of the usual file systems (NAME_MAX, PATH_MAX).
MAX_COMPONENT_BYTES = 255
MAX_PATH_BYTES = 4096
#: Largest reference amplitude (m): the cart of the paper moves 0.05 m; beyond a kilometre the
#: states leave the engine's divergence bound (1e6) for reasons that have nothing to do with the loop.
MAX_AMPLITUDE = 1e3
SCHEMA_FILE = "nestedctl.schema.json"


def _fail(msg: str, sub: str = "") -> PydanticCustomError:
    """A validation error whose text is ``msg``; the translator prefixes the field path (and ``.sub``)."""
    return PydanticCustomError("nestedctl", "{msg}", {"msg": msg, "sub": sub})


def _fail_lines(lines: Sequence[str]) -> PydanticCustomError:
    """A validation error made of whole lines that carry their own paths."""
    return PydanticCustomError("nestedctl_lines", "{msg}", {"msg": "\n".join(lines)})


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxdict = 3, 6, 6, 4
_REPR.maxstring, _REPR.maxlong, _REPR.maxother = 60, 40, 60


def show(v: Any) -> str:
    """A value for a message: its repr, shortened (no 400-digit numbers, no expanded aliases)."""
    return _REPR.repr(v)


def path_problem(value: str) -> str | None:
    """What keeps ``value`` from being a path the file system takes (NUL byte, encoding, lengths)."""
    if "\0" in value:
        return f"{show(value)} holds a NUL byte, which no file name may hold"
    try:
        raw = os.fsencode(value)
    except UnicodeError:
        return f"{show(value)} cannot be written as a file name (it is not valid Unicode)"
    if len(raw) > MAX_PATH_BYTES:
        return f"the path is {len(raw):,} bytes long, more than the {MAX_PATH_BYTES:,} a path may have"
    for part in raw.split(b"/"):
        if len(part) > MAX_COMPONENT_BYTES:
            return (f"{show(value)} has a component of {len(part)} bytes, more than the {MAX_COMPONENT_BYTES} "
                    "a file name may have")
    return None


def name_problem(value: Any) -> str | None:
    """What keeps ``value`` from being a plain results-folder name (checked when the spec is read)."""
    if not isinstance(value, str) or not value or value in (".", ".."):
        return f"{show(value)} must be a plain folder name"
    if "/" in value or "\\" in value:
        return f"{show(value)} must be a plain folder name, without / or \\"
    problem = path_problem(value)
    if problem:
        return problem
    size = len(os.fsencode(value))
    if size > MAX_NAME_BYTES:
        return f"{show(value)} is {size} bytes long, more than the {MAX_NAME_BYTES} a results folder name may have"
    return None


def finite(v: Any) -> float:
    """``v`` as a finite float, or the validation error ``<v> must be a finite number``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _fail(f"{show(v)} must be a finite number")
    try:
        x = float(v)
    except OverflowError:
        raise _fail(f"{show(v)} must be a finite number (it is beyond double precision)") from None
    if not math.isfinite(x):
        raise _fail(f"{show(v)} must be a finite number")
    return x


Kind = Literal["any", "pos", "nonneg", "unit", "ratio"]


def scalar(v: Any, kind: Kind, nullable: bool = False) -> float | None:
    """One number of the given kind: ``pos`` (> 0), ``nonneg`` (>= 0), ``unit`` (0 <= x <= 1),
    ``ratio`` (0 < x < 1) or ``any`` (finite). (nestedctl.spec.KINDS checks drawn values the same way.)"""
    if v is None and nullable:
        return None
    x = finite(v)
    if kind == "pos" and x <= 0:
        raise _fail(f"{show(v)} must be > 0")
    if kind == "nonneg" and x < 0:
        raise _fail(f"{show(v)} must be >= 0")
    if kind == "unit" and not 0 <= x <= 1:
        raise _fail(f"{show(v)} must be between 0 and 1")
    if kind == "ratio" and not 0 < x < 1:
        raise _fail(f"{show(v)} must be between 0 and 1 (exclusive)")
    return x


# ----------------------------------------------------------------------------- distributions

class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Uniform(_Strict):
    """Uniform on [low, high)."""

    distribution: Literal["uniform"] = Field(description="uniform on [low, high)")
    low: float = Field(description="lower bound")
    high: float = Field(description="upper bound (> low)")

    @model_validator(mode="after")
    def _order(self) -> Uniform:
        if not self.low < self.high:
            raise _fail(f"uniform low {self.low:g} must be smaller than high {self.high:g}")
        return self


class Normal(_Strict):
    """Normal (Gaussian) with mean and standard deviation."""

    distribution: Literal["normal"] = Field(description="normal with mean and std")
    mean: float = Field(description="mean")
    std: float = Field(ge=0, description="standard deviation (>= 0)")


class LogNormal(_Strict):
    """Log-normal: median times exp(sigma N(0, 1))."""

    distribution: Literal["lognormal"] = Field(description="median exp(sigma N(0, 1))")
    median: float = Field(gt=0, description="median (> 0)")
    sigma: float = Field(ge=0, description="standard deviation of the logarithm (>= 0)")


Distribution = Uniform | Normal | LogNormal
#: The distribution models, for isinstance checks.
DISTRIBUTION_TYPES = (Uniform, Normal, LogNormal)
DISTRIBUTIONS: dict[str, type[_Strict]] = {"uniform": Uniform, "normal": Normal, "lognormal": LogNormal}


def distribution(raw: dict[str, Any]) -> Distribution:
    """Validate a distribution mapping, with the first problem as one message."""
    name = raw.get("distribution")
    if not isinstance(name, str) or name not in DISTRIBUTIONS:
        raise _fail(f"{show(name)} must be one of {', '.join(DISTRIBUTIONS)}", "distribution")
    cls = DISTRIBUTIONS[name]
    keys = [k for k in cls.model_fields if k != "distribution"]
    bad = [k for k in raw if not isinstance(k, str) or k not in cls.model_fields]
    if bad:
        key = bad[0] if isinstance(bad[0], str) and len(bad[0]) <= 60 else show(bad[0])
        raise _fail(f"unknown key for a {name} distribution (allowed: {', '.join(keys)})", key)
    for k in keys:
        if k not in raw:
            raise _fail(f"missing; a {name} distribution needs {' and '.join(keys)}", k)
        try:
            finite(raw[k])
        except PydanticCustomError as exc:
            raise _fail(str(exc), k) from None
    lower = {"std": (0.0, ">="), "sigma": (0.0, ">="), "median": (0.0, ">")}
    for k in keys:
        if k in lower and (raw[k] < 0 or (lower[k][1] == ">" and raw[k] <= 0)):
            raise _fail(f"{raw[k]:g} must be {lower[k][1]} 0", k)
    try:
        out: Distribution = TypeAdapter(cls).validate_python(raw)  # type: ignore[assignment]
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        raise _fail(first["ctx"]["msg"] if first["type"] == "nestedctl" else _plain_message(first)) from None
    return out


Sweepable = float | list[float] | Distribution
SweepableOrNone = float | list[float] | Distribution | None


def sweepable(v: Any, kind: Kind, nullable: bool = False) -> Any:
    """A value, a list of distinct values, or a distribution; the message names the bad one."""
    if isinstance(v, dict):
        return distribution(v)
    if isinstance(v, list):
        if not v:
            raise _fail("an empty list; give a value or a list of values")
        out = [scalar(x, kind) for x in v]  # a list holds numbers (null is not a value to sweep)
        _distinct(out)
        return out
    return scalar(v, kind, nullable)


def _distinct(values: Sequence[Any]) -> None:
    """A swept list must not list a value twice (it would give duplicate rows)."""
    seen: list[Any] = []
    for v in values:
        if v in seen:
            raise _fail(f"lists {v:g} twice; each swept value must differ" if isinstance(v, float) else
                        f"lists {show(v)} twice; each swept value must differ")
        seen.append(v)


def values_of(v: Any) -> list[float]:
    """The listed values of a validated sweepable field ([] for a distribution or None)."""
    if v is None or isinstance(v, DISTRIBUTION_TYPES):
        return []
    return [float(x) for x in (v if isinstance(v, list) else [v])]


def _name(v: Any, allowed: Sequence[str], what: str) -> str:
    if not isinstance(v, str) or v not in allowed:  # (a list or mapping is no name)
        raise _fail(f"{show(v)} must be one of {', '.join(allowed)}" if what == "" else
                    f"{show(v)} is not {what}; choose from {', '.join(allowed)}")
    return v


def one_or_list(schema: dict[str, Any]) -> None:
    """The JSON Schema of a list field whose validator also takes a single item (``freqs: 0.5``,
    ``systems: standard``): an item or a list of items, as the tool reads it."""
    items = schema.pop("items")
    del schema["type"]
    schema["anyOf"] = [items, {"items": items, "type": "array"}]


# ----------------------------------------------------------------------------- sections

Choice = str | list[str]


def choice(v: Any, allowed: Sequence[str], what: str) -> Any:
    """One of ``allowed``, or a list of distinct ones (swept)."""
    if isinstance(v, list):
        if not v:
            raise _fail(f"an empty list; choose from {', '.join(allowed)}")
        for x in v:
            _name(x, allowed, what)
        _distinct(v)
        return v
    return _name(v, allowed, what)


def choices_of(v: Any) -> list[Any]:
    return list(v) if isinstance(v, list) else [v]


class Belt(_Strict):
    """A two-mass belt drive: motor-side mass and cart coupled by a belt (the designs stay rigid)."""

    f_res: Sweepable = Field(..., description=(
        "Resonance of the belt (Hz): the free mode of the motor-side mass and the cart on the belt. The step "
        f"must resolve it ({STEPS_PER_RESONANCE} steps a period)."))
    zeta: Sweepable = Field(0.05, description="Damping ratio of the belt's mode (>= 0). Default 0.05.")
    mass_ratio: Sweepable = Field(1.0, description=(
        "Cart mass over the motor-side (reflected) mass; their sum is the rigid cart's. Default 1."))
    friction_on: Literal[FRICTION_SITES] = Field("cart", description=(  # type: ignore[valid-type]
        "Where the friction curve acts: cart, motor, or both (split by friction_split). Default cart."))
    friction_split: Sweepable = Field(0.5, description=(
        "With friction_on both: the share of the friction force on the motor side (0-1). Default 0.5."))
    measure: Literal[MEASURE_AT] = Field("motor", description=(  # type: ignore[valid-type]
        "Where position and velocity are measured: motor (an encoder on the motor) or cart. F and P are "
        "always those of the cart. Default motor."))

    @field_validator("f_res", "mass_ratio", mode="before")
    @classmethod
    def _positive(cls, v: Any) -> Any:
        return sweepable(v, "pos")

    @field_validator("zeta", mode="before")
    @classmethod
    def _zeta(cls, v: Any) -> Any:
        return sweepable(v, "nonneg")

    @field_validator("friction_split", mode="before")
    @classmethod
    def _split(cls, v: Any) -> Any:
        return sweepable(v, "unit")

    @field_validator("friction_on", mode="before")
    @classmethod
    def _on(cls, v: Any) -> Any:
        return _name(v, FRICTION_SITES, "")

    @field_validator("measure", mode="before")
    @classmethod
    def _measure(cls, v: Any) -> Any:
        return _name(v, MEASURE_AT, "")


class Controller(_Strict):
    """How the controller runs: in continuous time (the paper's simulations) or sampled (a digital rig)."""

    sample_period: SweepableOrNone = Field(None, description=(
        "Sample period T of a digital controller (s), a whole number of simulation steps; u is held between "
        "samples (zero-order hold). Default: none, the continuous-time controller."))
    method: Choice = Field("zoh", description=(
        "How the continuous controller is discretized (python-control's sample_system): zoh, foh, tustin, "
        "euler, backward_diff; a list sweeps them. Default zoh."))
    delay: int | list[int] = Field(0, description=(
        "Computation delay in samples: 1 applies each sample's u at the next sample, 0 at once. Default 0."))

    @field_validator("sample_period", mode="before")
    @classmethod
    def _period(cls, v: Any) -> Any:
        return sweepable(v, "pos", nullable=True)

    @field_validator("method", mode="before")
    @classmethod
    def _method(cls, v: Any) -> Any:
        return choice(v, METHODS, "a discretization method")

    @field_validator("delay", mode="before")
    @classmethod
    def _delay(cls, v: Any) -> Any:
        raw = v if isinstance(v, list) else [v]
        if not raw:
            raise _fail("an empty list; give 0 or 1")
        for x in raw:
            if isinstance(x, bool) or x not in (0, 1) or not isinstance(x, int):
                raise _fail(f"{show(x)} must be 0 or 1 (samples)")
        _distinct(raw)
        return v


class Actuator(_Strict):
    """The amplifier between the controller and the motor."""

    u_max: SweepableOrNone = Field(None, description=(
        "Saturation of the plant input, |u| <= u_max (V). Default: none. The integrators have no anti-windup."))
    dac_resolution: SweepableOrNone = Field(None, description=(
        "Step of the DAC (V): u is rounded to it (needs controller.sample_period). Default: none."))

    @field_validator("u_max", "dac_resolution", mode="before")
    @classmethod
    def _positive(cls, v: Any) -> Any:
        return sweepable(v, "pos", nullable=True)


class Sensors(_Strict):
    """The measurements of a sampled controller (every key but the defaults needs controller.sample_period)."""

    position_resolution: SweepableOrNone = Field(None, description=(
        "Encoder resolution (m per count): the measured position is rounded to it. Default: exact."))
    velocity: Choice = Field("ideal", description=(
        "The measured velocity: ideal (the true one), difference (backward difference of the measured "
        "position over T, what most rigs do) or filtered (that difference through a first-order low-pass "
        "of time constant velocity_filter). Default ideal."))
    velocity_filter: SweepableOrNone = Field(None, validate_default=True, description=(
        "Time constant of the velocity filter (s), for velocity: filtered."))
    position_noise: Sweepable = Field(0.0, description=(
        "Standard deviation of Gaussian noise on the measured position (m). Default 0."))
    velocity_noise: Sweepable = Field(0.0, description=(
        "Standard deviation of Gaussian noise on the measured velocity (m/s), with velocity: ideal. Default 0."))
    noise_seed: int = Field(0, description=(
        "Seed of the measurement noise; each run has its own stream, the same on every rerun. Default 0."))

    @field_validator("position_resolution", "velocity_filter", mode="before")
    @classmethod
    def _positive(cls, v: Any) -> Any:
        return sweepable(v, "pos", nullable=True)

    @field_validator("position_noise", "velocity_noise", mode="before")
    @classmethod
    def _noise(cls, v: Any) -> Any:
        return sweepable(v, "nonneg")

    @field_validator("velocity", mode="before")
    @classmethod
    def _velocity(cls, v: Any) -> Any:
        return choice(v, VELOCITY_MODES, "a velocity measurement")

    @field_validator("velocity_filter", mode="after")
    @classmethod
    def _filter_given(cls, v: Any, info: ValidationInfo) -> Any:
        modes = choices_of(info.data.get("velocity", "ideal"))
        if "filtered" in modes and v is None:
            raise _fail("required with velocity: filtered (the filter's time constant, s)")
        if "filtered" not in modes and v is not None:
            raise _fail(f"given, but velocity is {modes[0]} (the filter is used with velocity: filtered)")
        return v

    @field_validator("noise_seed", mode="before")
    @classmethod
    def _seed(cls, v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
            raise _fail(f"{show(v)} must be a whole number >= 0 (and below 2**63)")
        return v


class Plant(_Strict):
    """The simulated plant ``x2' = -F(x2) + beta u`` (the paper's eq. 6 with F(x2) = alpha x2)."""

    alpha: Sweepable = Field(PAPER_ALPHA, description=(
        "Viscous coefficient alpha of the plant (1/s): the viscous term of friction models that have no "
        "viscous coefficient of their own (viscous, table); under stribeck, coulomb-viscous and lugre the "
        "model's sigma (sigma2) is the viscous term, and alpha then acts only where that is left empty. "
        "Default 1.3 (the paper's)."))
    beta: Sweepable = Field(PAPER_BETA, description="Input gain beta of the plant (m/s^2 per V). Default 1.3.")
    friction: Friction | None = Field(None, description=(
        "The friction curve F(v) (force per unit mass, N, against velocity, m/s). Default: none, the "
        "linear plant (viscous friction alpha v)."))
    belt: Belt | None = Field(None, description=(
        "A two-mass belt drive instead of the rigid cart: {f_res, zeta, mass_ratio, friction_on, measure}. "
        "Default: none, the rigid cart of eq. (6)."))

    @field_validator("alpha", "beta", mode="before")
    @classmethod
    def _positive(cls, v: Any) -> Any:
        return sweepable(v, "pos")


class Model(_Strict):
    """The linear design model ``x2' = -alpha x2 + beta u`` the controllers are designed from."""

    alpha: SweepableOrNone = Field(None, description=(
        "Viscous coefficient alpha of the design model (1/s). Default: the plant's alpha."))
    beta: SweepableOrNone = Field(None, description="Input gain beta of the design model (m/s^2 per V). "
                                                    "Default: the plant's beta.")

    @field_validator("alpha", "beta", mode="before")
    @classmethod
    def _positive(cls, v: Any) -> Any:
        return sweepable(v, "pos", nullable=True)


def resolved_tsv(ts: float, tsv: float | None, tsv_ratio: float | None) -> float:
    """Tsv given, or tsv_ratio Ts, or Ts / 4."""
    return tsv if tsv is not None else ts * (tsv_ratio or PAPER_TSV_RATIO)


def resolved_tso(tsv: float, tso: float | None, tso_ratio: float | None) -> float:
    """Tso given, or tso_ratio Tsv, or Tsv / 3."""
    return tso if tso is not None else tsv * (tso_ratio or PAPER_TSO_RATIO)


def tsv_error(ts: float, tsv: float | None, tsv_ratio: float | None) -> tuple[str, str] | None:
    """(path, message) when the resolved Tsv is not below Ts."""
    t = resolved_tsv(ts, tsv, tsv_ratio)
    if t < ts:
        return None
    if tsv is not None:
        return "design.tsv", f"{tsv:g} must be smaller than design.ts ({ts:g})"
    return "design.tsv_ratio", f"{tsv_ratio:g} makes tsv {t:g} >= design.ts ({ts:g})"


def tso_error(tsv: float, tso: float | None) -> tuple[str, str] | None:
    if tso is not None and tso >= tsv:
        return "design.tso", f"{tso:g} must be smaller than design.tsv ({tsv:g})"
    return None


def _grid(info: ValidationInfo, *names: str) -> list[list[float | None]] | None:
    """The listed values of earlier fields (None where a field is invalid or drawn)."""
    out: list[list[float | None]] = []
    for n in names:
        if n not in info.data:
            return None
        v = info.data[n]
        if isinstance(v, DISTRIBUTION_TYPES):
            return None
        out.append([None] if v is None else list(values_of(v)))
    return out


class Design(_Strict):
    """The controllers: Bessel poles scaled by settling times (the paper's Table I)."""

    ts: Sweepable = Field(PAPER_TS, description=(
        "Settling time Ts of the position loop (s): the standard loop's poles are s3/Ts, the outer loop's "
        "[s2/Tsv, s2/Ts]. Default 1 (the paper's)."))
    tsv: SweepableOrNone = Field(None, description=(
        "Settling time Tsv of the inner velocity loop (s), poles s2/Tsv; must be < Ts. Default: "
        "tsv_ratio Ts, i.e. Ts/4 = 0.25 s (the paper's)."))
    tsv_ratio: SweepableOrNone = Field(None, description=(
        "Tsv as a fraction of Ts (0 < x < 1), instead of tsv. Default 1/4."))
    tso: SweepableOrNone = Field(None, description=(
        "Settling time Tso of the observers (s): full-order s2/Tso, reduced-order s1/Tso; must be < Tsv. "
        "Default: tso_ratio Tsv, i.e. Tsv/3."))
    tso_ratio: SweepableOrNone = Field(None, description=(
        "Tso as a fraction of Tsv (0 < x < 1), instead of tso. Default 1/3."))
    domain: Literal["continuous", "discrete"] = Field("continuous", description=(
        "continuous (the paper's design, sampled as controller.method says when controller.sample_period is "
        "given) or discrete (designed in discrete time at design.sample_period: ZOH design model, discrete "
        "integrators, poles z = exp(sT); F and P then against the discrete reference model at the samples). "
        "Default continuous."))
    sample_period: float | None = Field(None, description=(
        "With domain discrete: the sample period T of the design and of the controller (s), a whole number "
        "of simulation steps; controller.sample_period defaults to it."))
    poles: Literal["table", "generated"] = Field("table", description=(
        "Bessel pole sets: table (the paper's Table I, orders 1-3) or generated (computed, 1 % settling "
        "time exactly 1 s). Default table."))

    @field_validator("ts", mode="before")
    @classmethod
    def _ts(cls, v: Any) -> Any:
        return sweepable(v, "pos")

    @field_validator("tsv", mode="before")
    @classmethod
    def _tsv(cls, v: Any, info: ValidationInfo) -> Any:
        out = sweepable(v, "pos", nullable=True)
        grid = _grid(info, "ts")
        if grid is not None and out is not None and not isinstance(out, DISTRIBUTION_TYPES):
            for ts in grid[0]:
                for tsv in values_of(out):
                    err = tsv_error(float(ts), tsv, None)  # type: ignore[arg-type]
                    if err:
                        raise _fail(err[1])
        return out

    @field_validator("tsv_ratio", "tso_ratio", mode="before")
    @classmethod
    def _ratio(cls, v: Any, info: ValidationInfo) -> Any:
        """A ratio instead of its settling time (tsv_ratio for tsv, tso_ratio for tso), not both."""
        out = sweepable(v, "ratio", nullable=True)
        time = str(info.field_name).removesuffix("_ratio")
        if out is not None and info.data.get(time) is not None:
            raise _fail(f"give either design.{time} or design.{info.field_name}, not both")
        return out

    @field_validator("tso", mode="before")
    @classmethod
    def _tso(cls, v: Any, info: ValidationInfo) -> Any:
        out = sweepable(v, "pos", nullable=True)
        grid = _grid(info, "ts", "tsv", "tsv_ratio")
        if grid is not None and out is not None and not isinstance(out, DISTRIBUTION_TYPES):
            for ts in grid[0]:
                for tsv in grid[1]:
                    for ratio in grid[2]:
                        t = resolved_tsv(float(ts), tsv, ratio)  # type: ignore[arg-type]
                        for tso in values_of(out):
                            err = tso_error(t, tso)
                            if err:
                                raise _fail(err[1])
        return out


    @field_validator("poles", mode="before")
    @classmethod
    def _poles(cls, v: Any) -> Any:
        return _name(v, POLE_SOURCES, "")

    @field_validator("domain", mode="before")
    @classmethod
    def _domain(cls, v: Any) -> Any:
        return _name(v, ("continuous", "discrete"), "")

    @field_validator("sample_period", mode="before")
    @classmethod
    def _sample_period(cls, v: Any, info: ValidationInfo) -> Any:
        out = scalar(v, "pos", nullable=True)
        if out is not None and info.data.get("domain", "continuous") != "discrete":
            raise _fail("given, but design.domain is continuous (the continuous design is sampled at "
                        "controller.sample_period)")
        return out


class Reference(_Strict):
    """The reference r(t): the paper's sine (one run per frequency), a step, a trapezoidal move or a
    trajectory file (see :mod:`nestedctl.references`)."""

    signal: Literal["sine", "step", "trapezoid", "file"] = Field("sine", description=(
        "The reference signal: sine (amplitude sin(2 pi f t), one run per frequency), step (amplitude from "
        "start on), trapezoid (a move of distance at most speed and acceleration from start, then at rest) or "
        "file (a CSV trajectory t, r, linear between samples). Default sine."))
    amplitude: Sweepable = Field(PAPER_AMPLITUDE, description=(
        "Amplitude A of the sine, or the size of the step (m). Default 0.05."))
    freqs: list[float] = Field(list(PAPER_FREQS), json_schema_extra=one_or_list, description=(
        "Reference frequencies f (Hz), each a run. Default the paper's 0.2, 0.5, 0.8, 1, 1.5, 2."))
    start: float = Field(0.0, description="When the step or the move starts (s). Default 0.")
    distance: float | None = Field(None, description="trapezoid: the move's distance (m, signed).")
    speed: float | None = Field(None, description="trapezoid: the move's largest speed (m/s).")
    acceleration: float | None = Field(None, description="trapezoid: the move's acceleration and deceleration (m/s^2).")
    file: str | None = Field(None, description=(
        "file: a CSV trajectory with columns t (s, increasing, from 0) and r (m), linear between samples "
        "and held after the last; a relative path is read from the spec's folder."))
    window: tuple[float, float] | None = Field(None, description=(
        "[start, end] (s): the window of F and P. Default the last whole period of a sine, from the signal's "
        "start to the end of the run otherwise."))

    #: The parameters that belong to each signal (beyond amplitude, which the sine and the step use: idle_keys).
    PARAMETERS: ClassVar[dict[str, tuple[str, ...]]] = {
        "sine": (), "step": ("start",), "trapezoid": ("start", "distance", "speed", "acceleration"),
        "file": ("file",)}

    @field_validator("amplitude", mode="before")
    @classmethod
    def _amplitude(cls, v: Any) -> Any:
        out = sweepable(v, "pos")
        for a in values_of(out):
            if a > MAX_AMPLITUDE:
                raise _fail(f"{a:g} m is beyond a physical range (at most {MAX_AMPLITUDE:g} m; the paper's is "
                            f"{PAPER_AMPLITUDE:g} m)")
        return out

    @field_validator("freqs", mode="before")
    @classmethod
    def _freqs(cls, v: Any) -> Any:
        raw = v if isinstance(v, list) else [v]
        if not raw:
            raise _fail("an empty list; give at least one frequency (Hz)")
        out = []
        for f in raw:
            try:
                x = finite(f)
            except PydanticCustomError:
                x = -1.0
            if not x > 0:
                raise _fail(f"{show(f)} must be a frequency > 0 Hz")
            out.append(x)
        if len(set(out)) != len(out):
            raise _fail(f"{show(raw)} lists a frequency twice")
        return out

    @field_validator("start", mode="before")
    @classmethod
    def _start(cls, v: Any) -> Any:
        x = finite(v)
        if x < 0:
            raise _fail(f"{show(v)} must be a time >= 0 s (a run starts at t = 0)")
        return x

    @field_validator("distance", "speed", "acceleration", mode="before")
    @classmethod
    def _move(cls, v: Any, info: ValidationInfo) -> Any:
        if v is None:
            return v
        x = finite(v)
        if info.field_name == "distance":
            if x == 0 or abs(x) > MAX_AMPLITUDE:
                raise _fail(f"{show(v)} must be a distance other than 0, at most {MAX_AMPLITUDE:g} m either way")
        elif x <= 0:
            raise _fail(f"{show(v)} must be > 0")
        return x

    @field_validator("file", mode="before")
    @classmethod
    def _file(cls, v: Any) -> Any:
        if v is None:
            return v
        if not isinstance(v, str) or not v:
            raise _fail(f"{show(v)} must be the path of a CSV file")
        problem = path_problem(v)
        if problem:
            raise _fail(problem)
        return v

    @field_validator("window", mode="before")
    @classmethod
    def _window(cls, v: Any) -> Any:
        if v is None:
            return v
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise _fail(f"{show(v)} must be a list [start, end] of two times (s)")
        a, b = (finite(x) for x in v)
        if a < 0:
            raise _fail(f"{show(v)}: the start {a:g} s must be >= 0")
        if not b > a:
            raise _fail(f"{show(v)}: the end {b:g} s must come after the start {a:g} s")
        return (a, b)

    @model_validator(mode="after")
    def _signal(self, info: ValidationInfo) -> Reference:
        """The parameters the signal needs, none it does not use, and a readable trajectory file."""
        kind = self.signal
        lines = []
        for key in ("start", "distance", "speed", "acceleration", "file"):
            if key in self.model_fields_set and key not in self.PARAMETERS[kind]:
                users = [s for s, keys in self.PARAMETERS.items() if key in keys]
                lines.append(f"reference.{key}: only for signal: {' or '.join(users)} (reference.signal is {kind})")
        for key in ("distance", "speed", "acceleration") if kind == "trapezoid" else ("file",) if kind == "file" \
                else ():
            if getattr(self, key) is None:
                lines.append(f"reference.{key}: required for signal: {kind}")
        if kind == "file" and self.file is not None and not lines:
            from nestedctl.references import Samples

            path = Path(self.file)
            base = (info.context or {}).get("base")
            if not path.is_absolute() and base is not None:
                path = Path(base) / path
            try:
                Samples.from_csv(path)
            except ConfigError as exc:
                lines.extend(exc.errors)
        if lines:
            raise _fail_lines(lines)
        return self


def timing_errors(ts: float, step: float, duration: float | None, freqs: Sequence[float]) -> list[tuple[str, str]]:
    """(path, message) for a duration too short, a step that does not divide it, or a step too coarse."""
    errs: list[tuple[str, str]] = []
    freqs = [g for g in freqs if g > 0]  # a non-periodic reference has none
    if not freqs:
        if duration is not None and abs(duration / step - round(duration / step)) > 1e-6:
            errs.append(("simulation.step", f"{step:g} s does not divide simulation.duration ({duration:g} s)"))
        return errs
    f = min(freqs)  # the lowest frequency needs the longest run
    need = SETTLE_FACTOR * ts + 1.0 / f
    if duration is not None and duration < need - 1e-9:
        errs.append(("simulation.duration", f"{duration:g} s is shorter than the settling time plus one period "
                                            f"at {f:g} Hz ({need:g} s)"))
    if duration is not None and abs(duration / step - round(duration / step)) > 1e-6:
        errs.append(("simulation.step", f"{step:g} s does not divide simulation.duration ({duration:g} s)"))
    if step >= min(1.0 / g for g in freqs) / 20:
        errs.append(("simulation.step", f"{step:g} s is too coarse for {max(freqs):g} Hz (20 steps a period at least)"))
    return errs


class Simulation(_Strict):
    """The fixed-step RK4 integration of each run."""

    step: Sweepable = Field(DEFAULT_STEP, description=(
        "Fixed RK4 step h (s). Default 1e-3; halving it changes no Table II F or P by more than 1e-4."))
    duration: SweepableOrNone = Field(None, description=(
        "Simulated time per run (s). Default max(8, 3 Ts + 2/f) per frequency; F and P are taken over the "
        "last period."))
    on_unstable: Literal["error", "skip"] = Field("error", description=(
        "An unstable loop or a diverging run: error (stop with its message) or skip (record it with NaN "
        "figures and a status, for studies that map a stability boundary). Default error."))
    record_every: int = Field(10, description=(
        "Time-series decimation for simulate and sweep --timeseries (steps between samples). Default 10."))

    @field_validator("step", mode="before")
    @classmethod
    def _step(cls, v: Any) -> Any:
        return sweepable(v, "pos")

    @field_validator("duration", mode="before")
    @classmethod
    def _duration(cls, v: Any) -> Any:
        return sweepable(v, "pos", nullable=True)

    @field_validator("on_unstable", mode="before")
    @classmethod
    def _on_unstable(cls, v: Any) -> Any:
        return _name(v, ("error", "skip"), "")

    @field_validator("record_every", mode="before")
    @classmethod
    def _record_every(cls, v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise _fail(f"{show(v)} must be a whole number >= 1")
        return v


class Outputs(_Strict):
    """Where results go and what they are compared with."""

    dir: str = Field("results", description="Parent folder of <name>/ (relative to the working folder). "
                                            "Default results.")
    compare: str | None = Field(None, description=(
        "A published table to compare with: table2 (the paper's simulation), table3 (its hardware) or a "
        "CSV file in the same layout. Default none."))
    timeseries: bool = Field(False, description="sweep: also write every run's time series and plot. Default false.")

    @field_validator("dir", mode="before")
    @classmethod
    def _dir(cls, v: Any) -> Any:
        if not isinstance(v, str) or not v:
            raise _fail(f"{show(v)} must be a folder name")
        problem = path_problem(v)
        if problem:
            raise _fail(problem)
        return v

    @field_validator("compare", mode="before")
    @classmethod
    def _compare(cls, v: Any, info: ValidationInfo) -> Any:
        if v is not None and (not isinstance(v, str) or not v):
            raise _fail(f"{show(v)} must be table2, table3 or a CSV file")
        if v is not None:  # read the table now, so that a bad one is found before any run
            from nestedctl.tables import load_paper_table

            problem = None if v in PAPER_TABLES else path_problem(v)
            if problem:
                raise _fail(problem)
            if v not in PAPER_TABLES:
                try:
                    load_paper_table(v, (info.context or {}).get("base"))
                except ConfigError as exc:
                    raise _fail_lines(exc.errors) from None
        return v

    @field_validator("timeseries", mode="before")
    @classmethod
    def _timeseries(cls, v: Any) -> Any:
        if not isinstance(v, bool):
            raise _fail(f"{show(v)} must be true or false")
        return v


class Executor(_Strict):
    """Where the batches run: local processes or a Dask cluster (give one)."""

    jobs: int | None = Field(None, description="Split the runs over this many local processes.")
    dask: str | None = Field(None, description="Run the batches on this Dask scheduler, e.g. tcp://host:8786.")

    @model_validator(mode="before")
    @classmethod
    def _one(cls, v: Any) -> Any:
        if not isinstance(v, dict) or any(k not in ("jobs", "dask") for k in v) or len(v) > 1:
            raise _fail(f"{show(v)} must be {{jobs: N}} or {{dask: ADDRESS}}")
        return v

    @field_validator("jobs", mode="before")
    @classmethod
    def _jobs(cls, v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise _fail(f"{show(v)} must be a whole number >= 1")
        return v

    @field_validator("dask", mode="before")
    @classmethod
    def _dask(cls, v: Any) -> Any:
        if not isinstance(v, str) or not v:
            raise _fail(f"{show(v)} must be a scheduler address, e.g. tcp://host:8786")
        return v


# ----------------------------------------------------------------------------- friction

#: Descriptions of the friction models' parameters (units; defaults come from nestedctl.friction).
FRICTION_DOCS: dict[str, str] = {
    "alpha": "viscous coefficient (N s/m per unit mass); empty: the plant's alpha",
    "Fc": "Coulomb level Fc (N)",
    "Fs": "static (breakaway) level Fs (N), >= Fc",
    "vs": "Stribeck velocity vs (m/s)",
    "delta": "Stribeck shape exponent delta",
    "sigma": "viscous coefficient sigma (N s/m); empty: the plant's alpha",
    "sign": "treatment of sgn(v): tanh (smooth, scale v_eps), karnopp (stick band dv), sat (linear ramp "
            "clip(v/dv, -1, 1)), exact",
    "v_eps": "velocity scale of the tanh sign (m/s)",
    "dv": "zero-velocity band of the Karnopp sign, or half-width of the sat sign's ramp (m/s)",
    "v": "velocities of the table's points (m/s), strictly increasing",
    "F": "forces of the table's points (N)",
    "file": "CSV file with columns v,F (relative to the spec's folder), instead of v and F",
    "sigma0": "LuGre bristle stiffness sigma0 (N/m)",
    "sigma1": "LuGre bristle damping sigma1 (N s/m)",
    "sigma2": "LuGre viscous coefficient sigma2 (N s/m); empty: the plant's alpha",
}
FRICTION_WHERE = "plant.friction"


class _FrictionBase(_Strict):
    """Shared validation of a friction model section (its class is made from the dataclass)."""

    kind: ClassVar[str] = ""

    @model_validator(mode="before")
    @classmethod
    def _table_file(cls, v: Any, info: ValidationInfo) -> Any:
        if cls.kind != "table" or not isinstance(v, dict) or "file" not in v:
            return v
        from nestedctl.friction import Table

        if "v" in v or "F" in v:
            raise _fail_lines([f"{FRICTION_WHERE}: give the curve either as v and F or as file, not both"])
        file = v["file"]
        if not isinstance(file, str) or not file:
            raise _fail_lines([f"{FRICTION_WHERE}.file: {show(file)} must be the path of a CSV file"])
        problem = path_problem(file)
        if problem:
            raise _fail_lines([f"{FRICTION_WHERE}.file: {problem}"])
        path = Path(file)
        base = (info.context or {}).get("base")
        if not path.is_absolute() and base is not None:
            path = Path(base) / path
        from nestedctl.files import read_text

        try:
            read_text(path, f"{FRICTION_WHERE}.file: {str(path)!r}")  # a regular UTF-8 file of at most 10 MB
            pts, forces = Table.read_csv(path, FRICTION_WHERE)
        except ConfigError as exc:
            raise _fail_lines(exc.errors) from None
        return {**v, "v": list(pts), "F": list(forces)}

    @model_validator(mode="after")
    def _physical(self) -> _FrictionBase:
        """Each value, with the others at their first values, through the model's own checks."""
        from nestedctl.friction import make_model

        listed: dict[str, list[Any]] = {}
        for k in self.model_fields_set | ({"v", "F"} & set(type(self).model_fields)):
            val = getattr(self, k)
            if k in ("model", "file") or (val is None and k in ("v", "F")):
                continue
            if k in ("v", "F"):
                listed[k] = [tuple(val)]
            elif not isinstance(val, DISTRIBUTION_TYPES):
                listed[k] = list(val) if isinstance(val, list) else [val]
        first = {k: v[0] for k, v in listed.items()}
        errors: list[str] = []
        for key in sorted(listed, key=list(type(self).model_fields).index):
            for val in dict.fromkeys(listed[key]):
                try:
                    make_model(self.kind, first | {key: val}, FRICTION_WHERE)
                except ConfigError as exc:
                    errors.extend(e for e in exc.errors if e not in errors)
                    break
        if errors:
            raise _fail_lines(errors)
        return self


def _friction_class(name: str, cls: type) -> type[_FrictionBase]:
    from nestedctl.friction import SIGN_CODES

    fields: dict[str, Any] = {"model": (Literal[name], Field(description=f"the friction model: {name}"))}
    numeric: list[str] = []
    nullables: set[str] = set()
    for f in dataclasses.fields(cls):
        if not f.repr:
            continue
        doc = FRICTION_DOCS.get(f.name, f.name)
        default = f.default
        if f.name == "sign":
            signs = tuple(SIGN_CODES)
            fields[f.name] = (Literal[signs] | list[Literal[signs]],  # type: ignore[valid-type]
                              Field(default, description=f"{doc}. Default {default}."))
        elif f.name in ("v", "F"):
            fields[f.name] = (list[float] | None, Field(None, description=doc))
        elif f.name == "file":
            fields[f.name] = (str | None, Field(None, description=doc))
        else:
            shown = "empty" if default is None else f"{default:g}"
            nullable = default is None or "None" in str(f.type)  # e.g. sigma: null takes the plant's alpha
            fields[f.name] = (SweepableOrNone if nullable else Sweepable,
                              Field(default, description=f"{doc}. Default {shown}."))
            numeric.append(f.name)
            if nullable:
                nullables.add(f.name)

    def _numbers(c: type, v: Any, info: ValidationInfo) -> Any:
        return sweepable(v, "any", nullable=info.field_name in nullables)

    def _sign(c: type, v: Any) -> Any:
        signs = v if isinstance(v, list) else [v]
        if not signs:
            raise _fail(f"{show(v)} must be one of {', '.join(SIGN_CODES)}")
        for one in signs:
            _name(one, tuple(SIGN_CODES), "")
        _distinct(signs)
        return v

    def _points(c: type, v: Any, info: ValidationInfo) -> Any:
        try:
            if not isinstance(v, list):
                raise _fail("")
            return [finite(x) for x in v]
        except PydanticCustomError:
            raise _fail("must be a list of finite numbers") from None

    validators: dict[str, Any] = {}
    if numeric:
        validators["_numbers"] = field_validator(*numeric, mode="before")(classmethod(_numbers))
    if "sign" in fields:
        validators["_sign"] = field_validator("sign", mode="before")(classmethod(_sign))
    if "v" in fields:
        validators["_points"] = field_validator("v", "F", mode="before")(classmethod(_points))
    title = "".join(p.capitalize() for p in name.split("-"))
    model: type[_FrictionBase] = create_model(
        f"{title}Friction", __base__=_FrictionBase, __doc__=(cls.__doc__ or name).strip().split("\n")[0],
        __validators__=validators, **fields)
    model.kind = name
    return model


def _friction_models() -> dict[str, type[_FrictionBase]]:
    from nestedctl.friction import MODELS

    return {name: _friction_class(name, cls) for name, cls in MODELS.items()}


FRICTION_MODELS = _friction_models()
if TYPE_CHECKING:
    Friction = _FrictionBase
else:
    Friction = Annotated[functools.reduce(operator.or_, FRICTION_MODELS.values()), Field(discriminator="model")]
Plant.model_rebuild()


# ----------------------------------------------------------------------------- the spec

#: Largest number of runs one spec may hold (memory: about 2 kB of records a run).
MAX_RUNS = 2_000_000
#: Memory a run's records take while a sweep runs (tracemalloc on the 20,000-run robustness study
#: measured a 1.4 kB peak per run; 2 kB leaves a margin).
BYTES_PER_RUN = 2_000


#: The folder relative friction files are read from, while a document is validated.
_BASE: ContextVar[Path | None] = ContextVar("nestedctl_spec_base", default=None)


class Spec(_Strict):
    """An experiment spec: the plant, the design model, the controllers, the reference, the runs.

    Every key is optional; the defaults are the paper's experiment (Table II with the linear
    plant unless a friction curve is given). Build one from YAML with :meth:`from_yaml`, or in
    Python with the sections as mappings or models::

        Spec(plant={"friction": {"model": "stribeck"}}, reference={"freqs": [0.5, 1.0]})

    Invalid input raises :class:`nestedctl.errors.ConfigError`, one line per problem.
    """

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
            self.__pydantic_validator__.validate_python(data, self_instance=self, context={"base": _BASE.get()})
        except ValidationError as exc:
            raise ConfigError(format_errors(exc)) from None

    @classmethod
    def validate_document(cls, data: dict[str, Any], base: Path | None = None) -> Spec:
        """Validate a spec mapping (a relative friction ``file`` is read from ``base``)."""
        bad = [k for k in data if not isinstance(k, str)]
        if bad:
            raise ConfigError(f"{show(bad[0])}: unknown key (allowed: {', '.join(cls.model_fields)})")
        token = _BASE.set(base)
        try:
            return cls(**data)
        finally:
            _BASE.reset(token)

    @classmethod
    def from_yaml(cls, path: str | Path) -> Spec:
        """Read and validate a YAML spec file (see :func:`nestedctl.spec.read_yaml`)."""
        from nestedctl.spec import read_yaml

        p = Path(path)
        spec = cls.validate_document(read_yaml(p), base=p.parent)
        spec._source = p
        return spec

    @field_validator("name", mode="before")
    @classmethod
    def _name(cls, v: Any) -> Any:
        if v is None:
            return v
        problem = name_problem(v)
        if problem:
            raise _fail(problem)
        return v

    @field_validator("description", mode="before")
    @classmethod
    def _description(cls, v: Any) -> Any:
        if not isinstance(v, str):
            raise _fail("must be text")
        return v

    @field_validator("plant", "model", "design", "reference", "simulation", "outputs", "controller", "actuator",
                     "sensors", mode="before")
    @classmethod
    def _section(cls, v: Any) -> Any:
        if v is None:
            return {}
        if not isinstance(v, (dict, BaseModel)):
            raise _fail(f"must be a mapping, got {show(v)}")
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
            raise _fail_lines(lines)
        return v

    @field_validator("systems", mode="before")
    @classmethod
    def _systems(cls, v: Any) -> Any:
        raw = v if isinstance(v, list) else [v]
        if not raw:
            raise _fail("an empty list; choose from " + ", ".join(SYSTEMS))
        for s in raw:
            _name(s, SYSTEMS, "a system")
        if len(set(raw)) != len(raw):
            raise _fail(f"{show(raw)} lists a system twice")
        return raw

    @field_validator("samples", mode="before")
    @classmethod
    def _samples(cls, v: Any) -> Any:
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise _fail(f"{show(v)} must be a whole number >= 1")
        return v

    @field_validator("seed", mode="before")
    @classmethod
    def _seed(cls, v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
            raise _fail(f"{show(v)} must be a whole number >= 0 (and below 2**63)")
        return v

    @model_validator(mode="after")
    def _draws(self) -> Spec:
        drawn = self.drawn()
        if drawn and self.samples is None:
            raise _fail_lines([f"samples: required when a parameter is drawn from a distribution ({drawn[0]})"])
        if self.samples is not None and not drawn and "samples" in self.model_fields_set:
            raise _fail_lines(["samples: given, but no parameter is drawn from a distribution"])
        n = self.n_runs
        if n > MAX_RUNS:  # counted from the lists and samples: nothing has been drawn or built
            raise _fail_lines([too_many_runs(n)])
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
            raise _fail_lines(lines)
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


def hardware_errors(periods: Sequence[float | None], steps: Sequence[float], f_res: Sequence[float]) -> list[str]:
    """One line per problem of the rig's keys: a sample period that is not a whole number of steps, a
    belt resonance the step cannot resolve (keys that need a sampled controller: :func:`idle_keys`)."""
    lines: list[str] = []
    for T in periods:
        for h in steps:
            if T is not None and (h * (1 - 1e-9) > T or abs(T / h - round(T / h)) > 1e-6):
                line = (f"controller.sample_period: {T:g} s is not a whole number of simulation steps "
                        f"({h:g} s)")
                if line not in lines:
                    lines.append(line)
    for f in f_res:
        for h in steps:
            need = 1.0 / (STEPS_PER_RESONANCE * f)
            if h > need * (1 + 1e-9):
                line = (f"plant.belt.f_res: the step {h:g} s cannot resolve a {f:g} Hz resonance "
                        f"(simulation.step <= {need:.3g} s: {STEPS_PER_RESONANCE} steps a period)")
                if line not in lines:
                    lines.append(line)
    return lines


#: What the keys of a sampled controller's rig need (:func:`idle_keys`).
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


def count_text(n: float) -> str:
    """A count for a message: 24,000 or, when huge, 9.6e+08."""
    try:
        return f"{int(n):,}" if n < 1e9 else f"{float(n):.3g}"
    except OverflowError:
        return "more than 1e308"


def too_many_runs(n: int) -> str:
    try:
        gb = f"about {n * BYTES_PER_RUN / 1e9:,.0f} GB"
    except OverflowError:
        gb = "more memory than exists"
    return (f"the spec resolves to {count_text(n)} runs ({gb} of run records in memory), more than the "
            f"{MAX_RUNS:,} one sweep may hold; split the sweep")


def _plain_message(e: Any) -> str:
    """A pydantic error in nestedctl's words."""
    t, v = e["type"], e.get("input")
    if t in ("nestedctl",):
        return str(e["ctx"]["msg"])
    if t in ("model_type", "model_attributes_type", "dict_type"):
        return f"must be a mapping, got {show(v)}"
    if t.startswith("bool"):
        return f"{show(v)} must be true or false"
    if t.startswith("int"):
        return f"{show(v)} must be a whole number"
    if t.startswith("float") or t == "finite_number":
        return f"{show(v)} must be a finite number"
    if t.startswith("greater_than"):
        return f"{show(v)} must be {'>' if t == 'greater_than' else '>='} {e['ctx'].get('gt', e['ctx'].get('ge'))}"
    if t.startswith("string"):
        return f"{show(v)} must be text"
    if t == "missing":
        return "missing"
    if t == "literal_error":
        return f"{show(v)} must be one of {e['ctx']['expected'].replace(' or ', ', ')}".replace("'", "")
    if t in ("list_type", "tuple_type"):
        return f"{show(v)} must be a list"
    return str(e["msg"]).lower()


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
            lines = [f"{path}: {_plain_message(e)}" if path else _plain_message(e)]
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
        if all(isinstance(a, type) and issubclass(a, _FrictionBase) for a in members):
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
