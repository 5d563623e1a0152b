"""The Python API: every ``nestedctl`` command as a function, returning objects, writing files only
when given ``out=``.

For notebooks and scripts::

    import nestedctl
    spec = nestedctl.Spec(plant={"friction": {"model": "stribeck"}}, reference={"freqs": [0.5, 1.0]})
    runs = nestedctl.sweep(spec)                     # a DataFrame, one row per run (runs.csv)
    series = nestedctl.simulate(spec, system="nested-reduced", freq=0.5)   # {run name: DataFrame}
    gains = nestedctl.design(ts=1.0)                 # the gains and poles, as 'nestedctl design --format json'

A spec may be a :class:`nestedctl.Spec`, a mapping in the YAML layout, or the path of a YAML
file. Invalid input raises :class:`nestedctl.errors.ConfigError` (one message per problem); the
messages name the command line's options (``--sample-period``), which are the keywords here.

The command line (:mod:`nestedctl.cli`) parses its options, calls these functions and prints what
they return; ``names=`` (how messages name the output target) is there for it.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import pandas as pd

from nestedctl import _signals, batch, outputs
from nestedctl import export as controller_files
from nestedctl import spec as resolver
from nestedctl.analyses.runs import results_frame
from nestedctl.analyses.timeseries import MAX_TIMESERIES_RUNS, run_name, series_frame
from nestedctl.batch import Run, RunResult
from nestedctl.catalog import ARCHITECTURES, METHODS, VERSION
from nestedctl.design import nested_design, standard_design
from nestedctl.discrete import discrete_nested_design, discrete_standard_design, discretized_controller
from nestedctl.errors import ConfigError, DesignError, OutputError
from nestedctl.evaluate import (
    Evaluated,
    compared_table,
    parse_window,
    score_logs,
    setting_from_spec,
    write_evaluation,
)
from nestedctl.experiment import SweepOutcome, run_sweep
from nestedctl.export import (
    FORMATS,
    ControllerExport,
    controller_export,
    sampled_loop,
    type_range_problem,
)
from nestedctl.fields import count_text
from nestedctl.figures import Plotter
from nestedctl.fit import (
    FitResult,
    check_input_limits,
    fit_budget_errors,
    fit_spec,
    friction_parameters,
    parse_bounds,
    parse_input_limits,
    spec_parameters,
    write_fit,
    write_fit_friction,
)
from nestedctl.fit import fit_friction as _fit_friction
from nestedctl.fitting import check_method, global_bounds_error
from nestedctl.folders import reserve, staged_dir, staged_file
from nestedctl.friction import make_model
from nestedctl.identification import RESERVED_STEMS as IDENTIFY_STEMS
from nestedctl.identification import Identified, write_identify
from nestedctl.identification import identify as identify_model
from nestedctl.logs import Columns, check_units, read_log, unique_names
from nestedctl.outputs import write_series
from nestedctl.parallel import check_address, execute
from nestedctl.poles import PoleSource
from nestedctl.report import design_dict, discrete_design_dict, sampled_design_dict
from nestedctl.schema import Spec, json_schema_text, markdown_table
from nestedctl.spec import (
    Experiment,
    budget_errors,
    build_runs,
    design_point,
    load_spec,
    parse_spec,
    series_errors,
)
from nestedctl.studies import plot_responses
from nestedctl.tables import load_paper_table

# batch.simulate, outputs.write_csv / plot_friction, controller_files.write_export and resolver.iter_runs are
# called through their modules, so that a patch of them (the tests' simulated failures) takes effect here.
SpecLike = Spec | Mapping[str, Any] | str | Path | Experiment
#: How messages name an output target and its last component (the command line: --out, or the spec's fields).
Names = tuple[str, str]
OUT_NAMES: Names = ("out=", "out=")


class _Default:
    """The type of :data:`DEFAULT`."""

    def __repr__(self) -> str:
        return "DEFAULT"


#: ``out=DEFAULT``: write where the command line writes without --out (under the spec's outputs.dir).
DEFAULT = _Default()
Out = str | Path | _Default | None

#: Where each command writes by default, under the spec's outputs.dir (each its own place).
DEFAULT_TARGETS = {"sweep": "{name}", "simulate": "{name}-simulate", "fit": "{name}-fit",
                   "fit-friction": "{name}-fit-friction", "identify": "{name}-identify",
                   "friction": "{name}-friction.png",
                   "evaluate": "{name}-evaluate"}

#: The range of friction --vmax (m/s): beyond it the curves' terms overflow (or the plot is a point).
MIN_VMAX, MAX_VMAX = 1e-9, 1e3


# -- helpers: specs, choices, output targets ------------------------------------------------------------


def experiment(spec: SpecLike, *, force: bool = False) -> Experiment:
    """Resolve a spec (model, mapping or YAML path) into its runs' parameters. ``force`` lifts the
    work budget."""
    if isinstance(spec, Experiment):
        return spec
    if isinstance(spec, (str, Path)):
        return load_spec(spec, force=force)
    if isinstance(spec, Spec):
        src = spec.source
        return parse_spec(spec, name=src.stem if src else "experiment", base=src.parent if src else None, path=src,
                          force=force)
    return parse_spec(dict(spec), force=force)


def default_target(spec: Experiment, command: str) -> Path:
    """Where ``nestedctl COMMAND`` writes without --out: under the spec's outputs.dir."""
    return spec.out_dir / DEFAULT_TARGETS[command].format(name=spec.name)


