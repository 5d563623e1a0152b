"""Issue 21, what a newcomer trips on: the design records carry what the package docstring lists;
runs without a frequency (step, move, file) are keyed by their reference in the tables and drawn as
bars or against their parameter; every figure keeps its lines visible, its units and its legend off
the data."""

from __future__ import annotations

import re
from pathlib import Path

import control
import numpy as np
import pandas as pd
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

import nestedctl
import nestedctl.figures as figures
from nestedctl import experiment, study
from nestedctl.analyses.runs import reference_text
from nestedctl.catalog import ARCHITECTURES
from nestedctl.charts import (
    F_FLOOR,
    chart_per_system,
    chart_versus_frequency,
    chart_versus_parameter,
    param_label,
    plottable,
)
from nestedctl.design import nested_design, plant_matrices, standard_design
from nestedctl.figures import SYSTEM_STYLES, Chart, Charts, Plotter, draw, layered
from nestedctl.spec import build_runs, load_spec, parse_spec
from tests.conftest import assert_same_poles

ROOT = Path(__file__).resolve().parent.parent
#: Two StateSpace objects built from the same numbers by different code compare to this.
SS_TOL = 1e-12


# ----------------------------------------------------------------------------- item 1: the records

def _documented() -> list[str]:
    """The attributes the package docstring lists for the design records."""
    doc = nestedctl.__doc__ or ""
    part = doc[doc.index(":func:`standard_design`"):doc.index(":class:`ConfigError`")]
    return sorted(set(re.findall(r"``(\w+)(?:\(\))?``", part)) - {"StateSpace"})


def test_the_docstring_lists_the_records_attributes() -> None:
    assert _documented() == ["controller", "inner_loop", "plant", "reference_model"]


@pytest.mark.parametrize("make", [standard_design, nested_design], ids=["standard", "nested"])
def test_both_designs_carry_reference_model_plant_and_controller(make: object) -> None:
    d = make()  # type: ignore[operator]
    for name in ("reference_model", "plant"):
        assert isinstance(getattr(d, name), control.StateSpace), name
    assert isinstance(d.controller(), control.StateSpace)


def test_a_nested_designs_plant_is_the_cart_of_eq_6() -> None:
    d = nested_design(alpha=1.1, beta=1.7)
    A, b, c = plant_matrices(1.1, 1.7)
    p = d.plant
    assert (p.ninputs, p.noutputs, p.nstates) == (1, 1, 2)
    assert np.allclose(p.A, A, rtol=0, atol=SS_TOL) and np.allclose(p.B.ravel(), b, rtol=0, atol=SS_TOL)
    assert np.allclose(p.C.ravel(), c, rtol=0, atol=SS_TOL) and np.allclose(p.D, 0.0)
    std = standard_design(alpha=1.1, beta=1.7).plant  # the standard design's plant: the same model
    assert np.allclose(std.A, p.A, rtol=0, atol=SS_TOL) and np.allclose(std.B, p.B, rtol=0, atol=SS_TOL)


def test_a_nested_designs_inner_loop_and_controllers() -> None:
    d = nested_design()
    inner = d.inner_loop
    assert isinstance(inner, control.StateSpace) and (inner.ninputs, inner.noutputs) == (1, 1)
    assert_same_poles(np.linalg.eigvals(np.asarray(inner.A)), d.inner.poles)
    for system in ARCHITECTURES[1:]:
        ctrl = d.controller(system)
        assert isinstance(ctrl, control.StateSpace) and ctrl.ninputs == 3, system
    assert d.reference_model.nstates == 4


def test_every_documented_attribute_exists_on_the_record_it_is_documented_for() -> None:
    nested, std = nested_design(), standard_design()
    for name in _documented():
        assert hasattr(nested, name), name
        if name != "inner_loop":  # documented for the nested design only
            assert hasattr(std, name), name
    assert "a nested design also ``inner_loop``" in (nestedctl.__doc__ or "")


# ----------------------------------------------------------------------------- item 2: references

STEP = """
name: s
plant:
  friction: {model: stribeck}
reference: {signal: step, amplitude: 0.02, start: 0.5}
simulation: {duration: 4}
systems: [standard, nested-reduced]
"""


