"""Benchmark: nestedctl's C kernel against its baselines, each figure side by side in one run.

Run as ``python benchmarks/bench_sim.py`` (``--quick`` for a 1,000-sample Monte Carlo instead of
10,000). Prints a table of each figure next to its baseline and target and, last, one JSON line
with every figure. Wall times are single measurements on a shared machine: compare them side by
side within one run, not across machines.

- **Reference C build** (``benchmarks/ref_kernel.c``, ``--no-reference`` to skip): the kernel
  batch's loop written in C for that one case (dense 6-state loop, the saturated-sign Stribeck
  friction, nothing general), compiled here with ``-O3 -march=native`` and again with
  ``-ffast-math`` (the "C limit" of issue 12, whose 40 M target is about 60 % of it), run on the
  same batch on every core, alternating with the kernel. The kernel's and the Monte Carlo's
  figures are also printed as shares of that limit: on this shared machine, whose speed varies
  by a factor of two from hour to hour, a share measured side by side is the figure to compare.
- **Tanh crossing:** the same batch under configs/table2-sharp.yaml's curve (a tanh sign, v_eps
  1 mm/s), kernel and reference C alike: both take tanh(x) as copysign(1, x) where |x| is at or
  beyond the kernel's TANH_SATURATES, where the two are the same double.
- **A fit's batches:** ``simulate()`` of 50 runs (the Table II spec's nested system with observer
  at 0.5 Hz, 50 plant betas) and of the Table III spec's 24 cells twice (48 runs on the rig, betas
  drawn), each called ``BATCH_REPEATS`` times as a fit calls it with runs that differ in the plant:
  the median share of a call's wall time spent outside the kernel's calls (``engine.integrate``).
- **Kernel:** run-steps/s of the C kernel (on every core) against the numba kernel nestedctl had
  before (``benchmarks/numba_engine.py``, a verbatim copy, also on every core), on the same
  batch: the nested loop with observer, the Table II friction (configs/table2.yaml), 1 ms
  step, 8 s runs, the plant's beta drawn. The numba baseline is measured only where numba
  happens to be installed (it is no dependency of nestedctl); otherwise it says so.
- **Monte Carlo end to end:** ``nestedctl sweep`` on a 10,000-sample spec (fixed design model,
  plant viscous term (sigma), beta and Fs drawn, one system, 8 s runs), minus the same spec's 20-sample run
  (the fixed start-up: imports, design, plots), as run-steps/s; each of the two the shortest of
  ``MC_ROUNDS`` runs, alternating (a run the machine's other work slowed down does not count); the
  baseline is the same path with the numba kernel swapped in.
- **Start-up:** a cold first run (fresh process, empty matplotlib and numba caches) and warm
  runs of ``nestedctl sweep configs/table2.yaml`` through the console entry point; the baseline
  is the numba kernel, cold (compiling) and warm (from its cache). The warm figure is the median
  of ``--warm-repeats`` runs of the command as a user runs it (its figures drawn in its process).
- **Peak RSS:** of each process on its own, read from ``VmHWM`` in ``/proc/self/status`` at
  exit (a new address space per exec; ``ru_maxrss`` would be inherited from the parent).
- **python-control:** the Table II grid with ``control.input_output_response`` (scipy's RK45
  at tolerances tight enough that its F agrees with ours within 0.01 point), against
  nestedctl's ``simulate()`` of the same grid (the median of 5 calls; OpenBLAS on one thread in this
  process as in the CLI's).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

# OpenBLAS kept to one thread in this process too, as the CLI does: its idle threads, spinning after
# each small LAPACK call of simulate()'s set-up, would compete with the kernel's (before numpy loads)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import control
import numpy as np

from nestedctl.batch import simulate
from nestedctl.catalog import DEFAULT_STEP
from nestedctl.loops import closed_loop
from nestedctl.metrics import figure_of_merit
from nestedctl.spec import build_runs, load_spec

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
TABLE2 = ROOT / "configs" / "table2.yaml"
TABLE2_SHARP = ROOT / "configs" / "table2-sharp.yaml"  # the same loop with a tanh crossing (v_eps 1 mm/s)
TABLE3 = ROOT / "configs" / "table3.yaml"
BASELINE_RTOL = 1e-8
BASELINE_ATOL = 1e-10
HAVE_NUMBA = importlib.util.find_spec("numba") is not None
KERNEL_RUNS = 2000
OURS_REPEATS = 5  # simulate() of the Table II grid: the median of this many
MC_ROUNDS = 2  # the Monte Carlo and its start-up, alternating: the shortest of this many of each
BATCH_RUNS = 50  # a fit's batch: one system at one frequency, 50 plant betas
BATCH_REPEATS = 21  # simulate() of a fit's batch: the median of this many calls

# A process's own peak RSS (VmHWM) and the kernel's choice, for every measured process.
_PRELUDE = r"""
import atexit, json, os, sys
kernel = sys.argv.pop(1)
if kernel == "numba":
    sys.path.insert(0, os.environ["BENCH_DIR"])
    import numba_engine
    from nestedctl import engine
    engine.integrate = numba_engine.integrate_batch

