"""Experiment specs: YAML -> validated :class:`Spec` -> list of runs.

The schema (every key optional; defaults are the paper's values)::

    name: table2                  # results go to <outputs.dir>/<name>/ (default: file stem)
    description: free text
    plant:                        # the simulated plant  x2' = -F(x2) + beta u
      alpha: 1.3                  # viscous coefficient (1/s) of friction models without their own
      beta: 1.3                   # input gain (m/s^2 per V)
      friction:                   # F(v); see nestedctl.friction
        model: stribeck           # viscous | coulomb-viscous | stribeck | table | lugre
        Fc: 0.3                   # ... that model's parameters
    model:                        # the linear design model (default: the plant's alpha, beta)
      alpha: 1.3
      beta: 1.3
    design:
      ts: 1.0                     # outer (position) loop settling time Ts (s)
      tsv: 0.25                   # inner (velocity) loop Tsv (s), or tsv_ratio (Tsv / Ts, default 1/4)
      tso: 0.0833                 # observer Tso (s), or tso_ratio (Tso / Tsv, default 1/3)
      poles: table                # Bessel poles: table (the paper's Table I) | generated
    reference:
      amplitude: 0.05             # m
      freqs: [0.2, 0.5, 0.8, 1.0, 1.5, 2.0]   # Hz
    systems: [standard, nested-measured, nested-observer, nested-reduced]
    simulation:
      step: 2.0e-4                # fixed RK4 step (s)
      duration: null              # s; default max(8, 3 Ts + 2/f) per frequency
      record_every: 10            # time-series decimation (steps), for simulate/--timeseries
    outputs:
      dir: results                # parent folder of <name>/
      compare: null               # a published table to compare with: table2 | table3 | file.csv
      timeseries: false           # sweep: also write every run's series and plot

``plant.alpha`` is the plant's viscous coefficient only under a friction model that has none of its
own (:data:`VISCOUS_PARAMETER`): ``viscous`` without ``alpha``, ``lugre`` without ``sigma2``,
``stribeck`` / ``coulomb-viscous`` with ``sigma: null`` (their default sigma is 1.31); ``table`` gives
the whole curve. It is also the default of ``model.alpha``. A spec that sweeps or draws
``plant.alpha`` under a model with its own viscous term is refused, naming the parameter to vary.

Any scalar number may be given as a list to sweep it (``design.tsv: [0.15, 0.25, 0.4]``,
``plant.friction.Fc: [0.2, 0.3]``); the runs are the product of all lists, the systems
and the frequencies, each labelled by the values that vary (a list must not repeat a value).

Limits, checked before anything is drawn, built or run: a spec file is a regular UTF-8 file of
at most :data:`MAX_FILE_BYTES` whose YAML expands to at most :data:`MAX_YAML_NODES` nodes; at most
:data:`MAX_RUNS` runs and :data:`MAX_STEPS_PER_RUN` steps a run; at most :data:`RUN_STEP_BUDGET`
run-steps unless forced (``--force``); ``name`` a plain folder name of at most
:data:`MAX_NAME_BYTES` bytes; ``reference.amplitude`` at most :data:`MAX_AMPLITUDE` m; the
design within the range of :func:`nestedctl.design.design_range_problems`.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import reprlib
import stat
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nestedctl.design import (
    PAPER_ALPHA,
    PAPER_BETA,
    PAPER_TS,
    PAPER_TSO_RATIO,
    PAPER_TSV_RATIO,
    NestedDesign,
    TrackingDesign,
    design_range_problems,
    nested_design,
    standard_design,
)
from nestedctl.errors import ConfigError, DesignError
from nestedctl.friction import MODELS, PARAMETERS, SIGN_CODES, FrictionModel, Table, make_model
from nestedctl.loops import ARCHITECTURES
from nestedctl.simulate import DEFAULT_STEP, MIN_DURATION, SETTLE_FACTOR, Run, default_duration

PAPER_FREQS = (0.2, 0.5, 0.8, 1.0, 1.5, 2.0)
PAPER_AMPLITUDE = 0.05
POLE_SOURCES = ("table", "generated")
#: A sweep beyond this many runs is refused (memory and time); split it.
MAX_RUNS = 2_000_000
#: Memory a run's records take while a sweep runs (run, result, table row): tracemalloc on the
#: 20,000-run robustness study measured a 1.4 kB peak per run; 2 kB leaves a margin.
BYTES_PER_RUN = 2_000
#: Total work a spec may ask for without ``--force``: runs x steps ("run-steps"). At the engine's
#: measured rate (:data:`ENGINE_RATE`, the README's Monte Carlo benchmark on 2 cores) this is
#: about half an hour.
RUN_STEP_BUDGET = 2e10
#: Engine throughput used for time estimates (run-steps per second).
ENGINE_RATE = 11e6
#: One run may take at most this many steps, --force or not (a step count must stay exact in
#: double precision and an int64 kernel counter; 1e12 steps is a day of one core).
MAX_STEPS_PER_RUN = 1e12
#: A spec file (YAML) or a table file (CSV) larger than this is refused.
MAX_FILE_BYTES = 10_000_000
#: A YAML document may expand (through aliases) to at most this many nodes ("billion laughs").
MAX_YAML_NODES = 1_000_000
#: The longest ``name`` (bytes): a file name may have 255, and the staging folders
#: (``.NAME.partial-XXXXXXXX``) and fit-friction's ``NAME-fit`` add to it.
MAX_NAME_BYTES = 200
#: Longest path component and path (bytes) of the usual file systems (NAME_MAX, PATH_MAX).
MAX_COMPONENT_BYTES = 255
MAX_PATH_BYTES = 4096
#: Time series a command may hold in memory (bytes; 6 channels of 8 bytes per recorded sample).
MAX_SERIES_BYTES = 5e8
SERIES_BYTES_PER_SAMPLE = 6 * 8
#: Largest reference amplitude (m): the cart of the paper moves 0.05 m; beyond a kilometre the
#: states leave the engine's divergence bound (1e6) for reasons that have nothing to do with the loop.
MAX_AMPLITUDE = 1e3

# sweepable scalar fields: path -> (default, kind); kind "pos" (> 0), "ratio" (0 < x < 1)
SCALARS: dict[str, tuple[float | None, str]] = {
    "plant.alpha": (PAPER_ALPHA, "pos"),
    "plant.beta": (PAPER_BETA, "pos"),
    "model.alpha": (None, "pos"),
    "model.beta": (None, "pos"),
    "design.ts": (PAPER_TS, "pos"),
    "design.tsv": (None, "pos"),
    "design.tsv_ratio": (None, "ratio"),
    "design.tso": (None, "pos"),
    "design.tso_ratio": (None, "ratio"),
    "reference.amplitude": (PAPER_AMPLITUDE, "pos"),
    "simulation.step": (DEFAULT_STEP, "pos"),
    "simulation.duration": (None, "pos"),
}
SECTIONS: dict[str, tuple[str, ...]] = {
    "plant": ("alpha", "beta", "friction"),
    "model": ("alpha", "beta"),
    "design": ("ts", "tsv", "tsv_ratio", "tso", "tso_ratio", "poles"),
    "reference": ("amplitude", "freqs"),
    "simulation": ("step", "duration", "record_every"),
    "outputs": ("dir", "compare", "timeseries"),
}
TOP_KEYS = ("name", "description", *SECTIONS, "systems", "samples", "seed", "executor")


@dataclass(frozen=True)
class Spec:
    """A validated experiment spec. ``values`` maps each sweepable path to its value(s)."""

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
        return self.sub_points(("simulation.step", "simulation.duration", "design.ts"))

    def run_steps(self, freqs: tuple[float, ...] | None = None, systems: tuple[str, ...] | None = None) -> float:
        """Total work: the sum over the runs of their steps ("run-steps"), optionally for a
        selection of the frequencies and systems."""
        freqs = self.freqs if freqs is None else freqs
        total = 0.0
        for point, weight in self.step_points():
            total += weight * sum(_run_length(point, f)[1] for f in freqs)
        return total * len(self.systems if systems is None else systems)

    def estimate(self) -> str:
        """Runs, run-steps and the time they take at the engine's rate, in words."""
        work = self.run_steps()
        return (f"{count_text(self.n_runs)} run{'' if self.n_runs == 1 else 's'}, {count_text(work)} run-steps: about "
                f"{duration_text(work / ENGINE_RATE)} of simulation at {ENGINE_RATE / 1e6:g} M run-steps/s "
                f"(the budget without --force: {RUN_STEP_BUDGET:.0e} run-steps)")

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


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_finite(x: Any) -> bool:
    """A number (not a bool) that is finite as a float (a 400-digit integer is not)."""
    if not _is_num(x):
        return False
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxdict = 3, 6, 6, 4
_REPR.maxstring, _REPR.maxlong, _REPR.maxother = 60, 40, 60