def _step_spec(tmp_path: Path, text: str = STEP) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(text)
    return path


def test_step_runs_are_keyed_by_their_reference_and_have_no_frequency(tmp_path: Path) -> None:
    out = experiment.run_sweep(load_spec(_step_spec(tmp_path)), tmp_path / "o")
    runs = pd.read_csv(tmp_path / "o" / "runs.csv", keep_default_na=False)
    assert list(runs.columns[:3]) == ["system", "reference", "freq_hz"]
    assert list(runs["reference"]) == ["step 20 mm at 0.5 s"] * 2
    assert list(runs["freq_hz"]) == ["", ""]  # empty, not 0
    table = (tmp_path / "o" / "table.csv").read_text().splitlines()
    assert table[0].startswith("reference,freq_hz,F_standard,")
    assert table[1].startswith("step 20 mm at 0.5 s,,")
    md = (tmp_path / "o" / "table.md").read_text()
    assert "| reference | F_standard |" in md and "| step 20 mm at 0.5 s |" in md and "nan" not in md
    assert out.table["F_standard"].notna().all()


def test_a_trapezoid_and_a_file_are_named_too() -> None:
    base = {"name": "t", "plant": {"friction": {"model": "stribeck"}}, "simulation": {"duration": 3},
            "systems": ["nested-reduced"]}
    trap = parse_spec({**base, "reference": {"signal": "trapezoid", "distance": 0.03, "speed": 0.1,
                                             "acceleration": 0.5}})

    run = build_runs(trap)[0]
    assert reference_text(run) == "trapezoid 30 mm (100 mm/s, 500 mm/s²) at 0 s"


def test_sine_tables_have_no_reference_column(tmp_path: Path) -> None:
    spec = parse_spec({"name": "t", "reference": {"freqs": [0.5]}, "systems": ["standard"],
                       "plant": {"friction": {"model": "stribeck"}}})
    experiment.run_sweep(spec, tmp_path / "o")
    assert (tmp_path / "o" / "runs.csv").read_text().splitlines()[0].startswith("system,freq_hz,F,")


def _artists(chart: Chart, method: str) -> list[tuple[tuple[object, ...], dict[str, object]]]:
    return [(a, k) for m, a, k in chart.artists if m == method]


def test_a_step_sweep_draws_a_bar_per_system_not_a_point_at_0_hz(tmp_path: Path) -> None:
    sent: list[tuple[object, str]] = []

    class Keep(Plotter):
        def draw(self, chart: Chart | Charts, path: Path) -> None:
            sent.append((chart, path.name))
            super().draw(chart, path)

    experiment.run_sweep(load_spec(_step_spec(tmp_path)), tmp_path / "o", plotter=Keep())
    charts = dict((name, chart) for chart, name in sent)
    merit, peak = charts["merit.png"], charts["peak_error.png"]
    assert isinstance(merit, Chart) and isinstance(peak, Chart)
    assert len(_artists(merit, "bar")) == 2 and len(_artists(peak, "bar")) == 1  # P of the nested system only
    assert merit.xticks == ([0.0, 1.0], ["standard", "nested-reduced"])
    assert "step 20 mm at 0.5 s" in merit.xlabel
    assert not any(a[0] == [0.0] for a, _ in _artists(merit, "plot"))  # nothing drawn at 0 Hz
    texts = [a[2] for a, _ in _artists(merit, "text")]
    assert all(str(t).endswith(" %") for t in texts)


def test_a_step_sweep_with_a_parameter_draws_f_against_it(tmp_path: Path) -> None:
    text = STEP + "design: {tsv: [0.2, 0.3]}\n"
    sent: list[tuple[object, str]] = []

    class Keep(Plotter):
        def draw(self, chart: Chart | Charts, path: Path) -> None:
            sent.append((chart, path.name))
            super().draw(chart, path)

    experiment.run_sweep(load_spec(_step_spec(tmp_path, text)), tmp_path / "o", plotter=Keep())
    merit = dict((n, c) for c, n in sent)["merit.png"]
    assert isinstance(merit, Chart) and merit.xlabel == "design.tsv (s)"
    lines = [(a, k) for a, k in _artists(merit, "plot") if k.get("label") in ("standard", "nested-reduced")]
    assert [a[0] for a, _ in lines] == [[0.2, 0.3], [0.2, 0.3]]
    runs = pd.read_csv(tmp_path / "o" / "runs.csv")
    assert runs["freq_hz"].isna().all() and runs["reference"].nunique() == 1