def _report():
    with open("/proc/self/status") as f:
        hwm = next(int(line.split()[1]) for line in f if line.startswith("VmHWM"))
    with open(os.environ["BENCH_OUT"], "w") as f:
        json.dump({"peak_rss_mb": hwm / 1024, **globals().get("FIGURES", {})}, f)

atexit.register(_report)
"""

_CLI = _PRELUDE + r"""
from nestedctl.__main__ import main  # the console entry point
sys.argv = ["nestedctl", *sys.argv[1:]]
main()
"""

_KERNEL = _PRELUDE + r"""
import time
from dataclasses import replace
import numpy as np
from nestedctl import engine
from nestedctl.batch import simulate
from nestedctl.spec import build_runs, load_spec

which, n = sys.argv[1], int(sys.argv[2])
table = build_runs(load_spec(sys.argv[3]))
simulate(table[:1])  # load (or compile) the kernel: not timed
if which == "table2":
    runs = table
elif which == "cells":  # every cell of the spec twice, the plant's beta drawn
    rng = np.random.default_rng(1)
    runs = [replace(r, plant_beta=r.plant_beta * rng.uniform(0.9, 1.1)) for r in table for _ in range(2)]
else:
    base = next(r for r in table if r.system == "nested-observer" and r.freq == 0.5)
    rng = np.random.default_rng(1)
    runs = [replace(base, plant_beta=1.3 * rng.uniform(0.7, 1.3), duration=8.0) for _ in range(n)]
spent = [0.0]
integrate = engine.integrate
captured = []

def timed(batch, k0, k1):
    t = time.perf_counter()
    integrate(batch, k0, k1)
    spent[0] += time.perf_counter() - t
    captured[:] = [batch]

engine.integrate = timed
t = time.perf_counter()
res = simulate(runs)
wall = time.perf_counter() - t
steps = sum(round(r.duration / r.step) for r in runs)
FIGURES = {"runs": len(runs), "run_steps": steps, "wall_s": wall, "kernel_s": spent[0],
           "kernel_run_steps_per_s": steps / spent[0], "run_steps_per_s": steps / wall, "F": [r.F for r in res[:24]]}
if which in ("batch", "cells"):
    # a fit's batch: simulate() of the same runs again and again; the time outside the kernel's calls
    # (engine.integrate) as a share of simulate()'s wall time, each call's, then the median
    shares, walls, kernels = [], [], []
    for _ in range(int(sys.argv[4])):
        spent[0] = 0.0
        t = time.perf_counter()
        simulate(runs)
        w = time.perf_counter() - t
        shares.append((w - spent[0]) / w)
        walls.append(w)
        kernels.append(spent[0])
    FIGURES.update(repeats=len(shares), runs=len(runs), outside_share=float(np.median(shares)),
                   wall_s=float(np.median(walls)), kernel_s=float(np.median(kernels)),
                   outside_s=float(np.median(np.array(walls) - kernels)), outside_shares=shares)