def show(value: Any) -> str:
    """A value for a message: its repr, shortened (no 400-digit numbers, no expanded aliases)."""
    return _REPR.repr(value)


def _key(k: Any) -> str:
    """A mapping key for a field path: as written if it is short text, else shortened."""
    return k if isinstance(k, str) and len(k) <= 60 else show(k)


def _choice(value: Any, options: Any) -> bool:
    """``value`` is one of the (string) ``options``; False for unhashable values (lists, mappings)."""
    return isinstance(value, str) and value in options


def count_text(n: float) -> str:
    """A count for a message: 24,000 or, when huge, 9.6e+08."""
    try:
        return f"{int(n):,}" if n < 1e9 else f"{float(n):.3g}"
    except OverflowError:
        return "more than 1e308"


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


DISTRIBUTIONS: dict[str, tuple[str, str]] = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "lognormal": ("median", "sigma"),
}


def _draw(errors: list[str], path: str, raw: dict[str, Any], samples: int | None, seed: int) -> tuple[float, ...]:
    """Validate a distribution and draw ``samples`` values; the stream depends on (seed, path) only."""
    name = raw.get("distribution")
    if not isinstance(name, str) or name not in DISTRIBUTIONS:
        errors.append(f"{path}.distribution: {show(name)} must be one of {', '.join(DISTRIBUTIONS)}")
        return ()
    a_key, b_key = DISTRIBUTIONS[name]
    bad = [k for k in raw if k not in ("distribution", a_key, b_key)]
    if bad:
        errors.append(f"{path}.{_key(bad[0])}: unknown key for a {name} distribution (allowed: {a_key}, {b_key})")
        return ()
    a, b = raw.get(a_key), raw.get(b_key)
    for k, v in ((a_key, a), (b_key, b)):
        if not _is_finite(v):
            errors.append(f"{path}.{k}: {show(v)} must be a finite number")
            return ()
    assert a is not None and b is not None
    if name == "uniform" and not a < b:
        errors.append(f"{path}: uniform low {a:g} must be smaller than high {b:g}")
        return ()
    if name in ("normal", "lognormal") and b < 0:
        errors.append(f"{path}.{b_key}: {b:g} must be >= 0")
        return ()
    if name == "lognormal" and a <= 0:
        errors.append(f"{path}.median: {a:g} must be > 0")
        return ()
    if samples is None:
        errors.append(f"samples: required when a parameter is drawn from a distribution ({path})")
        return ()
    rng = np.random.default_rng([seed, zlib.crc32(path.encode())])
    if name == "uniform":
        x = rng.uniform(a, b, samples)
    elif name == "normal":
        x = rng.normal(a, b, samples)
    else:
        x = a * np.exp(rng.normal(0.0, b, samples))
    return tuple(float(v) for v in x)


