"""The ``nestedctl`` command line: thin commands over the core (parse, call, write, report)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
from collections.abc import Callable, Iterator
from enum import StrEnum
from functools import wraps
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import typer

from nestedctl import _signals
from nestedctl.catalog import METHODS
from nestedctl.errors import ConfigError, NestedCtlError, OutputError

# The engine runs one thread per core; OpenBLAS's threads (idle spinning after each small
# LAPACK call of the set-up) would only compete with them. Before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

app = typer.Typer(
    name="nestedctl",
    help=("Design, simulate and compare friction-compensating position controllers: the standard "
          "integral tracking system and the nested velocity/position system with an observer of the "
          "velocity integrator (R. J. Vaccaro, 'Friction Compensation Without a Friction Model', ACC 2012)."),
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,  # help texts say [default: ...] and nestedctl[dask] literally
    context_settings={"help_option_names": ["-h", "--help"]},  # every command's as well
)

F = TypeVar("F", bound=Callable[..., Any])


def fail(lines: list[str] | str) -> typer.Exit:
    """Print each line as ``error: ...`` on stderr; return the exit to raise (code 1)."""
    with contextlib.suppress(OSError):  # no stderr to say it on: the status still says it
        for line in [lines] if isinstance(lines, str) else lines:
            typer.echo(f"error: {line}", err=True)
    return typer.Exit(code=1)


#: The signals received (see main and nestedctl._signals): SIGTERM and SIGHUP raise KeyboardInterrupt like Ctrl-C.
_received = _signals.received


def interrupted(what: str = "nothing was written (earlier results are untouched)") -> typer.Exit:
    """Print ``error: interrupted (SIGINT); <what>``; return the exit to raise: 128 + the signal.

    The signal named is the first one received (the one that stopped the command); without a
    terminal (SIGHUP), the line is lost and the exit code still says it."""
    sig = signal.Signals(_received[0] if _received else signal.SIGINT)
    with contextlib.suppress(OSError):
        typer.echo(f"error: interrupted ({sig.name}); {what}", err=True)
    return typer.Exit(code=128 + sig.value)


def _release_resources(ctx: Any) -> None:
    """Release what the command reserved on its context ``ctx`` (its output's lock: :func:`_reserve`)
    now, in the command's span, where a signal cannot leave the lock behind, rather than when Click
    closes the context (closing it twice is harmless: the second time there is nothing left)."""
    if callable(getattr(ctx, "close", None)) and hasattr(ctx, "with_resource"):  # Click's or Typer's own copy
        with _signals.held():
            ctx.close()


def _stdout_error(exc: OSError) -> bool:
    """Whether ``exc`` was raised writing the command's output to stdout (``typer.echo``)."""
    tb = exc.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code is typer.echo.__code__:  # Click's echo (Typer's own copy of it, lately)
            where = tb.tb_frame.f_locals  # not stderr, by err=True or as the file (the progress bar's)
            return not where.get("err", False) and where.get("file") not in (sys.stderr, sys.__stderr__)
        tb = tb.tb_next
    return False


def _output_failed(exc: OSError) -> typer.Exit:
    """The command's output could not be written to stdout: a reader that went (``| head``) ends the
    command as it would have ended (exit 0, nothing more printed); any other failure (``> /dev/full``)
    is one line on stderr and exit 1. Either way stdout is pointed at /dev/null, so that nothing
    else fails on it (the buffered rest of the output, flushed at exit)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    if isinstance(exc, BrokenPipeError):
        return typer.Exit(code=0)
    return fail(f"stdout: cannot write the command's output: {exc.strerror or exc} (what it prints is lost; "
                "the files it writes, if any, are written)")


def _check_working_folder() -> None:
    """Refuse to start in a working folder that was removed: every relative path would fail."""
    try:
        os.getcwd()
    except FileNotFoundError:
        from nestedctl.folders import NO_WORKING_FOLDER

        raise fail(NO_WORKING_FOLDER) from None


def handles_errors(fn: F) -> F:
    """Turn every NestedCtlError into one line per problem and exit code 1, no traceback;
    an interrupt (Ctrl-C, SIGTERM, SIGHUP) into one line and exit code 130 (143, 129), with every
    clean-up done (the output's lock released before the command's span ends); stdout that cannot
    be written: see :func:`_output_failed`."""

    @wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            _check_working_folder()
            with _signals.running():
                try:
                    return fn(*args, **kwargs)
                finally:
                    _release_resources(kwargs.get("ctx"))
        except KeyboardInterrupt:
            raise interrupted() from None
        except NestedCtlError as exc:
            if _received:  # failed because of the interrupt (e.g. its worker processes ended)
                raise interrupted() from None
            raise fail(exc.errors if isinstance(exc, ConfigError) else str(exc)) from None
        except OSError as exc:
            if not _stdout_error(exc):
                raise
            raise _output_failed(exc) from None

    return wrapper  # type: ignore[return-value]


OutOption = Annotated[Path | None, typer.Option(help="Output folder: new, empty or one that sweep wrote before. "
                                                      "[default: <outputs.dir>/<name>]")]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar, no summary.")]
ForceOption = Annotated[bool, typer.Option("--force", help="Run a spec beyond the work budget (2e10 run-steps, "
                                                          "about 30 min); 'validate' prints the estimate.")]




class OutputFormat(StrEnum):
    table = "table"
    json = "json"


AlphaOption = Annotated[float | None, typer.Option(help="Viscous coefficient alpha of the linear model (6), 1/s. "
                                                        "[default: 1.3]")]
BetaOption = Annotated[float | None, typer.Option(help="Input gain beta of the model (6), m/s^2 per V. "
                                                       "[default: 1.3]")]
TsOption = Annotated[float | None, typer.Option(help="Settling time Ts of the position loop, s. [default: 1]")]
TsvOption = Annotated[float | None, typer.Option(help="Settling time Tsv of the inner velocity loop, s; must be "
                                                      "< Ts. [default: Ts/4]")]
TsoOption = Annotated[float | None, typer.Option(help="Settling time Tso of the observers, s; must be < Tsv. "
                                                      "[default: Tsv/3]")]
TsoRatioOption = Annotated[float | None, typer.Option(help="Tso as a fraction of Tsv (instead of --tso).")]
ConfigOption = Annotated[Path | None, typer.Option(help="Take the model and design from this experiment spec "
                                                        "(YAML); options given here override it.")]
MethodOption = Annotated[str | None, typer.Option(
    help="Discretize the CONTINUOUS design's controller by this method instead (zoh, tustin, euler, "
         "backward_diff or foh; python-control's sample_system). Without it, the controller is the "
         "discrete design: ZOH design model, discrete integrators, poles z = exp(s T) placed.")]


def _design_spec(config: Path | None, alpha: float | None, beta: float | None, ts: float | None,
                 tsv: float | None, tso: float | None, tso_ratio: float | None) -> tuple[Any, dict[str, float]]:
    """The spec (from --config and the design options) and its single design point."""
    from nestedctl.spec import design_point, load_spec, parse_spec

    given = {"model.alpha": alpha, "model.beta": beta, "design.ts": ts, "design.tsv": tsv,
             "design.tso": tso, "design.tso_ratio": tso_ratio}
    overrides = {k: v for k, v in given.items() if v is not None}
    spec = load_spec(config, overrides, force=True) if config is not None else \
        parse_spec({}, overrides=overrides, force=True)  # no simulation: the work budget does not apply
    return spec, design_point(spec)


def _positive_option(name: str, value: float) -> float:
    import math

    if not math.isfinite(value):
        raise fail(f"{name}: {value!r} must be a finite number")
    if value <= 0:
        raise fail(f"{name}: {value!r} must be > 0")
    return value


def did_you_mean(value: str, choices: tuple[str, ...]) -> str:
    """``" (did you mean 'x'?)"`` for the choice closest to a mistyped ``value`` (difflib), or ``""``."""
    import difflib

    close = difflib.get_close_matches(value, choices, n=1, cutoff=0.75) or \
        difflib.get_close_matches(value.lower(), [c.lower() for c in choices], n=1, cutoff=0.75)
    if not close:
        return ""
    best = next(c for c in choices if c.lower() == close[0].lower())
    return f" (did you mean {best!r}?)"


def _choice(name: str, value: str, choices: tuple[str, ...]) -> str:
    """Every choice option's check: ``value`` among ``choices``, else one line with a suggestion."""
    if value not in choices:
        raise fail(f"{name}: {value!r} must be one of {', '.join(choices)}{did_you_mean(value, choices)}")
    return value


@contextlib.contextmanager
def _sample_period_errors() -> Iterator[None]:
    """A design refused for its sample period names the option (--sample-period)."""
    from nestedctl.errors import DesignError

    try:
        yield
    except DesignError as exc:
        text = str(exc)
        if text.startswith("sample_period:"):
            raise fail("--sample-period:" + text[len("sample_period:"):]) from None
        raise


@app.command()
@handles_errors
def design(
    alpha: AlphaOption = None,
    beta: BetaOption = None,
    ts: TsOption = None,
    tsv: TsvOption = None,
    tso: TsoOption = None,
    tso_ratio: TsoRatioOption = None,
    config: ConfigOption = None,
    fmt: Annotated[OutputFormat, typer.Option("--format", help="table (readable) or json (every gain and "
                                                                 "pole, for scripts).")] = OutputFormat.table,
    sample_period: Annotated[float | None, typer.Option(
        help="Design for a controller sampled at this period T (s): print the discrete gains with their "
             "requested (exp(s T)) and achieved z-poles and |z|, per loop and for each system's closed loop "
             "with the ZOH-discretized model.")] = None,
    method: MethodOption = None,
) -> None:
    """Print the gains of the standard and nested designs and each loop's requested and achieved poles.

    Poles are Bessel poles scaled by settling time (the paper's Table I): the standard loop
    s3/Ts; the inner velocity loop s2/Tsv; the outer position loop [s2/Tsv, s2/Ts]; the
    full-order observer s2/Tso and the reduced-order observer s1/Tso.

    With --sample-period T, the discrete design (Vaccaro's Digital Control): each loop placed at
    z = exp(s T) on the ZOH-discretized model, with the integrators xa[k+1] = xa[k] + T (r - y)
    and x3[k+1] = x3[k] + T (vc - v). With --method as well, no discrete design: the continuous
    gains, and the z-poles its controllers get when discretized by that method (emulation).
    """
    from nestedctl.design import nested_design, standard_design
    from nestedctl.report import design_dict, design_table

    if method is not None:
        _choice("--method", method, METHODS)
        if sample_period is None:
            raise fail("--method: needs --sample-period (the period to discretize at)")
    if sample_period is not None:
        _positive_option("--sample-period", sample_period)
    spec, p = _design_spec(config, alpha, beta, ts, tsv, tso, tso_ratio)
    std = standard_design(p["alpha"], p["beta"], p["ts"], spec.poles)
    nested = nested_design(p["alpha"], p["beta"], p["ts"], p["tsv"], p["tso"], spec.poles)
    if sample_period is None:
        data = design_dict(std, nested)
        typer.echo(json.dumps(data, indent=2) if fmt is OutputFormat.json else design_table(data))
        return
    from nestedctl.discrete import (
        discrete_nested_design,
        discrete_standard_design,
    )
    from nestedctl.report import discrete_design_dict, discrete_design_table, sampled_design_dict

    with _sample_period_errors():
        if method is None:
            dstd = discrete_standard_design(p["alpha"], p["beta"], p["ts"], sample_period, spec.poles)
            dnested = discrete_nested_design(p["alpha"], p["beta"], p["ts"], p["tsv"], p["tso"], sample_period,
                                             spec.poles)
            data = discrete_design_dict(dstd, dnested)
        else:
            data = sampled_design_dict(std, nested, sample_period, method)
    typer.echo(json.dumps(data, indent=2) if fmt is OutputFormat.json else discrete_design_table(data))


def _spec_u_max(spec: Any) -> float | None:
    """The spec's actuator.u_max (a key the engine work adds), or None."""
    values = getattr(spec, "values", {}).get("actuator.u_max")
    if values is not None:
        if len(values) > 1:
            raise fail("actuator.u_max: the spec sweeps it; 'export' writes one controller, give a single value")
        value = values[0]
    else:
        value = getattr(getattr(spec, "actuator", None), "u_max", None)
    return None if value is None else float(value)


@app.command()
@handles_errors
def export(
    ctx: typer.Context,
    system: Annotated[str, typer.Option(help="The architecture: standard, nested-measured, nested-observer or "
                                             "nested-reduced.")],
    sample_period: Annotated[float, typer.Option(help="Sample period T of the controller, s.")],
    out: Annotated[Path, typer.Option(help="Output folder: new, empty or one that export wrote before.")],
    fmt: Annotated[list[str] | None, typer.Option(
        "--format", help="json (matrices, units, design; nestedctl.export.load_controller reads it back), c "
                         "(a .h/.c pair with init() and step()) or python (a module with init() and step(), no "
                         "imports); repeat for several. [default: json]")] = None,
    method: MethodOption = None,
    single: Annotated[bool, typer.Option("--float", help="C code in float instead of double.")] = False,
    u_max: Annotated[float | None, typer.Option(help="Saturation limit of the plant input, V: step() clips u to "
                                                     "[-u_max, u_max]. [default: the spec's actuator.u_max, "
                                                     "else none]")] = None,
    config: ConfigOption = None,
    alpha: AlphaOption = None,
    beta: BetaOption = None,
    ts: TsOption = None,
    tsv: TsvOption = None,
    tso: TsoOption = None,
    tso_ratio: TsoRatioOption = None,
) -> None:
    """Write one system's controller as difference equations for a rig: x[k+1] = A x[k] + B [r, y, v],
    u[k] = C x[k] + D [r, y, v] (r, y in m; v in m/s; u in V), initial state zeros.

    Without --method it is the discrete design (as 'design --sample-period' prints it); with --method,
    the continuous design's controller discretized by that method. Each format holds the matrices,
    the input/output order and units, the sample period, the saturation limit and the design.
    """
    import dataclasses

    from nestedctl import __version__
    from nestedctl.catalog import ARCHITECTURES as SYSTEMS
    from nestedctl.design import nested_design, standard_design
    from nestedctl.discrete import discrete_nested_design, discrete_standard_design, sampled_controller
    from nestedctl.export import FORMATS, controller_export, sampled_loop, type_range_problem, write_export
    from nestedctl.folders import staged_dir

    _choice("--system", system, SYSTEMS)
    formats = tuple(dict.fromkeys(_choice("--format", f, FORMATS) for f in (fmt or ["json"])))
    if method is not None:
        _choice("--method", method, METHODS)
    _positive_option("--sample-period", sample_period)
    if u_max is not None:
        _positive_option("--u-max", u_max)
    spec, p = _design_spec(config, alpha, beta, ts, tsv, tso, tso_ratio)
    limit = u_max if u_max is not None else _spec_u_max(spec)
    if limit is not None:  # its C literal: within the chosen type's range, not rounded to 0
        in_float = single and "c" in formats
        problem = type_range_problem(limit, in_float)
        if problem is not None:
            where = "--u-max" if u_max is not None else "actuator.u_max"
            raise fail(f"{where}: {limit:g} V {problem}" + ("; with --float" if in_float else ""))
    with _sample_period_errors():
        if method is None:
            ctrl = (discrete_standard_design(p["alpha"], p["beta"], p["ts"], sample_period, spec.poles).controller()
                    if system == "standard" else
                    discrete_nested_design(p["alpha"], p["beta"], p["ts"], p["tsv"], p["tso"], sample_period,
                                           spec.poles).controller(system))
        else:
            cont = (standard_design(p["alpha"], p["beta"], p["ts"], spec.poles) if system == "standard" else
                    nested_design(p["alpha"], p["beta"], p["ts"], p["tsv"], p["tso"], spec.poles))
            ctrl = sampled_controller(cont, system, sample_period, method)
    info = {"system": system, "alpha": p["alpha"], "beta": p["beta"], "ts": p["ts"], "tsv": p["tsv"],
            "tso": p["tso"], "pole_source": spec.poles, "domain": "discrete" if method is None else "continuous",
            "method": method, "nestedctl": __version__}
    exp = controller_export(ctrl, system, info, limit)
    loop, problem = sampled_loop(exp, spec)  # sweep's check of the loop it closes with the spec's plant
    if problem is not None:
        raise fail(f"--sample-period: {problem}" + ("" if method is None else " or choose another --method")
                   + "; nothing was written")
    exp = dataclasses.replace(exp, closed_loop=loop)
    _reserve(ctx, out, "export", out)
    with staged_dir(out, command="export") as tmp:
        names = write_export(exp, tmp, formats, single)
    typer.echo(f"{exp.description}")
    typer.echo(f"wrote {out}/: {', '.join(names)}")


def _progress(total: int, quiet: bool, label: str) -> tuple[Callable[[int], None] | None, Callable[[], None]]:
    """A progress bar on a terminal (stderr), nothing otherwise or with --quiet."""
    if quiet or total < 2 or not sys.stderr.isatty():
        return None, lambda: None
    bar = typer.progressbar(length=total, label=label, file=sys.stderr, show_pos=True)
    bar.__enter__()
    done = [0]

    def update(n: int) -> None:
        bar.update(n - done[0])
        done[0] = n

    return update, lambda: bar.__exit__(None, None, None)


def _note_jobs_cap(jobs: int | None, executor: dict[str, Any]) -> None:
    """Say so (once, on stderr) when the local processes asked for are more than the cores."""
    from nestedctl.parallel import cores

    asked, where = (jobs, "--jobs") if jobs is not None else (executor.get("jobs"), "executor.jobs")
    if isinstance(asked, int) and asked > cores():
        typer.echo(f"note: {where} {asked} capped at {cores()}, the number of cores", err=True)


#: Where each command writes by default, under the spec's outputs.dir (each its own place).
DEFAULT_TARGETS = {"sweep": "{name}", "simulate": "{name}-simulate", "fit": "{name}-fit",
                   "fit-friction": "{name}-fit-friction", "friction": "{name}-friction.png",
                   "evaluate": "{name}-evaluate"}


def _out_folder(spec: Any, out: Path | None, command: str = "sweep") -> Path:
    return out if out is not None else spec.out_dir / DEFAULT_TARGETS[command].format(name=spec.name)


def _target_names(out: Path | None) -> tuple[str, str]:
    """How messages name the output target and its last component: --out, or the spec's fields."""
    return ("--out", "--out") if out is not None else ("outputs.dir", "name")


def _reserve(ctx: typer.Context, target: Path, command: str, out: Path | None,
             kind: Literal["dir", "file"] = "dir", force: bool = False) -> None:
    """Check and lock the output target now, before any computation; released when the command ends.
    ``force``: a file nestedctl did not write may be replaced."""
    from nestedctl.folders import reserve

    try:
        with _signals.held():  # a signal while it is taken: acted upon once it is registered for release
            ctx.with_resource(reserve(target, command, *_target_names(out), kind=kind, force=force))
    except OutputError as exc:
        if out is not None or "--out" in str(exc):
            raise
        # the default target (from the spec's outputs.dir and name): --out solves it
        raise OutputError(f"{exc} (or give --out)") from None


@app.command()
@handles_errors
def validate(
    config: Annotated[Path, typer.Argument(help="Experiment spec (YAML).")],
    force: ForceOption = False,
) -> None:
    """Check a spec and print the resolved run list (how many runs, what varies, the estimated
    simulation time) without running it."""
    from nestedctl.spec import iter_runs, load_spec

    spec = load_spec(config, force=force)
    runs, n_runs = [], 0
    for run in iter_runs(spec):  # every run built (and designed), the first 20 kept to be shown
        runs += [run] if n_runs < 20 else []
        n_runs += 1
    typer.echo(f"{config}: valid. {n_runs} runs = {spec.n_points} parameter point(s) x "
               f"{len(spec.systems)} system(s) x {len(spec.freqs)} frequency(ies)")
    typer.echo(f"estimate: {spec.estimate()}")
    typer.echo(f"systems: {', '.join(spec.systems)}")
    typer.echo(f"frequencies (Hz): {', '.join(f'{f:g}' for f in spec.freqs)}")
    resolved = spec.resolved()
    fr = resolved["plant"]["friction"]
    typer.echo("friction: " + ", ".join(f"{k} = {v}" for k, v in fr.items()))
    rig = {"plant.belt": resolved["plant"].get("belt")} | {k: resolved.get(k) for k in ("controller", "actuator",
                                                                                      "sensors")}
    if spec.design_period is not None:
        typer.echo(f"design: discrete, sample period {spec.design_period:g} s")
    shown_rig = [f"{k}: " + ", ".join(f"{kk} = {vv}" for kk, vv in v.items()) for k, v in rig.items() if v]
    typer.echo("rig: " + ("; ".join(shown_rig) if shown_rig else "none (the ideal loop: rigid cart, continuous "
                                                                   "controller, exact measurements)"))
    if spec.samples:
        typer.echo(f"samples: {spec.samples} (seed {spec.seed}), drawing " + ", ".join(spec.random))
    if spec.varied:
        for k in spec.swept:
            shown = ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in spec.values[k])
            typer.echo(f"varies: {k} = {shown}")
        for k in spec.random:
            vals = spec.values[k]
            typer.echo(f"varies: {k} drawn from {spec.raw_at(k)['distribution']}: min {min(vals):.4g}, "
                       f"max {max(vals):.4g}")
    else:
        typer.echo("varies: nothing but the systems and frequencies")
    typer.echo(f"results: {_out_folder(spec, None)}/")
    for i, run in enumerate(runs[:20]):
        typer.echo(f"  run {i}: {run.describe()}, step {run.step:g} s, duration {run.duration:g} s")
    if n_runs > 20:
        typer.echo(f"  ... and {n_runs - 20} more")


