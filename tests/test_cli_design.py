"""``nestedctl design``: table, JSON, config, bad options."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from nestedctl.design import (
    MAX_ALPHA_TS,
    MAX_LOOP_POLE,
    MAX_OBSERVER_POLE,
    MAX_SETTLING_TIME,
    nested_design,
    standard_design,
)
from nestedctl.errors import DesignError
from nestedctl.poles import bessel_poles
from tests.conftest import run_cli


def test_design_prints_every_gain_of_the_papers_design() -> None:
    code, out, _ = run_cli("design", "--tsv", "0.25")
    assert code == 0
    d, s = nested_design(), standard_design()
    for name in ("L1v", "L2v", "K", "l", "L1", "L2"):
        assert f"{name} = " in out
    for value in (s.L2, d.L1v, d.L2v, d.outer.L2, d.reduced.l, *s.L1, *d.outer.L1, *d.observer.K):
        assert f"{value:.6g}" in out
    assert "-16.2120+9.3600j" in out and "-48.6360+28.0800j" in out and "-55.4400" in out


def test_json_round_trips() -> None:
    code, out, _ = run_cli("design", "--format", "json", "--tsv", "0.2")
    assert code == 0
    data = json.loads(out)
    d = nested_design(tsv=0.2)
    assert data["inner"]["L1v"] == d.L1v and data["inner"]["L2v"] == d.L2v
    assert data["outer"]["L1"] == list(d.outer.L1) and data["observer"]["K"] == list(d.observer.K)
    assert data["reduced_observer"]["l"] == d.reduced.l
    assert data["settling_times_s"] == {"ts": 1.0, "tsv": 0.2, "tso": pytest.approx(0.2 / 3)}
    for key in ("standard", "inner", "outer", "observer", "reduced_observer"):
        req = np.array([complex(*p) for p in data[key]["requested_poles"]])
        ach = np.array([complex(*p) for p in data[key]["achieved_poles"]])
        np.testing.assert_allclose(ach, req, atol=1e-8 * np.max(np.abs(req)))
    assert json.loads(json.dumps(data)) == data


def test_options_override_the_paper_values() -> None:
    code, out, _ = run_cli("design", "--format", "json", "--alpha", "2", "--beta", "0.5", "--ts", "2",
                           "--tso-ratio", "0.5")
    assert code == 0
    data = json.loads(out)
    assert data["model"] == {"alpha": 2.0, "beta": 0.5}
    assert data["settling_times_s"] == {"ts": 2.0, "tsv": 0.5, "tso": 0.25}


def test_design_from_config(tmp_path: Path) -> None:
    cfg = tmp_path / "spec.yaml"
    cfg.write_text("plant: {alpha: 1.0, beta: 2.0}\ndesign: {ts: 2.0, tsv: 0.4}\n")
    code, out, _ = run_cli("design", "--config", str(cfg), "--format", "json")
    assert code == 0
    data = json.loads(out)
    assert data["model"] == {"alpha": 1.0, "beta": 2.0}
    assert data["settling_times_s"]["tsv"] == 0.4
    code, out, _ = run_cli("design", "--config", str(cfg), "--format", "json", "--tsv", "0.3")
    assert json.loads(out)["settling_times_s"]["tsv"] == 0.3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--alpha", "0"], "error: model.alpha: 0.0 must be > 0"),
        (["--beta", "-1.3"], "error: model.beta: -1.3 must be > 0"),
        (["--ts", "nan"], "error: design.ts: nan must be a finite number"),
        (["--tsv", "-0.25"], "error: design.tsv: -0.25 must be > 0"),
        (["--tsv", "1.5"], "error: design.tsv: 1.5 must be smaller than design.ts (1)"),
        (["--tsv", "0.2", "--tso", "0.3"], "error: design.tso: 0.3 must be smaller than design.tsv (0.2)"),
        (["--tso", "inf"], "error: design.tso: inf must be a finite number"),
        (["--tso-ratio", "1.5"], "error: design.tso_ratio: 1.5 must be between 0 and 1 (exclusive)"),
        (["--tso", "0.01", "--tso-ratio", "0.5"],
         "error: design.tso_ratio: give either design.tso or design.tso_ratio, not both"),
        (["--config", "does-not-exist.yaml"], "error: does-not-exist.yaml: no such file"),
    ],
    ids=lambda x: " ".join(x) if isinstance(x, list) else "",
)
def test_bad_options_exit_1_with_one_line(args: list[str], message: str) -> None:
    code, out, err = run_cli("design", *args)
    assert code == 1
    assert err.strip() == message
    assert out == ""
    assert "Traceback" not in err


def test_swept_design_in_config_is_refused(tmp_path: Path) -> None:
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text("design: {tsv: [0.2, 0.25]}\n")
    code, _, err = run_cli("design", "--config", str(cfg))
    assert code == 1
    assert err.strip() == "error: design.tsv: the spec sweeps it; 'design' shows one design, give a single value"


def test_help_explains_options_in_the_papers_terms() -> None:
    code, out, _ = run_cli("design", "--help")
    assert code == 0
    for words in ("Tsv", "inner velocity loop", "Ts", "Tso", "alpha", "beta", "json"):
        assert words in out
    code, out, _ = run_cli("--help")
    assert code == 0 and "design" in out and "Vaccaro" in out


def test_help_shows_bracketed_text_literally() -> None:
    # rich markup would eat "[default: ...]" and "nestedctl[dask]"
    code, out, _ = run_cli("sweep", "--help")
    assert code == 0
    assert "[default: <outputs.dir>/<name>]" in out and "nestedctl[dask]" in out
    code, out, _ = run_cli("design", "--help")
    assert "[s2/Tsv, s2/Ts]" in out


@pytest.mark.parametrize("source", ["table", "generated"])
def test_the_design_range_is_placed_accurately(source: str) -> None:
    """At the edges of the range design_range_problems allows, every pole is placed (the designs
    check their achieved poles against the requested ones); just beyond them, a clear refusal."""
    def fastest(order: int) -> float:
        return float(np.max(np.abs(bessel_poles(order, 1.0, source))))  # type: ignore[arg-type]

    ts_min = fastest(3) / MAX_LOOP_POLE * 1.001
    tsv_min = fastest(2) / MAX_LOOP_POLE * 1.001
    tso_min = fastest(2) / MAX_OBSERVER_POLE * 1.001
    for ts, tsv, tso in [(4 * tsv_min, tsv_min, tso_min), (1.0, tsv_min, tso_min), (MAX_SETTLING_TIME, None, None),
                         (ts_min * 4, None, None)]:
        top = min(MAX_LOOP_POLE, MAX_ALPHA_TS / ts) * 0.999
        for alpha in (1e-300, min(1.3, top), top):
            for beta in (1e-12, 1.3, 1e12):
                nested_design(alpha, beta, ts, tsv, tso, source)  # type: ignore[arg-type]
                standard_design(alpha, beta, ts, source)  # type: ignore[arg-type]
    for kwargs, field in [({"ts": ts_min / 1.01}, "ts"), ({"tsv": tsv_min / 1.01}, "tsv"),
                          ({"tso": tso_min / 1.01}, "tso"), ({"ts": MAX_SETTLING_TIME * 1.01}, "ts"),
                          ({"alpha": MAX_LOOP_POLE * 1.01, "ts": 0.01}, "alpha"), ({"alpha": 1.01e3}, "alpha"),
                          ({"beta": 1.01e12}, "beta"), ({"beta": 0.99e-12}, "beta")]:
        with pytest.raises(DesignError, match=rf"^{field}: "):
            nested_design(pole_source=source, **kwargs)  # type: ignore[arg-type]
