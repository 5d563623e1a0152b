"""Experiments: a spec's runs -> tidy tables, the paper's layout, comparisons, files.

This is the orchestration the CLI commands call; it knows nothing of Typer.
"""

from __future__ import annotations

import collections
import contextlib
import datetime as _dt
import hashlib
import json
import math
import platform
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from nestedctl import __version__, references, studies
from nestedctl.batch import Run, RunResult
from nestedctl.catalog import ARCHITECTURES, NESTED, PAPER_FREQS
from nestedctl.errors import ConfigError
from nestedctl.figures import Chart, Charts, Plotter
from nestedctl.folders import reserve, staged_dir
from nestedctl.metrics import STEADY_TOL
from nestedctl.outputs import (
    chart_per_system,
    chart_versus_frequency,
    chart_versus_parameter,
    panels_versus_frequency,
    param_value,
    plot_parameter,
    plot_robustness,
    plot_timeseries,
    series_frame,
    write_csv,
)
from nestedctl.spec import Experiment, build_runs, iter_runs
from nestedctl.tables import load_paper_table

#: The paper's threshold for "well described by its reference model" (Sec. III).
THRESHOLD = 95.0
#: Printed precision of runs.csv / table.csv (decimals): F in %, P in mm, u in V.
DECIMALS = {"F": 4, "F_prev": 4, "P_mm": 4, "P_prev_mm": 4, "u_peak_V": 4}
#: sweep --timeseries writes a CSV and a PNG per run: refuse beyond this many runs.
MAX_TIMESERIES_RUNS = 500


def _col(system: str) -> str:
    return system.replace("-", "_")


def reference_text(run: Run) -> str:
    """A run's reference in a few words, the key of a run without a frequency in the tables:
    ``step 50 mm at 0.5 s``, ``trapezoid 20 mm (100 mm/s, 500 mm/s²) at 0 s``, ``file path.csv``;
    ``sine 0.5 Hz`` for a sine."""
    sig = run.signal
    if sig is None:
        return f"sine {run.freq:g} Hz"
    if isinstance(sig, references.Step):
        return f"step {1000 * sig.size:g} mm at {sig.start:g} s"
    if isinstance(sig, references.Trapezoid):
        return (f"trapezoid {1000 * sig.distance:g} mm ({1000 * sig.speed:g} mm/s, {1000 * sig.acceleration:g} "
                f"mm/s²) at {sig.start:g} s")
    if isinstance(sig, references.Samples):
        return f"file {Path(sig.source).name}" if sig.source else "trajectory"
    return type(sig).__name__.lower()


def _freq(run: Run) -> float:
    """The run's frequency in the tables: NaN (an empty cell) for a reference without one."""
    return run.freq if run.signal is None else math.nan


def results_frame(results: Sequence[RunResult]) -> pd.DataFrame:
    """One row per run: the varied parameters, system, frequency, F, P (mm), steady flag, peak input.
    Where a run's reference is not a sine (a step, a move, a file), a ``reference`` column before the
    frequency names each run's reference (:func:`reference_text`) and its frequency is empty."""
    cols = results_columns(results)
    if cols is None:
        # runs with different parameters: one row each, the columns the union (missing values NaN)
        keyed = any(res.run.signal is not None for res in results)
        rows = []
        for res in results:
            row: dict[str, Any] = {k: _plain(v) for k, v in res.run.label}
            row["system"] = res.run.system
            if keyed:
                row["reference"] = reference_text(res.run)
            row.update({"freq_hz": _freq(res.run), "F": res.F, "P_mm": res.P_mm,
                        "F_prev": res.F_prev, "P_prev_mm": res.P_prev_mm, "steady": res.steady,
                        "u_peak_V": res.u_peak})
            rows.append(row)
        return pd.DataFrame(rows).round(DECIMALS)
    return pd.DataFrame(cols).round(DECIMALS)