def _poles(spec: Experiment) -> PoleSource:
    """The spec's pole source (design.poles), as the designs take it."""
    return cast(PoleSource, spec.poles)


def did_you_mean(value: str, choices: tuple[str, ...]) -> str:
    """``" (did you mean 'x'?)"`` for the choice closest to a mistyped ``value`` (difflib), or ``""``."""
    close = difflib.get_close_matches(value, choices, n=1, cutoff=0.75) or \
        difflib.get_close_matches(value.lower(), [c.lower() for c in choices], n=1, cutoff=0.75)
    if not close:
        return ""
    best = next(c for c in choices if c.lower() == close[0].lower())
    return f" (did you mean {best!r}?)"


def choice(name: str, value: str, choices: tuple[str, ...]) -> str:
    """Every choice option's check: ``value`` among ``choices``, else one line with a suggestion."""
    if value not in choices:
        raise ConfigError(f"{name}: {value!r} must be one of {', '.join(choices)}{did_you_mean(value, choices)}")
    return value


def positive(name: str, value: float) -> float:
    """A finite number > 0, else one line naming ``name``."""
    if not math.isfinite(value):
        raise ConfigError(f"{name}: {value!r} must be a finite number")
    if value <= 0:
        raise ConfigError(f"{name}: {value!r} must be > 0")
    return value


def _out_path(out: str | Path | None) -> Path | None:
    if out is not None and (not isinstance(out, (str, Path)) or str(out) == ""):
        raise OutputError(f"out=: {out!r} is not a folder name; give the folder to write into, or None for no files")
    return None if out is None else Path(out)


def _target(spec: Experiment, out: Out, command: str, names: Names) -> tuple[Path | None, Names]:
    """The output target (None: no files) and how messages name it."""
    if isinstance(out, _Default):
        return default_target(spec, command), ("outputs.dir", "name")
    return _out_path(out), names


def _reserve(stack: ExitStack, target: Path, command: str, names: Names,
             kind: Literal["dir", "file"] = "dir", force: bool = False) -> None:
    """Check and lock the output target now, before any computation; released when ``stack`` closes.
    ``force``: a file nestedctl did not write may be replaced."""
    try:
        with _signals.held():  # a signal while it is taken: acted upon once it is registered for release
            stack.enter_context(reserve(target, command, *names, kind=kind, force=force))
    except OutputError as exc:
        if names[0] != "outputs.dir" or "--out" in str(exc):
            raise
        # the default target (from the spec's outputs.dir and name): --out solves it
        raise OutputError(f"{exc} (or give --out)") from None


@contextmanager
def _reserved(target: Path | None, command: str, names: Names, kind: Literal["dir", "file"] = "dir",
              force: bool = False) -> Iterator[None]:
    """The span in which ``target`` is reserved (:func:`_reserve`; nothing without a target), released
    at its end where a signal cannot cut the release in two."""
    with ExitStack() as stack:
        if target is not None:
            _reserve(stack, target, command, names, kind, force)
        try:
            yield
        finally:
            with _signals.held():
                stack.close()


def _design_spec(config: str | Path | None, alpha: float | None, beta: float | None, ts: float | None,
                 tsv: float | None, tso: float | None, tso_ratio: float | None) -> tuple[Experiment, dict[str, float]]:
    """The spec (from ``config`` and the design options) and its single design point."""
    given = {"model.alpha": alpha, "model.beta": beta, "design.ts": ts, "design.tsv": tsv,
             "design.tso": tso, "design.tso_ratio": tso_ratio}
    overrides = {k: v for k, v in given.items() if v is not None}
    spec = load_spec(config, overrides, force=True) if config is not None else \
        parse_spec({}, overrides=overrides, force=True)  # no simulation: the work budget does not apply
    return spec, design_point(spec)


@contextmanager
def sample_period_errors() -> Iterator[None]:
    """A design refused for its sample period names the option (--sample-period)."""
    try:
        yield
    except DesignError as exc:
        text = str(exc)
        if text.startswith("sample_period:"):
            raise ConfigError("--sample-period:" + text[len("sample_period:"):]) from None
        raise