def test_the_early_and_the_streamed_step_sweep_write_the_same_files(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    spec = load_spec(_step_spec(tmp_path))
    experiment.run_sweep(spec, tmp_path / "early")
    monkeypatch.setattr(study, "STREAM_BLOCK", spec.n_runs - 1)
    experiment.run_sweep(spec, tmp_path / "streamed")
    for name in ("merit.png", "peak_error.png", "runs.csv", "table.csv", "table.md"):
        assert (tmp_path / "early" / name).read_bytes() == (tmp_path / "streamed" / name).read_bytes(), name


def test_a_monte_carlo_step_is_tabled_and_boxed_by_its_reference(tmp_path: Path) -> None:
    drawn = "samples: 3\nseed: 1\nplant:\n  beta: {distribution: uniform, low: 1.2, high: 1.4}\n"
    text = STEP.replace("plant:\n", drawn)
    experiment.run_sweep(load_spec(_step_spec(tmp_path, text)), tmp_path / "o")
    robust = pd.read_csv(tmp_path / "o" / "robustness.csv")
    assert list(robust["reference"]) == ["step 20 mm at 0.5 s"] * 2 and list(robust["samples"]) == [3, 3]
    assert robust["F_q50"].notna().all()  # not dropped for want of a frequency
    assert (tmp_path / "o" / "robustness.png").exists()


def test_a_sampled_step_gets_its_sampling_table_and_no_bandwidth(tmp_path: Path) -> None:
    text = STEP + "controller: {sample_period: [0.001, 0.005]}\n"
    experiment.run_sweep(load_spec(_step_spec(tmp_path, text)), tmp_path / "o")
    samp = pd.read_csv(tmp_path / "o" / "sampling.csv")
    assert list(samp["system"]) == ["standard", "nested-reduced"]
    assert list(samp["reference"]) == ["step 20 mm at 0.5 s"] * 2 and samp["F_continuous"].notna().all()
    assert not (tmp_path / "o" / "bandwidth.csv").exists()  # a usable bandwidth needs frequencies
    assert (tmp_path / "o" / "sampling.png").exists()


# ----------------------------------------------------------------------------- item 3: the figures

def test_coinciding_systems_stay_apart_by_style() -> None:
    looks = [tuple(sorted(s.items())) for s in SYSTEM_STYLES.values()]
    assert len(set(looks)) == 4
    assert len({s["color"] for s in SYSTEM_STYLES.values()}) == 4
    widths = [SYSTEM_STYLES[s]["lw"] for s in ARCHITECTURES[1:]]
    assert widths == sorted(widths, reverse=True)  # each later nested line fits inside the one below
    assert SYSTEM_STYLES["nested-observer"]["ls"] != SYSTEM_STYLES["nested-reduced"]["ls"]


def test_layered_lines_never_share_a_colour() -> None:
    looks = [layered(i, 20) for i in range(20)]
    assert len({look["color"] for look in looks}) == 20
    assert [look["lw"] for look in looks] == sorted((look["lw"] for look in looks), reverse=True)


def test_the_legend_is_outside_the_axes(tmp_path: Path) -> None:
    df = pd.DataFrame({"system": ["standard", "standard", "nested-reduced", "nested-reduced"],
                       "freq_hz": [0.5, 1.0, 0.5, 1.0], "F": [99.0, 90.0, 99.5, 97.0]})
    chart = chart_versus_frequency(df, "F", "F (%)", "t", threshold=95.0)
    assert chart.legend_loc == "outside"

    boxes: dict[str, object] = {}
    real = figures.save_figure

    def spy(fig: object, path: Path, rect: object = None) -> None:
        real(fig, path)  # type: ignore[arg-type]
        ax = fig.axes[0]  # type: ignore[attr-defined]
        renderer = FigureCanvasAgg(fig).get_renderer()  # type: ignore[arg-type]
        boxes["axes"] = ax.get_window_extent(renderer)
        boxes["legend"] = ax.get_legend().get_window_extent(renderer)

    figures.save_figure = spy  # type: ignore[assignment]
    try:
        draw(chart, tmp_path / "a.png")
    finally:
        figures.save_figure = real  # type: ignore[assignment]
    axes, legend = boxes["axes"], boxes["legend"]
    assert legend.x0 >= axes.x1  # type: ignore[attr-defined]


def test_f_far_below_zero_is_marked_on_the_edge_not_stretched_to() -> None:
    df = pd.DataFrame({"system": ["standard"] * 3, "freq_hz": [0.5, 1.0, 2.0], "F": [99.0, 50.0, -1400.0]})
    chart = chart_versus_frequency(df, "F", "F (%)", "t")
    assert chart.ylim is not None and chart.ylim[0] == F_FLOOR
    edge = [a for a, k in _artists(chart, "plot") if k.get("marker") == "v" and a[1] == [F_FLOOR]]
    assert edge == [([2.0], [F_FLOOR])]
    labels = [k.get("label") for _, k in _artists(chart, "plot")]
    assert any("F below -20 %" in str(x) and "-1400" in str(x) for x in labels)


def test_swept_parameters_carry_their_units() -> None:
    assert param_label("design.tsv") == "design.tsv (s)"
    assert param_label("plant.beta") == "plant.beta (m/s² per V)"
    assert param_label("plant.belt.zeta") == "plant.belt.zeta (dimensionless)"
    df = pd.DataFrame({"system": ["standard", "standard"], "design.tsv": [0.2, 0.1], "bandwidth_hz": [1.0, 2.0]})
    chart = chart_versus_parameter(df, "design.tsv", "bandwidth_hz", "bandwidth (Hz)", "t")
    assert chart.xlabel == "design.tsv (s)"
    assert _artists(chart, "plot")[0][0][:2] == ([0.1, 0.2], [2.0, 1.0])


def test_a_tsv_sweep_shows_every_tsv_in_a_panel_per_system(tmp_path: Path) -> None:
    spec = parse_spec({"name": "t", "plant": {"friction": {"model": "stribeck"}},
                       "design": {"tsv": [0.1, 0.2, 0.3]}, "reference": {"freqs": [0.5, 4.0]},
                       "systems": ["standard", "nested-reduced"]})
    sent: list[tuple[object, str]] = []

    class Keep(Plotter):
        def draw(self, chart: Chart | Charts, path: Path) -> None:
            sent.append((chart, path.name))
            super().draw(chart, path)

    experiment.run_sweep(spec, tmp_path / "o", plotter=Keep())
    merit = dict((n, c) for c, n in sent)["merit.png"]
    assert isinstance(merit, Charts) and [p.title for p in merit.panels] == ["standard", "nested-reduced"]
    for panel in merit.panels:
        labels = [k.get("label") for _, k in _artists(panel, "plot") if str(k.get("label", "")).startswith("design")]
        assert labels == ["design.tsv = 0.1 s", "design.tsv = 0.2 s", "design.tsv = 0.3 s"]
    assert [p.legend for p in merit.panels] == [False, True]


def test_a_held_parameter_is_held_where_there_are_values() -> None:
    """12 lines (6 p x 2 q) are more than MAX_LINES: q is held, at 20 where F has values, not at the first."""
    df = pd.DataFrame({"system": ["a"] * 12, "p": [1, 2, 3, 4, 5, 6] * 2, "q": [10] * 6 + [20] * 6,
                       "F": [np.nan] * 6 + [90.0] * 6})
    shown, group, held = plottable(df, ["system", "p", "q"])
    assert group == ["system", "p"] and held == "\n(q = 20; all in runs.csv)" and set(shown["q"]) == {20}


def test_bars_of_a_run_without_value_say_so() -> None:
    cols = {"system": ["standard", "nested-reduced"], "reference": ["step 5 mm at 0 s"] * 2,
            "F": np.array([np.nan, 99.0])}
    chart = chart_per_system(cols, "F", "F (%)", "t", 95.0)
    texts = [a[2] for a, _ in _artists(chart, "text")]
    assert texts == ["no value (unstable)", "99.000 %"]
