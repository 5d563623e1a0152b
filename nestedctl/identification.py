"""Identifying a rig's model from its logs: output error, under the spec's own controller.

Each log is replayed on the model and the model's parameters are fitted so that the simulated
position reproduces the logged one at the log's times (:func:`identify`):

* a **closed-loop log** (t, r, y and optionally u) is replayed under the spec's controller (the
  sampled one where the spec has one), driven by the logged r (linear between the samples); the
  design the controller comes from is held at the spec's start, so fitting the plant does not
  re-design the controller that ran;
* an **open-loop log** (t, u, y, no r) drives the plant alone with the logged u, held between
  samples (at ``controller.sample_period``, else at the log's own spacing) and passed through the
  actuator (``u_max``, ``dac``, ``delay``): :attr:`nestedctl.blocks.Hardware.open_loop`.

Every replay starts from rest at the log's first time. The sensors' noise is left out of the
model (a fixed noise realization would only add to the residual); the encoder's rounding stays in
the loop, where the controller sees it. The residual of a sample is ``(y_model - y_log) / 1 mm``
(an open-loop log's positions taken from its first one); the cost is ``0.5 sum r^2`` over all
samples of all logs (:mod:`nestedctl.fitting`, linear loss), the standard errors from its
Jacobian at the optimum. Each evaluation of a batch of candidates is one simulation of every
candidate's replays together.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml
from numpy.typing import NDArray

from nestedctl import rules
from nestedctl.batch import Run, RunResult, driven, simulate
from nestedctl.catalog import ARCHITECTURES
from nestedctl.errors import ConfigError, DesignError, SimulationError
from nestedctl.fields import count_text
from nestedctl.fit import RunsAt, runs_problem, spec_document, spec_parameters
from nestedctl.fitting import Parameter, Solution, candidate_bound, solve
from nestedctl.logs import POSITION_UNITS, Log, LogError, check_cells, check_time_axis, system_of, unit_hint
from nestedctl.outputs import plot_friction, plot_replay, write_csv
from nestedctl.references import Samples
from nestedctl.spec import ENGINE_RATE, RUN_STEP_BUDGET, Experiment, design_point, duration_text, parse_spec

Array = NDArray[np.float64]

#: The unit of a residual (m): residuals are in mm.
RESIDUAL_UNIT = 1e-3
#: A log's position peak (r for a closed-loop log, y for an open-loop one) within this factor of the
#: spec's reference amplitude is read in the right unit; beyond it the message names the unit that fits.
SCALE_RANGE = 100.0
#: Most samples of one replay kept for the residual (a longer log is decimated evenly).
MAX_SAMPLES = 20_000
#: Most samples recorded by one simulation of a batch's replays (6 series of 8 bytes each: about 240 MB);
#: a batch beyond it is simulated in groups of candidates.
MAX_RECORDED = 5_000_000


@dataclass(frozen=True)
class Replay:
    """One log as the model replays it: closed loop (``system``, driven by r) or open loop
    (``system`` None, driven by u held at ``hold`` s)."""

    log: Log
    name: str
    system: str | None
    tau: Array  # the log's times from its first (s)
    drive: Array  # r (m) or u (V) at tau
    target: Array  # the logged position the model should reproduce (m)
    hold: float | None
    duration: float
    keep: NDArray[np.int64]  # the samples that are residuals
    signal: Samples  # the drive, linear between the samples (one object: the batch computes its tables once)

    @property
    def kind(self) -> str:
        return "open-loop" if self.system is None else "closed-loop"


def replays(spec: Experiment, logs: Sequence[Log], names: Sequence[str], system: str | None = None) -> list[Replay]:
    """Each log checked against the spec and made a :class:`Replay` (one line naming the log for a bad one)."""
    point = next(spec.points())
    step = float(point["simulation.step"])
    sample = point.get("controller.sample_period")
    amplitude = max(abs(float(a)) for a in spec.values.get("reference.amplitude", (0.05,)))
    u_max = point.get("actuator.u_max")
    out = []
    for log, name in zip(logs, names, strict=True):
        tau = log.t - log.t[0]
        check_time_axis(log, tau, spec.controller_periods)
        check_cells(log, amplitude, u_max)
        open_loop = log.r is None
        positions = log.y - log.y[0] if open_loop else log.y
        _check_scale(log, log.y if open_loop else log.ref, amplitude)
        hold = None
        if open_loop:
            if log.u is None:  # pragma: no cover - read_log refuses a log with neither
                raise LogError(f"{log.path}: an open-loop log needs a u column")
            hold = float(sample) if sample is not None else _own_hold(log, tau, step)
        duration = rules.whole_steps_up(float(tau[-1]), step)
        keep = np.unique(np.linspace(0, len(tau) - 1, min(len(tau), MAX_SAMPLES)).round().astype(np.int64))
        chosen = None if open_loop else system_of(log, spec.systems, system)
        if chosen is not None and chosen not in spec.systems:
            where = "--system" if system is not None else f"{log.path}: its name"
            raise LogError(f"{where} names the system {chosen!r}, which the spec does not run (systems: "
                           f"{', '.join(spec.systems)}); add it to the spec's systems to replay the log under it")
        drive = log.u if open_loop else log.ref
        drive = np.asarray(drive, dtype=float)
        out.append(Replay(log, name, chosen, tau, drive, positions, hold, duration, keep,
                          Samples(tau, drive, str(log.path))))
    return out


def _own_hold(log: Log, tau: Array, step: float) -> float:
    """An open-loop log's input period without a controller.sample_period: its median spacing, in whole steps."""
    dt = float(np.median(np.diff(tau)))
    steps = max(1, round(dt / step))
    if abs(steps * step - dt) > 1e-6 * dt:
        raise LogError(f"{log.path}: its samples are {dt:g} s apart (median), not a whole number of simulation "
                       f"steps ({step:g} s): give controller.sample_period (the period the input was held at) or a "
                       "simulation.step that divides it")
    return steps * step


