"""The study runner (nestedctl/study.py) and the writers (nestedctl/outputs.py): the runner writes
nothing and names no analysis; the writers write exactly the artifacts it returns."""

from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest

from nestedctl.analyses.base import Options
from nestedctl.outputs import write_study
from nestedctl.spec import parse_spec

# the module nestedctl.study (`from nestedctl import study` is the API function nestedctl.study())
study = importlib.import_module("nestedctl.study")

SUFFIX = {"table": ".csv", "text": ".md", "figure": ".png", "record": ".json"}


def test_the_runner_writes_nothing_and_the_writer_writes_its_artifacts(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    spec = parse_spec({"systems": ["standard", "nested-reduced"], "reference": {"freqs": [0.5, 1.0]},
                       "design": {"tsv": [0.2, 0.25]}, "simulation": {"duration": 8.0}})
    done = study.run(spec, Options())
    assert list(tmp_path.iterdir()) == []
    names = {a.name + SUFFIX[a.kind] for a in done.artifacts}
    assert names == {"merit.png", "peak_error.png", "runs.csv", "table.csv", "table.md", "bandwidth.csv",
                     "bandwidth.png"}
    assert done.n_runs == len(done.runs) == 8 and set(done.results) == {"table", "comparison", "claims"}
    write_study(done, tmp_path / "o")
    assert {p.name for p in (tmp_path / "o").iterdir()} == names | {"manifest.json", "run.json"}


def test_the_runner_names_no_analysis() -> None:
    source = inspect.getsource(study)
    for word in ("robust", "bandwidth", "sampl", "belt", "timeseries", "paper", "actuator", ".csv", ".md", ".png"):
        assert not re.search(re.escape(word), source, re.IGNORECASE), word
