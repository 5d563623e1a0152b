"""Shared test helpers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from nestedctl.cli import app

#: Tolerance on placed poles (relative to the largest pole magnitude).
POLE_TOL = 1e-8


def assert_same_poles(achieved: np.ndarray, requested: np.ndarray, tol: float = POLE_TOL) -> None:
    from nestedctl.design import sorted_poles

    a, r = sorted_poles(achieved), sorted_poles(requested)
    assert a.shape == r.shape
    scale = max(1.0, float(np.max(np.abs(r))))
    np.testing.assert_allclose(a, r, atol=tol * scale, rtol=0)


def run_cli(*args: str) -> tuple[int, str, str]:
    """Run the CLI in-process; return (exit code, stdout, stderr)."""
    result = CliRunner().invoke(app, list(args), catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


#: One run of 10^9 steps: minutes of work, so that only an interrupt ends it early.
LONG_SPEC = """
name: long
plant:
  friction: {model: stribeck}
reference: {freqs: [0.5]}
systems: [nested-observer]
simulation: {duration: 1.0e+6}
"""


def live_processes(field: int, value: int) -> list[int]:
    """Live (not zombie) processes whose ``/proc/PID/stat`` field ``field``, counted after the name
    (2: process group, 3: session), is ``value``."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[field]) == value and fields[0] != "Z":
            pids.append(int(stat.parent.name))
    return pids