# -- design, export -------------------------------------------------------------------------------------


def design(*, config: str | Path | None = None, alpha: float | None = None, beta: float | None = None,
           ts: float | None = None, tsv: float | None = None, tso: float | None = None,
           tso_ratio: float | None = None, sample_period: float | None = None,
           method: str | None = None) -> dict[str, Any]:
    """The gains of the standard and nested designs and each loop's requested and achieved poles, as
    ``nestedctl design --format json`` prints them (a dict; nothing is written).

    With ``sample_period`` the discrete design; with ``method`` as well, the continuous design's
    controllers discretized by that method. Options left None come from ``config`` (a spec), else
    the paper's values.

    Examples
    --------
    >>> data = design(ts=1.0)
    >>> sorted(data)[:3]
    ['inner', 'model', 'observer']
    """
    if method is not None:
        choice("--method", method, METHODS)
        if sample_period is None:
            raise ConfigError("--method: needs --sample-period (the period to discretize at)")
    if sample_period is not None:
        positive("--sample-period", sample_period)
    spec, p = _design_spec(config, alpha, beta, ts, tsv, tso, tso_ratio)
    std = standard_design(p["alpha"], p["beta"], p["ts"], _poles(spec))
    nested = nested_design(p["alpha"], p["beta"], p["ts"], p["tsv"], p["tso"], _poles(spec))
    if sample_period is None:
        return design_dict(std, nested)
    with sample_period_errors():
        if method is not None:
            return sampled_design_dict(std, nested, sample_period, method)
        dstd = discrete_standard_design(p["alpha"], p["beta"], p["ts"], sample_period, _poles(spec))
        dnested = discrete_nested_design(p["alpha"], p["beta"], p["ts"], p["tsv"], p["tso"], sample_period,
                                         _poles(spec))
        return discrete_design_dict(dstd, dnested)


def spec_u_max(spec: Experiment) -> float | None:
    """The spec's actuator.u_max (a key the engine work adds), or None."""
    values = getattr(spec, "values", {}).get("actuator.u_max")
    if values is not None:
        if len(values) > 1:
            raise ConfigError("actuator.u_max: the spec sweeps it; 'export' writes one controller, give a single value")
        value = values[0]
    else:
        value = getattr(getattr(spec, "actuator", None), "u_max", None)
    return None if value is None else float(value)


def _export_controller(spec: Experiment, p: dict[str, float], system: str, sample_period: float,
                       method: str | None) -> Any:
    """The controller (a python-control StateSpace) that 'export' writes."""
    poles = _poles(spec)
    with sample_period_errors():
        if method is None:
            if system == "standard":
                return discrete_standard_design(p["alpha"], p["beta"], p["ts"], sample_period, poles).controller()
            return discrete_nested_design(p["alpha"], p["beta"], p["ts"], p["tsv"], p["tso"], sample_period,
                                          _poles(spec)).controller(system)
        cont = (standard_design(p["alpha"], p["beta"], p["ts"], _poles(spec)) if system == "standard" else
                nested_design(p["alpha"], p["beta"], p["ts"], p["tsv"], p["tso"], _poles(spec)))
        return discretized_controller(cont, system, sample_period, method)


def export(*, system: str, sample_period: float, out: str | Path | None = None,
           formats: Sequence[str] = ("json",), method: str | None = None, single: bool = False,
           u_max: float | None = None, config: str | Path | None = None, alpha: float | None = None,
           beta: float | None = None, ts: float | None = None, tsv: float | None = None,
           tso: float | None = None, tso_ratio: float | None = None,
           names: Names = OUT_NAMES) -> tuple[ControllerExport, list[str]]:
    """One system's controller as difference equations for a rig (as ``nestedctl export``): the
    :class:`nestedctl.export.ControllerExport` and, given ``out`` (a folder), the files written there
    in ``formats`` (json, c, python; ``single``: C in float).

    Examples
    --------
    >>> ctrl, written = export(system="nested-reduced", sample_period=0.001)
    >>> ctrl.system, written
    ('nested-reduced', [])
    """
    choice("--system", system, ARCHITECTURES)
    chosen = tuple(dict.fromkeys(choice("--format", f, FORMATS) for f in formats))
    if method is not None:
        choice("--method", method, METHODS)
    positive("--sample-period", sample_period)
    if u_max is not None:
        positive("--u-max", u_max)
    spec, p = _design_spec(config, alpha, beta, ts, tsv, tso, tso_ratio)
    limit = u_max if u_max is not None else spec_u_max(spec)
    if limit is not None:  # its C literal: within the chosen type's range, not rounded to 0
        in_float = single and "c" in chosen
        problem = type_range_problem(limit, in_float)
        if problem is not None:
            where = "--u-max" if u_max is not None else "actuator.u_max"
            raise ConfigError(f"{where}: {limit:g} V {problem}" + ("; with --float" if in_float else ""))
    ctrl = _export_controller(spec, p, system, sample_period, method)
    info = {"system": system, "alpha": p["alpha"], "beta": p["beta"], "ts": p["ts"], "tsv": p["tsv"],
            "tso": p["tso"], "pole_source": spec.poles, "domain": "discrete" if method is None else "continuous",
            "method": method, "nestedctl": VERSION}
    exp = controller_export(ctrl, system, info, limit)
    loop, problem = sampled_loop(exp, spec)  # sweep's check of the loop it closes with the spec's plant
    if problem is not None:
        raise ConfigError(f"--sample-period: {problem}" + ("" if method is None else " or choose another --method")
                          + "; nothing was written")
    exp = dataclasses.replace(exp, closed_loop=loop)
    target = _out_path(out)
    if target is None:
        return exp, []
    with _reserved(target, "export", names), staged_dir(target, command="export") as tmp:
        return exp, controller_files.write_export(exp, tmp, chosen, single)



