"""Stopping: Ctrl-C and SIGTERM end every command quickly and cleanly; --jobs and --scheduler limits.

The signal tests run the CLI in its own session (a subprocess) on a spec that would compute for
minutes (10^9 steps), send the signal, and check: exit code 130 (SIGINT) or 143 (SIGTERM)
within a generous bound, one line on stderr, the earlier result folder byte-identical, no
staging folder left, and no process of the session left (for --jobs 2: no worker either).
"""

from __future__ import annotations

import hashlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import nestedctl.batch
from nestedctl import parallel
from nestedctl.spec import build_runs, parse_spec
from tests.conftest import LONG_SPEC, live_processes, run_cli, wait_until_writing

#: Two runs of 10^9 steps, for two worker processes.
LONG_TWO = LONG_SPEC.replace("freqs: [0.5]", "freqs: [0.5, 1.0]")
#: The same run at its default duration (seconds of work).
QUICK = LONG_SPEC.replace("simulation: {duration: 1.0e+6}\n", "")
EXIT_WITHIN = 10.0  # s, a generous bound on "stops within about 2 s"
GONE_WITHIN = 10.0  # s for every process of the session to be gone


def _digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def earlier(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder holding a complete earlier result (this also leaves the engine compiled in the cache)."""
    root = tmp_path_factory.mktemp("interrupts")
    (root / "quick.yaml").write_text(QUICK)
    (root / "long.yaml").write_text(LONG_SPEC)
    (root / "long2.yaml").write_text(LONG_TWO)
    code, _, err = run_cli("sweep", str(root / "quick.yaml"), "--out", str(root / "results"), "-q")
    assert code == 0, err
    return root


def _session_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _interrupt(root: Path, spec: str, sig: signal.Signals, *extra: str, to_group: bool = False,
               workers: int = 0) -> tuple[int, str]:
    before = _digest(root / "results")
    proc = subprocess.Popen([sys.executable, "-m", "nestedctl.cli", "sweep", str(root / spec), "--out",
                             str(root / "results"), "-q", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        if workers:  # wait until the workers run (main, resource tracker and the workers)
            deadline = time.monotonic() + 60
            while len(live_processes(2, proc.pid)) < workers + 2 and time.monotonic() < deadline:
                time.sleep(0.2)
            assert len(live_processes(2, proc.pid)) >= workers + 2
        wait_until_writing(root / "results", proc)
        assert proc.poll() is None, proc.communicate()
        if to_group:
            os.killpg(proc.pid, sig)
        else:
            os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=EXIT_WITHIN)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    deadline = time.monotonic() + GONE_WITHIN
    while _session_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _session_alive(proc.pid), f"left behind: {live_processes(2, proc.pid)}"
    assert _digest(root / "results") == before
    assert [p.name for p in root.iterdir() if p.name.startswith(".")] == []
    return proc.returncode, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_the_compiled_loop(earlier: Path, sig: signal.Signals) -> None:
    code, err = _interrupt(earlier, "long.yaml", sig)
    assert code == 128 + sig.value
    assert err.strip() == (f"error: interrupted ({sig.name}); nothing was written to {earlier / 'results'} "
                           "(earlier results there are untouched)")


def test_ctrl_c_to_the_group_stops_every_worker(earlier: Path) -> None:
    code, err = _interrupt(earlier, "long2.yaml", signal.SIGINT, "--jobs", "2", to_group=True, workers=2)
    assert code == 130
    assert err.strip().splitlines()[-1] == (f"error: interrupted (SIGINT); nothing was written to "
                                            f"{earlier / 'results'} (earlier results there are untouched)")


def test_sigterm_to_the_main_process_stops_its_workers(earlier: Path) -> None:
    code, err = _interrupt(earlier, "long2.yaml", signal.SIGTERM, "--jobs", "2", workers=2)
    assert code == 143
    assert err.strip().splitlines()[-1].startswith("error: interrupted (SIGTERM); nothing was written to ")


def test_an_interrupt_in_process_exits_130_with_one_line(earlier: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def stop(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(nestedctl.batch, "simulate", stop)
    code, _, err = run_cli("simulate", str(earlier / "quick.yaml"), "--out", str(earlier / "sim"))
    assert code == 130
    assert err.strip() == "error: interrupted (SIGINT); nothing was written (earlier results are untouched)"
    assert not (earlier / "sim").exists()


# --- --jobs: never more processes than cores or batches ---------------------------------------

def test_jobs_beyond_the_cores_are_capped_with_a_note(earlier: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(parallel, "cores", lambda: 1)  # one core: the work stays in this process
    code, _, err = run_cli("sweep", str(earlier / "quick.yaml"), "--out", str(earlier / "capped"), "--jobs", "1000",
                           "-q")
    assert code == 0, err
    assert err.strip() == "note: --jobs 1000 capped at 1, the number of cores"
    assert (earlier / "capped" / "runs.csv").read_bytes() == (earlier / "results" / "runs.csv").read_bytes()


def test_no_more_workers_than_batches(monkeypatch: pytest.MonkeyPatch) -> None:
    started: list[int] = []

    class Pool:
        def __init__(self, max_workers: int, **kwargs: object) -> None:
            started.append(max_workers)
            raise KeyboardInterrupt  # nothing to run: only the count is looked at

    monkeypatch.setattr(parallel, "ProcessPoolExecutor", Pool)
    monkeypatch.setattr(parallel, "cores", lambda: 64)
    runs = build_runs(parse_spec({"reference": {"freqs": [0.5, 1.0, 2.0]}, "systems": ["standard"]}))
    with pytest.raises(KeyboardInterrupt):
        parallel.execute(runs, jobs=1000)
    assert started == [len(runs)]  # 3 runs: 3 batches of one run, 3 processes (not 1000, not 64)


# --- --scheduler: a bad address and an unreachable scheduler, one line each -------------------

@pytest.mark.parametrize("address", ["not-an-address", "tcp://host", "http://127.0.0.1:8786", "127.0.0.1:99999",
                                     "tcp://:8786", "ucx://127.0.0.1:8786"])
def test_a_malformed_scheduler_address_is_refused_before_connecting(earlier: Path, address: str) -> None:
    start = time.monotonic()
    code, _, err = run_cli("sweep", str(earlier / "quick.yaml"), "--out", str(earlier / "o"), "--scheduler", address)
    assert code == 1
    assert err.strip() == (f"error: --scheduler: {address!r} is not a scheduler address; give tcp://HOST:PORT, "
                           "tls://HOST:PORT or HOST:PORT (e.g. tcp://10.0.0.5:8786)")
    assert time.monotonic() - start < EXIT_WITHIN
    assert not (earlier / "o").exists()


@pytest.mark.parametrize("address", ["tcp://10.0.0.5:8786", "tls://sched.example.org:8786", "localhost:8786",
                                     "tcp://[::1]:8786", "inproc://10.0.0.5/123/1"])
def test_scheduler_addresses_of_every_form_are_accepted(address: str) -> None:
    parallel.check_address(address)


_CONNECT = """
import sys
from nestedctl import parallel
from nestedctl.errors import NestedCtlError
from nestedctl.spec import build_runs, parse_spec

address = sys.argv[1]
if address == "not-an-address":  # what the address check refuses, handed to the client anyway
    parallel.check_address = lambda address: None
parallel.DASK_TIMEOUT = 1.0
runs = build_runs(parse_spec({"reference": {"freqs": [0.5]}, "systems": ["standard"]}))
try:
    parallel.execute(runs, scheduler=address)
except NestedCtlError as exc:
    print(exc, file=sys.stderr)
"""


@pytest.mark.parametrize("address", ["unreachable", "not-an-address"])
def test_a_failed_connection_gives_one_line_and_nothing_from_the_client(address: str) -> None:
    # the client that failed to connect is collected at exit: it must print nothing then
    pytest.importorskip("distributed")

    if address == "unreachable":
        with socket.socket() as s:  # a loopback port that nothing listens on
            s.bind(("127.0.0.1", 0))
            address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    done = subprocess.run([sys.executable, "-c", _CONNECT, address], capture_output=True, text=True,
                          timeout=EXIT_WITHIN + 20)
    assert done.returncode == 0
    if address == "not-an-address":  # refused at once: the client's own error, no timeout claimed (M07b)
        assert done.stderr.strip() == (f"--scheduler: cannot connect to a Dask scheduler at {address!r}: "
                                       "ValueError: missing port number in address 'not-an-address'")
    else:  # it did wait the whole timeout: said so, with the last error met (a refusal; or, on a loaded
        # machine, the attempt that the deadline cut short: dask's own TimeoutError)
        assert done.stderr.strip().startswith(tuple(
            f"--scheduler: no Dask scheduler answers at {address!r} within 1 s (last: {last}"
            for last in ("ConnectionRefusedError: ", "TimeoutError"))), done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


@pytest.mark.parametrize("delay", [0.2, 0.35], ids=lambda d: f"{d:g}s")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
def test_an_early_signal_is_one_line_too(tmp_path: Path, sig: signal.Signals, delay: float) -> None:
    """A signal during start-up (imports, option parsing) or the run: one line, 128 + signal, no traceback.

    Before the command body there is nothing to clean up, so the handler exits at once;
    without it a Ctrl-C during the imports printed a traceback and one during option parsing
    exited silently (Click's own handling).
    """
    (tmp_path / "s.yaml").write_text(QUICK)
    proc = subprocess.Popen([sys.executable, "-m", "nestedctl", "sweep", str(tmp_path / "s.yaml"), "--out",
                             str(tmp_path / "res"), "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        time.sleep(delay)
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended before the signal (exit {proc.returncode}): {proc.communicate()[1]}")
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=EXIT_WITHIN)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    lines = err.strip().splitlines()
    assert proc.returncode == 128 + sig.value, err
    assert len(lines) == 1 and lines[0].startswith(f"error: interrupted ({sig.name})"), err
    assert not (tmp_path / "res").exists() or (tmp_path / "res" / "runs.csv").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".res")] == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
def test_a_signal_before_the_command_exits_at_once_with_one_line(sig: signal.Signals) -> None:
    """The handler's start-up branch: no command running yet, so one line and 128 + signal, at once."""
    code = ("import os, signal, time\nfrom nestedctl import _signals\n_signals.install()\n"
            f"os.kill(os.getpid(), signal.{sig.name})\ntime.sleep(10)\nprint('not stopped')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=EXIT_WITHIN)
    assert proc.returncode == 128 + sig.value
    assert proc.stderr == f"error: interrupted ({sig.name}); nothing was written\n" and proc.stdout == ""