def _scalar_values(errors: list[str], path: str, raw: Any, kind: str, nullable: bool,
                   samples: int | None = None, seed: int = 0, random: list[str] | None = None) -> tuple[Any, ...]:
    if isinstance(raw, dict) and random is not None:
        drawn = _draw(errors, path, raw, samples, seed)
        random.append(path)
        for i, v in enumerate(drawn):
            if (kind == "pos" and v <= 0) or (kind == "ratio" and not 0 < v < 1):
                allowed = "> 0" if kind == "pos" else "between 0 and 1"
                errors.append(f"{path}: the {raw['distribution']} distribution drew {v:.4g} (sample {i}), but it "
                              f"must be {allowed}; choose a narrower (or lognormal) distribution")
                return ()
        return drawn
    vals = raw if isinstance(raw, list) else [raw]
    if isinstance(raw, list) and not raw:
        errors.append(f"{path}: an empty list; give a value or a list of values")
        return ()
    out: list[Any] = []
    for v in vals:
        if v is None and nullable:
            out.append(None)
            continue
        if not _is_finite(v):
            errors.append(f"{path}: {show(v)} must be a finite number")
        elif kind == "pos" and v <= 0:
            errors.append(f"{path}: {show(v)} must be > 0")
        elif kind == "ratio" and not 0 < v < 1:
            errors.append(f"{path}: {show(v)} must be between 0 and 1 (exclusive)")
        else:
            out.append(float(v))
    _check_distinct(errors, path, out)
    return tuple(out)


def _check_distinct(errors: list[str], path: str, values: list[Any]) -> None:
    """A swept list must not list a value twice (it would give duplicate rows)."""
    seen: list[Any] = []
    for v in values:
        if v in seen:
            shown = f"{v:g}" if isinstance(v, float) else show(v)
            errors.append(f"{path}: lists {shown} twice; each swept value must differ")
            return
        seen.append(v)


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, also reading ``1e-3`` and ``1.0e4`` as numbers (YAML 1.2 does; 1.1 reads
    them as strings, a classic trap for step sizes and stiffnesses)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def check_file(path: Path, label: str) -> int:
    """Check that ``path`` names a regular file of at most :data:`MAX_FILE_BYTES` before opening it
    (a FIFO would block forever, ``/dev/zero`` would fill the memory); return its size.
    Raise :class:`ConfigError` as ``<label>: <what is wrong>``."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise ConfigError(f"{label}: no such file") from None
    except ValueError:  # embedded NUL byte
        raise ConfigError(f"{label}: not a usable file name (it holds a NUL byte)") from None
    except OSError as exc:
        raise ConfigError(f"{label}: cannot read: {exc.strerror}") from None
    if stat.S_ISDIR(info.st_mode):
        raise ConfigError(f"{label}: is a folder, not a file")
    if not stat.S_ISREG(info.st_mode):
        kind = "a FIFO" if stat.S_ISFIFO(info.st_mode) else \
            "a device" if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode) else "not a regular file"
        raise ConfigError(f"{label}: is {kind}, not a regular file; give a file")
    if info.st_size > MAX_FILE_BYTES:
        raise ConfigError(f"{label}: is {info.st_size / 1e6:.1f} MB, more than the {MAX_FILE_BYTES / 1e6:g} MB "
                          "a spec or table file may be")
    return int(info.st_size)


def read_text(path: Path, label: str) -> str:
    """The text of a regular UTF-8 file of at most :data:`MAX_FILE_BYTES` (see :func:`check_file`)."""
    check_file(path, label)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise ConfigError(f"{label}: cannot read: {exc.strerror}") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):  # replaced since the check
            raise ConfigError(f"{label}: is not a regular file; give a file")
        data = fh.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(f"{label}: is more than the {MAX_FILE_BYTES / 1e6:g} MB a spec or table file may be")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        bad = f"byte 0x{data[exc.start]:02x} at position {exc.start}"
        raise ConfigError(f"{label}: is not UTF-8 text ({bad})") from None


def _expanded_nodes(root: yaml.Node) -> int | None:
    """How many nodes the document has once every alias is expanded, without expanding it
    (each node's count is memoized); ``None`` if an alias refers to a node that contains it."""
    size: dict[int, int] = {}
    visiting: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]

    def children(node: yaml.Node) -> list[yaml.Node]:
        if isinstance(node, yaml.SequenceNode):
            return list(node.value)
        if isinstance(node, yaml.MappingNode):
            return [n for pair in node.value for n in pair]
        return []

    while stack:
        node, finished = stack.pop()
        nid = id(node)
        if finished:
            size[nid] = min(1 + sum(size[id(c)] for c in children(node)), MAX_YAML_NODES + 1)
            visiting.discard(nid)
            continue
        if nid in size:
            continue
        if nid in visiting:
            return None
        visiting.add(nid)
        stack.append((node, True))
        stack.extend((c, False) for c in children(node) if id(c) not in size)
    return size[id(root)]


