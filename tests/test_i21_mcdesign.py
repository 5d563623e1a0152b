"""Issue 21, audit rows B1 and B2: Monte Carlo draws designed in a batch, and the set-up counted.

B1: ``validate`` on 150,000 draws of ``plant.beta`` took 394 s and 1.2 GB, every draw designed one at a
time (2.6 ms, 8 kB each). The draws are now designed in batches (nestedctl.design.standard_designs,
nested_designs), which must give the designs of the one-at-a-time functions. B2: the estimate and the
work budget left that set-up out; both count SETUP_PER_RUN per run now.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import nestedctl.spec as spec_mod
from nestedctl.design import (
    BATCH_RTOL,
    NestedDesign,
    TrackingDesign,
    design_range_problems,
    nested_design,
    nested_designs,
    range_suspects,
    standard_design,
    standard_designs,
)
from nestedctl.discrete import discrete_nested_design, discrete_standard_design
from nestedctl.errors import ConfigError, DesignError
from nestedctl.spec import SETUP_PER_RUN, build_runs, duration_text, iter_runs, parse_spec
from tests.conftest import assert_same_poles, run_cli

TRACKING_FIELDS = ("A", "b", "c", "poles", "L1", "L2", "Ar", "br", "cr")
#: The audit's spec: the design follows the drawn plant (no model section), one system, one frequency.
FOLLOW: dict[str, Any] = {"samples": 40, "seed": 7,
                          "plant": {"beta": {"distribution": "uniform", "low": 0.91, "high": 1.69}},
                          "systems": ["nested-reduced"], "reference": {"freqs": [0.5]}}


def assert_same_tracking(a: TrackingDesign, b: TrackingDesign) -> None:
    for f in TRACKING_FIELDS:
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=BATCH_RTOL, atol=0, err_msg=f)


def assert_same_nested(a: NestedDesign, b: NestedDesign) -> None:
    assert (a.alpha, a.beta, a.ts, a.tsv, a.tso) == pytest.approx((b.alpha, b.beta, b.ts, b.tsv, b.tso),
                                                                  rel=BATCH_RTOL)
    assert_same_tracking(a.inner, b.inner)
    assert_same_tracking(a.outer, b.outer)
    for f in ("A1", "b1", "c1"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=BATCH_RTOL, atol=0, err_msg=f)
    for f in ("Ao", "bo", "co", "poles", "K"):
        np.testing.assert_allclose(getattr(a.observer, f), getattr(b.observer, f), rtol=BATCH_RTOL, atol=0)
    assert (a.reduced.pole, a.reduced.l) == pytest.approx((b.reduced.pole, b.reduced.l), rel=BATCH_RTOL)
    np.testing.assert_allclose(a.reduced.Ao, b.reduced.Ao, rtol=BATCH_RTOL, atol=0)


@pytest.mark.parametrize(("ts", "tsv", "tso", "source"), [
    (1.0, None, None, "table"), (0.5, 0.1, 0.01, "table"), (3.0, 1.0, 0.2, "generated"), (0.02, 0.004, 1e-4, "table"),
])
def test_a_batch_gives_the_designs_of_one_at_a_time_and_places_their_poles(
        ts: float, tsv: float | None, tso: float | None, source: Any) -> None:
    rng = np.random.default_rng(21)
    alpha, beta = rng.uniform(0.05, 40.0, 60), 10.0 ** rng.uniform(-3, 3, 60)
    std = standard_designs(alpha, beta, ts, source)
    nested = nested_designs(alpha, beta, ts, tsv, tso, source)
    for i in range(alpha.size):
        assert isinstance(std[i], TrackingDesign) and isinstance(nested[i], NestedDesign)
        assert_same_tracking(std[i], standard_design(alpha[i], beta[i], ts, source))
        assert_same_nested(nested[i], nested_design(alpha[i], beta[i], ts, tsv, tso, source))
        assert_same_poles(std[i].achieved_poles, std[i].poles)
        assert_same_poles(nested[i].inner.achieved_poles, nested[i].inner.poles)
        assert_same_poles(nested[i].outer.achieved_poles, nested[i].outer.poles)
        assert_same_poles(nested[i].observer.achieved_poles, nested[i].observer.poles)
        assert nested[i].reduced.achieved_pole == pytest.approx(nested[i].reduced.pole, rel=1e-9)


def test_a_model_that_cannot_be_designed_gets_the_error_of_its_one_at_a_time_design() -> None:
    alpha = [1.3, 1.3, -1.0, 1.3, 3e4, 1.3]
    beta = [1.3, 0.0, 1.3, 1e13, 1.3, 0.8]
    wanted: list[tuple[list[Any], Any]] = [
        (standard_designs(alpha, beta), lambda a, b: standard_design(a, b, 1.0)),
        (nested_designs(alpha, beta, 1.0, 0.25, 0.05), lambda a, b: nested_design(a, b, 1.0, 0.25, 0.05))]
    for batch, one in wanted:
        for i, got in enumerate(batch):
            try:
                want = one(alpha[i], beta[i])
            except DesignError as exc:
                assert isinstance(got, DesignError) and str(got) == str(exc)
            else:
                assert not isinstance(got, DesignError)
                (assert_same_tracking if isinstance(want, TrackingDesign) else assert_same_nested)(got, want)
    assert "beta: 1e+13 is beyond the design's range" in str(standard_designs(alpha, beta)[3])
    # settling times refused: every model gets the refusal
    assert {str(e) for e in nested_designs([1.3, 2.0], [1.3, 1.3], 1.0, 2.0, None)} == {
        "tsv: 2 must be smaller than ts (1)"}


def test_the_parts_that_the_drawn_value_does_not_enter_are_shared_and_read_only() -> None:
    designs = nested_designs([1.3] * 3, [0.9, 1.1, 1.5])
    assert designs[0].inner.A is designs[2].inner.A and designs[0].outer.poles is designs[1].outer.poles
    assert designs[0].outer.A is designs[0].A1  # one array, not a copy
    assert designs[0].inner.L1 is not designs[1].inner.L1
    for d in designs:
        assert not d.outer.L1.flags.writeable and not d.outer.poles.flags.writeable and not d.A1.flags.writeable


def test_sweep_runs_carry_the_designs_of_one_at_a_time_across_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(spec_mod, "DESIGN_BLOCK", 7)  # 40 draws: blocks of 7, the last one of 5
    spec = parse_spec(FOLLOW | {"systems": ["standard", "nested-observer"]})
    runs = build_runs(spec)
    assert len(runs) == 80 and [r.system for r in runs[:2]] == ["standard", "nested-observer"]
    for r in runs:
        assert r.design.beta == r.plant_beta if isinstance(r.design, NestedDesign) else True
        if r.system == "standard":
            assert isinstance(r.design, TrackingDesign)
            assert_same_tracking(r.design, standard_design(1.3, r.plant_beta))
        else:
            assert isinstance(r.design, NestedDesign)
            assert_same_nested(r.design, nested_design(1.3, r.plant_beta))
    assert [dict(r.label)["sample"] for r in runs[::2]] == list(range(40))


def test_a_fixed_design_model_is_designed_once_and_a_discrete_design_per_draw() -> None:
    nominal = build_runs(parse_spec(FOLLOW | {"model": {"beta": 1.3}}))
    assert len({id(r.design) for r in nominal}) == 1
    disc = parse_spec(FOLLOW | {"samples": 5, "systems": ["standard", "nested-reduced"],
                                "design": {"domain": "discrete", "sample_period": 0.002}})
    for r in build_runs(disc):
        want = (discrete_standard_design(1.3, r.plant_beta, 1.0, 0.002) if r.system == "standard" else
                discrete_nested_design(1.3, r.plant_beta, 1.0, None, None, 0.002))
        np.testing.assert_allclose(r.design.outer.L1 if r.system != "standard" else r.design.L1,  # type: ignore[union-attr]
                                   want.outer.L1 if r.system != "standard" else want.L1,  # type: ignore[union-attr]
                                   rtol=BATCH_RTOL, atol=0)
        assert_same_poles(want.achieved_poles if r.system == "standard" else want.outer.achieved_poles,  # type: ignore[union-attr]
                          r.design.achieved_poles if r.system == "standard" else r.design.outer.achieved_poles)  # type: ignore[union-attr]


def test_a_draw_that_cannot_be_designed_stops_the_runs_with_its_label(monkeypatch: pytest.MonkeyPatch) -> None:
    spec = parse_spec(FOLLOW | {"samples": 3})
    bad = spec.values["plant.beta"][1]
    real = nested_designs

    def failing(alpha: Any, beta: Any, *args: Any) -> list[Any]:
        out = real(alpha, beta, *args)
        return [DesignError("outer position loop: pole placement failed") if b == bad else d
                for b, d in zip(beta, out, strict=True)]

    monkeypatch.setattr(spec_mod, "nested_designs", failing)
    with pytest.raises(ConfigError, match=rf"design \(sample = 1, plant.beta = {bad}\): outer position loop: pole"):
        list(iter_runs(spec))


def test_the_range_check_of_many_designs_agrees_with_design_range_problems() -> None:
    rng = np.random.default_rng(5)
    n = 400
    ts = 10.0 ** rng.uniform(-4, 5.5, n)
    tsv, tso = ts * rng.uniform(0.01, 0.9, n), ts * rng.uniform(1e-6, 0.009, n)
    alpha, beta = 10.0 ** rng.uniform(-2, 5, n), 10.0 ** rng.uniform(-14, 14, n)
    sources: list[Any] = ["table", "generated"]
    for source in sources:
        got = range_suspects(alpha, beta, ts, tsv, tso, source)
        want = [bool(design_range_problems(alpha[i], ts[i], tsv[i], tso[i], source, beta[i]))
                for i in range(n)]
        assert got.tolist() == want and 0 < sum(want) < n


def test_drawn_betas_beyond_the_design_range_are_refused_by_the_check() -> None:
    data = FOLLOW | {"plant": {"beta": {"distribution": "uniform", "low": 1e-14, "high": 2e-14}}}
    with pytest.raises(ConfigError) as exc:
        parse_spec(data)
    first = float(parse_spec(data | {"model": {"beta": 1.3}}).values["plant.beta"][0])
    assert exc.value.errors[0] == (f"plant.beta: {first:g} is beyond the design's range of input gains (1e-12 to "
                                   "1e+12 m/s^2 per V): the gains scale as 1/beta")
    assert len(exc.value.errors) == 40  # one line for each distinct draw, as before


def test_the_estimate_counts_the_set_up_of_the_runs() -> None:
    spec = parse_spec(FOLLOW | {"samples": 16_000})
    text = spec.estimate()
    sim = spec.run_steps() / spec_mod.ENGINE_RATE
    assert (f"and {duration_text(16_000 * SETUP_PER_RUN)} to set up the runs ({SETUP_PER_RUN * 1e3:g} ms a run"
            in text)
    assert text.endswith(f"about {duration_text(sim + 16_000 * SETUP_PER_RUN)} in all")


def test_the_budget_counts_the_set_up_of_the_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    data = FOLLOW | {"samples": 2_000}  # 16e6 run-steps: far under the budget
    parse_spec(data)
    monkeypatch.setattr(spec_mod, "SETUP_PER_RUN", 1.0)  # 2,000 s of set-up: 2.2e10 run-steps' worth
    with pytest.raises(ConfigError) as exc:
        parse_spec(data)
    assert exc.value.errors[0].startswith(
        "the spec asks for 16,000,000 run-steps (2,000 runs) and the set-up of 2,000 runs (1000 ms each, as much "
        "as 2.2e+10 run-steps), about 33 min at the engine's 11 M run-steps/s: beyond the budget")
    parse_spec(data, force=True)


def test_validate_counts_every_run_and_shows_the_first_20(tmp_path: Path) -> None:
    p = tmp_path / "mc.yaml"
    p.write_text("samples: 30\nplant:\n  beta: {distribution: uniform, low: 0.91, high: 1.69}\n"
                 "systems: [nested-reduced]\nreference: {freqs: [0.5]}\n")
    code, out, err = run_cli("validate", str(p))
    assert code == 0, err
    assert "valid. 30 runs = 30 parameter point(s)" in out and "  run 19: nested-reduced" in out
    assert "  run 20:" not in out and "  ... and 10 more" in out