@app.command()
@handles_errors
def simulate(
    ctx: typer.Context,
    config: Annotated[Path, typer.Argument(help="Experiment spec (YAML).")],
    system: Annotated[str | None, typer.Option(help="Simulate only this system (standard, nested-measured, "
                                                    "nested-observer, nested-reduced).")] = None,
    freq: Annotated[float | None, typer.Option(help="Simulate only this reference frequency (Hz) of the spec.")] = None,
    out: Annotated[Path | None, typer.Option(help="Output folder: new, empty or one that simulate wrote before. "
                                                  "[default: <outputs.dir>/<name>-simulate]")] = None,
    quiet: QuietOption = False,
    force: ForceOption = False,
) -> None:
    """Simulate a spec's runs with time series: a CSV and a three-panel plot (like Figs. 4, 5, 8) per run.

    Prints F (%) and P (mm) of each run; writes <out>/summary.csv, <out>/<run>.csv and <out>/<run>.png
    (default <out>: <outputs.dir>/<name>-simulate), and for a step, move or trajectory reference
    <out>/responses.png (every system's position against its reference model). At most 500 runs
    (choose them with --system and --freq).
    """
    from nestedctl.batch import simulate as run_batch
    from nestedctl.experiment import MAX_TIMESERIES_RUNS, results_frame, write_series
    from nestedctl.fields import count_text
    from nestedctl.folders import staged_dir
    from nestedctl.outputs import write_csv
    from nestedctl.spec import budget_errors, build_runs, load_spec, series_errors

    spec = load_spec(config, force=True)  # the budget is checked below, on the selected runs
    systems, freqs = spec.systems, spec.freqs
    if system is not None:
        if system not in spec.systems:
            raise fail(f"--system: {system!r} is not among the spec's systems ({', '.join(spec.systems)})"
                       f"{did_you_mean(system, spec.systems)}")
        systems = (system,)
    if freq is not None:
        if not any(abs(f - freq) < 1e-9 for f in spec.freqs):
            raise fail(f"--freq: {freq:g} Hz is not among the spec's frequencies "
                       f"({', '.join(f'{f:g}' for f in spec.freqs)})")
        freqs = tuple(f for f in spec.freqs if abs(f - freq) < 1e-9)
    n = spec.n_points * len(systems) * len(freqs)
    if n > MAX_TIMESERIES_RUNS:  # counted before any run is built
        raise fail(f"simulate: the spec selects {count_text(n)} runs, which would write {count_text(2 * n + 1)} "
                   f"files (a CSV and a plot per run; at most {MAX_TIMESERIES_RUNS} runs); choose runs with "
                   "--system and --freq, or use 'nestedctl sweep' for F and P alone")
    problems = series_errors(spec, freqs, systems) + ([] if force else budget_errors(spec, freqs, systems))
    if problems:
        raise fail(problems[:1])
    runs = [r for r in build_runs(spec) if r.system in systems and any(abs(r.freq - f) < 1e-9 for f in freqs)]
    folder = _out_folder(spec, out, "simulate")
    _reserve(ctx, folder, "simulate", out)
    update, close = _progress(len(runs), quiet, "simulating")
    try:
        results = run_batch(runs, record_every=spec.record_every, progress=update)
    finally:
        close()
    with staged_dir(folder, command="simulate") as tmp:
        write_csv(results_frame(results), tmp / "summary.csv")
        names = write_series(results, tmp, spec.name)
        if len(results) > 1 and any(r.run.signal is not None for r in results):
            from nestedctl.studies import plot_responses

            plot_responses(results, tmp / "responses.png", f"{spec.name}: the systems' responses")
    if not quiet:
        for res, name in zip(results, names, strict=True):
            flag = "" if res.steady else f"  (not periodic: F over the period before is {res.F_prev:.4f})"
            typer.echo(f"{res.run.describe()}: F = {res.F:.4f} %, P = {res.P_mm:.4f} mm, "
                       f"peak plant input {res.u_peak:.3f} V{flag}  -> {folder / name}.png")
        typer.echo(f"wrote {folder}/")