def load_yaml(text: str, where: str) -> Any:
    """Parse YAML with :class:`_Loader`, refusing documents that expand (through aliases) beyond
    :data:`MAX_YAML_NODES` nodes or refer to themselves."""
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        n = _expanded_nodes(node)
        if n is None:
            raise ConfigError(f"{where}: a YAML alias refers to a node that contains it (a recursive document)")
        if n > MAX_YAML_NODES:
            raise ConfigError(f"{where}: the document expands (through YAML aliases) to more than "
                              f"{MAX_YAML_NODES:,} values, more than a spec may hold")
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{where}: not valid YAML{at}: {problem}") from None
    except RecursionError:
        raise ConfigError(f"{where}: the YAML is nested too deeply") from None
    finally:
        loader.dispose()


def load_spec(path: str | Path, overrides: dict[str, Any] | None = None, force: bool = False) -> Spec:
    """Read and validate a YAML spec file; raise :class:`ConfigError` listing every problem.

    ``force`` lifts the work budget (:data:`RUN_STEP_BUDGET`), not the other limits.
    """
    p = Path(path)
    where = str(p)
    data = load_yaml(read_text(p, where), where)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: the top level must be a mapping of sections, got {type(data).__name__}")
    return parse_spec(data, name=p.stem, base=p.parent, path=p, overrides=overrides, force=force)