# -- validate, simulate, sweep --------------------------------------------------------------------------


@dataclass(frozen=True)
class Validation:
    """A checked spec: the resolved spec, how many runs it has, and the first ``shown`` of them."""

    spec: Experiment
    n_runs: int
    runs: list[Run]


def validate(spec: SpecLike, *, force: bool = False, shown: int = 20) -> Validation:
    """Check a spec and build every run (and design) without simulating (as ``nestedctl validate``).

    Examples
    --------
    >>> v = validate({"systems": ["standard"], "reference": {"freqs": [0.5, 1.0]}})
    >>> v.n_runs, len(v.runs)
    (2, 2)
    """
    exp = experiment(spec, force=force)
    runs, n_runs = [], 0
    for run in resolver.iter_runs(exp):  # every run built (and designed), the first ``shown`` kept
        runs += [run] if n_runs < shown else []
        n_runs += 1
    return Validation(exp, n_runs, runs)


def simulate(spec: SpecLike, *, system: str | None = None, freq: float | None = None,
             record_every: int | None = None) -> dict[str, pd.DataFrame]:
    """Simulate ``spec``'s runs (or those of one ``system`` / ``freq``) and return their time series.

    Returns ``{run name: DataFrame}`` with the columns of ``nestedctl simulate``'s CSVs (t_s, r_m,
    y_m, yr_m, e_m, u_V, x3, x3_fb); each frame's ``attrs`` hold the run's F (%) and P (mm).
    ``record_every`` (steps) defaults to the spec's ``simulation.record_every``. To write the
    files ``nestedctl simulate`` writes, see :func:`simulate_to`.
    """
    exp = experiment(spec)
    runs = [r for r in build_runs(exp) if (system is None or r.system == system)
            and (freq is None or abs(r.freq - freq) < 1e-9)]
    if not runs:
        raise ConfigError(f"no run of the spec has system {system!r} and frequency {freq!r} "
                          f"(systems: {', '.join(exp.systems)}; frequencies: {', '.join(f'{f:g}' for f in exp.freqs)})")
    out: dict[str, pd.DataFrame] = {}
    for res in batch.simulate(runs, record_every=exp.record_every if record_every is None else record_every):
        assert res.series is not None
        frame = series_frame(res.series)
        frame.attrs.update({"F": float(res.F), "P_mm": float(res.P_mm), "run": res.run.describe()})
        out[run_name(res.run)] = frame
    return out


@dataclass(frozen=True)
class Simulation:
    """What :func:`simulate_to` ran: the results (with time series), their file stems, and the folder
    written (None without ``out``)."""

    results: list[RunResult]
    names: list[str]
    folder: Path | None


def _selected(exp: Experiment, system: str | None, freq: float | None) -> tuple[tuple[str, ...], tuple[float, ...]]:
    """The systems and frequencies of 'simulate --system --freq', checked against the spec."""
    systems, freqs = exp.systems, exp.freqs
    if system is not None:
        if system not in exp.systems:
            raise ConfigError(f"--system: {system!r} is not among the spec's systems ({', '.join(exp.systems)})"
                              f"{did_you_mean(system, exp.systems)}")
        systems = (system,)
    if freq is not None:
        if not any(abs(f - freq) < 1e-9 for f in exp.freqs):
            raise ConfigError(f"--freq: {freq:g} Hz is not among the spec's frequencies "
                              f"({', '.join(f'{f:g}' for f in exp.freqs)})")
        freqs = tuple(f for f in exp.freqs if abs(f - freq) < 1e-9)
    n = exp.n_points * len(systems) * len(freqs)
    if n > MAX_TIMESERIES_RUNS:  # counted before any run is built
        raise ConfigError(f"simulate: the spec selects {count_text(n)} runs, which would write "
                          f"{count_text(2 * n + 1)} files (a CSV and a plot per run; at most {MAX_TIMESERIES_RUNS} "
                          "runs); choose runs with --system and --freq, or use 'nestedctl sweep' for F and P alone")
    return systems, freqs