if which in ("mc", "tanh") and os.environ.get("BENCH_REF"):
    # the reference C build on the same batch, alternating with ours twice (the machine's speed drifts);
    # each figure the mean of its two rounds
    sys.path.insert(0, os.environ["BENCH_DIR"])
    import ref_kernel
    rounds = []
    for i in range(2):
        if i:
            spent[0] = 0.0
            simulate(runs)
        rounds.append((steps / spent[0], ref_kernel.measure(captured[0], os.environ["BENCH_REF"], [r.F for r in res])))
    FIGURES["kernel_rounds"] = [k for k, _ in rounds]
    FIGURES["kernel_run_steps_per_s"] = sum(k for k, _ in rounds) / len(rounds)
    FIGURES["reference"] = {name: {"run_steps_per_s": sum(r[name]["run_steps_per_s"] for _, r in rounds) / len(rounds),
                                   "rounds": [r[name]["run_steps_per_s"] for _, r in rounds],
                                   "max_abs_F_difference": max(r[name]["max_abs_F_difference"] for _, r in rounds),
                                   "all_finite": all(r[name]["all_finite"] for _, r in rounds)}
                            for name in os.environ["BENCH_REF"].split(",")}
"""

_MC_SPEC = """\
# the benchmark's Monte Carlo: one system, a fixed design model, the plant's viscous term, beta and Fs
# drawn (under stribeck the plant's viscous term -- its alpha -- is the friction's sigma)
name: mc{n}
samples: {n}
seed: 1
plant:
  beta: {{distribution: uniform, low: 0.91, high: 1.69}}
  friction:
    model: stribeck
    Fc: 0.0
    Fs: {{distribution: uniform, low: 0.292, high: 0.876}}
    vs: 0.162
    delta: 4.2
    sigma: {{distribution: uniform, low: 0.434, high: 0.806}}
    sign: sat
    dv: 0.0108