class Units(StrEnum):
    m = "m"
    mm = "mm"
    um = "um"
    counts = "counts"


class TimeUnit(StrEnum):
    s = "s"
    ms = "ms"
    us = "us"


class HoldChoice(StrEnum):
    auto = "auto"
    foh = "foh"


@app.command()
@handles_errors
def evaluate(
    ctx: typer.Context,
    logs: Annotated[list[Path], typer.Argument(metavar="LOG", help="Logged runs (CSV): time, reference r, position y "
                                                                   "and optionally the plant input u, one run each.")],
    config: Annotated[Path, typer.Option(help="Experiment spec (YAML): the design whose reference model the "
                                              "logs are scored against, and the reference signal.")],
    system: Annotated[str | None, typer.Option(help="The system that ran (standard, nested-measured, "
                                                    "nested-observer, nested-reduced). [default: from the log's "
                                                    "name as simulate writes it, or the spec's single system]")] = None,
    freq: Annotated[float | None, typer.Option(help="Reference frequency (Hz) of a sine. [default: the spec's single "
                                                    "frequency, else recovered from r]")] = None,
    window: Annotated[str | None, typer.Option(help="t0,t1: the window of F and P (s from the log's first time). "
                                                    "[default: the spec's reference.window, else the last whole "
                                                    "period of a sine, else from the signal's start on]")] = None,
    columns: Annotated[str | None, typer.Option(help="The log's column names, e.g. t=time,r=ref,y=pos,u=volt. "
                                                     "[default: t_s, r_m, y_m, u_V as simulate writes; then t, r, "
                                                     "y, u]")] = None,
    units: Annotated[Units, typer.Option(help="Unit of r and y in the log: m, mm, um, or encoder counts (give "
                                              "--resolution).")] = Units.m,
    resolution: Annotated[float | None, typer.Option(help="Encoder resolution (m per count) of a log in "
                                                          "counts.")] = None,
    time_unit: Annotated[TimeUnit, typer.Option(help="Unit of the log's time column: s, ms or us.")] = TimeUnit.s,
    compare: Annotated[str | None, typer.Option(help="Compare the table cell by cell with table2, table3 (the "
                                                     "paper's hardware) or a CSV table. [default: the spec's "
                                                     "outputs.compare]")] = None,
    hold: Annotated[HoldChoice, typer.Option(help="What drives the reference model: auto (the spec's signal where "
                                                  "the logged r is it, else r linear between samples) or foh "
                                                  "(always r linear between samples).")] = HoldChoice.auto,
    out: Annotated[Path | None, typer.Option(help="Output folder: new, empty or one that evaluate wrote before. "
                                                  "[default: <outputs.dir>/<name>-evaluate]")] = None,
    quiet: QuietOption = False,
) -> None:
    """Score logged runs (a rig's, or simulate's CSVs) against the spec's reference model, as the paper
    scored its hardware (Sec. IV).

    yr is the reference model (eq. 7 or 11) driven by the logged r from rest at the log's first
    time, computed exactly at the log's times (any spacing). Each log is checked against the spec
    first (its sample spacing, the logged r's period and amplitude, then F >= 0 and P within the
    amplitude): one that fails is refused, naming the --time-unit or --units that fits. Prints F
    (%, eq. 8) and P (mm) over the last whole period (or --window) of each log; writes
    <out>/scores.csv and, per log, the
    three-panel plot of Figs. 10 and 11 (<log>.png) and its series with yr (<log>.csv); given one
    log per system and frequency, table.csv/.md in the layout of Table III, and with --compare (or
    the spec's outputs.compare) comparison.csv/.md.
    """
    import dataclasses

    from nestedctl.evaluate import (
        Columns,
        LogError,
        check_units,
        evaluate_log,
        parse_window,
        plot_log,
        read_log,
        scores_frame,
        setting_from_spec,
        table_problem,
        unique_names,
    )
    from nestedctl.experiment import comparison, comparison_markdown, paper_layout, table_markdown
    from nestedctl.folders import staged_dir
    from nestedctl.outputs import write_csv
    from nestedctl.spec import load_spec
    from nestedctl.tables import load_paper_table

    try:
        cols = Columns.parse(columns)
        span = parse_window(window)
        check_units(units.value, resolution, time_unit.value)
    except LogError as exc:
        raise fail(str(exc)) from None
    spec = load_spec(config, force=True)  # nothing is simulated: the work budget does not apply
    setting = setting_from_spec(spec, system, freq, span, "foh" if hold is HoldChoice.foh else "auto")
    against = compare if compare is not None else spec.compare
    paper = None
    if against is not None:
        try:
            paper = load_paper_table(against, None if compare is not None or spec.path is None else spec.path.parent)
        except ConfigError as exc:
            raise fail([e.replace("outputs.compare", "--compare") if compare is not None else e
                        for e in exc.errors]) from None
    folder = _out_folder(spec, out, "evaluate")
    _reserve(ctx, folder, "evaluate", out)
    names = unique_names(logs)
    slack = 0.5 * resolution * (1 + 1e-9) if resolution is not None else 0.0
    evals = []
    for path, name in zip(logs, names, strict=True):
        _signals.check()
        log = read_log(path, cols, units.value, resolution, time_unit.value)
        evals.append(evaluate_log(log, setting, name, slack))
    scores = scores_frame(evals)
    problem = table_problem(evals)
    table = comp = None
    if problem is None:
        table = paper_layout(scores[["system", "freq_hz", "F", "P_mm", "steady"]])
        if paper is not None:
            comp = comparison(table, paper)
    with staged_dir(folder, command="evaluate") as tmp:
        write_csv(scores, tmp / "scores.csv")
        for ev in evals:
            write_csv(ev.series(), tmp / f"{ev.name}.csv")
            plot_log(ev, tmp / f"{ev.name}.png", f"{spec.name}: {ev.log.path.name} ({ev.system})")
        if table is not None:
            write_csv(table, tmp / "table.csv")
            (tmp / "table.md").write_text(table_markdown(table, spec))
        if comp is not None and not comp.empty:
            write_csv(comp, tmp / "comparison.csv")
            (tmp / "comparison.md").write_text(comparison_markdown(comp, [], dataclasses.replace(spec,
                                                                                                  compare=against)))
    if quiet:
        return
    for ev in evals:
        where = f"f = {ev.freq:g} Hz ({ev.freq_source})" if ev.freq is not None else \
            f"window {ev.window[0]:g}..{ev.window[1]:g} s"
        flag = "" if ev.steady else f"  (not periodic: F over the period before is {ev.F_prev:.4f})"
        peak = f", peak plant input {ev.u_peak:.3f} V" if ev.log.u is not None else ""
        typer.echo(f"{ev.log.path}: {ev.system}, {where}: F = {ev.F:.4f} %, P = {ev.P_mm:.4f} mm{peak}{flag}"
                   f"  -> {folder / ev.name}.png")
    if problem is not None and len(evals) > 1:
        typer.echo(f"no table: {problem}")
    elif comp is not None and comp.empty:
        typer.echo(f"no comparison: the table and {against} share no cell")
    typer.echo(f"wrote {folder}/")