def results_columns(results: Sequence[RunResult]) -> dict[str, Any] | None:
    """The columns of :func:`results_frame` (before its rounding to :data:`DECIMALS`) when every run has
    the same parameters (a spec's runs); None otherwise."""
    names = tuple(k for k, _ in results[0].run.label) if results else ()
    if not results or any(tuple(k for k, _ in res.run.label) != names for res in results):
        return None
    cols: dict[str, Any] = {k: [_plain(res.run.label[j][1]) for res in results] for j, k in enumerate(names)}
    F = np.array([res.F for res in results], dtype=float)
    F_prev = np.array([res.F_prev for res in results], dtype=float)
    cols["system"] = [res.run.system for res in results]
    if any(res.run.signal is not None for res in results):
        cols["reference"] = [reference_text(res.run) for res in results]
    cols.update({"freq_hz": [_freq(res.run) for res in results],
                 "F": F, "P_mm": [res.P_mm for res in results], "F_prev": F_prev,
                 "P_prev_mm": [res.P_prev_mm for res in results], "steady": np.abs(F - F_prev) <= STEADY_TOL,
                 "u_peak_V": [res.u_peak for res in results]})
    if any(res.status != "ok" for res in results):  # runs recorded as unstable (simulation.on_unstable: skip)
        cols["status"] = [res.status for res in results]
        cols["steady"] = cols["steady"] | np.isnan(F)
    return cols


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def paper_layout(runs: pd.DataFrame, params: Sequence[str] = ()) -> pd.DataFrame:
    """Pivot to the paper's Table II columns: F for the standard system; F and P for each nested variant.
    Runs keyed by their reference (a ``reference`` column: a step, a move, a file) keep it before the
    frequency, which is empty for them."""
    index = [*params, *point_keys(runs)]
    out = runs[index].drop_duplicates().sort_values(index).reset_index(drop=True)
    for system in ARCHITECTURES:
        sub = runs[runs["system"] == system]
        if sub.empty:
            continue
        keep = sub[[*index, "F", "P_mm", "steady"]].rename(columns={
            "F": f"F_{_col(system)}", "P_mm": f"P_{_col(system)}_mm", "steady": f"steady_{_col(system)}"})
        if system == "standard":
            keep = keep.drop(columns=[f"P_{_col(system)}_mm"])
        out = out.merge(keep, on=index, how="left")
    return out


def point_keys(runs: Any) -> list[str]:
    """The columns that say which reference a row is for: ``freq_hz``, after ``reference`` where the runs
    are keyed by their reference (:func:`results_frame`)."""
    return ["reference", "freq_hz"] if "reference" in runs.columns else ["freq_hz"]


def comparison(ours: pd.DataFrame, paper: pd.DataFrame) -> pd.DataFrame:
    """Cell by cell: quantity, system, frequency, ours, paper, difference (ours - paper)."""
    rows = []
    for col in paper.columns:
        if col == "freq_hz" or col not in ours.columns:
            continue
        qty = "F" if col.startswith("F_") else "P_mm"
        system = col[2:].removesuffix("_mm").replace("_", "-")
        for _, prow in paper.iterrows():
            match = ours[np.isclose(ours["freq_hz"], prow["freq_hz"])]
            if match.empty:
                continue
            mine = float(match[col].iloc[0])
            if not (math.isfinite(mine) and math.isfinite(float(prow[col]))):
                continue  # an empty cell of the table (or a cell we do not have): nothing to compare
            rows.append({"quantity": qty, "system": system, "freq_hz": float(prow["freq_hz"]),
                         "ours": round(mine, 2), "paper": float(prow[col]),
                         "difference": round(mine - float(prow[col]), 2)})
    return pd.DataFrame(rows)


def usable_bandwidth(freqs: Sequence[float], merit: Sequence[float], threshold: float = THRESHOLD) -> float:
    """Highest tested frequency up to which every F is >= threshold (0 if the first is below; a run with
    no F, an unstable loop, ends it too)."""
    bw = 0.0
    for f, m in sorted(zip(freqs, merit, strict=True)):
        if not m >= threshold:
            break
        bw = f
    return bw