def simulate_to(spec: SpecLike, *, system: str | None = None, freq: float | None = None,
                out: Out = None, force: bool = False,
                progress: Callable[[int, int], None] | None = None, names: Names = OUT_NAMES) -> Simulation:
    """Simulate a spec's runs with time series, as ``nestedctl simulate``: given ``out`` (a folder),
    write summary.csv, a CSV and a three-panel plot per run and, for a step, move or trajectory
    reference, responses.png. At most 500 runs (choose them with ``system`` and ``freq``);
    ``progress(done, total)`` hears how many have run.

    Examples
    --------
    >>> sim = simulate_to({"systems": ["standard"], "reference": {"freqs": [1.0]}})
    >>> sim.names, sim.folder
    (['standard_f1Hz'], None)
    """
    exp = experiment(spec, force=True)  # the budget is checked below, on the selected runs
    systems, freqs = _selected(exp, system, freq)
    problems = series_errors(exp, freqs, systems) + ([] if force else budget_errors(exp, freqs, systems))
    if problems:
        raise ConfigError(problems[:1])
    runs = [r for r in build_runs(exp) if r.system in systems and any(abs(r.freq - f) < 1e-9 for f in freqs)]
    folder, names = _target(exp, out, "simulate", names)
    with _reserved(folder, "simulate", names):
        report = None if progress is None else (lambda n: progress(n, len(runs)))
        results = batch.simulate(runs, record_every=exp.record_every, progress=report)
        if folder is None:
            return Simulation(results, [run_name(r.run) for r in results], None)
        with staged_dir(folder, command="simulate") as tmp:
            outputs.write_csv(results_frame(results), tmp / "summary.csv")
            stems = write_series(results, tmp, exp.name)
            if len(results) > 1 and any(r.run.signal is not None for r in results):
                plot_responses(results, tmp / "responses.png", f"{exp.name}: the systems' responses")
    return Simulation(results, stems, folder)


def sweep(spec: SpecLike, *, out: str | Path | None = None, jobs: int = 1,
          progress: Callable[[int], None] | None = None) -> pd.DataFrame:
    """Run every run of ``spec``; return one row per run (the columns of runs.csv).

    Nothing is written unless ``out`` names a folder: then everything ``nestedctl sweep --out``
    writes goes there (tables, plots, manifest); :func:`sweep_to` returns all of it.

    Examples
    --------
    >>> runs = sweep({"systems": ["nested-reduced"], "reference": {"freqs": [0.5]}})
    >>> list(runs.columns[:4]), len(runs)
    (['system', 'freq_hz', 'F', 'P_mm'], 1)
    """
    target = _out_path(out)
    exp = experiment(spec)
    if target is not None:
        return sweep_to(exp, out=target, jobs=jobs, progress=progress).runs
    return results_frame(execute(build_runs(exp), jobs, progress=progress))


def sweep_to(spec: SpecLike, *, out: str | Path, jobs: int | None = None, scheduler: str | None = None,
          timeseries: bool | None = None, progress: Callable[[int], None] | None = None,
          plotter: Plotter | None = None, names: Names = OUT_NAMES, force: bool = False) -> SweepOutcome:
    """Run every run of ``spec`` as ``nestedctl sweep`` does and write everything into the folder
    ``out``; return the outcome (runs, the table, the comparison and the paper's claims).

    ``jobs`` / ``scheduler`` (default: the spec's executor) say where the batches run;
    ``timeseries`` (default: the spec's) also writes every run's time series.
    """
    target = _out_path(out)
    assert target is not None
    if scheduler is not None:
        check_address(scheduler)  # its form, before anything else
    exp = experiment(spec, force=force)
    # messages name the target as the caller gave it (out=, --out, or the spec's outputs.dir and name)
    return run_sweep(exp, target, exp.timeseries if timeseries is None else timeseries, progress=progress,
                     jobs=jobs, scheduler=scheduler, what=names[0], name_what=names[1], plotter=plotter)


# -- friction, evaluate, fit, schema --------------------------------------------------------------------

