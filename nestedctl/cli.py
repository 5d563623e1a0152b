"""The ``nestedctl`` command line: each command parses its options, calls :mod:`nestedctl.api` and
prints what it returns (the API writes the files)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
from collections.abc import Callable
from enum import StrEnum
from functools import wraps
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from nestedctl import _signals, api, parallel
from nestedctl.analyses.paper import CLAIM_TABLES, aims_summary, claims_skipped
from nestedctl.catalog import VERSION
from nestedctl.errors import ConfigError, NestedCtlError, OutputError
from nestedctl.evaluate import Evaluated
from nestedctl.experiment import SweepOutcome
from nestedctl.figures import Plotter
from nestedctl.folders import NO_WORKING_FOLDER
from nestedctl.report import design_table, discrete_design_table
from nestedctl.spec import Experiment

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
        raise fail(NO_WORKING_FOLDER) from None


def handles_errors(fn: F) -> F:
    """Turn every NestedCtlError into one line per problem and exit code 1, no traceback;
    an interrupt (Ctrl-C, SIGTERM, SIGHUP) into one line and exit code 130 (143, 129), with every
    clean-up done (the API releases the output's lock before the command's span ends); stdout that cannot
    be written: see :func:`_output_failed`."""

    @wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            _check_working_folder()
            with _signals.running():
                return fn(*args, **kwargs)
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



#: How messages name an output target the user gave (--out); without it, the spec's fields.
CLI_NAMES: api.Names = ("--out", "--out")


def _out(out: Path | None) -> api.Out:
    """The API's ``out=`` for an --out option: the path given, else where the command writes by default."""
    return out if out is not None else api.DEFAULT


def _note(text: str) -> None:
    typer.echo(f"note: {text}", err=True)


class _Bar:
    """A progress bar as :func:`_progress` makes it, made at the first report (``done, total``),
    when the number of runs is known."""

    def __init__(self, quiet: bool, label: str) -> None:
        self.quiet, self.label = quiet, label
        self.update: Callable[[int], None] | None = None
        self.close: Callable[[], None] = lambda: None
        self.started = False

    def __call__(self, done: int, total: int) -> None:
        if not self.started:
            self.started = True
            self.update, self.close = _progress(total, self.quiet, self.label)
        if self.update is not None:
            self.update(done)


def _validation_lines(config: Path, checked: api.Validation) -> list[str]:
    """What 'validate' prints: the counts, the estimate, what varies, where results go, the first runs."""
    spec, n_runs = checked.spec, checked.n_runs
    lines = [f"{config}: valid. {n_runs} runs = {spec.n_points} parameter point(s) x "
             f"{len(spec.systems)} system(s) x {len(spec.freqs)} frequency(ies)",
             f"estimate: {spec.estimate()}", f"systems: {', '.join(spec.systems)}",
             f"frequencies (Hz): {', '.join(f'{f:g}' for f in spec.freqs)}"]
    resolved = spec.resolved()
    lines.append("friction: " + ", ".join(f"{k} = {v}" for k, v in resolved["plant"]["friction"].items()))
    rig = {"plant.belt": resolved["plant"].get("belt")} | {k: resolved.get(k) for k in ("controller", "actuator",
                                                                                      "sensors")}
    if spec.design_period is not None:
        lines.append(f"design: discrete, sample period {spec.design_period:g} s")
    shown_rig = [f"{k}: " + ", ".join(f"{kk} = {vv}" for kk, vv in v.items()) for k, v in rig.items() if v]
    lines.append("rig: " + ("; ".join(shown_rig) if shown_rig else "none (the ideal loop: rigid cart, continuous "
                                                                     "controller, exact measurements)"))
    if spec.samples:
        lines.append(f"samples: {spec.samples} (seed {spec.seed}), drawing " + ", ".join(spec.random))
    lines += _varies_lines(spec)
    lines.append(f"results: {api.default_target(spec, 'sweep')}/")
    lines += [f"  run {i}: {run.describe()}, step {run.step:g} s, duration {run.duration:g} s"
              for i, run in enumerate(checked.runs[:20])]
    if n_runs > 20:
        lines.append(f"  ... and {n_runs - 20} more")
    return lines