def bandwidth_frame(runs: pd.DataFrame, params: Sequence[str]) -> pd.DataFrame:
    """Usable bandwidth (Hz, 95 % threshold) of each system at each parameter point."""
    rows = []
    keys = [*params, "system"]
    for key, sub in runs.groupby(keys, sort=False):
        vals = key if isinstance(key, tuple) else (key,)
        rows.append({**dict(zip(keys, vals, strict=True)),
                     "bandwidth_hz": usable_bandwidth(list(sub["freq_hz"]), list(sub["F"]))})
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims: ``holds`` is None when it cannot be evaluated (``detail`` says why)."""

    text: str
    holds: bool | None
    detail: str

    @property
    def status(self) -> str:
        return "cannot be evaluated" if self.holds is None else "checked" if self.holds else "FAILED"


def claims_skipped(spec: Experiment) -> str | None:
    """Why the paper's claims about Table II do not apply to ``spec`` (None when they do): they are
    checked only for a spec that compares with table2, at the paper's frequencies, with all four
    systems and no swept or drawn parameter."""
    if spec.compare != "table2":
        return (f"the spec compares with {spec.compare}, and the claims are about Table II" if spec.compare
                else "the spec does not compare with the paper's Table II (outputs.compare: table2)")
    if spec.varied:
        return f"the spec varies {', '.join(spec.varied)}, and the claims are about one plant"
    if sorted(spec.freqs) != sorted(PAPER_FREQS):
        return "the spec's frequencies are not the paper's (" + ", ".join(f"{f:g}" for f in PAPER_FREQS) + " Hz)"
    if set(spec.systems) != set(ARCHITECTURES):
        return "the spec does not simulate all four systems"
    return None


def paper_claims(table: pd.DataFrame) -> list[Claim]:
    """The paper's five headline claims about Table II, checked on a table in its layout at the
    paper's frequencies (an empty list for any other table). A claim that cannot be evaluated
    (a zero peak error to divide by, say) has ``holds = None``."""
    need = ["F_standard"] + [f"F_{_col(s)}" for s in NESTED] + [f"P_{_col(s)}_mm" for s in NESTED]
    if any(c not in table.columns for c in need) or len(table) != len(PAPER_FREQS):
        return []
    t = table.sort_values("freq_hz")
    f = list(t["freq_hz"])
    if not all(math.isclose(a, b) for a, b in zip(f, PAPER_FREQS, strict=True)):
        return []
    if not np.all(np.isfinite(t[need].to_numpy(dtype=float))):
        return [Claim("the paper's claims about Table II", None, "cannot be evaluated: the table has missing cells")]
    claims = []
    bw = usable_bandwidth(f, list(t["F_standard"]))
    claims.append(Claim("with a 95% threshold, the standard system's usable bandwidth is 0.5 Hz",
                        math.isclose(bw, 0.5), f"standard: {bw:g} Hz"))
    bws = {s: usable_bandwidth(f, list(t[f"F_{_col(s)}"])) for s in NESTED}
    claims.append(Claim("every nested variant's usable bandwidth is 1.5 Hz (three-fold)",
                        all(math.isclose(b, 1.5) for b in bws.values()),
                        ", ".join(f"{s}: {b:g} Hz" for s, b in bws.items())))
    low = t[t["freq_hz"] <= 1.5 + 1e-9]
    order = ((low["F_nested_reduced"] >= low["F_nested_observer"])
             & (low["F_nested_observer"] >= low["F_nested_measured"])
             & (low["F_nested_measured"] > low["F_standard"]))
    bad = [f"{x:g} Hz" for x, ok in zip(low["freq_hz"], order, strict=True) if not ok]
    claims.append(Claim("for every frequency up to 1.5 Hz: F(reduced) >= F(observer) >= F(measured) > F(standard)",
                        not bad, "fails at " + ", ".join(bad) if bad else "at every frequency"))
    pbad = [f"{x:g} Hz" for x, a, b in zip(t["freq_hz"], t["P_nested_reduced_mm"], t["P_nested_observer_mm"],
                                           strict=True) if not a < b]
    claims.append(Claim("P(reduced) < P(observer) at every frequency", not pbad,
                        "fails at " + ", ".join(pbad) if pbad else "at every frequency"))
    first = t.iloc[0]
    text = (f"at {first['freq_hz']:g} Hz the reduced-order observer cuts the peak error of x3-measured by at "
            "least 35%")
    measured = float(first["P_nested_measured_mm"])
    if measured > 0:
        cut = 1.0 - float(first["P_nested_reduced_mm"]) / measured
        claims.append(Claim(text, bool(cut >= 0.35), f"cut by {100 * cut:.1f}%"))
    else:
        claims.append(Claim(text, None, f"cannot be evaluated: x3-measured's peak error is {measured:g} mm, "
                                        "nothing to cut (a plant without friction?)"))
    return claims


def spec_hash(resolved: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(resolved, sort_keys=True, default=str).encode()).hexdigest()


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=Path(__file__).parent, capture_output=True, text=True,
                             timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def _git_state() -> dict[str, Any]:
    """The commit of the source tree nestedctl runs from, and whether it has uncommitted changes."""
    commit = (_git("rev-parse", "HEAD") or "").strip() or None
    status = _git("status", "--porcelain") if commit else None
    return {"commit": commit, "dirty": None if status is None else bool(status.strip())}


def manifest(spec: Experiment, n_runs: int, extra: dict[str, Any]) -> dict[str, Any]:
    """What the results are: determined by the spec and the code's results only (byte-stable under a rerun).

    When, where and with what they were computed goes to :func:`run_record` (``run.json``).
    """
    resolved = spec.resolved()
    return {
        "name": spec.name,
        "spec": resolved,
        "spec_sha256": spec_hash(resolved),
        "runs": n_runs,
        "status": "complete",
        **extra,
    }


def run_record(spec: Experiment, started: float, finished: float) -> dict[str, Any]:
    """How one run of a spec went: the spec file, times, git commit (and dirty flag), package versions."""
    iso = _dt.UTC
    return {
        "spec_file": str(spec.path) if spec.path else None,
        "started": _dt.datetime.fromtimestamp(started, iso).isoformat(timespec="seconds"),
        "finished": _dt.datetime.fromtimestamp(finished, iso).isoformat(timespec="seconds"),
        "wall_time_s": round(finished - started, 3),
        "git": _git_state(),
        "versions": {"nestedctl": __version__, **{p: _version(p) for p in ("numpy", "scipy", "control",
                                                                             "pandas", "matplotlib")},
                     "python": platform.python_version()},
    }


def run_name(run: Run) -> str:
    """The file stem of a run: system, frequency and the varied values."""
    what = f"f{run.freq:g}Hz" if run.signal is None else type(run.signal).__name__.lower()
    parts = [run.system, what] + [f"{k.split('.')[-1]}{v:g}" for k, v in run.label
                                                if isinstance(v, float)]
    return "_".join(parts)


def write_series(results: Sequence[RunResult], folder: Path, title_prefix: str) -> list[str]:
    """Each run's time series CSV and three-panel plot; returns the file stems."""
    names = []
    for res in results:
        name = run_name(res.run)
        assert res.series is not None
        write_csv(series_frame(res.series), folder / f"{name}.csv")
        plot_timeseries(res, folder / f"{name}.png", f"{title_prefix}: {res.run.describe()}")
        names.append(name)
    return names


