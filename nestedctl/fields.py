"""The field types of a spec and their checks: numbers of a kind, sweepable values (a value, a list of
distinct values or a distribution), choices among names, paths and folder names, and the texts of values
in messages (:func:`show`, :func:`count_text`).

Each check raises a validation error in nestedctl's words (:func:`fail`: one message, which the
translator, :func:`nestedctl.schema.format_errors`, prefixes with the field's path; :func:`fail_lines`:
whole lines that carry their own paths). No check reads a file.
"""

from __future__ import annotations

import math
import os
import reprlib
from collections.abc import Sequence
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from nestedctl.rules import KIND_WORDS, outside

#: The longest ``name`` (bytes): a file name may have 255, and the staging folders
#: (``.NAME.partial-PID-XXXXXXXX``) and fit-friction's ``NAME-fit`` add to it.
MAX_NAME_BYTES = 200
#: Longest path component and path (bytes) of the usual file systems (NAME_MAX, PATH_MAX).
MAX_COMPONENT_BYTES = 255
MAX_PATH_BYTES = 4096


def fail(msg: str, sub: str = "") -> PydanticCustomError:
    """A validation error whose text is ``msg``; the translator prefixes the field path (and ``.sub``)."""
    return PydanticCustomError("nestedctl", "{msg}", {"msg": msg, "sub": sub})


def fail_lines(lines: Sequence[str]) -> PydanticCustomError:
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
        raise fail(f"{show(v)} must be a finite number")
    try:
        x = float(v)
    except OverflowError:
        raise fail(f"{show(v)} must be a finite number (it is beyond double precision)") from None
    if not math.isfinite(x):
        raise fail(f"{show(v)} must be a finite number")
    return x


Kind = Literal["any", "pos", "nonneg", "unit", "ratio"]


def scalar(v: Any, kind: Kind, nullable: bool = False) -> float | None:
    """One number of the given kind: ``pos`` (> 0), ``nonneg`` (>= 0), ``unit`` (0 <= x <= 1),
    ``ratio`` (0 < x < 1) or ``any`` (finite): :func:`nestedctl.rules.outside`, which checks drawn values too."""
    if v is None and nullable:
        return None
    x = finite(v)
    if kind != "any" and outside(x, kind):
        raise fail(f"{show(v)} must be {KIND_WORDS[kind]}")
    return x


def seed(v: Any) -> int:
    """A random seed: a whole number >= 0 below 2**63."""
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
        raise fail(f"{show(v)} must be a whole number >= 0 (and below 2**63)")
    return v


def count(v: Any) -> int:
    """A whole number >= 1 (processes, samples, steps between records)."""
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise fail(f"{show(v)} must be a whole number >= 1")
    return v


# ----------------------------------------------------------------------------- distributions

class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Uniform(Strict):
    """Uniform on [low, high)."""

    distribution: Literal["uniform"] = Field(description="uniform on [low, high)")
    low: float = Field(description="lower bound")
    high: float = Field(description="upper bound (> low)")

    @model_validator(mode="after")
    def _order(self) -> Uniform:
        if not self.low < self.high:
            raise fail(f"uniform low {self.low:g} must be smaller than high {self.high:g}")
        return self


class Normal(Strict):
    """Normal (Gaussian) with mean and standard deviation."""

    distribution: Literal["normal"] = Field(description="normal with mean and std")
    mean: float = Field(description="mean")
    std: float = Field(ge=0, description="standard deviation (>= 0)")


class LogNormal(Strict):
    """Log-normal: median times exp(sigma N(0, 1))."""

    distribution: Literal["lognormal"] = Field(description="median exp(sigma N(0, 1))")
    median: float = Field(gt=0, description="median (> 0)")
    sigma: float = Field(ge=0, description="standard deviation of the logarithm (>= 0)")


Distribution = Uniform | Normal | LogNormal
#: The distribution models, for isinstance checks.
DISTRIBUTION_TYPES = (Uniform, Normal, LogNormal)
DISTRIBUTIONS: dict[str, type[Strict]] = {"uniform": Uniform, "normal": Normal, "lognormal": LogNormal}


