"""Typed spec models: the published JSON Schema and key table, the Python API, the controllers."""

from __future__ import annotations

import doctest
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import nestedctl
from nestedctl.design import nested_design, standard_design
from nestedctl.errors import ConfigError
from nestedctl.poles import bessel_poles
from nestedctl.schema import SCHEMA_FILE, Spec, json_schema, json_schema_text, markdown_table
from nestedctl.spec import load_spec, parse_spec
from tests.conftest import assert_same_poles, run_cli

ROOT = Path(__file__).resolve().parent.parent
SCHEMA_LINE = "# yaml-language-server: $schema=../nestedctl.schema.json"


def test_committed_schema_is_the_generated_one() -> None:
    assert (ROOT / SCHEMA_FILE).read_text() == json_schema_text(), "run: nestedctl schema > nestedctl.schema.json"


def test_schema_command_prints_it() -> None:
    code, out, _ = run_cli("schema")
    assert code == 0 and json.loads(out) == json.loads(json_schema_text())


def test_docs_key_table_is_generated_from_the_models() -> None:
    text = (ROOT / "docs" / "spec.md").read_text()
    table = text.split("<!-- keys:start -->\n")[1].split("<!-- keys:end -->")[0]
    assert table == markdown_table(), ("regenerate the key table in docs/spec.md (between its keys:start and "
                                       "keys:end markers) with: nestedctl schema --markdown")
    code, out, _ = run_cli("schema", "--markdown")
    assert code == 0 and out == table


def test_every_field_is_described() -> None:
    def walk(node: object, path: str) -> list[str]:
        missing = []
        if isinstance(node, dict):
            for name, prop in (node.get("properties") or {}).items():
                if not prop.get("description"):
                    missing.append(f"{path}{name}")
            for k, v in node.items():
                missing += walk(v, f"{path}{k}." if k != "properties" else path)
        elif isinstance(node, list):
            for v in node:
                missing += walk(v, path)
        return missing

    assert walk(json_schema(), "") == []