@dataclass(frozen=True)
class SweepOutcome:
    folder: Path
    runs: pd.DataFrame
    table: pd.DataFrame
    comparison: pd.DataFrame | None
    claims: list[Claim]
    unsteady: int


QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def robustness_frame(runs: pd.DataFrame, params: Sequence[str]) -> pd.DataFrame:
    """Per system and frequency (and listed parameter), the distribution of F and P over the samples."""
    keys = [*params, "system", *point_keys(runs)]
    grouped = runs.groupby(keys, sort=False, dropna=False)  # (a reference without a frequency: NaN)
    out = grouped.size().rename("samples").reset_index()
    for col, name in (("F", "F"), ("P_mm", "P_mm")):
        stats = grouped[col].agg(["min", "mean", "max"]).reset_index(drop=True)
        out[f"{name}_min"], out[f"{name}_mean"], out[f"{name}_max"] = stats["min"], stats["mean"], stats["max"]
        q = grouped[col].quantile(np.array(QUANTILES)).unstack().reset_index(drop=True)
        for p in QUANTILES:
            out[f"{name}_q{round(100 * p):02d}"] = q[p].to_numpy()
    out["share_F_ge_95"] = grouped["F"].apply(lambda s: float((s >= THRESHOLD).mean())).to_numpy()
    return out.round(4)


def run_sweep(spec: Experiment, out: Path, timeseries: bool = False,
              progress: Callable[[int], None] | None = None, jobs: int | None = None,
              scheduler: str | None = None, what: str = "outputs.dir", name_what: str = "name",
              plotter: Plotter | None = None) -> SweepOutcome:
    """Run every run of ``spec``; write runs.csv, table.csv/.md, plots, comparison, manifest into ``out``.

    ``jobs`` / ``scheduler`` (default: the spec's ``executor``) say where the batches run. ``out`` is
    checked and locked before the first run (:func:`nestedctl.outputs.reserve`); ``what`` /
    ``name_what`` name it in messages (``--out`` when the user gave it). ``plotter`` draws the
    figures against frequency (a :class:`nestedctl.figures.Plotter`, by default one that is not quiet).
    """
    with reserve(out, "sweep", what, name_what):
        return _run_sweep(spec, out, timeseries, progress, jobs, scheduler, plotter or Plotter())


