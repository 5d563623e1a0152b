"""Scoring from the sensor (outputs.score, issue 24): F and P from the measured position, as a rig's own log
computes them, beside the default, the true cart position.

Every expectation is recomputed from the run's recorded series, scored as ``nestedctl evaluate`` scores a
rig's log: the true position y, the reference yr and the measured position y_meas, which the kernel records
as the left limit (at a sample instant the previous sample's reading), so that the reading of sample t_j is
y_meas[j + 1]. An ideal sensor scores the true
position at the sample instants; the encoder's rounding moves P by at most half a count; on a belt measured at
the motor the score moves by the belt's stretch.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import yaml

from nestedctl import api
from nestedctl.analyses.runs import score_text, score_words
from nestedctl.batch import RunResult, simulate
from nestedctl.catalog import ARCHITECTURES
from nestedctl.errors import ConfigError, SimulationError
from nestedctl.evaluate import score
from nestedctl.spec import build_runs, parse_spec
from tests.conftest import run_cli

#: runs.csv and residuals.csv print F and P to 4 decimals: one unit of the last digit, and its rounding.
PRINTED_DIGIT = 1.5e-4

T = 0.002  # the controller's sample period (s): two steps of 1 ms a sample
NS = 2
#: F and P from the kernel against the same trapezoid and maximum over the recorded samples.
SAME = 1e-9
#: A Stribeck curve of a lab cart (configs/table3.yaml's local fit before issue 24)
FRICTION = {"model": "stribeck", "Fc": 0.012, "Fs": 0.520, "vs": 0.287, "delta": 2.36, "sigma": 0.208, "sign": "sat",
            "dv": 0.0209}
#: A coarse encoder, so that its rounding shows in P (m).
Q = 2e-4


def _doc(score: str | None = None, sampled: bool = True, sensors: dict[str, Any] | None = None,
         belt: dict[str, Any] | None = None, freq: float = 0.5) -> dict[str, Any]:
    doc: dict[str, Any] = {"name": "score", "plant": {"friction": dict(FRICTION)},
                           "systems": ["nested-reduced", "standard"], "reference": {"freqs": [freq]}}
    if sampled:
        doc["controller"] = {"sample_period": T}
    if sensors:
        doc["sensors"] = sensors
    if belt:
        doc["plant"]["belt"] = belt
    if score is not None:
        doc["outputs"] = {"score": score}
    return doc


def _results(doc: dict[str, Any], every: int = NS) -> list[RunResult]:
    return simulate(build_runs(parse_spec(doc, name="score")), record_every=every)


def _scores(t: np.ndarray, y: np.ndarray, yr: np.ndarray, freq: float, stop: float | None = None
            ) -> tuple[float, float]:
    """(F, P in mm) over the period ending at ``stop`` (default t[-1]) of the samples (t, y): as ``nestedctl
    evaluate`` scores a rig's log (evaluate.score: the trapezoid over the samples, the maximum in (start, end])."""
    stop = float(t[-1] if stop is None else stop)
    F, P, _ = score(t, y, yr, (stop - 1.0 / freq, stop))
    return F, P


def test_the_default_is_the_true_position_and_the_manifest_says_nothing_new() -> None:
    spec = parse_spec(_doc(), name="score")
    assert spec.score == "exact"
    assert "score" not in spec.resolved()["outputs"]  # the committed manifests stay as they are
    assert parse_spec(_doc("measured"), name="score").resolved()["outputs"]["score"] == "measured"
    a, b = _results(_doc()), _results(_doc("exact"))
    assert [(r.F, r.P_mm, r.F_prev, r.u_peak) for r in a] == [(r.F, r.P_mm, r.F_prev, r.u_peak) for r in b]


@pytest.mark.parametrize("sampled", [True, False])
def test_an_ideal_sensor_on_the_cart_scores_the_true_position_at_the_sample_instants(sampled: bool) -> None:
    every = NS if sampled else 1
    for res in _results(_doc("measured", sampled), every):
        s = res.series
        assert s is not None
        F, P = _scores(s.t, s.y, s.yr, 0.5)
        assert abs(res.F - F) < SAME and abs(res.P_mm - P) < SAME
    if not sampled:  # a continuous controller's measured position on the rigid cart is the cart's: the same run
        exact = _results(_doc("exact", sampled), every)
        assert [r.F for r in exact] == [r.F for r in _results(_doc("measured", sampled), every)]