@pytest.mark.parametrize("path", sorted((ROOT / "configs").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_configs_name_the_schema(path: Path) -> None:
    assert path.read_text().splitlines()[0] == SCHEMA_LINE


def test_schema_rejects_what_the_models_reject() -> None:
    schema = json_schema()
    assert schema["additionalProperties"] is False
    assert set(schema["properties"]) == set(Spec.model_fields)
    friction = schema["$defs"]["StribeckFriction"]
    assert friction["additionalProperties"] is False and friction["properties"]["model"]["const"] == "stribeck"


def test_spec_in_python_equals_the_yaml_file(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text("plant: {beta: [1.0, 1.6], friction: {model: stribeck, Fs: 0.5}}\nreference: {freqs: [0.5]}\n")
    from_yaml = load_spec(p)
    model = Spec(plant={"beta": [1.0, 1.6], "friction": {"model": "stribeck", "Fs": 0.5}}, reference={"freqs": [0.5]})
    from_model = parse_spec(model, name="s", path=p)
    assert from_model.values == from_yaml.values and from_model.n_runs == from_yaml.n_runs == 8
    assert nestedctl.Spec.from_yaml(p).source == p


def test_python_errors_are_the_cli_lines() -> None:
    with pytest.raises(ConfigError) as info:
        Spec(design={"tsv": 1.5}, plant={"beta": "x"}, bogus=1)
    assert info.value.errors == [
        "bogus: unknown key (allowed: name, description, plant, model, design, reference, simulation, controller, "
        "actuator, sensors, outputs, systems, samples, seed, executor)",
        "plant.beta: 'x' must be a finite number",
        "design.tsv: 1.5 must be smaller than design.ts (1)",
    ]


@pytest.mark.parametrize(
    ("data", "lines"),
    [
        ({"design": {"ts": "x", "tsv": 1.5}}, ["design.ts: 'x' must be a finite number"]),  # tsv's rule needs ts
        ({"design": {"tsv": 0.5, "tso": 0.6}, "reference": {"freqs": []}},
         ["design.tso: 0.6 must be smaller than design.tsv (0.5)",
          "reference.freqs: an empty list; give at least one frequency (Hz)"]),
        ({"simulation": {"duration": 4.0}, "plant": {"alpha": -1}},
         ["plant.alpha: -1 must be > 0",
          "simulation.duration: 4 s is shorter than the settling time plus one period at 0.2 Hz (8 s)"]),
    ],
    ids=["needs-valid-ts", "tso-beside-freqs", "duration-beside-alpha"],
)
def test_cross_field_rules_run_wherever_their_fields_are_valid(data: dict[str, object], lines: list[str]) -> None:
    with pytest.raises(ConfigError) as info:
        parse_spec(data)
    assert info.value.errors == lines


def test_controllers_close_to_the_designed_poles() -> None:
    """Each controller StateSpace around the design model gives back the design's poles."""
    std = standard_design(1.3, 1.3, 1.0)
    nested = nested_design(1.3, 1.3, 1.0, 0.25, 0.25 / 3)
    A = np.array([[0.0, 1.0], [0.0, -1.3]])
    b = np.array([[0.0], [1.3]])
    cy, cv = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])
    s2v, s2, s2o, s1o = (bessel_poles(2, 0.25), bessel_poles(2, 1.0), bessel_poles(2, 0.25 / 3),
                         bessel_poles(1, 0.25 / 3))
    expected = {"standard": bessel_poles(3, 1.0), "nested-measured": np.concatenate([s2v, s2]),
                "nested-observer": np.concatenate([s2v, s2, s2o]), "nested-reduced": np.concatenate([s2v, s2, s1o])}
    for system, poles in expected.items():
        ss = std.controller() if system == "standard" else nested.controller(system)
        Ac, Bc, Cc, Dc = (np.asarray(m) for m in (ss.A, ss.B, ss.C, ss.D))
        feedback = Dc[:, 1:2] @ cy + Dc[:, 2:3] @ cv  # u = Cc xc + Dy y + Dv v (r = 0)
        top = np.hstack([A + b @ feedback, b @ Cc])
        bottom = np.hstack([Bc[:, 1:2] @ cy + Bc[:, 2:3] @ cv, Ac])
        assert_same_poles(np.linalg.eigvals(np.vstack([top, bottom])), poles)
        assert ss.input_labels == ["r", "y", "v"] and ss.output_labels == ["u"]
    assert_same_poles(np.linalg.eigvals(np.asarray(nested.reference_model.A)), np.concatenate([s2v, s2]))
    assert_same_poles(np.linalg.eigvals(np.asarray(nested.inner_loop.A)), s2v)


def test_api_sweep_writes_nothing_and_matches_the_cli(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    spec = {"plant": {"friction": {"model": "stribeck"}}, "reference": {"freqs": [0.5, 1.0]},
            "systems": ["standard", "nested-observer"]}
    runs = nestedctl.sweep(spec)
    assert list(tmp_path.iterdir()) == []
    p = tmp_path / "s.yaml"
    p.write_text(json.dumps(spec))
    code, _, _ = run_cli("sweep", str(p), "--out", str(tmp_path / "cli"), "--quiet")
    assert code == 0
    pd.testing.assert_frame_equal(runs, pd.read_csv(tmp_path / "cli" / "runs.csv"), check_dtype=False)
    series = nestedctl.simulate(spec, system="nested-observer", freq=1.0)
    assert list(series) == ["nested-observer_f1Hz"]
    frame = series["nested-observer_f1Hz"]
    assert frame.attrs["F"] == pytest.approx(float(runs.loc[runs["system"] == "nested-observer", "F"].iloc[1]),
                                             abs=1e-4)
    with pytest.raises(ConfigError, match=r"no run of the spec has system 'standard' and frequency 0\.7"):
        nestedctl.simulate(spec, system="standard", freq=0.7)


def test_public_surface() -> None:
    for name in nestedctl.__all__:
        assert getattr(nestedctl, name) is not None
    with pytest.raises(AttributeError):
        _ = nestedctl.not_a_thing  # type: ignore[attr-defined]


def test_readme_from_python_example_runs() -> None:
    text = (ROOT / "README.md").read_text()
    example = text.split("## From Python")[1].split("```python\n")[1].split("```")[0]
    test = doctest.DocTestParser().get_doctest(example, {}, "README From Python", "README.md", 0)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    runner.run(test)
    assert test.examples and runner.failures == 0
