"""Experiment specs: defaults, sweeps, every error with its field path."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import pytest

from nestedctl.batch import simulate
from nestedctl.catalog import PAPER_FREQS
from nestedctl.errors import ConfigError
from nestedctl.spec import build_runs, load_spec, parse_spec

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def test_empty_spec_is_the_papers_experiment() -> None:
    spec = parse_spec({})
    assert spec.freqs == PAPER_FREQS and len(spec.systems) == 4 and spec.n_runs == 24
    runs = build_runs(spec)
    nested = next(r for r in runs if r.system != "standard").design
    assert nested.tsv == 0.25 and nested.tso == pytest.approx(0.25 / 3)  # type: ignore[union-attr]
    assert {r.duration for r in runs if r.freq == 0.2} == {13.0}  # max(8, 3 Ts + 2/f)
    assert {r.duration for r in runs if r.freq == 2.0} == {8.0}


def test_lists_sweep_as_a_product() -> None:
    spec = parse_spec({"design": {"tsv": [0.15, 0.25, 0.4]}, "plant": {"beta": [1.0, 1.6]},
                       "systems": ["nested-reduced"], "reference": {"freqs": [0.5, 1.0]}})
    assert spec.varied == ["plant.beta", "design.tsv"]
    runs = build_runs(spec)
    assert len(runs) == 3 * 2 * 2
    assert {dict(r.label)["design.tsv"] for r in runs} == {0.15, 0.25, 0.4}
    r = next(r for r in runs if dict(r.label) == {"plant.beta": 1.6, "design.tsv": 0.4})
    assert r.plant_beta == 1.6 and r.design.beta == 1.6 and r.design.tsv == 0.4  # type: ignore[union-attr]


def test_model_defaults_to_plant_and_can_differ() -> None:
    runs = build_runs(parse_spec({"plant": {"beta": 1.8}, "model": {"beta": 1.3}}))
    assert all(r.plant_beta == 1.8 and r.design.beta == 1.3 for r in runs if r.system != "standard")


def test_friction_parameters_can_be_swept() -> None:
    spec = parse_spec({"plant": {"friction": {"model": "stribeck", "Fc": [0.2, 0.3], "Fs": 0.5}}})
    assert spec.varied == ["plant.friction.Fc"]
    assert {r.friction.Fc for r in build_runs(spec)} == {0.2, 0.3}  # type: ignore[union-attr]


def test_friction_table_from_a_csv_beside_the_spec(tmp_path: Path) -> None:
    (tmp_path / "curve.csv").write_text("v,F\n-0.5,-1\n0,0\n0.5,1\n")
    (tmp_path / "s.yaml").write_text("plant: {friction: {model: table, file: curve.csv}}\n")
    runs = build_runs(load_spec(tmp_path / "s.yaml"))
    assert runs[0].friction.v == (-0.5, 0.0, 0.5)  # type: ignore[union-attr]


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_config_loads_and_resolves(path: Path) -> None:
    spec = load_spec(path)
    assert len(build_runs(spec)) == spec.n_runs > 0


@pytest.mark.parametrize(
    ("data", "messages"),
    [
        ({"desing": {}}, ["desing: unknown key (allowed: name, description, plant, model, design"]),
        ({"design": {"tsv": 0.25, "tvs": 1}}, ["design.tvs: unknown key (allowed: ts, tsv, tsv_ratio"]),
        ({"design": {"ts": -1.0}}, ["design.ts: -1.0 must be > 0"]),
        ({"design": {"tsv": 1.5}}, ["design.tsv: 1.5 must be smaller than design.ts (1)"]),
        ({"design": {"tsv": [0.25, 1.2]}}, ["design.tsv: 1.2 must be smaller than design.ts (1)"]),
        ({"design": {"tso": 0.3}}, ["design.tso: 0.3 must be smaller than design.tsv (0.25)"]),
        ({"design": {"tsv": 0.2, "tsv_ratio": 0.2}}, ["design.tsv_ratio: give either design.tsv or design.tsv_ratio"]),
        ({"design": {"tso_ratio": 2}}, ["design.tso_ratio: 2 must be between 0 and 1 (exclusive)"]),
        ({"design": {"poles": "butterworth"}}, ["design.poles: 'butterworth' must be one of table, generated"]),
        ({"plant": {"alpha": "fast"}}, ["plant.alpha: 'fast' must be a finite number"]),
        ({"plant": {"beta": []}}, ["plant.beta: an empty list; give a value or a list of values"]),
        ({"plant": {"friction": {"Fc": 0.3}}}, ["plant.friction.model: missing; choose one of viscous"]),
        ({"plant": {"friction": {"model": "coulomb", "Fc": 1}}}, ["plant.friction.model: unknown friction model"]),
        ({"plant": {"friction": {"model": "stribeck", "Fc": -0.3}}}, ["plant.friction.Fc: -0.3 must be >= 0"]),
        ({"reference": {"freqs": []}}, ["reference.freqs: an empty list; give at least one frequency (Hz)"]),
        ({"reference": {"freqs": [0.5, -1]}}, ["reference.freqs: -1 must be a frequency > 0 Hz"]),
        ({"reference": {"freqs": [0.0]}}, ["reference.freqs: 0.0 must be a frequency > 0 Hz"]),
        ({"systems": ["standard", "nested"]}, ["systems: 'nested' is not a system; choose from standard"]),
        ({"systems": []}, ["systems: an empty list"]),
        ({"simulation": {"step": 0}}, ["simulation.step: 0 must be > 0"]),
        ({"simulation": {"step": 3e-4, "duration": 10.0}}, ["simulation.step: 0.0003 s does not divide"]),
        ({"simulation": {"duration": 4.0}}, ["simulation.duration: 4 s is shorter than the settling time plus one "
                                             "period at 0.2 Hz (8 s)"]),
        ({"simulation": {"record_every": 0}}, ["simulation.record_every: 0 must be a whole number >= 1"]),
        ({"outputs": {"timeseries": "yes"}}, ["outputs.timeseries: 'yes' must be true or false"]),
        ({"name": "../escape"}, ["name: '../escape' must be a plain folder name"]),
        ({"design": {"ts": 0, "foo": 1}, "systems": ["x"]},
         ["design.foo: unknown key", "design.ts: 0 must be > 0", "systems: 'x' is not a system"]),
    ],
    ids=lambda x: "" if isinstance(x, list) else str(x)[:60],
)
def test_bad_specs_list_every_error_with_its_path(data: dict[str, object], messages: list[str]) -> None:
    with pytest.raises(ConfigError) as info:
        parse_spec(data)
    errors = info.value.errors
    assert len(errors) == len(messages)
    for got, want in zip(sorted(errors), sorted(messages), strict=True):
        assert got.startswith(want), (got, want)


def test_sweep_too_large_is_refused_with_its_size() -> None:
    big = [0.1 + 0.001 * i for i in range(200)]
    with pytest.raises(ConfigError, match=re.escape("the spec resolves to 38,400,000 runs (about 77 GB of run "
                                                    "records in memory), more than the 2,000,000")):
        parse_spec({"plant": {"alpha": big, "beta": big}, "design": {"ts": big[:40]}})


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("plant: [1, 2\n", "not valid YAML (line 2, column 1)"),
        ("- a\n- b\n", "the top level must be a mapping of sections, got list"),
        ("plant: 3\n", "plant: must be a mapping, got 3"),
    ],
    ids=["malformed", "list", "section-not-mapping"],
)
def test_bad_files(tmp_path: Path, text: str, message: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_spec(p)


def test_missing_file() -> None:
    with pytest.raises(ConfigError, match=re.escape("nope.yaml: no such file")):
        load_spec("nope.yaml")


def test_exponent_numbers_are_numbers(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text("simulation: {step: 1e-4}\nplant: {friction: {model: lugre, sigma0: 1.0e4}}\nsamples: 3\n"
                 "seed: 7\nreference: {freqs: [1]}\n")
    with pytest.raises(ConfigError, match="samples: given, but no parameter is drawn from a distribution"):
        load_spec(p)
    p.write_text("simulation: {step: 1e-4}\nplant: {friction: {model: lugre, sigma0: 1.0e4}}\n")
    spec = load_spec(p)
    assert spec.values["simulation.step"] == (1e-4,) and spec.values["plant.friction.sigma0"] == (1e4,)


def test_robustness_study_varies_the_viscous_coefficient_it_claims_to() -> None:
    shipped = load_spec(CONFIGS / "robustness.yaml")
    assert "plant.friction.sigma" in shipped.random and "plant.alpha" not in shipped.varied
    data = {**shipped.raw, "samples": 2, "systems": ["nested-observer"], "reference": {"freqs": [1.0]}}
    spec = parse_spec(data)
    first, second = build_runs(spec)
    sigma = second.friction.sigma  # type: ignore[union-attr]
    assert sigma != first.friction.sigma  # type: ignore[union-attr]
    only_sigma = replace(first, friction=replace(first.friction, sigma=sigma))  # type: ignore[type-var]
    only_alpha = replace(first, plant_alpha=first.plant_alpha * 1.3)
    a, b, c = simulate([first, only_sigma, only_alpha])
    assert abs(a.F - b.F) > 1e-3  # sigma changes the plant
    assert a.F == c.F  # under the Stribeck model plant.alpha does not: that is why the study draws sigma


@pytest.mark.parametrize(
    ("friction", "allowed"),
    [
        ({"model": "viscous"}, True),
        ({"model": "stribeck", "sigma": None}, True),
        ({"model": "lugre"}, True),
        ({"model": "viscous", "alpha": 1.3}, False),
        ({"model": "coulomb-viscous"}, False),
        ({"model": "lugre", "sigma2": 1.3}, False),
    ],
    ids=lambda x: str(x),
)
def test_plant_alpha_may_vary_only_where_it_is_the_viscous_term(friction: dict[str, object], allowed: bool) -> None:
    data = {"plant": {"alpha": [1.0, 1.3], "friction": friction}, "simulation": {"step": 1e-5},
            "reference": {"freqs": [1.0]}, "systems": ["standard"]}
    if allowed:
        runs = build_runs(parse_spec(data))
        assert {r.plant_alpha for r in runs} == {1.0, 1.3}
    else:
        with pytest.raises(ConfigError, match=r"^plant\.alpha: varied, but under friction model"):
            parse_spec(data)
