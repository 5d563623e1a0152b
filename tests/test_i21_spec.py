"""Issue 21, the spec's items: YAML that reads otherwise than it looks (a NUL byte, keys given twice,
YAML 1.1 numbers), keys that do nothing without another, references whose window is empty or whose
length nothing counted, the unknown-key lists of nested sections, a compare table pandas cannot read,
and the JSON Schema against what the tool accepts."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from pydantic import BaseModel

from nestedctl.errors import ConfigError
from nestedctl.rules import MAX_STEPS_PER_RUN, MAX_TABLED_STEPS
from nestedctl.schema import SCHEMA_FILE, Spec, _model_in
from nestedctl.spec import load_spec, parse_spec
from nestedctl.specfile import read_yaml
from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parent.parent


def _errors(tmp_path: Path, text: str | bytes, files: dict[str, str] | None = None) -> list[str]:
    """The error lines of reading and resolving the spec ``text`` (written to s.yaml in ``tmp_path``)."""
    for name, content in (files or {}).items():
        (tmp_path / name).write_text(content)
    path = tmp_path / "s.yaml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(ConfigError) as info:
        load_spec(path)
    return info.value.errors


def _cli_error(tmp_path: Path, text: str | bytes, command: str = "validate") -> str:
    """stderr of ``nestedctl <command> s.yaml``, which must fail with exit code 1."""
    path = tmp_path / "s.yaml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    code, _, err = run_cli(command, str(path))
    assert code == 1
    return err


# ----------------------------------------------------------------------------- Y10h: a NUL byte

def test_nul_byte_in_yaml_is_one_line(tmp_path: Path) -> None:
    err = _cli_error(tmp_path, b"name: a\0b\n")
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("error: ") and ": not valid YAML (position 7): unacceptable character #x0000" in err


# ----------------------------------------------------------------------------- Y04a/b/c: keys given twice

@pytest.mark.parametrize(("text", "line"), [
    ("plant: {beta: 1.3}\nplant: {alpha: 2}\n", "plant: given twice (lines 1 and 2)"),
    ("plant: {beta: 1.3, beta: 9.9}\n", "plant.beta: given twice (line 1, columns 9 and 20)"),
    ("name: first\nsystems: [standard]\nname: second\n", "name: given twice (lines 1 and 3)"),
    ("design:\n  ts: 1\n  tsv: 0.2\n  ts: 2\n", "design.ts: given twice (lines 2 and 4)"),
], ids=["top-level", "inner", "name", "block-style"])
def test_duplicate_keys_are_refused(tmp_path: Path, text: str, line: str) -> None:
    errors = _errors(tmp_path, text)
    assert len(errors) == 1 and line in errors[0] and "give it once" in errors[0], errors


def test_aliases_and_merge_keys_are_not_duplicates(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text("plant: &p {beta: 1.3, alpha: 1.3}\nmodel:\n  <<: *p\n  beta: 2\n")
    assert read_yaml(path) == {"plant": {"beta": 1.3, "alpha": 1.3}, "model": {"beta": 2, "alpha": 1.3}}


# ----------------------------------------------------------------------------- Y09b: YAML 1.1 numbers

@pytest.mark.parametrize(("text", "line"), [
    ("name: 0777\n", "name: '0777' is a YAML 1.1 octal number (511); write 511 or quote it (line 1)"),
    ("seed: 0777\n", "seed: '0777' is a YAML 1.1 octal number (511); write 511 or quote it (line 1)"),
    ("simulation: {duration: 1:30}\n",
     "simulation.duration: '1:30' is a YAML 1.1 sexagesimal number (90); write 90 or quote it (line 1)"),
    ("plant: {beta: 1_3}\n", "plant.beta: '1_3' is a YAML 1.1 digit-separated number (13); write 13 or quote it"),
    ("plant: {beta: 1_3.5}\n", "plant.beta: '1_3.5' is a YAML 1.1 digit-separated number (13.5)"),
    ("seed: 0b101\n", "seed: '0b101' is a YAML 1.1 binary number (5); write 5 or quote it"),
    ("reference: {freqs: [0.5, 2:30]}\n", "reference.freqs[1]: '2:30' is a YAML 1.1 sexagesimal number (150)"),
], ids=["octal-name", "octal-seed", "sexagesimal", "underscore", "underscore-float", "binary", "in-a-list"])
def test_yaml11_numbers_are_refused_as_written(tmp_path: Path, text: str, line: str) -> None:
    errors = _errors(tmp_path, text)
    assert len(errors) == 1 and line in errors[0], errors


def test_plain_yaml12_numbers_and_quoted_text_still_read(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text("name: '0777'\nseed: 0\nplant: {beta: 1.3e+0, alpha: 0.5}\nsimulation: {step: 1e-3}\n"
                    "description: '1:30'\n")
    data = read_yaml(path)
    assert data["name"] == "0777" and data["seed"] == 0 and data["description"] == "1:30"
    assert isinstance(data["simulation"]["step"], float) and isinstance(data["plant"]["beta"], float)


# ----------------------------------------------------------------------------- R09c, R10e, R05b, RF01f

@pytest.mark.parametrize(("doc", "line"), [
    ({"controller": {"method": "tustin"}},
     "controller.method: needs a sampled controller (set controller.sample_period)"),
    ({"controller": {"delay": 1}}, "controller.delay: needs a sampled controller (set controller.sample_period)"),
    ({"controller": {"method": ["zoh", "euler"]}},
     "controller.method: needs a sampled controller (set controller.sample_period)"),
    ({"plant": {"belt": {"f_res": 30, "friction_split": 0.3}}},
     "plant.belt.friction_split: needs plant.belt.friction_on: both"),
    ({"plant": {"belt": {"f_res": 30, "friction_on": "motor", "friction_split": 0.3}}},
     "plant.belt.friction_split: needs plant.belt.friction_on: both"),
    ({"reference": {"signal": "step", "freqs": [0.5, 1]}}, "reference.freqs: needs reference.signal: sine"),
    ({"reference": {"signal": "trapezoid", "distance": 0.1, "speed": 0.1, "acceleration": 1, "freqs": [0.5]}},
     "reference.freqs: needs reference.signal: sine"),
    ({"reference": {"signal": "trapezoid", "distance": 0.1, "speed": 0.1, "acceleration": 1, "amplitude": 0.2}},
     "reference.amplitude: needs reference.signal: sine or step"),
], ids=["method", "delay", "method-list", "split-cart", "split-motor", "step-freqs", "trapezoid-freqs",
        "trapezoid-amplitude"])
def test_keys_that_do_nothing_alone_are_refused(doc: dict[str, Any], line: str) -> None:
    with pytest.raises(ConfigError) as info:
        Spec(**doc)
    assert any(e.startswith(line) for e in info.value.errors), info.value.errors


def test_file_reference_with_freqs_is_refused(tmp_path: Path) -> None:
    errors = _errors(tmp_path, "reference: {signal: file, file: r.csv, freqs: [0.5]}\n", {"r.csv": "t,r\n0,0\n1,1\n"})
    assert any(e.startswith("reference.freqs: needs reference.signal: sine") for e in errors), errors


@pytest.mark.parametrize("doc", [
    {"controller": {"sample_period": 0.002, "method": "tustin", "delay": 1}},
    {"controller": {"method": "zoh", "delay": 0}},  # the defaults written out do nothing, and say nothing
    {"design": {"domain": "discrete", "sample_period": 0.002}, "controller": {"delay": 1}},
    {"plant": {"belt": {"f_res": 30, "friction_on": "both", "friction_split": 0.3}}},
    {"reference": {"signal": "step"}},
    {"controller": {"sample_period": {"distribution": "uniform", "low": 0.001, "high": 0.002}},
     "sensors": {"velocity": "difference"}, "samples": 2},
], ids=["sampled", "defaults", "discrete-design", "split-both", "step", "drawn-period"])
def test_keys_that_act_are_accepted(doc: dict[str, Any]) -> None:
    Spec(**doc)


# ----------------------------------------------------------------------------- RF01d, RF04d: empty windows

@pytest.mark.parametrize(("text", "line"), [
    ("reference: {signal: step, amplitude: 0.02, start: 100}\nsimulation: {duration: 3}\n",
     "reference.start: the step starts at 100 s, at or after the end of the run (3 s, simulation.duration)"),
    ("reference: {signal: trapezoid, distance: 0.1, speed: 0.1, acceleration: 1, start: 9}\n"
     "simulation: {duration: 8}\n",
     "reference.start: the trapezoid starts at 9 s, at or after the end of the run (8 s, simulation.duration)"),
    ("reference: {signal: step, window: [20, 30]}\nsimulation: {duration: 5}\n",
     "reference.window: 20..30 s is not inside the run (0..5 s, simulation.duration)"),
    ("reference: {signal: step, window: [20, 30]}\n",
     "reference.window: 20..30 s is not inside the run (0..8 s, its default length)"),
    ("reference: {signal: step, start: 2, window: [0.5, 1.5]}\n",
     "reference.window: 0.5..1.5 s ends before the step starts (2 s)"),
], ids=["step-after-end", "move-after-end", "window-beyond", "window-beyond-default", "window-before-step"])
def test_reference_with_an_empty_window_is_refused(tmp_path: Path, text: str, line: str) -> None:
    errors = _errors(tmp_path, "systems: [standard]\n" + text)
    assert len(errors) == 1 and errors[0].startswith(line), errors


def test_file_reference_that_starts_after_the_run(tmp_path: Path) -> None:
    errors = _errors(tmp_path, "reference: {signal: file, file: r.csv}\nsimulation: {duration: 3}\n",
                     {"r.csv": "t,r\n5,0\n6,0.01\n"})
    assert errors == ["reference.file: 'r.csv' starts at t = 5 s, at or after the end of the run (3 s, "
                      "simulation.duration), so F and P would have no window; start it earlier or give a longer "
                      "simulation.duration"]


def test_step_sweep_with_start_after_end_exits_1(tmp_path: Path) -> None:
    err = _cli_error(tmp_path, "reference: {signal: step, amplitude: 0.02, start: 100}\n"
                               "simulation: {duration: 3}\nsystems: [standard]\n", "sweep")
    assert err.count("\n") == 1 and err.startswith("error: reference.start: the step starts at 100 s")


def test_window_inside_the_run_ends_it_and_counts_so() -> None:
    spec = parse_spec({"reference": {"signal": "step", "window": [2, 5]}, "systems": ["standard"]})
    assert spec.run_steps() == pytest.approx(5000, rel=1e-12)


# ----------------------------------------------------------------------------- RF02f, RF03q: the reference's length

def test_slow_trapezoid_is_refused_before_anything_runs(tmp_path: Path) -> None:
    err = _cli_error(tmp_path, "reference: {signal: trapezoid, distance: 0.1, speed: 1.0e-12, acceleration: 1}\n",
                     "sweep")
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("error: reference.speed: 1e-12 m/s makes the move last 1e+11 s, so a run lasts 1e+11 s, "
                          "1e+14 steps of 0.001 s, more than the 1e+12 steps one run may take")


def test_slow_acceleration_names_the_acceleration(tmp_path: Path) -> None:
    errors = _errors(tmp_path, "reference: {signal: trapezoid, distance: 0.1, speed: 1, acceleration: 1.0e-20}\n")
    assert len(errors) == 1 and errors[0].startswith("reference.acceleration: 1e-20 m/s^2 makes the move last")


def test_long_trajectory_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "traj.csv").write_text("t,r\n0,0\n1e12,0.1\n")
    err = _cli_error(tmp_path, "reference: {signal: file, file: traj.csv}\n", "sweep")
    assert err.count("\n") == 1
    assert err.startswith("error: reference.file: 'traj.csv' ends at t = 1e+12 s, so a run lasts 1e+12 s, 1e+15 "
                          f"steps of 0.001 s, more than the {MAX_STEPS_PER_RUN:.0e} steps one run may take")


def test_tabulated_reference_within_the_step_cap_is_bounded_by_memory(tmp_path: Path) -> None:
    """A trajectory of 1e6 s is 1e9 steps: under the run cap and (4 runs) the work budget, but its r and yr
    tables would take tens of GB: refused with the tabulated cap."""
    errors = _errors(tmp_path, "reference: {signal: file, file: traj.csv}\n", {"traj.csv": "t,r\n0,0\n1e6,0.1\n"})
    assert errors == [f"reference.file: 'traj.csv' ends at t = 1e+06 s, so a run lasts 1e+06 s, 1e+09 steps of "
                      f"0.001 s, more than the {MAX_TABLED_STEPS:.0e} steps a run with a file reference may take "
                      "(its r and yr are tabulated at every step, in memory)"]


def test_reference_length_is_counted_in_the_work() -> None:
    """A step at 100 s: each run lasts 100 s + 3 Ts (not 8 s), and the estimate counts it."""
    spec = parse_spec({"reference": {"signal": "step", "start": 100}, "systems": ["standard", "nested-reduced"]})
    assert spec.run_steps() == pytest.approx(2 * 103_000, rel=1e-9)
    many = {"reference": {"signal": "step", "start": 1.5e4}, "plant": {"beta": [1.0 + i / 1000 for i in range(400)]}}
    with pytest.raises(ConfigError) as info:
        parse_spec(many)
    assert "beyond the budget of 2e+10 run-steps" in info.value.errors[0]
    parse_spec(many, force=True)


# ----------------------------------------------------------------------------- R06b: unknown keys, any section

def _sections(model: type[BaseModel], prefix: str = "") -> list[tuple[str, type[BaseModel]]]:
    """Every nested section (a field holding one model) under ``model``, by dotted path."""
    out = []
    for name, f in model.model_fields.items():
        inner = _model_in(f.annotation)
        if inner is not None:
            out.append((f"{prefix}{name}", inner))
            out.extend(_sections(inner, f"{prefix}{name}."))
    return out


SECTIONS = [(p, m) for p, m in _sections(Spec) if p != "executor"]  # executor: {jobs: N} or {dask: ADDRESS}


@pytest.mark.parametrize(("path", "model"), SECTIONS, ids=[p for p, _ in SECTIONS])
def test_unknown_key_lists_its_own_sections_keys(path: str, model: type[BaseModel]) -> None:
    doc: dict[str, Any] = {"stiffness": 5}
    if path == "plant.belt":
        doc["f_res"] = 30
    for part in reversed(path.split(".")):
        doc = {part: doc}
    with pytest.raises(ConfigError) as info:
        Spec(**doc)
    line = f"{path}.stiffness: unknown key (allowed: {', '.join(model.model_fields)})"
    assert line in info.value.errors, info.value.errors


def test_belt_unknown_key_lists_the_belts_keys() -> None:
    with pytest.raises(ConfigError) as info:
        Spec(plant={"belt": {"f_res": 30, "stiffness": 5}})
    assert info.value.errors[0] == ("plant.belt.stiffness: unknown key (allowed: f_res, zeta, mass_ratio, friction_on, "
                                    "friction_split, measure)")


# ----------------------------------------------------------------------------- T08: a table pandas cannot read

def test_compare_table_pandas_cannot_parse_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "t.csv").write_text("freq_hz\n0.2\n0.5,1,2,3\n")
    err = _cli_error(tmp_path, f"outputs: {{compare: {tmp_path / 't.csv'}}}\n")
    assert err.count("\n") == 1 and "error: )" not in err
    assert re.search(r"is not a readable CSV table \(Error tokenizing data\. C error: Expected 1 fields in line 3, "
                     r"saw 4\)\n$", err), err


def test_reference_file_pandas_cannot_parse_is_one_line(tmp_path: Path) -> None:
    errors = _errors(tmp_path, "reference: {signal: file, file: r.csv}\n", {"r.csv": "t,r\n0,0\n1,2,3\n"})
    assert len(errors) == 1 and errors[0].startswith("reference.file: ")
    assert errors[0].endswith("r.csv' is not a readable CSV file (Error tokenizing data. C error: Expected 2 fields in "
                              "line 3, saw 3)")


# ----------------------------------------------------------------------------- the JSON Schema and the tool

def _check(schema: dict[str, Any], value: Any, root: dict[str, Any], where: str = "") -> list[str]:
    """The problems of ``value`` against ``schema``: the JSON Schema keywords nestedctl.schema.json uses
    (jsonschema is not a dependency). Keywords it does not know are taken as satisfied."""
    if "$ref" in schema:
        target: Any = root
        for part in schema["$ref"].removeprefix("#/").split("/"):
            target = target[part]
        return _check(target, value, root, where)
    if "anyOf" in schema or "oneOf" in schema:
        options = schema.get("anyOf") or schema["oneOf"]
        if not any(not _check(s, value, root, where) for s in options):
            return [f"{where}: {value!r} matches none of {len(options)} forms"]
    types = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}
    kind = schema.get("type")
    if kind in ("number", "integer"):
        if isinstance(value, bool) or not isinstance(value, (int, float) if kind == "number" else int):
            return [f"{where}: {value!r} is not a {kind}"]
    elif kind is not None and not isinstance(value, types[kind]):
        return [f"{where}: {value!r} is not a {kind}"]
    if "enum" in schema and value not in schema["enum"]:
        return [f"{where}: {value!r} not in {schema['enum']}"]
    if "const" in schema and value != schema["const"]:
        return [f"{where}: {value!r} is not {schema['const']!r}"]
    problems: list[str] = []
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for k, v in value.items():
            if k in props:
                problems += _check(props[k], v, root, f"{where}.{k}")
            elif schema.get("additionalProperties") is False:
                problems.append(f"{where}.{k}: not allowed")
        problems += [f"{where}.{k}: missing" for k in schema.get("required", []) if k not in value]
    if isinstance(value, list):
        for i, item in enumerate(value):
            prefix = schema.get("prefixItems", [])
            sub = prefix[i] if i < len(prefix) else schema.get("items")
            if isinstance(sub, dict):
                problems += _check(sub, item, root, f"{where}[{i}]")
    return problems


SCHEMA: dict[str, Any] = json.loads((ROOT / SCHEMA_FILE).read_text())
CONFIGS = sorted((ROOT / "configs").glob("*.yaml"))


def test_the_checker_refuses_what_the_schema_refuses() -> None:
    assert _check(SCHEMA, {"reference": {"freqs": "fast"}}, SCHEMA)
    assert _check(SCHEMA, {"plant": {"stiffness": 1}}, SCHEMA)
    assert _check(SCHEMA, {"systems": ["standard", "psychic"]}, SCHEMA)
    assert _check(SCHEMA, {"plant": {"friction": {"model": "stribeck", "Fs": "high"}}}, SCHEMA)


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_schema_validates_every_shipped_config(path: Path) -> None:
    doc = read_yaml(path)
    load_spec(path)  # the tool takes it
    assert _check(SCHEMA, doc, SCHEMA) == []


@pytest.mark.parametrize("doc", [{"reference": {"freqs": 0.5}}, {"systems": "standard"},
                                 {"reference": {"freqs": [0.5, 1.0]}, "systems": ["standard"]}],
                         ids=["scalar-freqs", "scalar-system", "lists"])
def test_schema_and_tool_agree_on_a_single_item(doc: dict[str, Any]) -> None:
    spec = parse_spec(doc)
    assert spec.n_runs >= 1
    assert _check(SCHEMA, doc, SCHEMA) == []
