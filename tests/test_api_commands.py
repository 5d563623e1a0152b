"""Issue 22: every command is a function of nestedctl.api; it returns objects and writes only given out=."""

from __future__ import annotations

import inspect
import os
import pkgutil
import pydoc
from pathlib import Path

import pandas as pd
import pytest

import nestedctl
from nestedctl import api
from nestedctl.analyses.paper import paper_layout
from nestedctl.errors import ConfigError, OutputError
from nestedctl.evaluate import Evaluated
from nestedctl.experiment import SweepOutcome
from nestedctl.export import ControllerExport
from nestedctl.fit import FitResult

QUICK = {"name": "quick", "systems": ["standard", "nested-reduced"], "reference": {"freqs": [1.0]}}
COMMANDS = ("design", "simulate", "simulate_to", "sweep", "sweep_to", "fit", "fit_friction", "evaluate", "export",
            "friction", "validate", "schema")


@pytest.fixture
def empty(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty working folder (a spec's outputs.dir, results, would be made in it)."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return work


def _nothing_in(folder: Path) -> None:
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_is_a_function_with_keyword_only_options(name: str) -> None:
    fn = getattr(api, name)
    assert inspect.isfunction(fn) and fn.__doc__
    params = list(inspect.signature(fn).parameters.values())
    # at most the spec (or the logs) positional; every option keyword-only
    assert all(p.kind is p.KEYWORD_ONLY for p in params[1:]), name


def test_help_lists_the_api() -> None:
    text = pydoc.render_doc(nestedctl, renderer=pydoc.plaintext)
    for name in COMMANDS:
        assert f"{name}`" in text or f"{name}(" in text, name
    assert nestedctl.simulate is api.simulate and inspect.isfunction(nestedctl.simulate)


def test_design(empty: Path) -> None:
    data = api.design(ts=1.0)
    assert isinstance(data, dict) and {"model", "standard"} <= set(data)
    discrete = api.design(sample_period=0.001)
    assert isinstance(discrete, dict) and discrete != data
    _nothing_in(empty)


def test_export_writes_only_given_out(empty: Path, tmp_path: Path) -> None:
    ctrl, written = api.export(system="nested-reduced", sample_period=0.001)
    assert isinstance(ctrl, ControllerExport) and written == []
    _nothing_in(empty)
    ctrl2, written = api.export(system="nested-reduced", sample_period=0.001, out=tmp_path / "ctrl",
                                formats=["json", "c"])
    assert (ctrl2.A == ctrl.A).all()
    assert written and all((tmp_path / "ctrl" / name).is_file() for name in written)


def test_validate(empty: Path) -> None:
    checked = api.validate(QUICK)
    assert isinstance(checked, api.Validation) and checked.n_runs == 2 and len(checked.runs) == 2
    _nothing_in(empty)


def test_simulate_and_simulate_to(empty: Path, tmp_path: Path) -> None:
    series = api.simulate(QUICK, system="standard")
    assert list(series) == ["standard_f1Hz"] and isinstance(series["standard_f1Hz"], pd.DataFrame)
    sim = api.simulate_to(QUICK, freq=1.0)
    assert isinstance(sim, api.Simulation) and sim.folder is None and len(sim.results) == 2
    _nothing_in(empty)
    sim = api.simulate_to(QUICK, system="standard", out=tmp_path / "sim")
    assert sim.folder == tmp_path / "sim" and (tmp_path / "sim" / "summary.csv").is_file()
    assert (tmp_path / "sim" / f"{sim.names[0]}.png").is_file()


def test_sweep_and_sweep_to(empty: Path, tmp_path: Path) -> None:
    runs = api.sweep(QUICK)
    assert isinstance(runs, pd.DataFrame) and len(runs) == 2
    _nothing_in(empty)
    outcome = api.sweep_to(QUICK, out=tmp_path / "res")
    assert isinstance(outcome, SweepOutcome) and (tmp_path / "res" / "runs.csv").is_file()
    assert outcome.runs[["system", "F"]].equals(runs[["system", "F"]])


def test_friction(empty: Path, tmp_path: Path) -> None:
    drawn = api.friction({"plant": {"friction": {"model": "stribeck", "Fs": [0.3, 0.5]}}}, vmax=0.2)
    assert isinstance(drawn, api.Curves) and drawn.file is None
    assert [c[0] for c in drawn.curves] == ["Fs = 0.3", "Fs = 0.5"]
    _nothing_in(empty)
    drawn = api.friction(QUICK, out=tmp_path / "f.png")
    assert drawn.file == tmp_path / "f.png" and drawn.file.is_file()


def test_evaluate(empty: Path, tmp_path: Path) -> None:
    sim = api.simulate_to(QUICK, out=tmp_path / "sim")
    logs = [tmp_path / "sim" / f"{name}.csv" for name in sim.names]
    before = sorted(p.name for p in (tmp_path / "sim").iterdir())
    done = api.evaluate(logs, config=QUICK)
    assert isinstance(done, Evaluated) and done.folder is None and len(done.evaluations) == 2
    assert isinstance(done.scores, pd.DataFrame) and done.table is not None
    assert sorted(p.name for p in (tmp_path / "sim").iterdir()) == before
    _nothing_in(empty)
    done = api.evaluate(logs, config=QUICK, out=tmp_path / "ev")
    assert (tmp_path / "ev" / "scores.csv").is_file() and (tmp_path / "ev" / "table.md").is_file()


SPEC = {"name": "fit", "plant": {"friction": {"model": "stribeck", "Fs": 0.4}}, "reference": {"freqs": [1.0]},
        "systems": ["standard"]}


def test_fit_and_fit_friction(empty: Path, tmp_path: Path) -> None:
    table = paper_layout(api.sweep(SPEC))
    table.to_csv(tmp_path / "target.csv", index=False)
    target = str(tmp_path / "target.csv")
    notes: list[str] = []
    done = api.fit(SPEC, params="plant.friction.Fs", compare=target, options=api.FitOptions(max_evals=1),
                   note=notes.append)
    assert isinstance(done, api.Fitted) and isinstance(done.result, FitResult) and done.folder is None
    assert done.result.params["plant.friction.Fs"] == pytest.approx(0.4, rel=1e-3)
    done = api.fit_friction(SPEC, compare=target, params=["Fs"], options=api.FitOptions(max_evals=1))
    assert isinstance(done.result, FitResult) and done.friction_model == "stribeck"
    assert sorted(os.listdir(empty)) == []
    done = api.fit_friction(SPEC, compare=target, params="Fs", options=api.FitOptions(max_evals=1),
                            out=tmp_path / "ff")
    assert done.folder == tmp_path / "ff" and (tmp_path / "ff" / "fit.json").is_file()


def test_schema(empty: Path) -> None:
    assert api.schema().startswith("{")
    table = api.schema(markdown=True)
    assert isinstance(table, str) and "plant.friction" in table
    _nothing_in(empty)


def test_the_api_says_out_for_a_bad_target(empty: Path) -> None:
    with pytest.raises(OutputError, match=r"^out=: ''"):
        api.export(system="standard", sample_period=0.001, out="")
    with pytest.raises(ConfigError, match=r"must be a \.png file"):
        api.friction(QUICK, out=empty / "f.txt")


def test_no_package_level_name_shadows_a_module() -> None:
    """``from nestedctl import X`` must give the module ``nestedctl.X`` where one exists (the API function
    ``study`` once hid the runner's module): the API names at the package level are not module names."""
    modules = {m.name for m in pkgutil.iter_modules(nestedctl.__path__)}
    shadowing = [n for n in set(nestedctl.__all__) & modules if not inspect.ismodule(getattr(nestedctl, n))]
    assert shadowing == []