@app.command()
@handles_errors
def sweep(
    config: Annotated[Path, typer.Argument(help="Experiment spec (YAML), e.g. configs/table2.yaml.")],
    out: OutOption = None,
    timeseries: Annotated[bool, typer.Option("--timeseries", help="Also write every run's time series "
                                                                  "(CSV and three-panel plot).")] = False,
    quiet: QuietOption = False,
    jobs: Annotated[int | None, typer.Option(help="Split the runs over this many local processes. "
                                                  "[default: the spec's executor, else 1]")] = None,
    scheduler: Annotated[str | None, typer.Option(help="Run the batches on this Dask scheduler, e.g. "
                                                       "tcp://10.0.0.5:8786 (pip install 'nestedctl[dask]').")] = None,
    force: ForceOption = False,
) -> None:
    """Run every run of a spec; write runs.csv, table.csv/.md (Table II layout), merit.png, peak_error.png,
    manifest.json and, when the spec names a published table, comparison.csv/.md with the paper's claims.
    """
    if jobs is not None and jobs < 1:
        raise fail(f"--jobs: {jobs} must be >= 1")
    if jobs is not None and scheduler is not None:
        raise fail("--jobs: give either --jobs or --scheduler, not both")
    from nestedctl.experiment import claims_skipped, run_sweep
    from nestedctl.figures import Plotter
    from nestedctl.spec import load_spec

    if scheduler is not None:
        from nestedctl.parallel import check_address

        check_address(scheduler)  # its form, before anything else
    spec = load_spec(config, force=force)
    folder = _out_folder(spec, out)
    _note_jobs_cap(jobs, spec.executor if scheduler is None else {})
    update, close = _progress(spec.n_runs, quiet, f"{spec.name}: {spec.n_runs} runs")
    try:
        outcome = run_sweep(spec, folder, timeseries or spec.timeseries, progress=update, jobs=jobs,
                            scheduler=scheduler, what=_target_names(out)[0], name_what=_target_names(out)[1],
                            plotter=Plotter(quiet))
    except OutputError as exc:  # the target itself: the message says what was (not) written
        close()
        raise fail(str(exc)) from None
    except NestedCtlError as exc:
        close()
        kept = " (earlier results there are untouched)" if folder.exists() else ""
        if _received:  # failed because of the interrupt (e.g. its worker processes ended)
            raise interrupted(f"nothing was written to {folder}{kept}") from None
        raise fail(f"{exc}\nnothing was written to {folder}{kept}".split("\n")) from None
    except KeyboardInterrupt:
        close()
        kept = " (earlier results there are untouched)" if folder.exists() else ""
        raise interrupted(f"nothing was written to {folder}{kept}") from None
    close()
    if quiet:
        return
    shown = outcome.table[[c for c in outcome.table.columns if not c.startswith("steady_")]]
    if len(shown) > 40:
        typer.echo(f"{len(shown)} table rows; see {folder / 'table.md'}")
    else:
        params = {c: (lambda v: f"{v:g}") for c in shown.columns if "." in c}  # the spec's parameters
        typer.echo(shown.to_string(index=False, float_format=lambda v: f"{v:.2f}", formatters=params))
    if spec.samples:
        typer.echo(f"medians over {spec.samples} samples; distributions in {folder / 'robustness.csv'}")
    if outcome.unsteady:
        typer.echo(f"warning: {outcome.unsteady} run(s) are not periodic over the last two periods "
                   "(F differs by more than 0.1 point); see the steady column of runs.csv")
    if outcome.claims:
        typer.echo("the paper's claims about its Table II (the spec compares with table2 at the paper's "
                   "frequencies):")
        for c in outcome.claims:
            typer.echo(f"[{c.status}] {c.text} ({c.detail})")
    elif spec.compare is not None:
        typer.echo(f"the paper's claims about its Table II are not checked: {claims_skipped(spec)}")
    typer.echo(f"wrote {folder}/")