def parse_spec(data: dict[str, Any], name: str = "experiment", base: Path | None = None,
               path: Path | None = None, overrides: dict[str, Any] | None = None, force: bool = False) -> Spec:
    """Validate a spec given as a mapping (see the module docstring for the schema).

    The size of the spec (runs) is counted from the list lengths and ``samples`` before any
    value is drawn or checked; ``force`` lifts the work budget :data:`RUN_STEP_BUDGET` only.
    """
    errors: list[str] = []
    data = dict(data)
    for key, value in (overrides or {}).items():  # dotted-path overrides, e.g. from the CLI
        sec, _, leaf = key.partition(".")
        if leaf:
            section = data.get(sec) or {}
            if isinstance(section, dict):
                data[sec] = {**section, leaf: value}
        else:
            data[sec] = value
    for k in data:
        if not _choice(k, TOP_KEYS):
            errors.append(f"{_key(k)}: unknown key (allowed: {', '.join(TOP_KEYS)})")
    sections: dict[str, dict[str, Any]] = {}
    for sec, keys in SECTIONS.items():
        raw = data.get(sec)
        if raw is None:
            sections[sec] = {}
            continue
        if not isinstance(raw, dict):
            errors.append(f"{sec}: must be a mapping, got {show(raw)}")
            sections[sec] = {}
            continue
        for k in raw:
            if not _choice(k, keys):
                errors.append(f"{sec}.{_key(k)}: unknown key (allowed: {', '.join(keys)})")
        sections[sec] = raw

    samples = data.get("samples")
    if samples is not None and (not isinstance(samples, int) or isinstance(samples, bool) or samples < 1):
        errors.append(f"samples: {show(samples)} must be a whole number >= 1")
        samples = None
    seed = data.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**63:
        errors.append(f"seed: {show(seed)} must be a whole number >= 0 (and below 2**63)")
        seed = 0
    n_runs = count_runs(data, sections, samples)
    if n_runs > MAX_RUNS:  # before drawing or checking anything
        raise ConfigError([*errors, _too_many_runs(n_runs)])
    random: list[str] = []
    values: dict[str, tuple[Any, ...]] = {}
    for p, (default, kind) in SCALARS.items():
        sec, key = p.split(".")
        raw = sections[sec].get(key, default)
        values[p] = _scalar_values(errors, p, raw, kind, default is None, samples, seed, random)
    for v in values["reference.amplitude"]:
        if v > MAX_AMPLITUDE:
            errors.append(f"reference.amplitude: {v:g} m is beyond a physical range (at most {MAX_AMPLITUDE:g} m; "
                          f"the paper's is {PAPER_AMPLITUDE:g} m)")
            break

    d = sections["design"]
    for a, b in (("tsv", "tsv_ratio"), ("tso", "tso_ratio")):
        if d.get(a) is not None and d.get(b) is not None:
            errors.append(f"design.{b}: give either design.{a} or design.{b}, not both")
    poles = d.get("poles", "table")
    if not _choice(poles, POLE_SOURCES):
        errors.append(f"design.poles: {show(poles)} must be one of {', '.join(POLE_SOURCES)}")

    friction_model, fvalues = _friction_section(errors, sections["plant"].get("friction"), base, samples, seed,
                                                random)
    values.update(fvalues)

    ref = sections["reference"]
    freqs_raw = ref.get("freqs", list(PAPER_FREQS))
    if not isinstance(freqs_raw, list):
        freqs_raw = [freqs_raw]
    freqs: list[float] = []
    if not freqs_raw:
        errors.append("reference.freqs: an empty list; give at least one frequency (Hz)")
    for f in freqs_raw:
        if not _is_finite(f) or f <= 0:
            errors.append(f"reference.freqs: {show(f)} must be a frequency > 0 Hz")
        else:
            freqs.append(float(f))
    if len(set(freqs)) != len(freqs):
        errors.append(f"reference.freqs: {show(freqs_raw)} lists a frequency twice")

    systems_raw = data.get("systems", list(ARCHITECTURES))
    if not isinstance(systems_raw, list):
        systems_raw = [systems_raw]
    if not systems_raw:
        errors.append("systems: an empty list; choose from " + ", ".join(ARCHITECTURES))
    for s in systems_raw:
        if not _choice(s, ARCHITECTURES):
            errors.append(f"systems: {show(s)} is not a system; choose from {', '.join(ARCHITECTURES)}")
    if all(isinstance(s, str) for s in systems_raw) and len(set(systems_raw)) != len(systems_raw):
        errors.append(f"systems: {show(systems_raw)} lists a system twice")

    sim = sections["simulation"]
    rec = sim.get("record_every", 10)
    if not isinstance(rec, int) or isinstance(rec, bool) or rec < 1:
        errors.append(f"simulation.record_every: {show(rec)} must be a whole number >= 1")
        rec = 10

    out = sections["outputs"]
    out_dir = out.get("dir", "results")
    if not isinstance(out_dir, str) or not out_dir:
        errors.append(f"outputs.dir: {show(out_dir)} must be a folder name")
        out_dir = "results"
    elif not check_path(errors, "outputs.dir", out_dir):
        out_dir = "results"
    compare = out.get("compare")
    if compare is not None and not isinstance(compare, str):
        errors.append(f"outputs.compare: {show(compare)} must be table2, table3 or a CSV file")
        compare = None
    elif compare is not None:
        _check_compare(errors, compare, base)
    timeseries = out.get("timeseries", False)
    if not isinstance(timeseries, bool):
        errors.append(f"outputs.timeseries: {show(timeseries)} must be true or false")
    spec_name = data.get("name", name)
    if not check_name(errors, spec_name, given="name" in data):
        spec_name = name
    description = data.get("description", "")
    if not isinstance(description, str):
        errors.append("description: must be text")
        description = ""

    if samples is not None and not random and "samples" in data:
        errors.append("samples: given, but no parameter is drawn from a distribution")
    executor = data.get("executor") or {}
    if not isinstance(executor, dict) or any(not _choice(k, ("jobs", "dask")) for k in executor) \
            or len(executor) > 1:
        errors.append(f"executor: {show(executor)} must be {{jobs: N}} or {{dask: ADDRESS}}")
        executor = {}
    elif "jobs" in executor and (not isinstance(executor["jobs"], int) or isinstance(executor["jobs"], bool)
                                 or executor["jobs"] < 1):
        errors.append(f"executor.jobs: {show(executor['jobs'])} must be a whole number >= 1")
    elif "dask" in executor and (not isinstance(executor["dask"], str) or not executor["dask"]):
        errors.append(f"executor.dask: {show(executor['dask'])} must be a scheduler address, e.g. tcp://host:8786")

    if not errors:
        spec = Spec(spec_name, description, path, values, friction_model, str(poles), tuple(freqs),
                    tuple(systems_raw), rec, Path(out_dir), compare, bool(timeseries), data,
                    samples if random else None, seed, tuple(random), dict(executor))
        # each check looks at the combinations of the values it depends on, not at every point
        errors.extend(_alpha_checks(spec))
        errors.extend(_design_checks(spec))
        if not errors:
            errors.extend(_length_checks(spec))
        if not errors and not force:
            errors.extend(budget_errors(spec))
        if not errors:
            errors.extend(_cross_checks(spec))
    if errors:
        raise ConfigError(errors)
    return spec


def count_runs(data: dict[str, Any], sections: dict[str, dict[str, Any]], samples: int | None) -> int:
    """The number of runs a spec asks for, from its list lengths, ``samples``, systems and
    frequencies alone (nothing drawn, built or checked): what :data:`MAX_RUNS` is checked against."""
    n = 1
    for p in SCALARS:
        sec, key = p.split(".")
        raw = sections[sec].get(key)
        if isinstance(raw, list):
            n *= max(len(raw), 1)
    fr = sections["plant"].get("friction")
    if isinstance(fr, dict) and fr.get("model") != "table":
        for k, v in fr.items():
            if k != "model" and isinstance(v, list):
                n *= max(len(v), 1)
    freqs = sections["reference"].get("freqs", PAPER_FREQS)
    systems = data.get("systems", ARCHITECTURES)
    for listed in (freqs, systems):
        if isinstance(listed, (list, tuple)):
            n *= max(len(listed), 1)
    return n * (samples or 1)


