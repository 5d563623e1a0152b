"""Shared test helpers."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from nestedctl.cli import app
from nestedctl.design import sorted_poles

# A shell that starts the suite in the background (`bash .ci/run &`, no job control) ignores Ctrl-C
# in it, and every command the tests start would inherit that: nestedctl keeps an ignored SIGINT
# ignored (as nohup means it), so the interrupt tests would see no interrupt. The suite itself runs
# with Ctrl-C as a terminal gives it.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

#: Tolerance on placed poles (relative to the largest pole magnitude).
POLE_TOL = 1e-8


def assert_same_poles(achieved: np.ndarray, requested: np.ndarray, tol: float = POLE_TOL) -> None:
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


#: s to wait, after a command took its output's lock, for it to be well into its work (the loop)
INTO_THE_WORK = 0.5


def wait_until_writing(target: Path, proc: subprocess.Popen[str], timeout: float = 120.0) -> None:
    """Wait until the command ``proc`` holds the lock of its output ``target`` (``.NAME.lock`` beside
    it): from then on it is in its body, past its imports and checks, so that a signal meets the work
    and not the start-up, however loaded the machine is; then :data:`INTO_THE_WORK` more."""
    lock = target.with_name(f".{target.name}.lock")
    deadline = time.monotonic() + timeout
    while not lock.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert lock.exists(), f"{lock} never appeared (exit {proc.poll()})"
    time.sleep(INTO_THE_WORK)


#: A small spec (two systems, one frequency) the output tests write as small.yaml.
SMALL = """
name: small
plant: {friction: {model: stribeck}}
reference: {freqs: [1.0]}
systems: [standard, nested-reduced]
simulation: {step: 5.0e-4, record_every: 20}
"""


@pytest.fixture
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The current folder (tmp_path/work, holding small.yaml); HOME is tmp_path/home."""
    (tmp_path / "home").mkdir()
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    w = tmp_path / "work"
    w.mkdir()
    (w / "small.yaml").write_text(SMALL)
    monkeypatch.chdir(w)
    return w
