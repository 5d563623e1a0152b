"""Benchmark: peak memory of ``nestedctl sweep`` against the number of runs, each case in a fresh process.

Run as ``python benchmarks/bench_memory.py`` (``--samples 1000 10000 50000`` by default). Each
case is a Monte Carlo spec (benchmarks/bench_sim.py's: one system, a fixed design model, the
plant's beta, sigma and Fs drawn), metrics only, with short runs (4 s at 2 Hz, 1 ms step), run
by ``nestedctl sweep -q`` in a process of its own; the figure is that process's own peak RSS
(``VmHWM`` of ``/proc/self/status`` at exit: a fresh address space, unlike ``ru_maxrss``,
which a child inherits from its parent through fork). The figures' worker is a process of its
own and not counted (none in this build: the figures are drawn in the command's process).
Prints the peak per case and the growth per run between the cases.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

SPEC = """\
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
reference: {{amplitude: 0.05, freqs: [2.0]}}
systems: [nested-observer]
simulation: {{step: 1.0e-3, duration: 4.0}}
"""

_CHILD = r"""
import atexit, json, os, sys
def _report():
    with open("/proc/self/status") as f:
        hwm = next(int(line.split()[1]) for line in f if line.startswith("VmHWM"))
    with open(os.environ["BENCH_OUT"], "w") as f:
        json.dump({"peak_rss_mb": hwm / 1024}, f)
atexit.register(_report)
from nestedctl.cli import main
sys.argv = ["nestedctl", *sys.argv[1:]]
main()
"""


def peak_rss(n: int, tmp: Path) -> float:
    spec = tmp / f"mc{n}.yaml"
    spec.write_text(SPEC.format(n=n))
    out = tmp / f"peak{n}.json"
    done = subprocess.run([sys.executable, "-c", _CHILD, "sweep", str(spec), "-q", "--out", str(tmp / f"out{n}")],
                          env={**os.environ, "BENCH_OUT": str(out), "OPENBLAS_NUM_THREADS": "1"},
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"nestedctl sweep failed for {n} samples:\n{done.stderr}")
    return float(json.loads(out.read_text())["peak_rss_mb"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[1_000, 10_000, 50_000])
    args = ap.parse_args()
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in sorted(args.samples):
            figures[str(n)] = peak_rss(n, Path(tmp))
    ns = sorted(args.samples)
    print(f"{'runs':>8} {'peak RSS':>10} {'growth per run since the previous case':>40}")
    for i, n in enumerate(ns):
        growth = "" if i == 0 else (f"{(figures[str(n)] - figures[str(ns[i - 1])]) * 1024 * 1024 / (n - ns[i - 1]):.0f}"
                                    " B")
        print(f"{n:>8,} {figures[str(n)]:>7.1f} MB {growth:>40}")
    print(json.dumps({"peak_rss_mb": figures}))


if __name__ == "__main__":
    main()