def _too_many_runs(n: int) -> str:
    try:
        gb = f"about {n * BYTES_PER_RUN / 1e9:,.0f} GB"
    except OverflowError:
        gb = "more memory than exists"
    return (f"the spec resolves to {count_text(n)} runs ({gb} of run records in memory), more than the "
            f"{MAX_RUNS:,} one sweep may hold; split the sweep")


def check_path(errors: list[str], where: str, value: str) -> bool:
    """A file or folder path the file system can take: no NUL byte, encodable, components of at most
    :data:`MAX_COMPONENT_BYTES` bytes. Appends the problem to ``errors``; returns whether it is fine."""
    if "\0" in value:
        errors.append(f"{where}: {show(value)} holds a NUL byte, which no file name may hold")
        return False
    try:
        raw = os.fsencode(value)
    except UnicodeError:
        errors.append(f"{where}: {show(value)} cannot be written as a file name (it is not valid Unicode)")
        return False
    if len(raw) > MAX_PATH_BYTES:
        errors.append(f"{where}: the path is {len(raw):,} bytes long, more than the {MAX_PATH_BYTES:,} a path "
                      "may have")
        return False
    for part in raw.split(b"/"):
        if len(part) > MAX_COMPONENT_BYTES:
            errors.append(f"{where}: {show(value)} has a component of {len(part)} bytes, more than the "
                          f"{MAX_COMPONENT_BYTES} a file name may have")
            return False
    return True


def check_name(errors: list[str], value: Any, given: bool = True) -> bool:
    """``name`` must be a plain folder name: text, no path separator, no NUL, at most
    :data:`MAX_NAME_BYTES` bytes (checked here, not when the results are written)."""
    src = "" if given else " (the spec file's name)"
    if not isinstance(value, str) or not value or value in (".", ".."):
        errors.append(f"name: {show(value)} must be a plain folder name{src}")
        return False
    if "/" in value or "\\" in value:
        errors.append(f"name: {show(value)} must be a plain folder name, without / or \\{src}")
        return False
    if not check_path(errors, "name", value):
        return False
    size = len(os.fsencode(value))
    if size > MAX_NAME_BYTES:
        errors.append(f"name: {show(value)} is {size} bytes long, more than the {MAX_NAME_BYTES} a results "
                      f"folder name may have{src}")
        return False
    return True


def _check_compare(errors: list[str], compare: str, base: Path | None) -> None:
    """Load ``outputs.compare`` now, so that a bad table is found before any run."""
    from nestedctl.experiment import PAPER_TABLES, load_paper_table

    if compare in PAPER_TABLES:
        return
    if not check_path(errors, "outputs.compare", compare):
        return
    try:
        load_paper_table(compare, base)
    except ConfigError as exc:
        errors.extend(exc.errors)


#: The friction parameter that gives each model's viscous term (None: the model has none of its own).
VISCOUS_PARAMETER = {"viscous": "alpha", "coulomb-viscous": "sigma", "stribeck": "sigma", "lugre": "sigma2",
                     "table": None}


def _alpha_checks(spec: Spec) -> list[str]:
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


def _run_length(point: dict[str, Any], freq: float) -> tuple[float, float]:
    """(duration s, steps) of one run, in floats (a tiny step or frequency must not overflow)."""
    step = point["simulation.step"]
    dur = point["simulation.duration"]
    if dur is None:
        dur = max(MIN_DURATION, SETTLE_FACTOR * point["design.ts"] + 2.0 / freq)
    return dur, dur / step


def _length_checks(spec: Spec) -> list[str]:
    """No run may take more than :data:`MAX_STEPS_PER_RUN` steps; ``record_every`` must fit in a run."""
    errors: list[str] = []
    longest: tuple[float, dict[str, Any], float, float] | None = None
    shortest = math.inf
    for point, _ in spec.step_points():
        for f in spec.freqs:
            dur, n = _run_length(point, f)
            if longest is None or n > longest[0]:
                longest = (n, point, f, dur)
            shortest = min(shortest, n)
    assert longest is not None
    n, point, f, dur = longest
    if not n <= MAX_STEPS_PER_RUN:
        step, ts = point["simulation.step"], point["design.ts"]
        tail = f"more than the {MAX_STEPS_PER_RUN:.0e} steps one run may take"
        if dur <= MAX_STEPS_PER_RUN * DEFAULT_STEP:  # an ordinary length: the step is too small
            errors.append(f"simulation.step: {step:g} s makes a run of {dur:g} s take {n:.3g} steps, {tail}")
        elif point["simulation.duration"] is not None:
            errors.append(f"simulation.duration: a run of {dur:g} s at step {step:g} s takes {n:.3g} steps, {tail}")
        elif 2.0 / f > max(MIN_DURATION, SETTLE_FACTOR * ts):
            errors.append(f"reference.freqs: {f:g} Hz makes a run last {dur:.3g} s (the settling time plus two "
                          f"periods), {n:.3g} steps of {step:g} s, {tail}")
        else:
            errors.append(f"design.ts: {ts:g} s makes a run last {dur:.3g} s ({SETTLE_FACTOR:g} Ts plus two "
                          f"periods), {n:.3g} steps of {step:g} s, {tail}")
    elif spec.record_every > shortest:
        errors.append(f"simulation.record_every: {show(spec.record_every)} is more than the "
                      f"{count_text(shortest)} steps of the shortest run, so the series would hold only "
                      "its first sample")
    return errors