def test_a_discrete_design_with_an_ideal_sensor_scores_exactly_the_true_position() -> None:
    """A discrete design is already scored at its sample instants: the ideal encoder's reading is the cart's
    position itself (x + 0), so the two scores are the same numbers."""
    doc = _doc(sampled=False)
    doc["design"] = {"domain": "discrete", "sample_period": T}
    exact = _results({**doc, "outputs": {"score": "exact"}})
    measured = _results({**doc, "outputs": {"score": "measured"}})
    assert [(r.F, r.P_mm, r.F_prev, r.P_prev_mm) for r in exact] == [(r.F, r.P_mm, r.F_prev, r.P_prev_mm)
                                                                    for r in measured]


def test_the_encoders_rounding_moves_p_by_at_most_half_a_count() -> None:
    sensors = {"position_resolution": Q}
    exact, measured = _results(_doc("exact", sensors=sensors)), _results(_doc("measured", sensors=sensors))
    for a, b in zip(exact, measured, strict=True):
        s = b.series
        assert s is not None
        # the reading at each sample instant t_j: y(t_j) rounded (no noise) -- not the previous sample's
        F, P = _scores(s.t, Q * np.floor(s.y / Q + 0.5), s.yr, 0.5)
        assert abs(b.F - F) < SAME and abs(b.P_mm - P) < SAME
        assert abs(b.P_mm - a.P_mm) <= 1000 * Q / 2 * (1 + 1e-6) + 1e-6  # P of the true position at every step
        assert abs(b.F - a.F) < 0.05
        assert b.P_mm != a.P_mm


def test_the_previous_samples_reading_would_bias_p() -> None:
    """What the scoring must not do: the reading of t_{k-1} scored at t_k (the recorded left limit)."""
    (res, _) = _results(_doc("measured", sensors={"position_resolution": 1e-6}))
    s = res.series
    assert s is not None and s.y_meas is not None
    _, lagged = _scores(s.t, s.y_meas, s.yr, 0.5)
    assert abs(lagged - res.P_mm) > 0.05  # v T at 0.5 Hz, 5 cm, 2 ms: about 0.3 mm


def test_noise_is_scored_as_the_controller_read_it() -> None:
    """With noise, the score's reading of t_j is the one the controller took at t_j (recorded at t_{j+1}):
    over the previous period, whose readings are all in the record."""
    for res in _results(_doc("measured", sensors={"position_resolution": Q, "position_noise": 1e-4})):
        s = res.series
        assert s is not None and s.y_meas is not None
        F, P = _scores(s.t[:-1], s.y_meas[1:], s.yr[:-1], 0.5, stop=s.t[-1] - 2.0)  # 2 s: a period at 0.5 Hz
        assert abs(res.F_prev - F) < SAME and abs(res.P_prev_mm - P) < SAME


@pytest.mark.parametrize("sampled", [False, True])
def test_a_belt_measured_at_the_motor_scores_the_motor_side(sampled: bool) -> None:
    """The motor leads the cart by the belt's stretch, which drags the cart against its friction: the
    measured position is ahead of the true one in the direction of motion, and the score is the motor's."""
    belt = {"f_res": 15.0, "zeta": 0.05, "measure": "motor"}
    every = NS if sampled else 1
    exact = _results(_doc("exact", sampled, belt=belt, freq=0.2), every)
    measured = _results(_doc("measured", sampled, belt=belt, freq=0.2), every)
    for a, b in zip(exact, measured, strict=True):
        s = b.series
        assert s is not None and s.y_meas is not None
        ym = s.y_meas if not sampled else np.append(s.y_meas[1:], np.nan)  # sampled: the reading of t_j
        F, P = _scores(s.t[:-1], ym[:-1], s.yr[:-1], 0.2, stop=s.t[-1] - 5.0)  # 5 s: a period at 0.2 Hz
        assert abs(b.F_prev - F) < SAME and abs(b.P_prev_mm - P) < SAME
        stretch = (ym - s.y)[:-1]
        v = np.gradient(s.y, s.t)[:-1]
        moving = np.abs(v) > 0.2 * np.max(np.abs(v))
        assert np.mean(np.sign(stretch[moving]) == np.sign(v[moving])) > 0.95
        assert b.F != a.F and b.P_mm != a.P_mm
        _, Pe = _scores(s.t, s.y, s.yr, 0.2)  # the exact score of the same run, at its samples
        assert abs(a.P_mm - Pe) < 1000 * np.max(np.abs(np.diff(s.y)))  # (a's metric is at every step)
        assert abs(b.P_mm - Pe) <= 1000 * np.max(np.abs(stretch)) + 1e-6