def _check_scale(log: Log, position: Array, amplitude: float) -> None:
    """A log whose positions are far from the spec's reference amplitude: read in the wrong unit?"""
    peak = float(np.max(np.abs(position)))

    def fits(k: float) -> bool:
        return amplitude / SCALE_RANGE <= peak * k <= amplitude * SCALE_RANGE

    if peak == 0.0 or fits(1.0):
        return
    what = (f"its {'positions peak' if log.r is None else 'reference peaks'} at {peak / log.pos_scale:g} (read as "
            f"{log.units}), {peak / amplitude:.3g} times the spec's reference amplitude {amplitude:g} m")
    hint = unit_hint(log.units, POSITION_UNITS, fits) if log.units != "counts" else None
    if hint is not None:
        raise LogError(f"{log.path}: positions look like {hint}: {what}; give --units {hint}")
    raise LogError(f"{log.path}: {what}, beyond a factor {SCALE_RANGE:g}; check --units (and --resolution) and "
                   "--columns, or give reference.amplitude near the logged runs' in the spec")


# ----------------------------------------------------------------------------- the replays at candidate values

@dataclass(frozen=True)
class _Model:
    """The replays' runs at any values of the fitted parameters: the spec's runs (its design model pinned,
    :class:`nestedctl.fit.RunsAt`) driven by the logs; ``designs``: system -> the design every candidate
    runs (the same object, so that a batch makes each log's reference tables once)."""

    runs: RunsAt
    replays: Sequence[Replay]
    designs: dict[str, Any] = dataclasses.field(default_factory=dict)

    def runs_at(self, values: Sequence[float]) -> list[Run] | ConfigError | DesignError:
        runs = self.runs.runs_at(values)
        if not isinstance(runs, list):
            return runs
        return [_replay_run(runs, rp, self.designs) for rp in self.replays]

    def positions(self, results: Sequence[RunResult]) -> list[Array]:
        """The model's position at each replay's kept samples."""
        out = []
        for rp, res in zip(self.replays, results, strict=True):
            s = res.series
            assert s is not None  # recorded: simulate(record_every=1)
            y = np.interp(rp.tau[rp.keep], s.t, s.y)
            out.append(y - y[0] if rp.system is None else y)
        return out

    def residuals(self, results: Sequence[RunResult]) -> Array:
        pieces = [(y - rp.target[rp.keep]) / RESIDUAL_UNIT for rp, y in zip(self.replays, self.positions(results),
                                                                             strict=True)]
        return np.concatenate(pieces)

    @property
    def size(self) -> int:
        return sum(len(rp.keep) for rp in self.replays)

    def batch(self, values: Array) -> Array:
        """The residuals of each candidate (rows of ``values``), all replays in one simulation (in groups of
        at most :data:`MAX_RECORDED` recorded samples); NaN rows for a candidate that cannot run."""
        candidates = [self.runs_at(v) for v in values]
        rows = np.full((len(candidates), self.size), np.nan)
        valid = [(i, c) for i, c in enumerate(candidates) if isinstance(c, list)]
        if not valid:
            return rows
        per = sum(round(r.duration / r.step) + 1 for r in valid[0][1])  # samples each candidate records
        size = max(1, MAX_RECORDED // per)
        for start in range(0, len(valid), size):
            group = valid[start:start + size]
            for (i, _), results in zip(group, _simulated([c for _, c in group]), strict=True):
                if results is not None:
                    rows[i] = self.residuals(results)
        return rows


def _simulated(candidates: Sequence[list[Run]]) -> list[list[RunResult] | None]:
    """Each candidate's replays, recorded at every step, in one simulation (None for a candidate whose runs
    cannot run: then each candidate is simulated alone to find which)."""
    try:
        flat = simulate([r for c in candidates for r in c], record_every=1)
    except SimulationError:
        out: list[list[RunResult] | None] = []
        for c in candidates:
            try:
                out.append(simulate(c, record_every=1))
            except SimulationError:
                out.append(None)
        return out
    ends = np.cumsum([len(c) for c in candidates])
    return [flat[e - len(c):e] for c, e in zip(candidates, ends, strict=True)]


def _replay_run(runs: Sequence[Run], rp: Replay, designs: Mapping[str, Any]) -> Run:
    """The spec's run of the replay's system (any, open loop) driven by the log, from rest, for the log's length;
    its design the one of ``designs`` (the same object for every candidate) where given."""
    template = runs[0] if rp.system is None else next(r for r in runs if r.system == rp.system)
    if template.system in designs:
        template = dataclasses.replace(template, design=designs[template.system])
    quiet = dataclasses.replace(template.hardware, noise_position=0.0, noise_velocity=0.0)
    template = dataclasses.replace(template, hardware=quiet, label=(("log", rp.name),))
    return driven(template, rp.signal, rp.duration, rp.hold if rp.system is None else None)


def replay_model(spec: Experiment, parameters: Sequence[Parameter], reps: Sequence[Replay]
                 ) -> tuple[_Model, list[str]]:
    """The replays at any values of ``parameters``, the spec's design model pinned (and notes saying so)."""
    doc, notes = pinned_document(spec, [p.path for p in parameters])
    pinned = parse_spec(doc, name=spec.name, path=spec.path, force=True)
    runs = runs_problem(pinned, parameters)
    start = runs.runs_at([p.start for p in parameters])
    redesigns = any(p.path.startswith(("model.", "design.")) for p in parameters)
    designs = {} if redesigns or not isinstance(start, list) else {r.system: r.design for r in start}
    return _Model(runs, reps, designs), notes


def pinned_document(spec: Experiment, paths: Sequence[str]) -> tuple[dict[str, Any], list[str]]:
    """The spec's document with its design model held at the start (the controller that ran), unless a
    fitted path names it; and notes saying so."""
    doc = spec_document(spec)
    notes = []
    design = design_point(spec)
    model = doc.setdefault("model", {})
    for key in ("alpha", "beta"):
        if model.get(key) is None and f"model.{key}" not in paths:
            model[key] = float(design[key])
            if f"plant.{key}" in paths:
                notes.append(f"model.{key}: held at {design[key]:g} (the design the logs' controller ran), so "
                             f"fitting plant.{key} does not re-design the controller")
    return doc, notes


# ----------------------------------------------------------------------------- identify

@dataclass(frozen=True)
class Identified:
    """What :func:`identify` found: the fitted values and the fit (:class:`nestedctl.fitting.Solution`),
    per log its residual RMS (mm) and the model's positions, the friction curve at the start and the end,
    and the identified spec's document."""

    parameters: list[Parameter]
    solution: Solution
    replays: list[Replay]
    rms_mm: list[float]
    start_rms_mm: list[float]
    positions: list[Array]  # the identified model's position at each log's kept samples (m)
    curves: list[tuple[str, Array, Array]]
    document: dict[str, Any]
    notes: tuple[str, ...]

    @property
    def values(self) -> dict[str, float]:
        return {p.path: float(v) for p, v in zip(self.parameters, self.solution.values, strict=True)}

    def table(self) -> pd.DataFrame:
        """Per parameter: start, identified value, standard error, bounds."""
        s = self.solution
        return pd.DataFrame({"parameter": [p.path for p in self.parameters],
                             "start": [p.start for p in self.parameters], "identified": s.values,
                             "stderr": s.stderr, "low": [p.low for p in self.parameters],
                             "high": [p.high for p in self.parameters]})

    def logs(self) -> pd.DataFrame:
        """Per log: its kind, system, samples, residual RMS (mm) at the start and identified."""
        return pd.DataFrame({"log": [rp.name for rp in self.replays], "kind": [rp.kind for rp in self.replays],
                             "system": [rp.system or "" for rp in self.replays],
                             "samples": [len(rp.keep) for rp in self.replays],
                             "start_rms_mm": self.start_rms_mm, "rms_mm": self.rms_mm})


def identify_budget_errors(spec: Experiment, reps: Sequence[Replay], candidates: int) -> list[str]:
    """Refuse (unless forced) an identification whose replays would take more than the work budget."""
    per = sum(rp.duration / float(next(spec.points())["simulation.step"]) for rp in reps)
    work = per * candidates
    if work <= RUN_STEP_BUDGET:
        return []
    return [f"the identification may take {count_text(work)} run-steps: up to {count_text(candidates)} candidate "
            f"models x {count_text(per)} run-steps of replays ({len(reps)} log{'' if len(reps) == 1 else 's'}), about "
            f"{duration_text(work / ENGINE_RATE)} at the engine's {ENGINE_RATE / 1e6:g} M run-steps/s: beyond the "
            f"budget of {RUN_STEP_BUDGET:.0e} run-steps; lower --max-evals, fit fewer parameters, shorten the logs, "
            "or pass --force to run it anyway"]


def identify(spec: Experiment, logs: Sequence[Log], names: Sequence[str], params: Sequence[str],
             bounds: Mapping[str, tuple[float, float]] | None = None, *, method: str = "local",
             seed: int | None = 0, max_evals: int = 60, system: str | None = None, force: bool = False,
             progress: Callable[[int, float], None] | None = None) -> Identified:
    """Fit the spec's numeric keys ``params`` (dotted paths) so that the model replays ``logs``
    (see the module docstring); ``bounds`` path -> (low, high), default ``[x0/10, 10 x0]``."""
    parameters, notes = spec_parameters(spec, list(params), bounds)
    reps = replays(spec, logs, names, system)
    model, pinned = replay_model(spec, parameters, reps)
    start_runs = model.runs_at([p.start for p in parameters])
    if not isinstance(start_runs, list):
        raise start_runs
    problems = [] if force else identify_budget_errors(spec, reps, candidate_bound(len(parameters), max_evals, method))
    if problems:
        raise ConfigError(problems)
    simulate(start_runs)  # a start that cannot run says why, first (solve only sees it as NaN)
    sol = solve(parameters, model.batch, method=method, loss="linear", seed=seed, max_evals=max_evals,  # type: ignore[arg-type]
                progress=progress)
    end_runs = model.runs_at(list(sol.values))
    if not isinstance(end_runs, list):  # pragma: no cover - the optimizer keeps to evaluated, valid points
        raise end_runs
    end_results = simulate(end_runs, record_every=1)
    notes += pinned
    notes += [f"{p}: changes no logged position at the start, so the logs cannot identify it" for p in sol.dead]
    notes += [f"{p}: ended at its {side} bound {b:.6g}; widen --bounds if the optimum may lie beyond"
              for p, side, b in sol.at_bound]
    v = np.linspace(-0.5, 0.5, 2001)
    first, last = start_runs[0], end_runs[0]
    curves = [("start", v, first.friction.force(v, first.plant_alpha)),
              ("identified", v, last.friction.force(v, last.plant_alpha))]
    return Identified(parameters, sol, reps, _rms(reps, sol.residuals), _rms(reps, sol.start_residuals),
                      model.positions(end_results), curves, model.runs.document_at(list(sol.values)), tuple(notes))


def _rms(reps: Sequence[Replay], residuals: Array) -> list[float]:
    """Each replay's residual RMS (mm), from the residual vector (the replays' samples, in order)."""
    ends = np.cumsum([len(rp.keep) for rp in reps])
    return [float(np.sqrt(np.mean(r ** 2))) for r in np.split(residuals, ends[:-1])]


# ----------------------------------------------------------------------------- what identify writes

def identified_spec_text(result: Identified, spec: Experiment, log_names: Sequence[str]) -> str:
    """The identified spec as YAML: the spec with the identified values, its design model held at the
    controller that ran and every architecture, ready for ``nestedctl sweep``."""
    doc = copy.deepcopy(result.document)
    doc["name"] = f"{spec.name}-identified"
    doc["systems"] = list(ARCHITECTURES)  # the prediction: every architecture on the identified model
    values = ", ".join(f"{k} = {v:.6g} +- {e:.2g}" for k, v, e in zip(result.values, result.values.values(),
                                                                      result.solution.stderr, strict=True))
    head = (f"# identified by nestedctl identify from {', '.join(log_names)}\n"
            f"# {values}\n# nestedctl sweep this file to predict F and P of every system on the identified model\n")
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


#: The stems of the files identify writes beside the logs' plots.
RESERVED_STEMS = ("parameters", "logs", "identified", "identify", "friction")


def write_identify(result: Identified, folder: Path, spec: Experiment) -> None:
    """identified.yaml, identify.json, parameters.csv, logs.csv, a plot per log and friction.png."""
    s = result.solution
    write_csv(result.table(), folder / "parameters.csv")
    write_csv(result.logs(), folder / "logs.csv")
    (folder / "identified.yaml").write_text(identified_spec_text(result, spec, [rp.name for rp in result.replays]))
    (folder / "identify.json").write_text(json.dumps({
        "params": [p.path for p in result.parameters], "identified": result.values,
        "stderr": dict(zip(result.values, [_finite(x) for x in s.stderr], strict=True)),
        "correlation": [[_finite(x) for x in row] for row in s.correlation],
        "start": {p.path: p.start for p in result.parameters},
        "bounds": {p.path: [_finite(p.low), _finite(p.high)] for p in result.parameters},
        "method": s.method, "seed": s.seed, "cost": s.cost, "start_cost": s.start_cost,
        "cost_definition": "0.5 sum r^2 over the samples, r = (y_model - y_log) / 1 mm",
        "evaluations": s.evaluations, "batches": s.batches, "wall_s": s.wall_s,
        "at_bound": [{"parameter": p, "side": side, "bound": b} for p, side, b in s.at_bound],
        "logs": result.logs().to_dict(orient="records"), "success": s.success, "message": s.message,
        "notes": list(result.notes)}, indent=2) + "\n")
    for rp, y, rms in zip(result.replays, result.positions, result.rms_mm, strict=True):
        plot_replay(rp.tau[rp.keep], rp.target[rp.keep], y, folder / f"{rp.name}.png",
                    f"{spec.name}: {rp.log.path.name} ({rp.kind}{', ' + rp.system if rp.system else ''}), "
                    f"residual RMS {rms:.3g} mm")
    plot_friction(result.curves, folder / "friction.png", f"{spec.name}: identified friction curve "
                  f"({spec.friction_model})")


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None
