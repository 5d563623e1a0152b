"""A fit's evaluations (issue 23): k candidate parameter sets through one residuals() call, one batch of
all their runs, against k calls of one candidate each, side by side in one run, on the cells of
configs/table3.yaml (4 systems x 6 frequencies: 24 runs of 13 s at 1 ms, 42 cells a candidate).

Two fits, each parameter drawn within 10 % of the spec's value: the friction curve (Fs, vs, sigma,
Fc), whose candidates reuse the start's runs with a new friction model, and model.beta with the
friction curve, whose candidates each resolve the spec again (model.beta re-designs the
controllers). For each: one at a time (each candidate its own document and simulation, as a fit ran
before its batches), batched from the documents, and batched with the reused runs where they apply.
Best of ``--repeat`` (5) timings each, the variants timed in turn; the residuals of every variant are
checked to be equal first.

Run ``python benchmarks/bench_fit.py [--k 32] [--repeat 3]`` from the repository root (a minute or two).
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from nestedctl.fit import cell_residuals, spec_parameters
from nestedctl.spec import load_spec
from nestedctl.tables import load_paper_table

ROOT = Path(__file__).resolve().parent.parent
WEIGHTS = {"f_scale": 0.01, "p_scale": 0.2, "f_rel": 0.2, "f_max": 1.0, "min_f": 0.0}
FRICTION = ("plant.friction.Fs", "plant.friction.vs", "plant.friction.sigma", "plant.friction.Fc")
FITS = {"friction curve (Fs, vs, sigma, Fc)": FRICTION, "model.beta and the friction curve": ("model.beta", *FRICTION)}
SPREAD = 0.1  # candidates within +-10 % of the spec's values


def best_of(repeat: int, fns: dict[str, Callable[[], object]]) -> dict[str, float]:
    """The best of ``repeat`` timings of each function, the functions taken in turn (so that a change
    in the machine's load falls on all of them alike)."""
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, default=32, help="candidates a batch (a Jacobian's columns, a generation)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    spec, table = load_spec(ROOT / "configs" / "table3.yaml"), load_paper_table("table3")
    print(f"configs/table3.yaml: {spec.n_runs} runs a candidate, {spec.run_steps():.3g} run-steps; "
          f"k = {args.k} candidates a batch; best of {args.repeat}; load average {os.getloadavg()[0]:.2f}")
    print(f"{'fit':<36} {'variant':<34} {'evaluations/s':>14} {'vs one at a time':>17}")
    point = next(spec.points())
    for label, paths in FITS.items():
        bounds = {p: (point[p] * (1 - SPREAD), point[p] * (1 + SPREAD)) for p in paths}
        parameters, _ = spec_parameters(spec, list(bounds), bounds)
        rng = np.random.default_rng(1)
        resolved = cell_residuals(spec, table, parameters, WEIGHTS, reuse=False)
        reused = cell_residuals(spec, table, parameters, WEIGHTS)
        # the candidates that run: near the shipped Table III model a sharper friction crossing is too
        # stiff for the 1 ms step (the fit's search meets that wall too), and such a candidate costs nothing
        drawn = np.array([[rng.uniform(lo, hi) for lo, hi in bounds.values()] for _ in range(4 * args.k)])
        V = drawn[np.all(np.isfinite(resolved(drawn)), axis=1)][:args.k]
        assert len(V) == args.k, f"only {len(V)} of {len(drawn)} candidates could run"
        variants: dict[str, Callable[[], np.ndarray]] = {
            "one at a time (k calls)": lambda r=resolved, V=V: np.vstack([r(V[i:i + 1]) for i in range(len(V))]),
            "batched, from the documents": lambda r=resolved, V=V: r(V),
        }
        if reused.problem.start_runs is not None:
            variants["batched, the start's runs reused"] = lambda r=reused, V=V: r(V)
        first = [fn() for fn in variants.values()]
        assert all(np.array_equal(first[0], f, equal_nan=True) for f in first), "the variants disagree"
        assert np.all(np.isfinite(first[0])), "a candidate could not run"
        times = best_of(args.repeat, variants)
        base = args.k / times["one at a time (k calls)"]
        for name, t in times.items():
            print(f"{label:<36} {name:<34} {args.k / t:>14.1f} {args.k / t / base:>16.2f}x")


if __name__ == "__main__":
    main()