def _run_sweep(spec: Experiment, out: Path, timeseries: bool, progress: Callable[[int], None] | None,
               jobs: int | None, scheduler: str | None, plotter: Plotter) -> SweepOutcome:
    from nestedctl.parallel import execute

    started = time.time()
    if timeseries and spec.n_runs > MAX_TIMESERIES_RUNS:
        raise ConfigError(f"--timeseries: the spec has {spec.n_runs:,} runs, which would write {2 * spec.n_runs:,} "
                          f"files (at most {MAX_TIMESERIES_RUNS} runs); use 'nestedctl simulate --system --freq' "
                          "for the runs you want to see")
    if scheduler is None and jobs is None:
        scheduler = spec.executor.get("dask")
    jobs = jobs if jobs is not None else int(spec.executor.get("jobs", 1))
    rig = any(k.startswith(("plant.belt.", "controller.sample_period")) and v != (None,)
              for k, v in spec.values.items()) or spec.design_period is not None
    params = spec.varied
    listed = spec.swept
    paper = load_paper_table(spec.compare, spec.path.parent if spec.path else None) if spec.compare else None
    modes: pd.DataFrame | None = None
    results: list[RunResult]
    if not timeseries:
        # metrics only (here, in local processes or on Dask): the runs built and simulated a block at a
        # time, each block's Run and RunResult objects dropped once its rows (and, on the rig, its
        # continuous twins and loop modes) are made: memory holds the tables only
        results = []
        df, n_runs, modes = _streamed_frame(spec, progress, jobs, scheduler, params if rig else None,
                                            with_modes=not spec.samples)
    else:
        runs = build_runs(spec)
        n_runs = len(runs)
        results = execute(runs, jobs, scheduler, record_every=spec.record_every, progress=progress)
        df = results_frame(results)
        if any(r.hardware.sample_period is not None for r in runs):
            df = _with_twins(df, runs, jobs, scheduler)
        if any(r.hardware.belt is not None for r in runs) and not spec.samples:
            modes = studies.belt_modes(runs, df, params)
    robust = robustness_frame(df, listed) if spec.samples else None
    if robust is not None:  # the paper's layout of the medians
        med = robust.rename(columns={"F_q50": "F", "P_mm_q50": "P_mm"})
        med["steady"] = df.groupby([*listed, "system", *point_keys(df)], sort=False,
                                   dropna=False)["steady"].all().to_numpy()
    with staged_dir(out, command="sweep") as tmp:
        label = {"table2": "Table II", "table3": "Table III"}.get(spec.compare or "", str(spec.compare))
        lines = list(listed if robust is not None else params)
        median = " (median over the samples)" if spec.samples else ""
        _sweep_charts(med if robust is not None else df, lines, tmp, spec.name, median,
                      paper if not params else None, label, plotter)
        table = paper_layout(med, listed) if robust is not None else paper_layout(df, params)
        comp = comparison(table, paper) if paper is not None and not params else None
        claims = paper_claims(table) if claims_skipped(spec) is None else []
        write_csv(df, tmp / "runs.csv")
        write_csv(table, tmp / "table.csv")
        (tmp / "table.md").write_text(table_markdown(table, spec))
        if robust is not None:
            write_csv(robust, tmp / "robustness.csv")
            plot_robustness(df, tmp / "robustness.png", f"{spec.name}: F over {spec.samples} samples")
        periodic = "reference" not in df.columns  # a usable bandwidth needs frequencies
        if params and robust is None and periodic:
            bw = bandwidth_frame(df, params)
            write_csv(bw, tmp / "bandwidth.csv")
            if len(params) == 1:
                plot_parameter(bw, params[0], "bandwidth_hz", tmp / "bandwidth.png",
                               "Usable bandwidth (Hz), F >= 95 %",
                               f"{spec.name}: usable bandwidth against {params[0]}", plotter=plotter)
        if studies.PERIOD in listed and robust is None:
            samp = studies.sampling_frame(df, listed)
            write_csv(samp, tmp / "sampling.csv")
            summary = studies.sampling_summary(samp)
            write_csv(summary, tmp / "sampling_summary.csv")
            losses = " and ".join(f"{x:g}" for x in studies.LOSSES)
            (tmp / "sampling.md").write_text(
                f"# {spec.name}: the first sample period at which any system loses F\n\n"
                "Over the systems and frequencies of the spec; inf: not within the swept periods.\n\n"
                + _md(summary, general=list(summary.columns))
                + f"\n## {spec.name}: the sample period at which F loses {losses} point\n\n"
                "F_continuous: the same loop under the continuous controller; worst_loss: the largest loss over "
                "the stable swept periods (negative: sampling raised F); inf: not reached in the grid; "
                "T_unstable_ms: the first swept period at which the loop is unstable.\n\n"
                + _md(samp, general=[c for c in samp.columns if c.startswith("T_")]))
            studies.sampling_plots(df, listed, tmp, spec.name)
        if modes is not None and robust is None:
            write_csv(modes, tmp / "belt_modes.csv")
            belt = studies.belt_summary(modes, bandwidth_frame(df, params) if params and periodic else None)
            if not belt.empty:
                write_csv(belt, tmp / "belt_summary.csv")
                (tmp / "belt_summary.md").write_text(
                    f"# {spec.name}: the fastest stable inner loop on each belt\n\n"
                    "fastest_stable_tsv: the smallest swept design.tsv whose linearized loop is stable; the "
                    "least damping ratio of that loop and its usable bandwidth (F >= 95 %).\n\n"
                    + _md(belt, general=list(belt.columns)))
            numeric = [p for p in params if pd.api.types.is_numeric_dtype(modes[p])]
            if 1 <= len(numeric) <= 2:  # against the parameter with the most values, styled by the other
                x = max(numeric, key=lambda p: modes[p].nunique())
                other = next((p for p in numeric if p != x), None)
                studies.plot_belt_modes(modes, x, tmp / "belt_modes.png",
                                        f"{spec.name}: the least damped mode of each loop", other)
        if comp is not None:
            write_csv(comp, tmp / "comparison.csv")
            (tmp / "comparison.md").write_text(comparison_markdown(comp, claims, spec))
        if timeseries:
            sub = tmp / "timeseries"
            sub.mkdir()
            write_series(results, sub, spec.name)
        finished = time.time()
        extra = {"unsteady_runs": int((~df["steady"]).sum()),
                 "claims": [{"claim": c.text, "holds": c.holds, "detail": c.detail} for c in claims]}
        (tmp / "manifest.json").write_text(json.dumps(manifest(spec, n_runs, extra), indent=2) + "\n")
        (tmp / "run.json").write_text(json.dumps(run_record(spec, started, finished), indent=2) + "\n")
    return SweepOutcome(out, df, table, comp, claims, int((~df["steady"]).sum()))