def distribution(raw: dict[str, Any]) -> Distribution:
    """Validate a distribution mapping, with the first problem as one message."""
    name = raw.get("distribution")
    if not isinstance(name, str) or name not in DISTRIBUTIONS:
        raise fail(f"{show(name)} must be one of {', '.join(DISTRIBUTIONS)}", "distribution")
    cls = DISTRIBUTIONS[name]
    keys = [k for k in cls.model_fields if k != "distribution"]
    bad = [k for k in raw if not isinstance(k, str) or k not in cls.model_fields]
    if bad:
        key = bad[0] if isinstance(bad[0], str) and len(bad[0]) <= 60 else show(bad[0])
        raise fail(f"unknown key for a {name} distribution (allowed: {', '.join(keys)})", key)
    for k in keys:
        if k not in raw:
            raise fail(f"missing; a {name} distribution needs {' and '.join(keys)}", k)
        try:
            finite(raw[k])
        except PydanticCustomError as exc:
            raise fail(str(exc), k) from None
    lower = {"std": (0.0, ">="), "sigma": (0.0, ">="), "median": (0.0, ">")}
    for k in keys:
        if k in lower and (raw[k] < 0 or (lower[k][1] == ">" and raw[k] <= 0)):
            raise fail(f"{raw[k]:g} must be {lower[k][1]} 0", k)
    try:
        out: Distribution = TypeAdapter(cls).validate_python(raw)  # type: ignore[assignment]
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        raise fail(first["ctx"]["msg"] if first["type"] == "nestedctl" else plain_message(first)) from None
    return out


Sweepable = float | list[float] | Distribution
SweepableOrNone = float | list[float] | Distribution | None


def sweepable(v: Any, kind: Kind, nullable: bool = False) -> Any:
    """A value, a list of distinct values, or a distribution; the message names the bad one."""
    if isinstance(v, dict):
        return distribution(v)
    if isinstance(v, list):
        if not v:
            raise fail("an empty list; give a value or a list of values")
        out = [scalar(x, kind) for x in v]  # a list holds numbers (null is not a value to sweep)
        distinct(out)
        return out
    return scalar(v, kind, nullable)


def distinct(values: Sequence[Any]) -> None:
    """A swept list must not list a value twice (it would give duplicate rows)."""
    seen: list[Any] = []
    for v in values:
        if v in seen:
            raise fail(f"lists {v:g} twice; each swept value must differ" if isinstance(v, float) else
                        f"lists {show(v)} twice; each swept value must differ")
        seen.append(v)


def values_of(v: Any) -> list[float]:
    """The listed values of a validated sweepable field ([] for a distribution or None)."""
    if v is None or isinstance(v, DISTRIBUTION_TYPES):
        return []
    return [float(x) for x in (v if isinstance(v, list) else [v])]


def pick(v: Any, allowed: Sequence[str], what: str) -> str:
    if not isinstance(v, str) or v not in allowed:  # (a list or mapping is no name)
        raise fail(f"{show(v)} must be one of {', '.join(allowed)}" if what == "" else
                    f"{show(v)} is not {what}; choose from {', '.join(allowed)}")
    return v


def one_or_list(schema: dict[str, Any]) -> None:
    """The JSON Schema of a list field whose validator also takes a single item (``freqs: 0.5``,
    ``systems: standard``): an item or a list of items, as the tool reads it."""
    items = schema.pop("items")
    del schema["type"]
    schema["anyOf"] = [items, {"items": items, "type": "array"}]


# ----------------------------------------------------------------------------- choices

Choice = str | list[str]


def choice(v: Any, allowed: Sequence[str], what: str) -> Any:
    """One of ``allowed``, or a list of distinct ones (swept)."""
    if isinstance(v, list):
        if not v:
            raise fail(f"an empty list; choose from {', '.join(allowed)}")
        for x in v:
            pick(x, allowed, what)
        distinct(v)
        return v
    return pick(v, allowed, what)


def choices_of(v: Any) -> list[Any]:
    return list(v) if isinstance(v, list) else [v]


def count_text(n: float) -> str:
    """A count for a message: 24,000 or, when huge, 9.6e+08."""
    try:
        return f"{int(n):,}" if n < 1e9 else f"{float(n):.3g}"
    except OverflowError:
        return "more than 1e308"


def plain_message(e: Any) -> str:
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
