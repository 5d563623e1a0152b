"""Spec parsing speed: validating and resolving 10,000-sample Monte Carlo specs (issue 9's check).

Run ``python benchmarks/bench_spec.py``; it prints the best of five parses of each spec.
"""

from __future__ import annotations

import time
from typing import Any

from nestedctl.spec import parse_spec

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


def main() -> None:
    for label, data in SPECS.items():
        parse_spec(data)  # warm: imports, caches
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            parse_spec(data)
            best = min(best, time.perf_counter() - t0)
        print(f"{label}: {best * 1000:.1f} ms")


if __name__ == "__main__":
    main()