def series_errors(spec: Spec, freqs: tuple[float, ...] | None = None,
                  systems: tuple[str, ...] | None = None) -> list[str]:
    """Refuse time series beyond :data:`MAX_SERIES_BYTES` in memory (``simulate``, ``--timeseries``)."""
    samples = spec.run_steps(freqs, systems) / spec.record_every
    size = samples * SERIES_BYTES_PER_SAMPLE
    if size <= MAX_SERIES_BYTES:
        return []
    return [f"simulation.record_every: {spec.record_every} records {count_text(samples)} samples in all, about "
            f"{size / 1e9:.3g} GB of time series (at most {MAX_SERIES_BYTES / 1e9:g} GB); record less often "
            "(a larger simulation.record_every) or select fewer runs"]


def budget_errors(spec: Spec, freqs: tuple[float, ...] | None = None,
                  systems: tuple[str, ...] | None = None) -> list[str]:
    """The work budget: refuse (unless ``--force``) a spec of more than :data:`RUN_STEP_BUDGET`
    run-steps, with the estimate. ``freqs`` / ``systems`` restrict it to a selection of the runs."""
    work = spec.run_steps(freqs, systems)
    if work <= RUN_STEP_BUDGET:
        return []
    n = spec.n_points * len(spec.systems if systems is None else systems) * len(spec.freqs if freqs is None
                                                                                  else freqs)
    return [f"the spec asks for {count_text(work)} run-steps ({count_text(n)} run{'' if n == 1 else 's'}), about "
            f"{duration_text(work / ENGINE_RATE)} at the engine's {ENGINE_RATE / 1e6:g} M run-steps/s: beyond "
            f"the budget of {RUN_STEP_BUDGET:.0e} run-steps (about {duration_text(RUN_STEP_BUDGET / ENGINE_RATE)});"
            " use fewer runs or a larger simulation.step, or pass --force to run it anyway"]


def _friction_section(errors: list[str], raw: Any, base: Path | None, samples: int | None = None, seed: int = 0,
                      random: list[str] | None = None) -> tuple[str, dict[str, tuple[Any, ...]]]:
    where = "plant.friction"
    if raw is None:
        return "viscous", {}
    if not isinstance(raw, dict):
        errors.append(f"{where}: must be a mapping with a 'model' key, got {show(raw)}")
        return "viscous", {}
    model = raw.get("model")
    if model is None:
        errors.append(f"{where}.model: missing; choose one of {', '.join(MODELS)}")
        return "viscous", {}
    if not _choice(model, MODELS):
        errors.append(f"{where}.model: unknown friction model {show(model)}; choose one of {', '.join(MODELS)}")
        return "viscous", {}
    params = {k: v for k, v in raw.items() if k != "model"}
    allowed = PARAMETERS[model]
    bad = [k for k in params if not _choice(k, allowed)]
    for k in bad:
        errors.append(f"{where}.{_key(k)}: unknown parameter for friction model {model!r} "
                      f"(allowed: {', '.join(allowed)})")
    if bad:
        return model, {}
    out: dict[str, tuple[Any, ...]] = {}
    if model == "table":
        if "file" in params:
            if "v" in params or "F" in params:
                errors.append(f"{where}: give the curve either as v and F or as file, not both")
                return model, {}
            file = params["file"]
            if not isinstance(file, str) or not file:
                errors.append(f"{where}.file: {show(file)} must be the path of a CSV file")
                return model, {}
            if not check_path(errors, f"{where}.file", file):
                return model, {}
            fpath = Path(file)
            if not fpath.is_absolute() and base is not None:
                fpath = base / fpath
            try:
                read_text(fpath, f"{where}.file: {str(fpath)!r}")  # a regular UTF-8 file of at most 10 MB
                v, f = Table.read_csv(fpath, where)
            except ConfigError as exc:
                errors.extend(exc.errors)
                return model, {}
            params = {"v": list(v), "F": list(f)}
        for k in ("v", "F"):
            val = params.get(k)
            if not isinstance(val, list) or not all(_is_finite(x) for x in val):
                errors.append(f"{where}.{k}: must be a list of finite numbers")
                return model, {}
            out[f"{where}.{k}"] = (tuple(float(x) for x in val),)
    else:
        for k, val in params.items():
            if k == "sign":
                vals = val if isinstance(val, list) else [val]
                wrong = [x for x in vals if not _choice(x, SIGN_CODES)]
                if wrong or not vals:
                    errors.append(f"{where}.sign: {show(wrong[0] if wrong else val)} must be one of "
                                  f"{', '.join(SIGN_CODES)}")
                    continue
                _check_distinct(errors, f"{where}.sign", vals)
                out[f"{where}.{k}"] = tuple(vals)
                continue
            if isinstance(val, dict) and random is not None:
                drawn = _draw(errors, f"{where}.{k}", val, samples, seed)
                random.append(f"{where}.{k}")
                out[f"{where}.{k}"] = drawn
                continue
            vals = val if isinstance(val, list) else [val]
            if not vals:
                errors.append(f"{where}.{k}: an empty list; give a value or a list of values")
                continue
            good: list[float | None] = []
            for x in vals:
                if x is None:
                    good.append(None)
                elif not _is_finite(x):
                    errors.append(f"{where}.{k}: {show(x)} must be a finite number")
                else:
                    good.append(float(x))
            _check_distinct(errors, f"{where}.{k}", good)
            out[f"{where}.{k}"] = tuple(good)
    if not errors:  # each value, with the others at their first values (every point is checked in build_runs)
        first = {k.split(".")[-1]: v[0] for k, v in out.items() if v}
        for key, fvals in out.items():
            name = key.split(".")[-1]
            for v in dict.fromkeys(fvals):
                try:
                    make_model(model, first | {name: v}, where)
                except ConfigError as exc:
                    for e in exc.errors:
                        if e not in errors:
                            errors.append(e)
                    break
    return model, out