def _varies_lines(spec: Experiment) -> list[str]:
    if not spec.varied:
        return ["varies: nothing but the systems and frequencies"]
    lines = []
    for k in spec.swept:
        shown = ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in spec.values[k])
        lines.append(f"varies: {k} = {shown}")
    for k in spec.random:
        vals = spec.values[k]
        lines.append(f"varies: {k} drawn from {spec.raw_at(k)['distribution']}: min {min(vals):.4g}, "
                     f"max {max(vals):.4g}")
    return lines


def _sweep_lines(outcome: SweepOutcome, spec: Experiment, folder: Path) -> list[str]:
    """What 'sweep' prints: the table (or where it is), the samples, unsteady runs, the paper's claims."""
    shown = outcome.table[[c for c in outcome.table.columns if not c.startswith("steady_")]]
    if len(shown) > 40:
        lines = [f"{len(shown)} table rows; see {folder / 'table.md'}"]
    else:
        params = {c: (lambda v: f"{v:g}") for c in shown.columns if "." in c}  # the spec's parameters
        lines = [shown.to_string(index=False, float_format=lambda v: f"{v:.2f}", formatters=params)]
    if spec.samples:
        lines.append(f"medians over {spec.samples} samples; distributions in {folder / 'robustness.csv'}")
    if outcome.unsteady:
        lines.append(f"warning: {outcome.unsteady} run(s) are not periodic over the last two periods "
                     "(F differs by more than 0.1 point); see the steady column of runs.csv")
    label = CLAIM_TABLES.get(spec.compare or "", "Table II")
    if outcome.claims:
        lines.append(f"the paper's claims about its {label} (the spec compares with {spec.compare} at the paper's "
                     "frequencies):")
        lines += [f"[{c.status}] {c.text} ({c.detail})" for c in outcome.claims]
    elif spec.compare is not None:
        lines.append(f"the paper's claims about its {label} are not checked: {claims_skipped(spec)}")
    if spec.aims and outcome.comparison is not None:
        got = aims_summary(outcome.comparison)
        lines.append(f"aims (outputs.aims): {got['within']} of {got['cells']} cells within"
                     + (f"; beyond: see {folder / 'comparison.md'}" if got["beyond"] else ""))
    lines.append(f"wrote {folder}/")
    return lines


def _evaluation_lines(done: Evaluated) -> list[str]:
    """What 'evaluate' prints: each log's F and P, why there is no table or comparison, the folder."""
    assert done.folder is not None
    lines = []
    for ev in done.evaluations:
        where = f"f = {ev.freq:g} Hz ({ev.freq_source})" if ev.freq is not None else \
            f"window {ev.window[0]:g}..{ev.window[1]:g} s"
        flag = "" if ev.steady else f"  (not periodic: F over the period before is {ev.F_prev:.4f})"
        peak = f", peak plant input {ev.u_peak:.3f} V" if ev.log.u is not None else ""
        lines.append(f"{ev.log.path}: {ev.system}, {where}: F = {ev.F:.4f} %, P = {ev.P_mm:.4f} mm{peak}{flag}"
                     f"  -> {done.folder / ev.name}.png")
    if done.problem is not None and len(done.evaluations) > 1:
        lines.append(f"no table: {done.problem}")
    elif done.comparison is not None and done.comparison.empty:
        lines.append(f"no comparison: the table and {done.against} share no cell")
    lines.append(f"wrote {done.folder}/")
    return lines


def _tree(params: dict[str, float]) -> dict[str, Any]:
    """Dotted paths -> nested mappings (a spec snippet)."""
    tree: dict[str, Any] = {}
    for path, val in params.items():
        node = tree
        *parents, leaf = path.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = val
    return tree