model: {{alpha: 1.3, beta: 1.3}}
design: {{ts: 1.0, tsv: 0.25}}
reference: {{amplitude: 0.05, freqs: [0.5]}}
systems: [nested-observer]
simulation: {{step: 1.0e-3, duration: 8.0}}
outputs: {{dir: {out}}}
"""


def run_process(script: str, kernel: str, args: list[str], env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run ``script`` in a fresh interpreter; its figures, its own peak RSS and the wall time from outside."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "figures.json"
        # OpenBLAS kept to one thread as the CLI does (its idle threads spin on the kernel's cores)
        full = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "BENCH_OUT": str(out), "BENCH_DIR": str(HERE), **(env or {})}
        start = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", script, kernel, *args], env=full, capture_output=True, text=True,
                              cwd=ROOT)
        wall = time.perf_counter() - start
        if done.returncode != 0:
            raise SystemExit(f"benchmark process failed ({kernel} {' '.join(args)}):\n{done.stderr}")
        figures: dict[str, Any] = json.loads(out.read_text())
    return {"process_wall_s": wall, **figures}


def python_control_run(run: Any) -> tuple[float, float]:
    """One run with control.input_output_response; returns (F, wall seconds)."""
    loop = closed_loop(run.system, run.design, run.plant_beta)
    fr, alpha = run.friction, run.plant_alpha
    M, nvec = loop.M, loop.n

    def upd(t: float, x: np.ndarray, u: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        dx = M @ x + nvec * u[0]
        dx[1] -= float(fr.force(np.array([x[1]]), alpha)[0])
        return dx

    sys_ = control.nlsys(upd, lambda t, x, u, params: x[:1], inputs=1, outputs=1, states=7, name="closed_loop")
    t = np.arange(0.0, run.duration + 0.5 * run.step, run.step)
    r = run.amplitude * np.sin(2 * math.pi * run.freq * t)
    start = time.perf_counter()
    resp = control.input_output_response(sys_, t, r, np.zeros(7),
                                         solve_ivp_kwargs={"rtol": BASELINE_RTOL, "atol": BASELINE_ATOL})
    wall = time.perf_counter() - start
    ref = control.ss(loop.Ar, loop.br.reshape(-1, 1), loop.cr.reshape(1, -1), 0)
    yr = control.forced_response(ref, t, r).outputs
    return figure_of_merit(t, np.asarray(resp.outputs).ravel(), np.asarray(yr).ravel(), run.freq), wall


def _spread(walls: list[float]) -> str:
    """Median (min-max) of a few wall times."""
    return f"{float(np.median(walls)):.2f} ({min(walls):.2f}-{max(walls):.2f}) s"


def _m(x: float) -> str:
    return f"{x / 1e6:.1f} M"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="1,000-sample Monte Carlo instead of 10,000")
    ap.add_argument("--baseline-runs", type=int, default=24, help="python-control runs (24: the Table II grid)")
    ap.add_argument("--no-reference", action="store_true", help="skip the reference C builds (need a C compiler)")
    ap.add_argument("--warm-repeats", type=int, default=7, help="warm Table II sweeps (median)")
    args = ap.parse_args()

    kernels = ["c", "numba"] if HAVE_NUMBA else ["c"]
    figures: dict[str, Any] = {"numba_installed": HAVE_NUMBA}

    # 1. the kernel, on the same batch, each in a fresh process on every core
    for k in kernels:  # the reference C builds beside the C kernel, in its process
        with_ref = {"BENCH_REF": "plain,fast"} if k == "c" and not args.no_reference else None
        figures[f"kernel_{k}"] = run_process(_KERNEL, k, ["mc", str(KERNEL_RUNS), str(TABLE2)], with_ref)
    # the same with a tanh crossing (the kernel skips tanh where it is exactly +-1; so does the reference)
    figures["kernel_tanh_c"] = run_process(_KERNEL, "c", ["tanh", str(KERNEL_RUNS), str(TABLE2_SHARP)],
                                           None if args.no_reference else {"BENCH_REF": "plain,fast"})
    # a fit's batches: the share of simulate()'s wall time outside the kernel's calls
    figures["batch_c"] = run_process(_KERNEL, "c", ["batch", str(BATCH_RUNS), str(TABLE2), str(BATCH_REPEATS)])
    figures["cells_c"] = run_process(_KERNEL, "c", ["cells", "0", str(TABLE3), str(BATCH_REPEATS)])
    # 2. the Monte Carlo through nestedctl sweep, minus the 20-sample run's fixed start-up
    n_mc = 1_000 if args.quick else 10_000
    with tempfile.TemporaryDirectory() as tmp:
        for n in (20, n_mc):
            (Path(tmp) / f"mc{n}.yaml").write_text(_MC_SPEC.format(n=n, out=Path(tmp) / "out"))
        for k in kernels:
            smalls, bigs = [], []
            for i in range(MC_ROUNDS):  # alternating; each the least disturbed of its rounds
                smalls.append(run_process(_CLI, k, ["sweep", str(Path(tmp) / "mc20.yaml"), "--quiet", "--out",
                                                    str(Path(tmp) / f"{k}-20-{i}")]))
                bigs.append(run_process(_CLI, k, ["sweep", str(Path(tmp) / f"mc{n_mc}.yaml"), "--quiet", "--out",
                                                  str(Path(tmp) / f"{k}-{n_mc}-{i}")]))
            small = min(smalls, key=lambda f: f["process_wall_s"])
            big = min(bigs, key=lambda f: f["process_wall_s"])
            steps = (n_mc - 20) * round(8.0 / DEFAULT_STEP)
            extra = big["process_wall_s"] - small["process_wall_s"]
            figures[f"mc_sweep_{k}"] = {"samples": n_mc, "wall_s": big["process_wall_s"],
                                        "startup_wall_s": small["process_wall_s"], "run_steps": steps,
                                        "run_steps_per_s": steps / extra, "peak_rss_mb": big["peak_rss_mb"],
                                        "startup_peak_rss_mb": small["peak_rss_mb"],
                                        "rounds_wall_s": [f["process_wall_s"] for f in bigs],
                                        "rounds_startup_wall_s": [f["process_wall_s"] for f in smalls]}
        # 3. cold first run and warm runs of the Table II sweep
        for k in kernels:
            caches = {"MPLCONFIGDIR": str(Path(tmp) / f"mpl-{k}"), "NUMBA_CACHE_DIR": str(Path(tmp) / f"numba-{k}")}
            cold = run_process(_CLI, k, ["sweep", str(TABLE2), "--quiet", "--out", str(Path(tmp) / f"t2-{k}-cold")],
                               caches)
            warm: list[float] = []
            peak = 0.0
            loads = []
            for i in range(args.warm_repeats if k == "c" else 1):
                loads.append(os.getloadavg()[0])
                run = run_process(_CLI, k, ["sweep", str(TABLE2), "--quiet", "--out", str(Path(tmp) / f"t2-{k}-{i}")],
                                  caches)
                warm.append(run["process_wall_s"])
                peak = max(peak, run["peak_rss_mb"])
            figures[f"table2_sweep_{k}"] = {"cold_s": cold["process_wall_s"], "warm_s": float(np.median(warm)),
                                            "peak_rss_mb": peak, "warm_runs_s": warm,
                                            "load_average_1min": [min(loads), max(loads)]}
    # 4. python-control on the Table II grid against simulate()
    table = build_runs(load_spec(TABLE2))
    simulate(table[:1])
    walls = []
    for _ in range(OURS_REPEATS):  # a figure of some 15 ms: the median of a few
        start = time.perf_counter()
        ours_table = simulate(table)
        walls.append(time.perf_counter() - start)
    ours_wall = float(np.median(walls))
    one = next(i for i, r in enumerate(table) if r.system == "nested-observer" and r.freq == 0.5)
    base_runs = table[: args.baseline_runs] if args.baseline_runs <= len(table) else [table[one]] * args.baseline_runs
    base_F, base_wall = [], 0.0
    for run in base_runs:
        f, w = python_control_run(run)
        base_F.append(f)
        base_wall += w
    ours_F = [ours_table[table.index(r)].F for r in base_runs]
    dF = max(abs(a - b) for a, b in zip(base_F, ours_F, strict=True))
    ratio = base_wall / ours_wall * (len(table) / len(base_runs))
    figures["python_control"] = {"runs": len(base_runs), "wall_s": base_wall, "nestedctl_wall_s": ours_wall,
                                 "ratio": ratio, "max_abs_F_difference": dF}

    # the table
    na = "unavailable (numba not installed)"

    def base(key: str, field: str, fmt: Any) -> str:
        return fmt(figures[key][field]) if key in figures else na

    kc = figures["kernel_c"]
    mc = figures["mc_sweep_c"]
    t2 = figures["table2_sweep_c"]
    wr = t2["warm_runs_s"]
    ref = kc.get("reference")
    limit = ref["fast"]["run_steps_per_s"] if ref else None

    def share(x: float) -> str:
        return f"{100.0 * x / limit:.0f} %" if limit else "-"

    rows = [
        ("kernel, run-steps/s (all cores)", _m(kc["kernel_run_steps_per_s"]),
         base("kernel_numba", "kernel_run_steps_per_s", _m), "-"),
    ]
    kt = figures["kernel_tanh_c"]
    rt = kt.get("reference")
    rows.append(("kernel, tanh crossing (table2-sharp), run-steps/s", _m(kt["kernel_run_steps_per_s"]), "-", "-"))
    if rt:
        tanh_share = 100.0 * kt["kernel_run_steps_per_s"] / rt["fast"]["run_steps_per_s"]
        rows += [("reference C, tanh, + -ffast-math (its C limit)", _m(rt["fast"]["run_steps_per_s"]), "-", "-"),
                 ("tanh kernel / its C limit", f"{tanh_share:.0f} %", "-", "-")]
    for key, what in (("batch_c", f"batch of {BATCH_RUNS} (Table II, 1 system, {BATCH_RUNS} betas)"),
                      ("cells_c", f"batch of {figures['cells_c']['runs']} (Table III, 24 cells x 2)")):
        b = figures[key]
        rows.append((f"{what}: outside kernel", f"{100.0 * b['outside_share']:.1f} %", "-", "<= 20 %"))
        rows.append(("  the same: wall / in kernel / outside (medians)",
                     f"{b['wall_s'] * 1e3:.1f} / {b['kernel_s'] * 1e3:.1f} / {b['outside_s'] * 1e3:.1f} ms", "-", "-"))
    if ref:
        rows += [
            ("reference C build, -O3 -march=native", _m(ref["plain"]["run_steps_per_s"]), "-", "-"),
            ("reference C build, + -ffast-math (C limit)", _m(limit), "-", "-"),
            ("kernel / C limit", share(kc["kernel_run_steps_per_s"]), "-", "-"),
            (f"Monte Carlo {'1,000' if args.quick else '10,000'} via sweep / C limit", share(mc["run_steps_per_s"]),
             "-", ">= 55 %"),
        ]
    rows += [
        (f"Monte Carlo {n_mc:,} via sweep, run-steps/s", _m(mc["run_steps_per_s"]),
         base("mc_sweep_numba", "run_steps_per_s", _m), ">= 40 M"),
        (f"Monte Carlo {n_mc:,} via sweep, wall", f"{mc['wall_s']:.2f} s",
         base("mc_sweep_numba", "wall_s", lambda x: f"{x:.2f} s"), "-"),
        ("Monte Carlo 20 via sweep (start-up), wall", f"{mc['startup_wall_s']:.2f} s",
         base("mc_sweep_numba", "startup_wall_s", lambda x: f"{x:.2f} s"), "-"),
        ("table2 sweep, cold first run", f"{t2['cold_s']:.2f} s",
         base("table2_sweep_numba", "cold_s", lambda x: f"{x:.2f} s"), "< 5 s"),
        ("table2 sweep, warm: median (min-max)", _spread(wr),
         base("table2_sweep_numba", "warm_s", lambda x: f"{x:.2f} s"), "< 2 s"),
        ("peak RSS, table2 sweep", f"{t2['peak_rss_mb']:.0f} MB",
         base("table2_sweep_numba", "peak_rss_mb", lambda x: f"{x:.0f} MB"), "-"),
        ("peak RSS, Monte Carlo 20 via sweep", f"{mc['startup_peak_rss_mb']:.0f} MB",
         base("mc_sweep_numba", "startup_peak_rss_mb", lambda x: f"{x:.0f} MB"), "-"),
        (f"peak RSS, Monte Carlo {n_mc:,} via sweep", f"{mc['peak_rss_mb']:.0f} MB",
         base("mc_sweep_numba", "peak_rss_mb", lambda x: f"{x:.0f} MB"), "flat"),
        ("Table II grid, python-control / simulate()", f"{ratio:,.0f}x", f"{base_wall:.1f} s (python-control)",
         ">= 500x"),
    ]
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"step {DEFAULT_STEP:g} s; each figure from a fresh process; shared machine: compare within this run")
    print(f"{'what':<56} {'C kernel':>20} {'baseline (numba kernel)':>26} {'target':>9}")
    for name, new, old, target in rows:
        print(f"{name:<56} {new:>20} {old:>26} {target:>9}")
    print(f"(python-control: largest |F difference| {dF:.2g} points over {len(base_runs)} runs, "
          f"rtol {BASELINE_RTOL:g}, atol {BASELINE_ATOL:g})")
    print(f"(warm table2 sweep: {args.warm_repeats} runs, median (min-max), the command as a user runs it; "
          f"load average "
          f"{t2['load_average_1min'][0]:.2f}-{t2['load_average_1min'][1]:.2f} during them)")
    print(f"(batches of a fit: simulate() of the same runs {BATCH_REPEATS} times, each call's share of its wall time "
          "outside engine.integrate, median)")
    if ref:
        print(f"(reference C: the same batch, alternating with the kernel twice; largest |F difference| from the "
              f"kernel's {max(ref[k]['max_abs_F_difference'] for k in ref):.2g} points; "
              f"benchmarks/ref_kernel.c says what it leaves out)")
    if rt:
        print(f"(reference C, tanh crossing: largest |F difference| from the kernel's "
              f"{max(rt[k]['max_abs_F_difference'] for k in rt):.2g} points)")
    print(json.dumps({"step_s": DEFAULT_STEP, **figures}))


if __name__ == "__main__":
    main()