def _resolved_times(point: dict[str, Any]) -> tuple[float, float, float]:
    ts = point["design.ts"]
    tsv = point["design.tsv"]
    if tsv is None:
        tsv = ts * (point["design.tsv_ratio"] or PAPER_TSV_RATIO)
    tso = point["design.tso"]
    if tso is None:
        tso = tsv * (point["design.tso_ratio"] or PAPER_TSO_RATIO)
    return float(ts), float(tsv), float(tso)


def _design_checks(spec: Spec) -> list[str]:
    """Each point's design within the range pole placement handles (the first problem of each)."""
    errors: list[str] = []
    seen: set[tuple[Any, ...]] = set()
    for point, _ in spec.sub_points(("plant.alpha", "model.alpha", "plant.beta", "model.beta", *_TIMES)):
        ts, tsv, tso = _resolved_times(point)
        alpha = point["model.alpha"] if point["model.alpha"] is not None else point["plant.alpha"]
        if not tso < tsv < ts or (alpha, ts, tsv, tso, point["model.beta"], point["plant.beta"]) in seen:
            continue  # the order of the settling times is checked in _cross_checks
        seen.add((alpha, ts, tsv, tso, point["model.beta"], point["plant.beta"]))
        beta = point["model.beta"] if point["model.beta"] is not None else point["plant.beta"]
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


_TIMES = ("design.ts", "design.tsv", "design.tsv_ratio", "design.tso", "design.tso_ratio")


def _cross_checks(spec: Spec) -> list[str]:
    errors: list[str] = []
    for point, _ in spec.sub_points((*_TIMES, "simulation.step", "simulation.duration")):
        ts, tsv, tso = _resolved_times(point)
        if tsv >= ts:
            src = "design.tsv" if point["design.tsv"] is not None else "design.tsv_ratio"
            msg = f"design.tsv: {tsv:g} must be smaller than design.ts ({ts:g})" if src == "design.tsv" else \
                f"design.tsv_ratio: {point['design.tsv_ratio']:g} makes tsv {tsv:g} >= design.ts ({ts:g})"
            if msg not in errors:
                errors.append(msg)
        if tso >= tsv:
            msg = f"design.tso: {tso:g} must be smaller than design.tsv ({tsv:g})"
            if msg not in errors:
                errors.append(msg)
        step = point["simulation.step"]
        dur = point["simulation.duration"]
        f = min(spec.freqs)  # the lowest frequency needs the longest run
        need = SETTLE_FACTOR * ts + 1.0 / f
        if dur is not None and dur < need - 1e-9:
            msg = (f"simulation.duration: {dur:g} s is shorter than the settling time plus one period "
                   f"at {f:g} Hz ({need:g} s)")
            if msg not in errors:
                errors.append(msg)
        if dur is not None and abs(dur / step - round(dur / step)) > 1e-6:
            msg = f"simulation.step: {step:g} s does not divide simulation.duration ({dur:g} s)"
            if msg not in errors:
                errors.append(msg)
        if step >= min(1.0 / f for f in spec.freqs) / 20:
            msg = f"simulation.step: {step:g} s is too coarse for {max(spec.freqs):g} Hz (20 steps a period at least)"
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


def build_runs(spec: Spec) -> list[Run]:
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


def design_point(spec: Spec) -> dict[str, float]:
    """The single design of a spec (for ``nestedctl design --config``); refuse a swept design."""
    swept = [k for k in spec.varied if k.startswith(("design.", "model.", "plant.alpha", "plant.beta"))]
    if swept:
        raise ConfigError(f"{swept[0]}: the spec sweeps it; 'design' shows one design, give a single value")
    point = next(spec.points())
    ts, tsv, tso = _resolved_times(point)
    alpha = point["model.alpha"] if point["model.alpha"] is not None else point["plant.alpha"]
    beta = point["model.beta"] if point["model.beta"] is not None else point["plant.beta"]
    return {"alpha": alpha, "beta": beta, "ts": ts, "tsv": tsv, "tso": tso}
