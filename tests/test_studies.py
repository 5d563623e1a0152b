"""The hardware studies: configs/sampling.yaml and configs/belt-resonance.yaml through the CLI.

Their headline statements (docs/studies/sampling.md, docs/studies/belt-resonance.md and docs/rig.md's
Table III) are checked on the CSVs the sweeps write, and the fresh runs equal the committed results to
their printed digits.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from nestedctl import parallel, studies, study
from nestedctl.analyses.base import Options, Sweep
from nestedctl.analyses.belt_modes import BeltModes
from nestedctl.analyses.runs import results_frame
from nestedctl.analyses.sampling import Sampling
from nestedctl.batch import simulate
from nestedctl.spec import build_runs, parse_spec
from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parent.parent
PRINTED = 1e-4
NESTED = ("nested-measured", "nested-observer", "nested-reduced")


def _sweep(tmp_path_factory: pytest.TempPathFactory, name: str) -> Path:
    out = tmp_path_factory.mktemp(name)
    code, _, err = run_cli("sweep", str(ROOT / "configs" / f"{name}.yaml"), "--out", str(out), "-q")
    assert code == 0, err
    return out


@pytest.fixture(scope="module")
def sampling(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _sweep(tmp_path_factory, "sampling")


@pytest.fixture(scope="module")
def belt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _sweep(tmp_path_factory, "belt-resonance")


def test_zoh_without_delay_costs_the_nested_systems_nothing(sampling: Path) -> None:
    """ZOH at once: every nested variant within 0.1 point of its continuous F at every T up to 20 ms; no
    system loses a whole point."""
    table = pd.read_csv(sampling / "sampling.csv")
    zoh = table[(table["controller.method"] == "zoh") & (table["controller.delay"] == 0)]
    assert (zoh[zoh["system"].isin(NESTED)]["worst_loss"] < 0.1).all()
    assert (zoh["worst_loss"] < 1.0).all()
    assert not math.isfinite(float(zoh["T_unstable_ms"].min()))


def test_the_standard_system_is_the_first_to_lose(sampling: Path) -> None:
    summary = pd.read_csv(sampling / "sampling_summary.csv")
    row = summary[(summary["controller.method"] == "zoh") & (summary["controller.delay"] == 0)].iloc[0]
    assert row["first_0.1"] == "standard at 0.5 Hz"
    assert 1.0 < row["T_loss_0.1_ms"] < 5.0


def test_forward_euler_is_the_worst_method(sampling: Path) -> None:
    summary = pd.read_csv(sampling / "sampling_summary.csv")
    at_once = summary[summary["controller.delay"] == 0].set_index("controller.method")
    euler = at_once.loc["euler", "T_loss_1_ms"]
    assert euler < 10.0
    assert all(euler < at_once.loc[m, "T_loss_1_ms"] for m in ("zoh", "foh", "tustin", "backward_diff"))


def test_a_one_sample_delay_destabilizes_the_reduced_observer_at_20_ms(sampling: Path) -> None:
    table = pd.read_csv(sampling / "sampling.csv")
    row = table[(table["controller.method"] == "zoh") & (table["controller.delay"] == 1)
                & (table["system"] == "nested-reduced")]
    assert (row["T_unstable_ms"] == 20.0).all()
    runs = pd.read_csv(sampling / "runs.csv")
    bad = runs[runs["F"].isna()]
    assert not bad.empty and bad["status"].str.startswith("the sampled loop is unstable").all()


def test_a_30_hz_belt_allows_tsv_down_to_the_papers_quarter_second(belt: Path) -> None:
    """The paper's Sec. IV: Tsv below 0.25 s excited the belt. With a 30 Hz belt measured on the cart the
    fastest stable inner loop is Tsv = 0.25 s for every nested variant, with a 1.5 Hz usable bandwidth
    there (Table III's); a stiffer belt allows a faster loop, a softer one a slower."""
    summary = pd.read_csv(belt / "belt_summary.csv")
    at30 = summary[summary["plant.belt.f_res"] == 30]
    assert (at30["fastest_stable_tsv"] == 0.25).all()
    assert (at30["bandwidth_hz_there"] == 1.5).all()
    fastest = summary.groupby("plant.belt.f_res")["fastest_stable_tsv"].max()
    assert list(fastest.index) == [20, 30, 40]
    assert fastest.is_monotonic_decreasing and fastest.iloc[0] > fastest.iloc[-1]


@pytest.mark.parametrize("name", ["sampling", "belt-resonance"])
def test_fresh_runs_equal_the_committed_results(name: str, sampling: Path, belt: Path) -> None:
    fresh = pd.read_csv((sampling if name == "sampling" else belt) / "runs.csv")
    committed = pd.read_csv(ROOT / "results" / name / "runs.csv")
    assert list(fresh.columns) == list(committed.columns)
    for col in ("F", "P_mm", "F_continuous"):
        if col in fresh:
            both = fresh[col].notna() & committed[col].notna()
            assert (fresh[col].isna() == committed[col].isna()).all()
            assert ((fresh[col][both] - committed[col][both]).abs() <= PRINTED).all(), col


@pytest.fixture(scope="module")
def table3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _sweep(tmp_path_factory, "table3")


def _hardware_table(table3: Path) -> pd.DataFrame:
    return pd.read_csv(table3 / "table.csv").set_index("freq_hz")


def test_table3_headline_figures_at_half_a_hertz(table3: Path) -> None:
    """Sec. IV: F = 96.67 % (standard) and 99.97 % (nested reduced) at 0.5 Hz on the hardware."""
    t = _hardware_table(table3)
    assert abs(t.loc[0.5, "F_standard"] - 96.67) <= 0.5
    assert abs(t.loc[0.5, "F_nested_reduced"] - 99.97) <= 0.05


def test_table3_usable_bandwidths_and_ranking(table3: Path) -> None:
    """Table III's usable bandwidths (95 %): 0.5 Hz standard, 1.5 Hz every nested variant; up to 1.5 Hz
    F(reduced) >= F(observer) >= F(measured) > F(standard), and P(reduced) < P(observer) everywhere."""
    t = _hardware_table(table3)
    freqs = sorted(t.index)

    def bandwidth(col: str) -> float:
        bw = 0.0
        for f in freqs:
            if not t.loc[f, col] >= 95.0:
                break
            bw = f
        return bw

    assert bandwidth("F_standard") == 0.5
    assert all(bandwidth(f"F_{s}") == 1.5 for s in ("nested_measured", "nested_observer", "nested_reduced"))
    for f in [f for f in freqs if f <= 1.5]:
        row = t.loc[f]
        assert row["F_nested_reduced"] >= row["F_nested_observer"] >= row["F_nested_measured"] > row["F_standard"]
    assert (t["P_nested_reduced_mm"] < t["P_nested_observer_mm"]).all()


def test_table3_fresh_run_equals_the_committed_results(table3: Path) -> None:
    fresh = pd.read_csv(table3 / "runs.csv")
    committed = pd.read_csv(ROOT / "results" / "table3" / "runs.csv")
    assert ((fresh[["F", "P_mm"]] - committed[["F", "P_mm"]]).abs() <= PRINTED).all().all()


def test_a_streamed_rig_sweep_gives_the_same_tables_in_blocks_and_in_processes(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The rig's keys streamed block by block (each block's continuous twins simulated with it, its belt
    modes made with it), here in blocks of 5 and in two local processes: the very tables of the whole
    sweep at once, and a progress in runs."""
    spec = parse_spec({"plant": {"friction": {"model": "stribeck"},
                                 "belt": {"f_res": 40.0, "zeta": 0.1, "mass_ratio": 1.0, "measure": "cart"}},
                       "controller": {"sample_period": [1e-3, 5e-3]}, "design": {"tsv": [0.25, 0.3]},
                       "systems": ["standard", "nested-reduced"], "reference": {"freqs": [0.5, 1.0]},
                       "simulation": {"duration": 8.0, "step": 5e-4}})
    runs = build_runs(spec)
    whole = studies.with_continuous(results_frame(simulate(runs)),
                                    simulate(studies.continuous_twins(runs)[0]), studies.continuous_twins(runs)[1])
    modes = studies.belt_modes(runs, whole, spec.varied)
    monkeypatch.setattr(study, "STREAM_BLOCK", 5)
    monkeypatch.setattr(parallel, "cores", lambda: 2)
    for jobs in (1, 2):
        seen: list[int] = []  # the progress counts the runs, not their twins
        belt = BeltModes(spec, Options())
        df, n = study.stream(spec, [Sampling(spec, Options()), belt], seen.append, jobs, None)
        found = belt.finish(Sweep(spec, df, n, Options())).artifacts
        got_modes = next((a.content for a in found if (a.kind, a.name) == ("table", "belt_modes")), None)
        assert n == len(runs) == 16
        assert seen == sorted(seen) and seen[-1] == 16 and max(seen) == 16
        pd.testing.assert_frame_equal(df, whole)
        assert got_modes is not None
        pd.testing.assert_frame_equal(got_modes, modes)