Curve = tuple[str, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Curves:
    """Friction curves as (label, v in m/s, force in N), and the PNG written (None without ``out``)."""

    curves: list[Curve]
    file: Path | None = None


def friction(spec: SpecLike, *, vmax: float = 0.5, out: Out = None, force: bool = False,
             names: Names = OUT_NAMES) -> Curves:
    """The friction curves F(v) of a spec, one per swept friction value, as (label, v in m/s, force in N)
    over -vmax..vmax; given ``out`` (a .png file), the plot ``nestedctl friction`` draws (``force``:
    replace a file nestedctl did not write).

    Examples
    --------
    >>> [label for label, v, F in friction({"plant": {"friction": {"model": "stribeck"}}}).curves]
    ['stribeck']
    """
    if not (vmax > 0 and np.isfinite(vmax)):
        raise ConfigError(f"--vmax: {vmax:g} must be a positive number of m/s")
    if not MIN_VMAX <= vmax <= MAX_VMAX:
        raise ConfigError(f"--vmax: {vmax:g} m/s is outside the range a friction curve is plotted over "
                          f"({MIN_VMAX:g} to {MAX_VMAX:g} m/s)")
    exp = experiment(spec, force=True)  # no simulation: the work budget does not apply
    v = np.linspace(-vmax, vmax, 2001)
    curves: list[Curve] = []
    for point in exp.points():
        params = {k.split(".")[-1]: val for k, val in point.items() if k.startswith("plant.friction.")}
        model = make_model(exp.friction_model, params, "plant.friction")
        label = ", ".join(f"{k.split('.')[-1]} = {point[k]:g}" for k in exp.varied
                          if k.startswith("plant.") and isinstance(point[k], float)) or exp.friction_model
        if label not in [c[0] for c in curves]:
            curves.append((label, v, model.force(v, point["plant.alpha"])))
    target, names = _target(exp, out, "friction", names)
    if target is None:
        return Curves(curves)
    if target.suffix.lower() != ".png":
        raise ConfigError(f"{'--out' if names[0] == 'outputs.dir' else names[0]}: {target} must be a .png file")
    with _reserved(target, "friction", names, kind="file", force=force), \
            staged_file(target, command="friction") as tmp:
        outputs.plot_friction(curves, tmp, f"{exp.name}: friction force vs velocity ({exp.friction_model})")
    return Curves(curves, target)


def evaluate(logs: Sequence[str | Path], *, config: SpecLike, system: str | None = None, freq: float | None = None,
             window: str | tuple[float, float] | None = None, columns: str | None = None, units: str = "m",
             resolution: float | None = None, time_unit: str = "s", compare: str | None = None,
             hold: Literal["auto", "foh"] = "auto", out: Out = None, names: Names = OUT_NAMES) -> Evaluated:
    """Score logged runs (a rig's, or simulate's CSVs) against the spec's reference model, as
    ``nestedctl evaluate``: F (%) and P (mm) per log, and, given one log per system and frequency, the
    table in the paper's layout and its comparison with ``compare`` (default: the spec's
    outputs.compare). Given ``out`` (a folder), the files ``nestedctl evaluate`` writes.
    """
    cols = Columns.parse(columns)
    span = parse_window(window) if window is None or isinstance(window, str) else (float(window[0]),
                                                                                    float(window[1]))
    check_units(units, resolution, time_unit)
    exp = experiment(config, force=True)  # nothing is simulated: the work budget does not apply
    setting = setting_from_spec(exp, system, freq, span, hold)
    against, paper = compared_table(exp, compare)
    folder, names = _target(exp, out, "evaluate", names)
    with _reserved(folder, "evaluate", names):
        evaluated = score_logs([Path(p) for p in logs], setting, cols, units, resolution, time_unit, against, paper,
                               exp.aims)
        if folder is None:
            return evaluated
        with staged_dir(folder, command="evaluate") as tmp:
            write_evaluation(evaluated, tmp, exp)
    return dataclasses.replace(evaluated, folder=folder)


@dataclass(frozen=True)
class FitOptions:
    """The weights, limits and search of a fit (the options shared by 'fit' and 'fit-friction').

    ``method``: local (least squares from the spec's values) or global (differential evolution
    over the bounds, every parameter bounded, then a local polish); ``seed``: the global method's
    random generator (0 by default, so that a fit repeats; None: fresh entropy); ``max_evals``: the
    most batched evaluations of each stage (:func:`nestedctl.fitting.solve`)."""

    f_scale: float = 0.01
    f_rel: float = 0.2
    f_max: float = 1.0
    p_scale: float = 0.2
    min_f: float = 0.0
    max_evals: int = 60
    method: str = "local"
    seed: int | None = 0

    def check(self) -> None:
        """One line for the first bad weight, limit or search option."""
        for name, scale in (("--f-scale", self.f_scale), ("--p-scale", self.p_scale), ("--f-rel", self.f_rel),
                            ("--f-max", self.f_max)):
            if not (scale > 0 and np.isfinite(scale)):
                raise ConfigError(f"{name}: {scale:g} must be > 0")
        if not (np.isfinite(self.min_f) and 0 <= self.min_f <= 100):
            raise ConfigError(f"--min-f: {self.min_f:g} must be between 0 and 100")
        if isinstance(self.max_evals, int) and self.max_evals < 1:
            raise ConfigError(f"--max-evals: {self.max_evals} must be >= 1")
        check_method(self.method, max_evals=self.max_evals, seed=self.seed)

    def search(self) -> dict[str, Any]:
        """The keywords of fit_spec / fit_friction for the search."""
        return {"max_evals": self.max_evals, "method": self.method, "seed": self.seed}


def _load_table(name: str, option: str, base: Path | None = None) -> pd.DataFrame:
    """A table to fit to, its errors naming ``option`` (--compare or outputs.compare)."""
    try:
        return load_paper_table(name, base)
    except ConfigError as exc:
        raise ConfigError([e.replace("outputs.compare", option) for e in exc.errors]) from None


@dataclass(frozen=True)
class Fitted:
    """A fit's result (:class:`nestedctl.fit.FitResult`), the parameters fitted, the table it was
    fitted to (``compare``), and the folder written (None without ``out``)."""

    result: FitResult
    params: list[str]
    compare: str
    folder: Path | None = None
    friction_model: str = ""


def _checked_start(exp: Experiment, chosen: Sequence[Any], options: FitOptions, force: bool) -> None:
    """Refuse, before anything runs, a fit beyond the work budget or a global one without bounds."""
    problems = [] if force else fit_budget_errors(exp, len(chosen), options.max_evals, options.method)
    if problems:
        raise ConfigError(problems)
    problem = global_bounds_error(chosen) if options.method == "global" else None
    if problem is not None:
        raise ConfigError(problem)


def _bounds(bounds: str | Mapping[str, tuple[float, float]] | None) -> Mapping[str, tuple[float, float]] | None:
    return parse_bounds(bounds) if isinstance(bounds, str) else bounds


def fit(spec: SpecLike, *, params: str | Sequence[str], compare: str | None = None,
        bounds: str | Mapping[str, tuple[float, float]] | None = None, options: FitOptions = FitOptions(),
        force: bool = False, out: Out = None, progress: Callable[[int, float], None] | None = None,
        note: Callable[[str], None] | None = None, names: Names = OUT_NAMES,
        input_limits: str | Sequence[tuple[str, float, float]] = ()) -> Fitted:
    """Fit numeric spec parameters (dotted paths, e.g. ``plant.friction.Fs``) so that simulated F and P
    match a table (``compare``: table2, table3 or a CSV; default the spec's outputs.compare), as
    ``nestedctl fit``; ``input_limits``: (system, Hz, V) or ``--input-limit``'s text, the peak plant input
    kept within V (:func:`nestedctl.fit.fit_spec`). ``note`` hears each note (where the starts come from,
    ...); given ``out`` (a folder), fit.json, residuals.csv, fit.png, residuals.png and, with friction parameters,
    friction.png.
    """
    options.check()
    chosen_names = [p.strip() for p in params.split(",") if p.strip()] if isinstance(params, str) else list(params)
    limits = _bounds(bounds)
    exp = experiment(spec, force=force)
    inputs = check_input_limits(exp, parse_input_limits(input_limits) if isinstance(input_limits, str)
                                else list(input_limits))
    chosen, said = spec_parameters(exp, chosen_names, limits)  # every parameter checked before anything is run
    _checked_start(exp, chosen, options, force)
    for text in said:  # where the starts come from, before the fit starts
        (note or (lambda _: None))(text)
    if compare is not None:
        table, against, what = _load_table(compare, "--compare"), compare, "--compare"
    elif exp.compare is not None:
        base = exp.path.parent if exp.path is not None else None
        table, against, what = _load_table(exp.compare, "outputs.compare", base), exp.compare, "outputs.compare"
    else:
        raise ConfigError("--compare: nothing to compare with; give --compare table2, table3 or a CSV file, or "
                          "outputs.compare in the spec")
    folder, names = _target(exp, out, "fit", names)
    with _reserved(folder, "fit", names):
        o = options
        result = fit_spec(exp, table, chosen_names, limits, o.f_scale, o.p_scale, o.f_rel, o.min_f, f_max=o.f_max,
                          progress=progress, what=what, force=True, input_limits=inputs,
                          **o.search())  # the budget: checked above
        for text in result.notes:
            if text not in said:
                (note or (lambda _: None))(text)
        if folder is not None:
            with staged_dir(folder, command="fit") as tmp:
                write_fit(result, tmp, exp, chosen_names, against, dataclasses.asdict(options))
    return Fitted(result, chosen_names, against, folder, exp.friction_model)


def fit_friction(spec: SpecLike, *, compare: str, params: str | Sequence[str] | None = None,
                 bounds: str | Mapping[str, tuple[float, float]] | None = None,
                 options: FitOptions = FitOptions(), force: bool = False, out: Out = None,
                 progress: Callable[[int, float], None] | None = None, note: Callable[[str], None] | None = None,
                 names: Names = OUT_NAMES) -> Fitted:
    """Fit the friction curve's parameters (short names, e.g. Fc, Fs, vs; F for a table's forces) so
    that simulated F and P match the table ``compare``, as ``nestedctl fit-friction``; ``bounds`` by
    short name or path (``Fs=0.1:1``); given ``out`` (a folder), fit.json, residuals.csv,
    residuals.png and friction.png."""
    options.check()
    limits = _bounds(bounds)
    exp = experiment(spec, force=force)
    table = _load_table(compare, "--compare")
    chosen_names = [p.strip() for p in params.split(",") if p.strip()] if isinstance(params, str) else \
        (list(params) if params is not None else None)
    chosen, _ = friction_parameters(exp, chosen_names, limits)  # every parameter checked before anything is run
    _checked_start(exp, chosen, options, force)
    folder, names = _target(exp, out, "fit-friction", names)
    with _reserved(folder, "fit-friction", names):
        o = options
        result = _fit_friction(exp, table, chosen_names, o.f_scale, o.p_scale, o.f_rel, o.min_f, f_max=o.f_max,
                               progress=progress, force=True, bounds=limits, **o.search())  # the budget: checked above
        for text in result.notes:
            (note or (lambda _: None))(text)
        if folder is not None:
            with staged_dir(folder, command="fit-friction") as tmp:
                write_fit_friction(result, tmp, exp, compare, dataclasses.asdict(options))
    return Fitted(result, list(result.params), compare, folder, exp.friction_model)


def identify(logs: Sequence[str | Path], *, config: SpecLike, params: str | Sequence[str],
             bounds: str | Mapping[str, tuple[float, float]] | None = None, method: str = "local",
             seed: int | None = 0, max_evals: int = 60, system: str | None = None, columns: str | None = None,
             units: str = "m", resolution: float | None = None, time_unit: str = "s", force: bool = False,
             out: Out = None, progress: Callable[[int, float], None] | None = None,
             note: Callable[[str], None] | None = None, names: Names = OUT_NAMES) -> Identification:
    """Identify a rig's model from its logs, as ``nestedctl identify``: fit the spec's numeric keys
    ``params`` (dotted paths: plant.alpha, plant.beta, plant.friction.Fs, plant.belt.f_res, ...) so
    that the model, driven by each log's input (a closed-loop log's r under the spec's controller, an
    open-loop log's u on the plant alone), reproduces each log's position. Given ``out`` (a folder),
    identified.yaml (the spec with the identified values, for ``sweep``), identify.json,
    parameters.csv, logs.csv, a plot per log and friction.png.
    """
    cols = Columns.parse(columns)
    check_units(units, resolution, time_unit)
    check_method(method, "linear", max_evals)
    chosen = [p.strip() for p in params.split(",") if p.strip()] if isinstance(params, str) else list(params)
    limits = parse_bounds(bounds) if isinstance(bounds, str) else bounds
    exp = experiment(config, force=True)  # the identification's own budget is checked below
    spec_parameters(exp, chosen, limits)  # every parameter checked before a log is read
    paths = [Path(p) for p in logs]
    if not paths:
        raise ConfigError("LOG: give one or more logs to identify the model from")
    read = [read_log(p, cols, units, resolution, time_unit, open_loop=True) for p in paths]
    folder, names = _target(exp, out, "identify", names)
    with _reserved(folder, "identify", names):
        result = identify_model(exp, read, unique_names(paths, IDENTIFY_STEMS), chosen, limits, method=method,
                                seed=seed, max_evals=max_evals, system=system, force=force, progress=progress)
        for text in result.notes:
            (note or (lambda _: None))(text)
        if folder is not None:
            with staged_dir(folder, command="identify") as tmp:
                write_identify(result, tmp, exp)
    return Identification(result, folder)


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found (:class:`nestedctl.identification.Identified`) and the folder written."""

    result: Identified
    folder: Path | None = None


def schema(*, markdown: bool = False) -> str:
    """The JSON Schema of experiment specs (as ``nestedctl schema``), or with ``markdown`` the table of
    spec keys.

    Examples
    --------
    >>> schema().startswith("{")
    True
    """
    return markdown_table() if markdown else json_schema_text()
