"""Benchmark: peak memory of ``nestedctl sweep`` against the number of runs, each case in a fresh process.

Run as ``python benchmarks/bench_memory.py`` (``--samples 1000 10000 50000`` by default). Each
case is a Monte Carlo spec (benchmarks/bench_sim.py's: one system, a fixed design model, the
plant's beta, sigma and Fs drawn), metrics only, with short runs (4 s at 2 Hz, 1 ms step), run
by ``nestedctl sweep -q`` in a process of its own; the figure is that process's own peak RSS
(``VmHWM`` of ``/proc/self/status`` at exit: a fresh address space, unlike ``ru_maxrss``,
which a child inherits from its parent through fork). The figures' worker is a process of its
own and not counted (none in this build: the figures are drawn in the command's process). The spec and
the process runner are bench_sim.py's.
Prints the peak per case and the growth per run between the cases.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sim import _CLI, _MC_SPEC, run_process  # the benchmark's Monte Carlo and its process runner

# bench_sim.py's Monte Carlo spec, with shorter runs (4 s at 2 Hz)
SPEC = _MC_SPEC.replace("freqs: [0.5]", "freqs: [2.0]").replace("duration: 8.0", "duration: 4.0")
assert SPEC.count("freqs: [2.0]") == 1 and SPEC.count("duration: 4.0") == 1


# --rig: the same runs on the rig's blocks (a controller sampled at 1 ms, a 20 um encoder, a differenced velocity)
RIG = "controller: {sample_period: 1.0e-3}\nsensors: {position_resolution: 2.0e-5, velocity: difference}\n"


def peak_rss(n: int, tmp: Path, jobs: int = 1, rig: bool = False) -> float:
    spec = tmp / f"mc{n}.yaml"
    spec.write_text(SPEC.format(n=n, out=tmp / "out") + (RIG if rig else ""))
    more = ["--jobs", str(jobs)] if jobs > 1 else []
    figures = run_process(_CLI, "c", ["sweep", str(spec), "-q", "--out", str(tmp / f"out{n}-{jobs}"), *more])
    return float(figures["peak_rss_mb"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[1_000, 10_000, 50_000])
    ap.add_argument("--jobs", type=int, default=1, help="the sweep in this many local processes (the figure: the "
                    "main process's peak; each worker holds one batch of at most 4,096 runs)")
    ap.add_argument("--rig", action="store_true", help="the runs on the rig's blocks (sampled controller, encoder)")
    args = ap.parse_args()
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in sorted(args.samples):
            figures[str(n)] = peak_rss(n, Path(tmp), args.jobs, args.rig)
    ns = sorted(args.samples)
    where = f"--jobs {args.jobs}" if args.jobs > 1 else "in one process"
    print(where + (", on the rig's blocks" if args.rig else ""))
    print(f"{'runs':>8} {'peak RSS':>10} {'growth per run since the previous case':>40}")
    for i, n in enumerate(ns):
        growth = "" if i == 0 else (f"{(figures[str(n)] - figures[str(ns[i - 1])]) * 1024 * 1024 / (n - ns[i - 1]):.0f}"
                                    " B")
        print(f"{n:>8,} {figures[str(n)]:>7.1f} MB {growth:>40}")
    print(json.dumps({"peak_rss_mb": figures}))


if __name__ == "__main__":
    main()