#: Runs built and simulated at a time by a streamed sweep.
STREAM_BLOCK = 4096


def _with_twins(df: pd.DataFrame, runs: Sequence[Run], jobs: int, scheduler: str | None) -> pd.DataFrame:
    """``df`` with, beside each sampled run, its loop under the continuous controller (studies)."""
    from nestedctl.parallel import execute

    twins, of = studies.continuous_twins(runs)
    return studies.with_continuous(df, execute(twins, jobs, scheduler), of) if twins else df


def _streamed_frame(spec: Experiment, progress: Callable[[int], None] | None, jobs: int = 1,
                    scheduler: str | None = None, rig_params: list[str] | None = None, with_modes: bool = True
                    ) -> tuple[pd.DataFrame, int, pd.DataFrame | None]:
    """The runs' table (:func:`results_frame`), the runs built, simulated and tabled a block at a time
    (:data:`STREAM_BLOCK` runs; with ``jobs`` processes or a Dask ``scheduler``, the next block is
    simulated while this one is tabled). With ``rig_params`` (the swept keys of a spec with rig keys):
    each sampled run's continuous twin beside it (simulated with its block, on the same executor), and
    (``with_modes``) the belt loops' modes (None: no belt)."""
    from nestedctl.parallel import execute_blocks

    # per block handed out, in order: its runs, and its twins' indices (studies.continuous_twins)
    handed: collections.deque[tuple[list[Run], list[int]]] = collections.deque()
    sizes: list[tuple[int, int]] = []  # (runs, runs + twins) of each block, for the progress in runs

    def blocks() -> Iterator[list[Run]]:
        block: list[Run] = []
        for run in iter_runs(spec):
            block.append(run)
            if len(block) == STREAM_BLOCK:
                yield with_twins(block)
                block = []
        if block:
            yield with_twins(block)

    def with_twins(block: list[Run]) -> list[Run]:
        twins, of = studies.continuous_twins(block) if rig_params is not None else ([], [])
        handed.append((block, of if twins else []))
        sizes.append((len(block), len(block) + len(twins)))
        return block + twins

    def runs_done(simulated: int) -> None:  # the stream counts the twins too; the caller's total does not
        assert progress is not None
        runs = 0
        for n, total in sizes:
            if simulated < total:
                progress(runs + simulated * n // total)
                return
            runs += n
            simulated -= total
        progress(runs)

    frames: list[pd.DataFrame] = []
    modes: list[pd.DataFrame] = []
    seen: set[tuple[Any, ...]] = set()
    done = 0
    with contextlib.closing(execute_blocks(blocks(), jobs, scheduler,
                                           progress=None if progress is None else runs_done)) as stream:
        for results in stream:
            runs, of = handed.popleft()
            frame = results_frame(results[:len(runs)])
            if of:
                frame = studies.with_continuous(frame, results[len(runs):], of)
            if rig_params is not None and with_modes and any(r.hardware.belt is not None for r in runs):
                modes.append(studies.belt_modes(runs, frame, rig_params, seen))
            frames.append(frame)
            done += len(runs)
    if not frames:
        frames.append(results_frame([]))
    mode_frame = None if not modes else modes[0] if len(modes) == 1 else pd.concat(modes, ignore_index=True)
    df = frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)
    return df, done, mode_frame


