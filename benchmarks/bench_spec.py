"""Spec parsing speed: validating and resolving 10,000-sample Monte Carlo specs (issue 9's check),
and the set-up of each draw's run (issue 21: designs in a batch, beside one at a time).

Run ``python benchmarks/bench_spec.py``; it prints the best of five parses of each spec, then the
per-draw set-up cost (a few seconds in all).
"""

from __future__ import annotations

import time
from typing import Any

from nestedctl.design import nested_design
from nestedctl.spec import SETUP_PER_RUN, build_runs, parse_spec

UNIFORM = {"distribution": "uniform"}
SPECS: dict[str, dict[str, Any]] = {
    "fixed design model; beta, sigma, Fs drawn": {
        "samples": 10_000, "seed": 1, "model": {"alpha": 1.3, "beta": 1.3},
        "plant": {"beta": UNIFORM | {"low": 0.91, "high": 1.69},
                  "friction": {"model": "stribeck", "sigma": UNIFORM | {"low": 0.91, "high": 1.69},
                               "Fs": UNIFORM | {"low": 0.3, "high": 0.8}}},
        "systems": ["nested-observer"], "reference": {"freqs": [1.0]}},
    "design model follows the drawn plant (beta, Fs drawn)": {
        "samples": 10_000, "seed": 1,
        "plant": {"beta": UNIFORM | {"low": 0.91, "high": 1.69},
                  "friction": {"model": "stribeck", "Fs": UNIFORM | {"low": 0.3, "high": 0.8}}},
        "systems": ["nested-observer"], "reference": {"freqs": [1.0]}},
}


#: The audit's B1 spec, smaller: the design follows the drawn plant, one system, one frequency.
SETUP_SPEC: dict[str, Any] = {
    "samples": 4_000, "seed": 1, "plant": {"beta": UNIFORM | {"low": 0.91, "high": 1.69}},
    "systems": ["nested-reduced"], "reference": {"freqs": [0.5]}}


def setup_cost() -> None:
    """Per-draw set-up: the runs built (each draw designed, in batches) against one-at-a-time designs."""
    spec = parse_spec(SETUP_SPEC)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        runs = build_runs(spec)
        best = min(best, time.perf_counter() - t0)
    n = len(runs)
    betas = spec.values["plant.beta"][:200]
    t0 = time.perf_counter()
    for b in betas:
        nested_design(1.3, b)
    one = (time.perf_counter() - t0) / len(betas)
    print(f"set-up of {n:,} drawn runs (each its own design, in batches): {best / n * 1e3:.3f} ms a run "
          f"(spec.SETUP_PER_RUN: {SETUP_PER_RUN * 1e3:g} ms, with the staging of the loops and the tables); "
          "one nested_design at a time: "
          f"{one * 1e3:.2f} ms")


def main() -> None:
    for label, data in SPECS.items():
        parse_spec(data)  # warm: imports, caches
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            parse_spec(data)
            best = min(best, time.perf_counter() - t0)
        print(f"{label}: {best * 1000:.1f} ms")
    setup_cost()


if __name__ == "__main__":
    main()