def _flow(d: dict[str, Any]) -> str:
    """A nested mapping in YAML's flow style."""
    return "{" + ", ".join(f"{k}: {_flow(x) if isinstance(x, dict) else f'{x:.6g}'}" for k, x in d.items()) + "}"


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
    data = api.design(config=config, alpha=alpha, beta=beta, ts=ts, tsv=tsv, tso=tso, tso_ratio=tso_ratio,
                      sample_period=sample_period, method=method)
    if fmt is OutputFormat.json:
        typer.echo(json.dumps(data, indent=2))
    else:
        typer.echo(design_table(data) if sample_period is None else discrete_design_table(data))


@app.command()
@handles_errors
def export(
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
    exp, names = api.export(system=system, sample_period=sample_period, out=out, formats=fmt or ["json"],
                            method=method, single=single, u_max=u_max, config=config, alpha=alpha, beta=beta,
                            ts=ts, tsv=tsv, tso=tso, tso_ratio=tso_ratio, names=CLI_NAMES)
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
    asked, where = (jobs, "--jobs") if jobs is not None else (executor.get("jobs"), "executor.jobs")
    if isinstance(asked, int) and asked > parallel.cores():  # through the module: a test patches it
        typer.echo(f"note: {where} {asked} capped at {parallel.cores()}, the number of cores", err=True)


@app.command()
@handles_errors
def validate(
    config: Annotated[Path, typer.Argument(help="Experiment spec (YAML).")],
    force: ForceOption = False,
) -> None:
    """Check a spec and print the resolved run list (how many runs, what varies, the estimated
    simulation time) without running it."""
    checked = api.validate(config, force=force)
    for line in _validation_lines(config, checked):
        typer.echo(line)


@app.command()
@handles_errors
def simulate(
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
    bar = _Bar(quiet, "simulating")
    try:
        sim = api.simulate_to(config, system=system, freq=freq, out=_out(out), force=force, progress=bar,
                              names=CLI_NAMES)
    finally:
        bar.close()
    if not quiet:
        assert sim.folder is not None
        for res, name in zip(sim.results, sim.names, strict=True):
            flag = "" if res.steady else f"  (not periodic: F over the period before is {res.F_prev:.4f})"
            typer.echo(f"{res.run.describe()}: F = {res.F:.4f} %, P = {res.P_mm:.4f} mm, "
                       f"peak plant input {res.u_peak:.3f} V{flag}  -> {sim.folder / name}.png")
        typer.echo(f"wrote {sim.folder}/")


class Units(StrEnum):
    m = "m"
    mm = "mm"
    um = "um"
    counts = "counts"


class TimeUnit(StrEnum):
    s = "s"
    ms = "ms"
    us = "us"


#: How evaluate and identify read a log (nestedctl.logs): its columns and units.
LogColumnsOption = Annotated[str | None, typer.Option(help="The logs' column names, e.g. t=time,r=ref,y=pos,u=volt. "
                                                           "[default: t_s, r_m, y_m, u_V as simulate writes; then t, "
                                                           "r, y, u]")]
LogUnitsOption = Annotated[Units, typer.Option(help="Unit of r and y in the logs: m, mm, um, or encoder counts (give "
                                                    "--resolution).")]
LogResolutionOption = Annotated[float | None, typer.Option(help="Encoder resolution (m per count) of logs in "
                                                                "counts.")]
LogTimeUnitOption = Annotated[TimeUnit, typer.Option(help="Unit of the logs' time column: s, ms or us.")]


class HoldChoice(StrEnum):
    auto = "auto"
    foh = "foh"


@app.command()
@handles_errors
def evaluate(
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
    columns: LogColumnsOption = None,
    units: LogUnitsOption = Units.m,
    resolution: LogResolutionOption = None,
    time_unit: LogTimeUnitOption = TimeUnit.s,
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
    done = api.evaluate(logs, config=config, system=system, freq=freq, window=window, columns=columns,
                        units=units.value, resolution=resolution, time_unit=time_unit.value, compare=compare,
                        hold="foh" if hold is HoldChoice.foh else "auto", out=_out(out), names=CLI_NAMES)
    for line in [] if quiet else _evaluation_lines(done):
        typer.echo(line)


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
    if scheduler is not None:
        parallel.check_address(scheduler)  # its form, before anything else
    spec = api.experiment(config, force=force)
    folder = out if out is not None else api.default_target(spec, "sweep")
    _note_jobs_cap(jobs, spec.executor if scheduler is None else {})
    update, close = _progress(spec.n_runs, quiet, f"{spec.name}: {spec.n_runs} runs")
    try:
        outcome = api.sweep_to(spec, out=folder, timeseries=True if timeseries else None, progress=update, jobs=jobs,
                            scheduler=scheduler, names=CLI_NAMES if out is not None else ("outputs.dir", "name"),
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
    if not quiet:
        for line in _sweep_lines(outcome, spec, folder):
            typer.echo(line)


@app.command()
@handles_errors
def friction(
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
    drawn = api.friction(config, vmax=vmax, out=_out(out), force=force, names=CLI_NAMES)
    typer.echo(f"wrote {drawn.file}")


FScaleOption = Annotated[float, typer.Option(help="F residual scale: a difference of min(f_scale + f_rel "
                                                   "(100 - F), f_max) points counts 1.")]
FRelOption = Annotated[float, typer.Option(help="Relative part of the F scale (of the shortfall 100 - F).")]
FMaxOption = Annotated[float, typer.Option(help="Largest F scale (points), for the cells far below 100 %.")]
PScaleOption = Annotated[float, typer.Option(help="P residual scale: a difference of this many mm counts 1.")]
MinFOption = Annotated[float, typer.Option(help="Leave out the cells (F and P) where the table's F is below this "
                                                "(%). [default: 0, every cell]", show_default=False)]
MaxEvalsOption = Annotated[int, typer.Option(help="Most batched evaluations of each stage of the search (each one "
                                                  "simulation of all its candidates' runs together): local, the "
                                                  "least-squares evaluations (the point and its n Jacobian steps); "
                                                  "global, the generations of the population (15 x n "
                                                  "candidates), then as many for the local polish.")]
FitMethodOption = Annotated[str, typer.Option(help="local: least squares from the spec's values; global: "
                                                   "differential evolution over the bounds (every parameter needs "
                                                   "finite ones), then a local polish from its best candidate.")]
PathBoundsOption = Annotated[str | None, typer.Option(help="Bounds per parameter, PATH=LOW:HIGH,... (an empty side "
                                                             "is unbounded), e.g. plant.friction.Fs=0.1:1. [default: "
                                                             "x0/10 to 10 x0 around the start x0]")]
SeedOption = Annotated[int, typer.Option(help="Seed of the global method's random generator (a fit with the same "
                                              "seed repeats exactly; the local method draws nothing).")]
FitOutOption = Annotated[Path | None, typer.Option(help="Output folder. [default: <outputs.dir>/<name>-fit]")]
FitFrictionOutOption = Annotated[Path | None, typer.Option(help="Output folder. [default: "
                                                                "<outputs.dir>/<name>-fit-friction]")]
CompareTableHelp = ("Table of F (%) and P (mm) per system and frequency to fit to, in the paper's layout (freq_hz, "
                    "F_<system>, P_<system>_mm): table2, table3 or a CSV file.")
FitQuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="Print only the fitted parameters.")]


def _fit_progress(quiet: bool, step: str = "evaluation", cost: str = "soft-L1") -> Callable[[int, float], None]:
    """The progress of a fit on stderr: each ``step`` (evaluation, batch) and its ``cost``."""
    def report(i: int, value: float) -> None:
        if not quiet:
            typer.echo(f"{step} {i}: cost {value:.6g} ({cost})", err=True)

    return report


def _worst_line(worst: Any) -> str:
    return "worst cell per column: " + "; ".join(
        f"{r.quantity} {r.system} {r.difference:+.3f} at {r.freq_hz:g} Hz" for r in worst.itertuples())


def _fit_report(result: Any, cells: Any, folder: Path | None) -> None:
    """What every fit prints beyond its values: the cells, the worst ones, the standard errors and
    correlations, the cost before and after, the search and its work, the parameters at a bound."""
    typer.echo(cells.to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    typer.echo(_worst_line(result.worst().drop(columns="start", errors="ignore")))
    typer.echo("standard errors: " + ", ".join(
        f"{k} ± {e:.3g}" if math.isfinite(e) else f"{k}: not identifiable from the table" for k, e in
        result.stderr.items()))
    if len(result.params) > 1:
        names = list(result.params)
        width = max(len(k) for k in names)
        rows = [" " * width + "".join(f"{i + 1:>7}" for i in range(len(names)))]
        rows += [f"{k:<{width}}" + "".join(f"{x:>+7.2f}" if math.isfinite(x) else f"{'-':>7}" for x in row)
                 + f"  ({i + 1})" for i, (k, row) in enumerate(zip(names, result.correlation, strict=True))]
        typer.echo("correlation:\n" + "\n".join(rows))
    limited = len(result.limit_rows)
    over = f"{len(result.cells) - limited} cells" + (f" and {limited} input limit{'s' * (limited > 1)}" if limited
                                                     else "")
    typer.echo(f"cost {result.cost:.6g} (soft-L1, over {over}; as in fit.json; {result.start_cost:.6g} at the start)")
    seed = f", seed {result.seed}" if result.method == "global" else ""
    typer.echo(f"{result.method} fit{seed}: {result.evaluations} evaluations in {result.batches} batches, "
               f"{result.wall_s:.1f} s; {result.message}")
    if result.at_bound:
        typer.echo("at a bound: " + ", ".join(f"{p} at its {side} bound {b:.6g}" for p, side, b in result.at_bound))
    typer.echo(f"wrote {folder}/")


@app.command("fit")
@handles_errors
def fit_cmd(
    config: Annotated[Path, typer.Argument(help="Experiment spec (YAML) holding the starting values.")],
    params: Annotated[str, typer.Option(help="Comma-separated dotted paths of the numeric spec keys to fit, e.g. "
                                             "plant.friction.Fs,plant.alpha,model.beta,design.tsv (any key whose "
                                             "value is a number; each with a single value in the spec, its "
                                             "start).")],
    compare: Annotated[str | None, typer.Option(help=CompareTableHelp + " [default: the spec's "
                                                     "outputs.compare]")] = None,
    bounds: PathBoundsOption = None,
    method: FitMethodOption = "local",
    seed: SeedOption = 0,
    f_scale: FScaleOption = 0.01,
    f_rel: FRelOption = 0.2,
    f_max: FMaxOption = 1.0,
    p_scale: PScaleOption = 0.2,
    min_f: MinFOption = 0.0,
    max_evals: MaxEvalsOption = 60,
    input_limit: Annotated[str | None, typer.Option(help=(
        "Keep the peak plant input within a limit: SYSTEM@FREQ=VOLTS,..., e.g. standard@0.5=0.5 (what a "
        "rig's scope showed). Each is a residual after the cells, 0 within the limit, the excess over "
        "a tenth of the limit beyond it."))] = None,
    out: FitOutOption = None,
    quiet: FitQuietOption = False,
    force: ForceOption = False,
) -> None:
    """Fit any numeric spec parameters so that simulated F and P match a table (scipy least squares,
    or a global search).

    Each evaluation resolves the spec with the parameters' values, as a sweep point is resolved,
    so parameters of the design model and the settling times re-design the controllers; the
    candidates of an evaluation (a Jacobian's steps, a generation) run as one batch. A positive
    parameter is fitted on the logarithm of its value. Prints and writes the fitted values with
    their bounds, standard errors and correlations (fit.json, and a spec snippet), the cells at
    the start and at the end against the table (residuals.csv, fit.png, residuals.png), the
    worst cell per column, the soft-L1 cost before and after, sum(sqrt(1 + r^2) - 1) over the
    scaled residuals r, the evaluations and the wall time, and the parameters that end at a
    bound; with friction parameters also the fitted against the starting curve (friction.png).
    """
    done = api.fit(config, params=params, compare=compare, bounds=bounds,
                   options=api.FitOptions(f_scale, f_rel, f_max, p_scale, min_f, max_evals, method, seed),
                   force=force, out=_out(out), progress=_fit_progress(quiet), note=_note, names=CLI_NAMES,
                   input_limits=input_limit or "")
    result = done.result
    typer.echo("fitted: " + ", ".join(f"{k} = {val:.6g}" for k, val in result.params.items()))
    if quiet:
        return
    typer.echo(f"as a spec: {_flow(_tree(result.params))}")
    bounds_text = ", ".join(f"{k} {lo:g}..{hi:g}" for k, (lo, hi) in result.bounds.items())
    typer.echo(f"bounds: {bounds_text}")
    _fit_report(result, result.cells, done.folder)


@app.command("fit-friction")
@handles_errors
def fit_friction_cmd(
    config: Annotated[Path, typer.Argument(help="Experiment spec (YAML): plant, design, systems, frequencies "
                                                "and the friction model (with starting values) to fit.")],
    compare: Annotated[str | None, typer.Option(help=CompareTableHelp + " [required]",
                                                show_default=False)] = None,
    params: Annotated[str | None, typer.Option(help="Comma-separated parameters to fit, e.g. Fc,Fs,vs; also "
                                                    "delta, the sign's crossing width (v_eps for tanh, dv for "
                                                    "sat) and, for table friction, F (the forces on the "
                                                    "table's velocity points). A parameter given as 0 starts "
                                                    "from 0.001. [default: every numeric parameter of the "
                                                    "model but those]")] = None,
    bounds: Annotated[str | None, typer.Option(help="Bounds per parameter, NAME=LOW:HIGH,... by short name or "
                                                    "path (an empty side is unbounded), e.g. Fs=0.1:1,vs=0.01:1; "
                                                    "a table force as F[2]. [default: unbounded, > 0 on a log "
                                                    "scale; --method global needs both]")] = None,
    method: FitMethodOption = "local",
    seed: SeedOption = 0,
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
    """Fit the friction curve's parameters so that simulated F and P match a table (scipy least squares,
    or a global search).

    The special case of 'nestedctl fit' for the friction curve: parameters by their short names,
    unbounded unless --bounds, and a friction table's forces as well; the same search, reports
    and options. Prints and writes the fitted parameters with their standard errors and
    correlations (fit.json, and a spec snippet), the residual cell by cell (residuals.csv,
    residuals.png), the worst cell per column, the soft-L1 cost before and after, sum(sqrt(1 +
    r^2) - 1) over the scaled residuals r, the evaluations and the wall time, and the fitted
    against the starting curve (friction.png).
    """
    if compare is None:
        raise fail("--compare: required: the table to fit to (table2, table3 or a CSV file)")
    done = api.fit_friction(config, compare=compare, params=params, bounds=bounds,
                            options=api.FitOptions(f_scale, f_rel, f_max, p_scale, min_f, max_evals, method, seed),
                            force=force, out=_out(out), progress=_fit_progress(quiet), note=_note, names=CLI_NAMES)
    result, model = done.result, done.friction_model
    typer.echo("fitted: " + ", ".join(f"{k} = {val:.6g}" for k, val in result.params.items()))
    if not quiet:
        snippet = ", ".join(f"{k}: [{', '.join(f'{x:.4g}' for x in val)}]" if isinstance(val, tuple)
                            else f"{k}: {val:.4g}" for k, val in result.curve.items())
        typer.echo(f"as a spec: plant: {{friction: {{model: {model}, {snippet}}}}}")
        _fit_report(result, result.cells.drop(columns="start"), done.folder)


@app.command()
@handles_errors
def identify(
    logs: Annotated[list[Path], typer.Argument(metavar="LOG", help="Logged runs (CSV), one run each: closed loop "
                                                                   "(time, reference r, position y, optionally "
                                                                   "u) or open loop (time, plant input u, y).")],
    config: Annotated[Path, typer.Option(help="Experiment spec (YAML): the rig's model with starting values, "
                                              "the controller that ran (its design model, sample period, "
                                              "sensors, actuator).")],
    params: Annotated[str, typer.Option(help="Comma-separated dotted paths of the numeric spec keys to "
                                             "identify, e.g. plant.alpha,plant.beta,plant.friction.Fs (each with "
                                             "a single value in the spec, its start).")],
    bounds: PathBoundsOption = None,
    method: FitMethodOption = "local",
    seed: SeedOption = 0,
    max_evals: MaxEvalsOption = 60,
    system: Annotated[str | None, typer.Option(help="The system that ran the closed-loop logs. [default: from "
                                                    "each log's name, or the spec's single system]")] = None,
    columns: LogColumnsOption = None,
    units: LogUnitsOption = Units.m,
    resolution: LogResolutionOption = None,
    time_unit: LogTimeUnitOption = TimeUnit.s,
    out: Annotated[Path | None, typer.Option(help="Output folder: new, empty or one that identify wrote "
                                                  "before. [default: <outputs.dir>/<name>-identify]")] = None,
    quiet: FitQuietOption = False,
    force: ForceOption = False,
) -> None:
    """Identify a rig's model from its logs: fit spec parameters so that the model, driven by each
    log's input, reproduces each log's position (output error).

    A closed-loop log is replayed under the spec's controller (sampled where the spec says so),
    driven by its logged r; an open-loop log drives the plant alone with its logged u, held between
    samples, through the actuator. The controller's design model stays at the spec's values (the
    controller that ran). Prints the identified values with standard errors and correlations and
    the residual RMS per log; writes identified.yaml (the spec with the identified values: give it
    to sweep to predict F and P), identify.json, parameters.csv, logs.csv, a plot per log (logged
    against simulated position, and the residual) and friction.png.
    """
    done = api.identify(logs, config=config, params=params, bounds=bounds, method=method, seed=seed,
                        max_evals=max_evals, system=system, columns=columns, units=units.value,
                        resolution=resolution, time_unit=time_unit.value, force=force, out=_out(out),
                        progress=_fit_progress(quiet, "batch", "0.5 sum r^2, r in mm"), note=_note, names=CLI_NAMES)
    res = done.result
    typer.echo("identified: " + ", ".join(f"{k} = {v:.6g} +- {e:.2g}" for (k, v), e in
                                          zip(res.values.items(), res.solution.stderr, strict=True)))
    if quiet:
        return
    for line in _identify_lines(done):
        typer.echo(line)


def _identify_lines(done: api.Identification) -> list[str]:
    res, s = done.result, done.result.solution
    names = list(res.values)
    lines = ["correlations: " + ("; ".join(f"{names[i]} ~ {names[j]} {s.correlation[i, j]:+.2f}"
                                           for i in range(len(names)) for j in range(i + 1, len(names)))
                                 or "(one parameter)")]
    lines.append(res.logs().to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    lines.append(f"cost {s.cost:.6g} ({s.start_cost:.6g} at the start), {s.evaluations} candidate models in "
                 f"{s.batches} batches, {s.wall_s:.1f} s, method {s.method}" + (f", seed {s.seed}" if
                                                                                 s.method == "global" else ""))
    lines.append(s.message)
    if done.folder is not None:
        lines.append(f"wrote {done.folder}/ (identified.yaml: nestedctl sweep {done.folder}/identified.yaml "
                     "predicts F and P on the identified model)")
    return lines


@app.command()
@handles_errors
def schema(
    markdown: Annotated[bool, typer.Option("--markdown", help="Print the table of spec keys (Markdown) instead, "
                                                              "as in docs/spec.md.")] = False,
) -> None:
    """Print the JSON Schema of experiment specs (for editors: checking and completion as you type).

    The schema is committed as nestedctl.schema.json; every shipped config names it in its first
    line (# yaml-language-server: $schema=../nestedctl.schema.json).
    """
    typer.echo(api.schema(markdown=markdown), nl=False)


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
        typer.echo(f"nestedctl {VERSION}")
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