@pytest.mark.parametrize(("value", "message"), [
    ("true", "outputs.score: 'true' must be one of exact, measured"),
    (True, "outputs.score: true (a YAML boolean) must be exact (the true cart position) or measured"),
    ("sensor", "outputs.score: 'sensor' must be one of exact, measured"),
    (["exact", "measured"], "outputs.score: ['exact', 'measured'] must be one of exact, measured"),
])
def test_bad_values_of_the_key_get_their_one_line_message(value: Any, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_spec(_doc(value), name="score")
    assert str(err.value).strip() == message


def test_a_run_with_an_unknown_score_is_refused() -> None:
    run = build_runs(parse_spec(_doc(), name="score"))[0]
    with pytest.raises(SimulationError, match=r"^runs\[0\]\.score: 'x' must be one of exact, measured$"):
        simulate([dataclasses.replace(run, score="x")])


@pytest.mark.parametrize("score", ["exact", "measured"])
def test_the_tables_and_the_manifest_say_what_was_scored(score: str, tmp_path: Path) -> None:
    """A spec scored from the measured position says so in runs.csv, table.md, comparison.md and manifest.json;
    the default adds nothing (the committed results, all of the true position, are unchanged)."""
    doc = _doc(score, sensors={"position_resolution": Q}, belt={"f_res": 30.0, "zeta": 0.1, "measure": "cart"})
    doc["outputs"] = {"score": score, "compare": "table3"}
    doc["systems"] = list(ARCHITECTURES)
    doc["reference"] = {"freqs": [0.5, 1.0]}
    api.sweep(doc, out=tmp_path)
    runs = pd.read_csv(tmp_path / "runs.csv")
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    said = "Scored from the measured position (encoder, cart side)"
    texts = [(tmp_path / name).read_text() for name in ("table.md", "comparison.md")]
    if score == "exact":
        assert "scored_from" not in runs.columns and "scored_from" not in manifest
        assert "score" not in manifest["spec"]["outputs"]
        assert not any("Scored from" in t for t in texts)
        return
    assert set(runs["scored_from"]) == {"measured position (encoder, cart side)"}
    assert all(said in t for t in texts)
    assert manifest["spec"]["outputs"]["score"] == "measured" and manifest["scored_from"].startswith(said)


def test_the_words_name_the_sensors_side_and_kind() -> None:
    assert score_words("exact", True, "motor") == "true position"
    assert score_words("measured", True, "motor") == "measured position (encoder, motor side)"
    assert score_words("measured", False, "cart") == "measured position (exact, cart side)"
    run = build_runs(parse_spec(_doc("measured", sampled=False, belt={"f_res": 30.0, "measure": "motor"}),
                                name="score"))[0]
    assert score_text(run) == "measured position (exact, motor side)"


def test_a_fit_scores_its_cells_as_the_sweep_does(tmp_path: Path) -> None:
    # a belt measured at the motor: its measured score differs from the cart's true position by points of
    # F at 2 Hz, so a fit that dropped outputs.score (as it once did) would match the wrong numbers
    spec = ("plant: {friction: {model: stribeck}, belt: {f_res: 30.0, zeta: 0.1, measure: motor}}\n"
            "controller: {sample_period: 0.001}\nsensors: {position_resolution: 2.0e-5, velocity: difference}\n"
            "reference: {freqs: [0.5, 2.0]}\nsystems: [standard, nested-reduced]\n"
            "outputs: {score: measured, compare: table3}\n")
    (tmp_path / "s.yaml").write_text(spec)
    code, _, err = run_cli("sweep", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "sweep"), "-q")
    assert code == 0, err
    code, _, err = run_cli("fit", str(tmp_path / "s.yaml"), "--params", "plant.friction.Fs", "--max-evals", "1",
                           "--out", str(tmp_path / "fit"), "-q")
    assert code == 0, err
    swept = pd.read_csv(tmp_path / "sweep" / "runs.csv")
    cells = pd.read_csv(tmp_path / "fit" / "residuals.csv").merge(swept, on=["system", "freq_hz"])
    start = np.where(cells["quantity"] == "F", cells["F"], cells["P_mm"])
    assert np.max(np.abs(cells["start"] - start)) <= PRINTED_DIGIT
    # the premise: here the measured score and the true position's differ
    doc = parse_spec(yaml.safe_load(spec.replace("score: measured", "score: exact")))
    true_f = {(r.run.system, r.run.freq): r.F for r in simulate(build_runs(doc))}
    assert max(abs(f - true_f[(s, q)]) for s, q, f in zip(swept["system"], swept["freq_hz"], swept["F"],
                                                           strict=True)) > 100 * PRINTED_DIGIT