#: The range of friction --vmax (m/s): beyond it the curves' terms overflow (or the plot is a point).
MIN_VMAX, MAX_VMAX = 1e-9, 1e3


@app.command()
@handles_errors
def friction(
    ctx: typer.Context,
    config: Annotated[Path, typer.Argument(help="Experiment spec (YAML) whose plant.friction to plot.")],
    out: Annotated[Path | None, typer.Option(help="PNG file: new, or one that friction wrote before (a link is "
                                                  "written through); a missing folder is created. "
                                                  "[default: <outputs.dir>/<name>-friction.png]")] = None,
    vmax: Annotated[float, typer.Option(help="Plot over -vmax..vmax (m/s).")] = 0.5,
    force: Annotated[bool, typer.Option("--force", help="Replace the --out file even if nestedctl did not "
                                                        "write it.")] = False,
) -> None:
    """Plot the friction curve F(v) of a spec (force in N against velocity in m/s, like the paper's Fig. 3).

    A swept friction parameter gives one curve per value; LuGre shows its steady-state curve.
    """
    import numpy as np

    from nestedctl.folders import staged_file
    from nestedctl.friction import make_model
    from nestedctl.outputs import plot_friction
    from nestedctl.spec import load_spec

    if not (vmax > 0 and np.isfinite(vmax)):
        raise fail(f"--vmax: {vmax:g} must be a positive number of m/s")
    if not MIN_VMAX <= vmax <= MAX_VMAX:
        raise fail(f"--vmax: {vmax:g} m/s is outside the range a friction curve is plotted over "
                   f"({MIN_VMAX:g} to {MAX_VMAX:g} m/s)")
    spec = load_spec(config, force=True)  # no simulation: the work budget does not apply
    v = np.linspace(-vmax, vmax, 2001)
    curves: list[tuple[str, np.ndarray, np.ndarray]] = []
    for point in spec.points():
        params = {k.split(".")[-1]: val for k, val in point.items() if k.startswith("plant.friction.")}
        model = make_model(spec.friction_model, params, "plant.friction")
        label = ", ".join(f"{k.split('.')[-1]} = {point[k]:g}" for k in spec.varied
                          if k.startswith("plant.") and isinstance(point[k], float)) or spec.friction_model
        curve = (label, v, model.force(v, point["plant.alpha"]))
        if curve[0] not in [c[0] for c in curves]:
            curves.append(curve)
    target = _out_folder(spec, out, "friction")
    if target.suffix.lower() != ".png":
        raise fail(f"--out: {target} must be a .png file")
    _reserve(ctx, target, "friction", out, kind="file", force=force)
    with staged_file(target, command="friction") as tmp:
        plot_friction(curves, tmp, f"{spec.name}: friction force vs velocity ({spec.friction_model})")
    typer.echo(f"wrote {target}")


