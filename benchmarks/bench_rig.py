"""Benchmark: what the rig's blocks cost in the engine, side by side in one run (issue 12's 1.5x target).

Run as ``python benchmarks/bench_rig.py [--runs N] [--repeats K]``. The same batch (the nested loop
with the reduced-order observer, the Table II friction, 1 ms step, 8 s runs at 0.5 Hz, the plant's beta
spread over +-20 %) is simulated as the ideal loop (a rigid cart, continuous controller) and with the
rig's blocks: a controller sampled at 1 ms and 5 ms, a 40 Hz belt measured on the cart, a 20 um
encoder and a differenced velocity, and the continuous controller on the belt. Each case is timed
``repeats`` times, interleaved, and the median is printed as run-steps/s with its ratio to the ideal
loop (target: the sampled, belt and encoder case at most 1.5x the ideal loop's time). Wall times on a
shared machine: compare within one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from nestedctl.batch import simulate
from nestedctl.blocks import Belt, Hardware
from nestedctl.spec import build_runs, load_spec

ROOT = Path(__file__).resolve().parent.parent
BELT = Belt(40.0, 0.1, 1.0, measure="cart")
CASES = {
    "ideal loop (rigid, continuous)": Hardware(),
    "sampled 1 ms, rigid": Hardware(sample_period=1e-3),
    "sampled 1 ms, belt, encoder, diff. velocity": Hardware(sample_period=1e-3, belt=BELT,
                                                             position_resolution=2e-5, velocity="difference"),
    "sampled 5 ms, belt, encoder, diff. velocity": Hardware(sample_period=5e-3, belt=BELT,
                                                             position_resolution=2e-5, velocity="difference"),
    "continuous, belt": Hardware(belt=BELT),
}
TARGET_CASE = "sampled 1 ms, belt, encoder, diff. velocity"
TARGET_RATIO = 1.5


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2048)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    base = next(r for r in build_runs(load_spec(ROOT / "configs" / "table2.yaml"))
                if r.system == "nested-reduced" and r.freq == 0.5)
    runs = [dataclasses.replace(base, plant_beta=1.3 * (0.8 + 0.4 * i / max(1, args.runs - 1)), duration=8.0)
            for i in range(args.runs)]
    steps = sum(round(r.duration / r.step) for r in runs)
    batches = {name: [dataclasses.replace(r, hardware=hw) for r in runs] for name, hw in CASES.items()}
    for batch in batches.values():  # warm: the kernel loaded, the designs' controllers cached
        simulate(batch[:16])
    times: dict[str, list[float]] = {name: [] for name in CASES}
    for _ in range(args.repeats):
        for name, batch in batches.items():
            t = time.perf_counter()
            simulate(batch)
            times[name].append(time.perf_counter() - t)
    ideal = statistics.median(times["ideal loop (rigid, continuous)"])
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"{args.runs} runs x {steps // args.runs} steps, median of {args.repeats}")
    print(f"{'case':<46} {'M run-steps/s':>14} {'time / ideal':>13}")
    figures = {}
    for name in CASES:
        med = statistics.median(times[name])
        figures[name] = {"run_steps_per_s": steps / med, "ratio": med / ideal}
        print(f"{name:<46} {steps / med / 1e6:>14.1f} {med / ideal:>13.2f}")
    ratio = figures[TARGET_CASE]["ratio"]
    print(f"target: '{TARGET_CASE}' at most {TARGET_RATIO}x the ideal loop: {ratio:.2f}x "
          f"({'met' if ratio <= TARGET_RATIO else 'NOT met'})")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