#: The most lines a plot against frequency shows (one colour each, never recycled).
MAX_LINES = 10


def _sweep_charts(source: pd.DataFrame, lines: list[str], tmp: Path, name: str, median: str,
                  paper: pd.DataFrame | None, label: str, plotter: Plotter) -> None:
    """merit.png and peak_error.png (the nested systems') of a sweep, from its table. Sine references:
    against frequency, a line per system, or with swept parameters a panel per system and a line per
    parameter value (at most :data:`MAX_LINES`; the last parameters held at one value, see
    :func:`_plottable`). Other references (no frequency): a bar per system, or against the first swept
    parameter."""
    keyed = "reference" in source
    nested = source[source["system"] != "standard"]
    for value, ylabel, what, sub, threshold in (
            ("F", "Figure of merit F (%)", "figure of merit", source, THRESHOLD),
            ("P_mm", "Peak tracking error P (mm)", "peak tracking error", nested, None)):
        if not len(sub["system"]):
            continue
        path = tmp / ("merit.png" if value == "F" else "peak_error.png")
        title = f"{name}: {what}" + (median if value == "F" else "")
        chart: Chart | Charts
        if keyed and not lines:
            chart = chart_per_system(sub, value, ylabel, title, threshold)
        elif keyed:
            shown, group, held = _plottable(sub, ["system", *lines[1:]], value, per_system=False)
            chart = chart_versus_parameter(shown, lines[0], value, ylabel, title + held, threshold, group)
        elif not lines:
            chart = chart_versus_frequency(sub, value, ylabel, title, threshold, paper=paper, paper_label=label)
        else:
            shown, group, held = _plottable(sub, ["system", *lines], value)
            if len(group) > 1:
                chart = panels_versus_frequency(shown, value, ylabel, title, group[1:], threshold, held)
            else:  # the one parameter has too many values: held at one, a line per system
                chart = chart_versus_frequency(shown, value, ylabel, title + held, threshold)
        plotter.draw(chart, path)