FScaleOption = Annotated[float, typer.Option(help="F residual scale: a difference of min(f_scale + f_rel "
                                                   "(100 - F), f_max) points counts 1.")]
FRelOption = Annotated[float, typer.Option(help="Relative part of the F scale (of the shortfall 100 - F).")]
FMaxOption = Annotated[float, typer.Option(help="Largest F scale (points), for the cells far below 100 %.")]
PScaleOption = Annotated[float, typer.Option(help="P residual scale: a difference of this many mm counts 1.")]
MinFOption = Annotated[float, typer.Option(help="Leave out the cells (F and P) where the table's F is below this "
                                                "(%). [default: 0, every cell]", show_default=False)]
MaxEvalsOption = Annotated[int, typer.Option(help="Most least-squares iterations (each is one batched "
                                                  "simulation).")]
FitOutOption = Annotated[Path | None, typer.Option(help="Output folder. [default: <outputs.dir>/<name>-fit]")]
FitFrictionOutOption = Annotated[Path | None, typer.Option(help="Output folder. [default: "
                                                                "<outputs.dir>/<name>-fit-friction]")]
CompareTableHelp = ("Table of F (%) and P (mm) per system and frequency to fit to, in the paper's layout (freq_hz, "
                    "F_<system>, P_<system>_mm): table2, table3 or a CSV file.")
FitQuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="Print only the fitted parameters.")]


def _check_fit_options(f_scale: float, p_scale: float, f_rel: float, f_max: float, min_f: float,
                       max_evals: int) -> None:
    """The weights and limits shared by fit and fit-friction, one line for the first bad one."""
    import numpy as np

    for name, scale in (("--f-scale", f_scale), ("--p-scale", p_scale), ("--f-rel", f_rel), ("--f-max", f_max)):
        if not (scale > 0 and np.isfinite(scale)):
            raise fail(f"{name}: {scale:g} must be > 0")
    if not (np.isfinite(min_f) and 0 <= min_f <= 100):
        raise fail(f"--min-f: {min_f:g} must be between 0 and 100")
    if max_evals < 1:
        raise fail(f"--max-evals: {max_evals} must be >= 1")


def _load_table(name: str, option: str, base: Path | None = None) -> Any:
    """A table to fit to, its errors naming ``option`` (--against, --compare or outputs.compare)."""
    from nestedctl.tables import load_paper_table

    try:
        return load_paper_table(name, base)
    except ConfigError as exc:
        raise fail([e.replace("outputs.compare", option) for e in exc.errors]) from None


def _fit_progress(quiet: bool) -> Callable[[int, float], None]:
    def report(i: int, cost: float) -> None:
        if not quiet:
            typer.echo(f"evaluation {i}: cost {cost:.6g} (soft-L1)", err=True)

    return report


def _worst_line(worst: Any) -> str:
    return "worst cell per column: " + "; ".join(
        f"{r.quantity} {r.system} {r.difference:+.3f} at {r.freq_hz:g} Hz" for r in worst.itertuples())


def _json_bound(x: float) -> float | None:
    import math

    return x if math.isfinite(x) else None


