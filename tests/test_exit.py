"""The command line's exit (``python -m nestedctl``, a plain ``sys.exit``): the status, the message and
every line of output; a reader gone is no failure; an interrupted sweep is one line and leaves nothing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import LONG_SPEC, live_processes, wait_until_writing

ROOT = Path(__file__).resolve().parent.parent


def test_the_command_line_exits_with_its_status_and_its_whole_output(tmp_path: Path) -> None:
    design = subprocess.run([sys.executable, "-m", "nestedctl", "design", "--tsv", "0.25"], capture_output=True,
                            text=True, cwd=ROOT)
    assert design.returncode == 0 and design.stdout.count("\n") >= 8 and design.stderr == ""
    missing = subprocess.run([sys.executable, "-m", "nestedctl", "sweep", str(tmp_path / "none.yaml")],
                             capture_output=True, text=True, cwd=ROOT)
    assert missing.returncode == 1 and missing.stderr.count("\n") == 1 and "no such file" in missing.stderr
    usage = subprocess.run([sys.executable, "-m", "nestedctl", "bogus"], capture_output=True, text=True, cwd=ROOT)
    assert usage.returncode == 2 and "No such command 'bogus'" in usage.stderr


def test_a_reader_gone_before_the_output_is_no_traceback() -> None:
    """``nestedctl design | head -0``: the output cannot be written; the command ends without a traceback,
    and with the status it would have had (0): a reader that stops reading is no failure of the command,
    and the status must not depend on when the reader went (issue 21: ``validate | head -1`` exited 1
    only sometimes)."""
    r, w = os.pipe()
    os.close(r)
    try:
        done = subprocess.run([sys.executable, "-m", "nestedctl", "design", "--tsv", "0.25"], stdout=w,
                              stderr=subprocess.PIPE, text=True, cwd=ROOT)
    finally:
        os.close(w)
    assert done.returncode == 0 and done.stderr == ""


def _wait_gone(field: int, value: int, within: float = 10.0) -> list[int]:
    deadline = time.monotonic() + within  # a killed process of another parent is reaped by init
    while live_processes(field, value) and time.monotonic() < deadline:
        time.sleep(0.05)
    return live_processes(field, value)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_sweep_is_one_line_and_leaves_nothing(tmp_path: Path, sig: signal.Signals) -> None:
    (tmp_path / "long.yaml").write_text(LONG_SPEC)
    proc = subprocess.Popen([sys.executable, "-m", "nestedctl", "sweep", str(tmp_path / "long.yaml"), "--out",
                             str(tmp_path / "out"), "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, start_new_session=True)
    try:
        wait_until_writing(tmp_path / "out", proc)  # into the long run
        assert proc.poll() is None
        proc.send_signal(sig)
        started = time.monotonic()
        _, err = proc.communicate(timeout=10)
        stopped = time.monotonic() - started
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 128 + sig.value and stopped < 5
    assert err == f"error: interrupted ({sig.name}); nothing was written to {tmp_path / 'out'}\n"
    assert _wait_gone(3, proc.pid) == []  # the session: nothing of it left running
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.yaml"]