def _plottable(df: pd.DataFrame, group: list[str], value: str = "F",
               per_system: bool = True) -> tuple[pd.DataFrame, list[str], str]:
    """At most :data:`MAX_LINES` lines for each system (``per_system``, a panel each; else in all): the last
    parameters of ``group`` (after the system)
    are held at one value until the lines fit, the value with the most runs that have a ``value`` (the
    first of those: a value where the loops are unstable shows nothing); returns the rows to plot, the
    grouping and a note for the title (the full table is in the CSV)."""
    held: list[str] = []
    group = list(group)
    systems = max(df["system"].nunique(), 1) if per_system else 1
    while len(group) > 1 and (df.groupby(group, sort=False).ngroups + systems - 1) // systems > MAX_LINES:
        p = group.pop()
        counts = df[value].notna().groupby(df[p], sort=False).sum()
        v = counts.index[int(np.argmax(counts.to_numpy()))]
        df = df[df[p] == v]
        held.append(param_value(p, v))
    return df, group, (f"\n({', '.join(reversed(held))}; all in runs.csv)" if held else "")


def _md(df: pd.DataFrame, floatfmt: str = ".2f", general: Sequence[str] = ()) -> str:
    """A markdown table: numbers with ``floatfmt``, but the frequency, the spec's parameters (dotted
    paths) and the ``general`` columns with ``g``; booleans as yes / **no**."""
    cols = list(df.columns)
    plain = set(general)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---:" for _ in cols) + "|"]
    for _, row in df.iterrows():
        cells = []
        for c in cols:
            v = row[c]
            if isinstance(v, (bool, np.bool_)):
                cells.append("yes" if v else "**no**")
            elif isinstance(v, (float, np.floating)):
                param = c == "freq_hz" or "." in c or c in plain
                cells.append(f"{float(v):g}" if param else format(float(v), floatfmt))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table_markdown(table: pd.DataFrame, spec: Experiment) -> str:
    if spec.samples:
        spec_note = f"Medians over {spec.samples} random samples (seed {spec.seed}); see robustness.csv.\n\n"
    else:
        spec_note = ""
    shown = table[[c for c in table.columns if not c.startswith("steady_")
                   and not (c == "freq_hz" and "reference" in table.columns and table[c].isna().all())]]
    unsteady = [c for c in table.columns if c.startswith("steady_") and not table[c].all()]
    note = ""
    if unsteady:
        where = []
        for c in unsteady:
            rows = table.loc[~table[c].astype(bool)]
            freqs = ", ".join(rows["reference"] if "reference" in table.columns else
                              (f"{f:g} Hz" for f in rows["freq_hz"]))
            where.append(f"{c.removeprefix('steady_')} at {freqs}")
        note = ("\nNot periodic (F changes by more than 0.1 point between the last two periods): "
                + ", ".join(where) + ".\n")
    return (f"# {spec.name}: figure of merit F (%) and peak error P (mm)\n\n{spec.description}\n\n"
            + spec_note + _md(shown) + note)


def comparison_markdown(comp: pd.DataFrame, claims: Sequence[Claim], spec: Experiment) -> str:
    lines = [f"# {spec.name}: ours vs the paper ({spec.compare})", "", spec.description, ""]
    if claims:
        lines += ["## The paper's claims", ""]
        lines += [f"- [{'x' if c.holds else ' '}] {c.text} — "
                  f"{'holds' if c.holds else 'FAILS' if c.holds is False else 'cannot be evaluated'} ({c.detail})"
                  for c in claims]
        lines.append("")
    lines += ["## Cell by cell (difference = ours − paper)", ""]
    for system in dict.fromkeys(comp["system"]):
        sub = comp[comp["system"] == system]
        wide = sub.pivot_table(index="freq_hz", columns="quantity", values=["ours", "paper", "difference"])
        cols = [(k, q) for q in dict.fromkeys(sub["quantity"]) for k in ("ours", "paper", "difference")]
        wide = wide.loc[:, cols]
        wide.columns = [f"{q.replace('_mm', ' (mm)')} {k}" for k, q in cols]
        lines += [f"### {system}", "", _md(wide.reset_index())]
    lines += ["## Largest differences", ""]
    for (system, qty), sub in comp.groupby(["system", "quantity"], sort=False):
        i = sub["difference"].abs().to_numpy().argmax()
        row = sub.iloc[int(i)]
        unit = " mm" if qty == "P_mm" else " points"
        lines.append(f"- {str(qty).removesuffix('_mm')} of {system}: {row['difference']:+.2f}{unit} at "
                     f"{row['freq_hz']:g} Hz ({row['ours']:.2f} vs {row['paper']:.2f})")
    lines.append("")
    return "\n".join(lines)