@app.command("fit")
@handles_errors
def fit_cmd(
    ctx: typer.Context,
    config: Annotated[Path, typer.Argument(help="Experiment spec (YAML) holding the starting values.")],
    params: Annotated[str, typer.Option(help="Comma-separated dotted paths of the numeric spec keys to fit, e.g. "
                                             "plant.friction.Fs,plant.alpha,model.beta,design.tsv (any key whose "
                                             "value is a number; each with a single value in the spec, its "
                                             "start).")],
    compare: Annotated[str | None, typer.Option(help=CompareTableHelp + " [default: the spec's "
                                                     "outputs.compare]")] = None,
    bounds: Annotated[str | None, typer.Option(help="Bounds per parameter, PATH=LOW:HIGH,... (an empty side is "
                                                    "unbounded), e.g. plant.friction.Fs=0.1:1. [default: x0/10 "
                                                    "to 10 x0 around the start x0]")] = None,
    f_scale: FScaleOption = 0.01,
    f_rel: FRelOption = 0.2,
    f_max: FMaxOption = 1.0,
    p_scale: PScaleOption = 0.2,
    min_f: MinFOption = 0.0,
    max_evals: MaxEvalsOption = 60,
    out: FitOutOption = None,
    quiet: FitQuietOption = False,
    force: ForceOption = False,
) -> None:
    """Fit any numeric spec parameters so that simulated F and P match a table (scipy least squares).

    Each evaluation resolves the spec with the parameters' values, as a sweep point is resolved,
    so parameters of the design model and the settling times re-design the controllers. A
    positive parameter is fitted on the logarithm of its value. Prints and writes the fitted
    values with their bounds (fit.json, and a spec snippet), the cells at the start and at the
    end against the table (residuals.csv, fit.png), the worst cell per column and the soft-L1
    cost, sum(sqrt(1 + r^2) - 1) over the scaled residuals r; with friction parameters also
    the fitted against the starting curve (friction.png).
    """
    import numpy as np

    from nestedctl.fit import fit_budget_errors, fit_spec, parse_bounds, spec_parameters
    from nestedctl.folders import staged_dir
    from nestedctl.friction import make_model
    from nestedctl.outputs import plot_fit, plot_friction, write_csv
    from nestedctl.spec import load_spec

    _check_fit_options(f_scale, p_scale, f_rel, f_max, min_f, max_evals)
    names = [p.strip() for p in params.split(",") if p.strip()]
    limits = parse_bounds(bounds) if bounds is not None else None
    spec = load_spec(config, force=force)
    chosen, said = spec_parameters(spec, names, limits)  # every parameter checked before anything is reserved or run
    problems = [] if force else fit_budget_errors(spec, len(chosen), max_evals)  # max_evals x (n + 1) sweeps
    if problems:
        raise fail(problems)
    for note in said:  # where the starts come from, before the fit starts
        typer.echo(f"note: {note}", err=True)
    if compare is not None:
        table, against, what = _load_table(compare, "--compare"), compare, "--compare"
    elif spec.compare is not None:
        table, against, what = _load_table(spec.compare, "outputs.compare", config.parent), spec.compare, \
            "outputs.compare"
    else:
        raise fail("--compare: nothing to compare with; give --compare table2, table3 or a CSV file, or "
                   "outputs.compare in the spec")
    folder = _out_folder(spec, out, "fit")
    _reserve(ctx, folder, "fit", out)
    result = fit_spec(spec, table, names, limits, f_scale, p_scale, f_rel, min_f, max_evals, f_max,
                      progress=_fit_progress(quiet), what=what, force=True)  # the budget: checked above
    for note in result.notes:
        if note not in said:
            typer.echo(f"note: {note}", err=True)
    worst = result.worst()
    with staged_dir(folder, command="fit") as tmp:
        write_csv(result.cells, tmp / "residuals.csv")
        (tmp / "fit.json").write_text(json.dumps({
            "params": names, "fitted": result.params, "initial": result.initial,
            "bounds": {k: [_json_bound(lo), _json_bound(hi)] for k, (lo, hi) in result.bounds.items()},
            "scale": result.scales, "compare": against, "f_scale": f_scale, "f_rel": f_rel, "f_max": f_max,
            "p_scale": p_scale, "min_f": min_f, "cells": len(result.cells), "cost": result.cost,
            "start_cost": result.start_cost,
            "cost_definition": "soft-L1: sum(sqrt(1 + r^2) - 1) over the scaled residuals r",
            "worst": [{"quantity": r.quantity, "system": r.system, "freq_hz": r.freq_hz,
                       "difference": r.difference} for r in worst.itertuples()],
            "residuals": result.cells.to_dict(orient="records"),
            "iterations": result.evaluations, "success": result.success, "message": result.message,
            "notes": list(result.notes),
        }, indent=2) + "\n")
        plot_fit(result.cells, tmp / "fit.png", f"{spec.name}: fit of {', '.join(names)} to {against}\n"
                 f"soft-L1 cost {result.start_cost:.4g} at the start, {result.cost:.4g} fitted")
        if result.curve:
            point = next(spec.points())
            base = {k.split(".")[-1]: v for k, v in point.items() if k.startswith("plant.friction.")}
            v = np.linspace(-0.5, 0.5, 2001)
            alpha = [result.params.get("plant.alpha", point["plant.alpha"]), point["plant.alpha"]]
            start = make_model(spec.friction_model, base | result.start, "plant.friction")
            fitted = make_model(spec.friction_model, base | result.curve, "plant.friction")
            plot_friction([("start", v, start.force(v, alpha[1])), ("fitted", v, fitted.force(v, alpha[0]))],
                          tmp / "friction.png", f"{spec.name}: fitted friction curve ({spec.friction_model})")
    typer.echo("fitted: " + ", ".join(f"{k} = {val:.6g}" for k, val in result.params.items()))
    if quiet:
        return
    tree: dict[str, Any] = {}
    for path, val in result.params.items():
        node = tree
        *parents, leaf = path.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = val

    def flow(d: dict[str, Any]) -> str:
        return "{" + ", ".join(f"{k}: {flow(x) if isinstance(x, dict) else f'{x:.6g}'}" for k, x in d.items()) + "}"

    typer.echo(f"as a spec: {flow(tree)}")
    bounds_text = ", ".join(f"{k} {lo:g}..{hi:g}" for k, (lo, hi) in result.bounds.items())
    typer.echo(f"bounds: {bounds_text}")
    typer.echo(result.cells.to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    typer.echo(_worst_line(worst))
    typer.echo(f"cost {result.cost:.6g} (soft-L1, over {len(result.cells)} cells; as in fit.json; "
               f"{result.start_cost:.6g} at the start)")
    typer.echo(f"{result.message} ({result.evaluations} iterations)")
    typer.echo(f"wrote {folder}/")


@app.command("fit-friction")
@handles_errors
def fit_friction_cmd(
    ctx: typer.Context,
    config: Annotated[Path, typer.Argument(help="Experiment spec (YAML): plant, design, systems, frequencies "
                                                "and the friction model (with starting values) to fit.")],
    compare: Annotated[str | None, typer.Option(help=CompareTableHelp + " [required]",
                                                show_default=False)] = None,
    against: Annotated[str | None, typer.Option(hidden=True, help="The old name of --compare (deprecated).")] = None,
    params: Annotated[str | None, typer.Option(help="Comma-separated parameters to fit, e.g. Fc,Fs,vs; also "
                                                    "delta, the sign's crossing width (v_eps for tanh, dv for "
                                                    "sat) and, for table friction, F (the forces on the "
                                                    "table's velocity points). A parameter given as 0 starts "
                                                    "from 0.001. [default: every numeric parameter of the "
                                                    "model but those]")] = None,
    f_scale: FScaleOption = 0.01,
    f_rel: FRelOption = 0.2,
    f_max: FMaxOption = 1.0,
    p_scale: PScaleOption = 0.2,
    min_f: MinFOption = 0.0,
    max_evals: MaxEvalsOption = 60,
    out: FitFrictionOutOption = None,
    quiet: FitQuietOption = False,
    force: ForceOption = False,
) -> None:
    """Fit the friction curve's parameters so that simulated F and P match a table (scipy least squares).

    The special case of 'nestedctl fit' for the friction curve: parameters by their short names,
    unbounded, and a friction table's forces as well. Prints and writes the fitted parameters
    (fit.json, and a spec snippet), the residual cell by cell (residuals.csv), the worst cell per
    column, and the fitted against the starting curve (friction.png). The cost printed while
    fitting and written to fit.json is the same soft-L1 cost, sum(sqrt(1 + r^2) - 1) over the
    scaled residuals r.
    """
    import numpy as np

    from nestedctl.fit import fit_budget_errors, fit_friction, friction_parameters
    from nestedctl.folders import staged_dir
    from nestedctl.friction import make_model
    from nestedctl.outputs import plot_friction, write_csv
    from nestedctl.spec import load_spec

    if compare is not None and against is not None and compare != against:
        raise fail("--against: the old name of --compare; give --compare alone")
    table_name = compare if compare is not None else against
    if table_name is None:
        raise fail("--compare: required: the table to fit to (table2, table3 or a CSV file)")
    if against is not None and compare is None:
        typer.echo("note: --against is the old name of --compare (as in 'fit'); use --compare", err=True)
    _check_fit_options(f_scale, p_scale, f_rel, f_max, min_f, max_evals)
    spec = load_spec(config, force=force)
    table = _load_table(table_name, "--compare")
    names = [p.strip() for p in params.split(",") if p.strip()] if params is not None else None
    chosen, _ = friction_parameters(spec, names)  # every parameter checked before anything is reserved or run
    problems = [] if force else fit_budget_errors(spec, len(chosen), max_evals)  # max_evals x (n + 1) sweeps
    if problems:
        raise fail(problems)
    folder = _out_folder(spec, out, "fit-friction")
    _reserve(ctx, folder, "fit-friction", out)
    result = fit_friction(spec, table, names, f_scale, p_scale, f_rel, min_f, max_evals, f_max,
                          progress=_fit_progress(quiet), force=True)  # the budget: checked above
    for note in result.notes:
        typer.echo(f"note: {note}", err=True)
    point = next(spec.points())
    base = {k.split(".")[-1]: v for k, v in point.items() if k.startswith("plant.friction.")}
    v = np.linspace(-0.5, 0.5, 2001)
    start = make_model(spec.friction_model, base | result.start, "plant.friction")
    fitted = make_model(spec.friction_model, base | result.curve, "plant.friction")
    worst = result.worst().drop(columns="start")
    cells = result.cells.drop(columns="start")
    with staged_dir(folder, command="fit-friction") as tmp:
        write_csv(cells, tmp / "residuals.csv")
        (tmp / "fit.json").write_text(json.dumps({
            "model": spec.friction_model, "fitted": result.params, "initial": result.initial,
            "compare": table_name, "against": table_name, "f_scale": f_scale, "f_rel": f_rel, "f_max": f_max,
            "p_scale": p_scale, "min_f": min_f, "cells": len(cells),
            "cost": result.cost, "cost_definition": "soft-L1: sum(sqrt(1 + r^2) - 1) over the scaled residuals r",
            "worst": [{"quantity": r.quantity, "system": r.system, "freq_hz": r.freq_hz,
                       "difference": r.difference} for r in worst.itertuples()],
            "iterations": result.evaluations, "success": result.success, "message": result.message,
            "notes": list(result.notes),
        }, indent=2) + "\n")
        plot_friction([("start", v, start.force(v, point["plant.alpha"])),
                       ("fitted", v, fitted.force(v, point["plant.alpha"]))], tmp / "friction.png",
                      f"{spec.name}: fitted friction curve ({spec.friction_model})")
    typer.echo("fitted: " + ", ".join(f"{k} = {val:.6g}" for k, val in result.params.items()))
    if not quiet:
        snippet = ", ".join(f"{k}: [{', '.join(f'{x:.4g}' for x in val)}]" if isinstance(val, tuple)
                            else f"{k}: {val:.4g}" for k, val in result.curve.items())
        typer.echo(f"as a spec: plant: {{friction: {{model: {spec.friction_model}, {snippet}}}}}")
        typer.echo(cells.to_string(index=False, float_format=lambda x: f"{x:.2f}"))
        typer.echo(_worst_line(worst))
        typer.echo(f"cost {result.cost:.6g} (soft-L1, over {len(cells)} cells; as in fit.json)")
        typer.echo(f"{result.message} ({result.evaluations} iterations)")
        typer.echo(f"wrote {folder}/")


@app.command()
@handles_errors
def schema(
    markdown: Annotated[bool, typer.Option("--markdown", help="Print the table of spec keys (Markdown) instead, "
                                                              "as in the README.")] = False,
) -> None:
    """Print the JSON Schema of experiment specs (for editors: checking and completion as you type).

    The schema is committed as nestedctl.schema.json; every shipped config names it in its first
    line (# yaml-language-server: $schema=../nestedctl.schema.json).
    """
    from nestedctl.schema import json_schema_text, markdown_table

    typer.echo(markdown_table() if markdown else json_schema_text(), nl=False)


class _PlainHelpCommand(typer.core.TyperCommand):
    """A command whose --help shows plain metavars (CONFIG, FLOAT, TEXT..., [table|json]) instead of
    Typer's ``{config}``, ``<float>`` and ``<list[str]>``; set on every command below."""

    def get_params(self, ctx: Any) -> list[Any]:
        params: list[Any] = super().get_params(ctx)
        for p in params:
            if getattr(p, "_plain", False) or getattr(p, "is_flag", False) or getattr(p, "count", False):
                continue
            p._plain = True
            if not hasattr(p, "display_type"):  # an older Typer (click's own help): its metavars are plain already
                continue
            if p.param_type_name == "argument" and hasattr(p, "_usage_display_name"):
                name = (p.metavar or p.name).upper() + ("..." if p.nargs != 1 else "")
                p.metavar = name
                usage = name if p.required else f"[{name}]"
                p.display_type_rich = lambda ctx: ""  # the name alone: CONFIG, LOG...
                p._usage_display_name = lambda usage=usage: usage
            elif p.param_type_name == "option" and p.metavar is None:
                p.metavar = _plain_metavar(str(p.display_type(ctx)))
        return params


def _plain_metavar(typer_label: str) -> str:
    """``<float>`` -> FLOAT, ``<list[str]>`` -> TEXT..., ``<table|json>`` -> [table|json], ``<path>`` -> PATH."""
    label = typer_label.strip("<>")
    many = label.startswith("list[") and label.endswith("]")
    if many:
        label = label[5:-1]
    if "|" in label:
        plain = f"[{label}]"
    else:
        plain = {"str": "TEXT", "int": "INTEGER", "float": "FLOAT", "bool": "BOOLEAN"}.get(label, label.upper())
    return plain + ("..." if many else "")


for _command in app.registered_commands:
    if _command.cls in (None, typer.core.TyperCommand):
        _command.cls = _PlainHelpCommand


def _print_version(value: bool) -> None:
    if value:
        from nestedctl import __version__

        typer.echo(f"nestedctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_print_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """nestedctl: friction compensation without a friction model (Vaccaro, ACC 2012)."""


def main() -> None:
    """Console-script entry point.

    SIGTERM and SIGHUP are turned into KeyboardInterrupt, as Ctrl-C is, so that every clean-up runs
    (a half-written output folder is removed) and the command ends with one line and exit code
    143, 129 (130 for Ctrl-C). Signals that the caller has set to be ignored stay ignored.
    """
    _signals.install()
    app(prog_name="nestedctl")


if __name__ == "__main__":  # pragma: no cover
    main()
