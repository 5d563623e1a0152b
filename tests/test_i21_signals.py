"""Issue 21, signals and processes: SIGHUP, a main process killed outright, stdout that cannot be
written, a signal at the end of a command, --scheduler's connection errors, --jobs from a script
without the ``__main__`` guard.

The signal tests run the console entry point (``python -m nestedctl``) in its own session on a spec
that would compute for minutes, send the signal, and check the exit code (within a generous bound),
the one line, that no lock or staging folder is left beside the output, and that no process of the
session is left (workers, multiprocessing's resource tracker).
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from nestedctl import _signals, parallel
from nestedctl.errors import NestedCtlError
from nestedctl.spec import build_runs, parse_spec
from tests.conftest import LONG_SPEC, live_processes, wait_until_writing

ROOT = Path(__file__).resolve().parent.parent
LONG_TWO = LONG_SPEC.replace("freqs: [0.5]", "freqs: [0.5, 1.0]")
#: The long run with few records, for simulate (its time series stay small).
LONG_SIM = LONG_SPEC.replace("simulation: {duration: 1.0e+6}", "simulation: {duration: 1.0e+6, record_every: 1000000}")
EXIT_WITHIN = 10.0  # s, a generous bound on "stops within about 2 s"
GONE_WITHIN = 10.0  # s for every process of the session to be gone

needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
needs_two_cores = pytest.mark.skipif(parallel.cores() < 2, reason="--jobs 2 needs two cores")


def _session(sid: int) -> list[int]:
    return live_processes(3, sid)


def _wait_gone(sid: int) -> list[int]:
    deadline = time.monotonic() + GONE_WITHIN
    while _session(sid) and time.monotonic() < deadline:
        time.sleep(0.1)
    return _session(sid)


def _kill_session(sid: int) -> None:
    for pid in _session(sid):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


def _start(args: list[str], cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "nestedctl", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_workers(proc: subprocess.Popen[str], workers: int) -> None:
    """Until the main process's group holds the workers and the resource tracker as well."""
    deadline = time.monotonic() + 60
    while len(live_processes(2, proc.pid)) < workers + 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert len(live_processes(2, proc.pid)) >= workers + 2


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture
def specs(tmp_path: Path) -> Path:
    (tmp_path / "long.yaml").write_text(LONG_SPEC)
    (tmp_path / "long2.yaml").write_text(LONG_TWO)
    (tmp_path / "sim.yaml").write_text(LONG_SIM)
    return tmp_path


# --- SIGHUP: SIGTERM's twin for every command --------------------------------------------------

COMMANDS = {
    "sweep": ["sweep", "long.yaml", "--out", "res", "-q"],
    "sweep-jobs2": ["sweep", "long2.yaml", "--out", "res", "-q", "--jobs", "2"],
    "simulate": ["simulate", "sim.yaml", "--out", "res", "-q"],
    "fit": ["fit", "long.yaml", "--params", "plant.friction.Fs", "--compare", "table2", "--force", "--out", "res",
            "-q"],
    "fit-friction": ["fit-friction", "long.yaml", "--compare", "table2", "--force", "--out", "res", "-q"],
}


#: (command, to the process group): the group for the sweeps (the commands share the handling)
CASES = [(c, False) for c in COMMANDS] + [("sweep", True), ("sweep-jobs2", True)]


@needs_proc
@pytest.mark.parametrize(("command", "to_group"), CASES, ids=[f"{c}-{'group' if g else 'main'}" for c, g in CASES])
def test_sighup_stops_every_command_with_one_line_and_129(specs: Path, command: str, to_group: bool) -> None:
    if command == "sweep-jobs2" and parallel.cores() < 2:
        pytest.skip("--jobs 2 needs two cores")
    proc = _start(COMMANDS[command], specs)
    try:
        if command == "sweep-jobs2":
            _wait_workers(proc, 2)
        wait_until_writing(specs / "res", proc)
        assert proc.poll() is None, proc.communicate()
        if to_group:
            os.killpg(proc.pid, signal.SIGHUP)
        else:
            os.kill(proc.pid, signal.SIGHUP)
        _, err = proc.communicate(timeout=EXIT_WITHIN)
    finally:
        _kill_session(proc.pid)
        proc.wait()
    assert proc.returncode == 128 + signal.SIGHUP, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: interrupted (SIGHUP); nothing was written"), err
    assert _wait_gone(proc.pid) == []  # workers, the resource tracker: all gone
    assert _leftovers(specs) == []  # no .res.lock, no .res.partial-*
    assert not (specs / "res").exists()


_HUP = textwrap.dedent("""
    import importlib, os, signal, sys, time
    module, name = sys.argv[1].rsplit(".", 1)

    def hang_up(*args, **kwargs):  # the terminal closes while the command works
        os.kill(os.getpid(), signal.SIGHUP)
        time.sleep(10)
        raise AssertionError("not interrupted")

    setattr(importlib.import_module(module), name, hang_up)
    sys.argv = ["nestedctl", *sys.argv[2:]]
    from nestedctl.__main__ import main
    main()
""")
#: The commands too quick to time a signal into from outside: the hang-up sent from within their work.
QUICK = {
    "evaluate": ("nestedctl.evaluate.read_log", ["evaluate", "LOG", "--config", "configs/table2.yaml", "--system",
                                                 "standard", "--out", "OUT"]),
    "export": ("nestedctl.export.write_export", ["export", "--system", "standard", "--sample-period", "0.001",
                                                 "--out", "OUT"]),
    "validate": ("nestedctl.spec.iter_runs", ["validate", "configs/table2.yaml"]),
}


@pytest.mark.parametrize("command", list(QUICK))
def test_sighup_while_a_quick_command_works(tmp_path: Path, command: str) -> None:
    hook, args = QUICK[command]
    (tmp_path / "log.csv").write_text("t_s,r_m,y_m\n0,0,0\n")
    args = [str(tmp_path / "log.csv") if a == "LOG" else str(tmp_path / "out") if a == "OUT" else a for a in args]
    done = subprocess.run([sys.executable, "-c", _HUP, hook, *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert done.returncode == 129
    assert done.stderr.startswith("error: interrupted (SIGHUP); nothing was written") and \
        done.stderr.count("\n") == 1, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv"]  # no lock, no staging, no output


# --- a main process killed outright: its workers go with it ------------------------------------

@needs_proc
@needs_two_cores
def test_workers_end_when_the_main_process_is_killed(specs: Path) -> None:
    proc = _start(COMMANDS["sweep-jobs2"], specs)
    try:
        _wait_workers(proc, 2)
        time.sleep(1.0)
        others = [p for p in _session(proc.pid) if p != proc.pid]
        assert len(others) >= 3  # two workers and the resource tracker at least
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=EXIT_WITHIN)
        left = _wait_gone(proc.pid)
    finally:
        _kill_session(proc.pid)
        proc.communicate()
    assert left == []


_CHILD = textwrap.dedent("""
    import os, sys, time
    from nestedctl import _signals
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:
        _signals.die_with_parent(parent, sys.argv[1] == "main-thread")
        time.sleep(120)
        os._exit(0)
    print(pid, flush=True)
    time.sleep(120)
""")


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state == "Z"


@needs_proc
@pytest.mark.parametrize("how", ["main-thread", "other-thread"], ids=["pdeathsig", "parent-watch"])
def test_a_worker_dies_with_its_parent(how: str) -> None:
    """On Linux the kernel's PR_SET_PDEATHSIG; where the parent's thread that started it is not its main
    thread (or elsewhere), a thread watching the parent."""
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, how], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        child = int(proc.stdout.readline())
        time.sleep(0.3)
        assert not _gone(child)
        proc.kill()
        proc.wait()
        deadline = time.monotonic() + GONE_WITHIN
        while not _gone(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _gone(child)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_worker_whose_parent_already_went_ends_at_once() -> None:
    """The race before prctl: the parent it was told of is not its parent any more."""
    done = subprocess.run([sys.executable, "-c", "from nestedctl import _signals\n_signals.die_with_parent(1)\n"
                           "print('still running')"], capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout) == (1, "")


# --- stdout full, closed, or a reader gone -----------------------------------------------------

def _closed_stdout(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["sh", "-c", 'exec "$0" "$@" >&-', sys.executable, "-m", "nestedctl", *args],
                          stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=120)


@pytest.mark.parametrize("command", ["sweep", "design"])
def test_stdout_on_a_full_device_is_one_line_and_exit_1(tmp_path: Path, command: str) -> None:
    args = ["sweep", "configs/table2.yaml", "--out", str(tmp_path / "p11")] if command == "sweep" else ["design"]
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, "-m", "nestedctl", *args], stdout=full, stderr=subprocess.PIPE,
                              text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 1
    assert done.stderr == ("error: stdout: cannot write the command's output: No space left on device (what it "
                           "prints is lost; the files it writes, if any, are written)\n")
    if command == "sweep":
        assert (tmp_path / "p11" / "runs.csv").exists() and _leftovers(tmp_path) == []


@pytest.mark.parametrize("command", ["design", "validate", "sweep"])
def test_stdout_closed_exits_quietly(tmp_path: Path, command: str) -> None:
    args = {"design": ["design"], "validate": ["validate", "configs/table2.yaml"],
            "sweep": ["sweep", "configs/table2.yaml", "--out", str(tmp_path / "p12")]}[command]
    done = _closed_stdout(*args)
    assert (done.returncode, done.stderr) == (0, "")
    if command == "sweep":
        assert (tmp_path / "p12" / "runs.csv").exists() and _leftovers(tmp_path) == []


def test_a_reader_that_stops_early_is_no_failure() -> None:
    """``validate | head -1``: exit 0 whether or not the reader went before the output was written (the
    status must not depend on when it went), and nothing on stderr. Both cases: a pipe whose reader
    is gone before the command writes (the write fails), and one that reads a line and goes."""
    r, w = os.pipe()
    os.close(r)
    try:
        gone = subprocess.run([sys.executable, "-m", "nestedctl", "validate", "configs/table2.yaml"], stdout=w,
                              stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=120)
    finally:
        os.close(w)
    assert (gone.returncode, gone.stderr) == (0, "")
    proc = subprocess.Popen([sys.executable, "-m", "nestedctl", "validate", "configs/table2.yaml"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    assert proc.stdout is not None and proc.stderr is not None
    assert "valid" in proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read()
    assert (proc.wait(timeout=120), err) == (0, "")


# --- a signal at the end of a command: no lock left, one line ----------------------------------

_EXPORT = textwrap.dedent("""
    import os, signal, sys, time
    import typer
    import nestedctl.export
    from nestedctl import _signals
    from nestedctl.errors import NestedCtlError

    real_echo = typer.echo
    case = sys.argv[2]

    def write_export(*args, **kwargs):
        if case == "finished":  # the command fails: its error line is written after its body
            raise NestedCtlError("boom")
        os.kill(os.getpid(), signal.SIGINT)  # the first Ctrl-C, in the body
        time.sleep(10)
        raise AssertionError("not interrupted")

    def echo(message=None, *args, **kwargs):
        text = str(message)
        if case == "finished" and text.startswith("error: boom") and _signals.phase == "finished":
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C while the error line is written
            time.sleep(10)
        if case == "twice" and text.startswith("error: interrupted"):
            os.kill(os.getpid(), signal.SIGINT)  # a second Ctrl-C while the first one's line is written
            time.sleep(0.3)
        real_echo(message, *args, **kwargs)

    nestedctl.export.write_export = write_export
    typer.echo = echo
    sys.argv = ["nestedctl", "export", "--system", "standard", "--sample-period", "0.001", "--out", sys.argv[1]]
    from nestedctl.__main__ import main
    main()
""")


@pytest.mark.parametrize("case", ["finished", "twice"])
def test_a_signal_at_the_end_of_a_command_leaves_no_lock_and_one_line(tmp_path: Path, case: str) -> None:
    """The audit's S-evaluate-sparse450M-SIGINT-10s (a signal after the body: the lock was left) and
    S-evaluate-5M-double-SIGINT (a second Ctrl-C 50 ms later: a second line, and the lock left)."""
    done = subprocess.run([sys.executable, "-c", _EXPORT, str(tmp_path / "e10"), case], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 130
    if case == "finished":
        assert done.stderr == "error: interrupted (SIGINT) after the command had finished\n"
    else:
        assert done.stderr == "error: interrupted (SIGINT); nothing was written (earlier results are untouched)\n"
    assert _leftovers(tmp_path) == [] and not (tmp_path / "e10").exists()


def test_a_signal_while_the_lock_is_taken_or_released_waits_for_its_end() -> None:
    code = ("import os, signal\nfrom nestedctl import _signals\n_signals.install()\n"
            "with _signals.running():\n"
            "    try:\n"
            "        with _signals.held():\n"
            "            os.kill(os.getpid(), signal.SIGHUP)\n"
            "            print('held to the end', flush=True)\n"
            "    except KeyboardInterrupt:\n"
            "        print('then interrupted', flush=True)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout, done.stderr) == (0, "held to the end\nthen interrupted\n", "")


def test_the_first_signal_is_named_and_later_ones_ignored() -> None:
    code = ("import os, signal, time\nfrom nestedctl import _signals\n_signals.install()\n"
            "with _signals.running():\n"
            "    try:\n"
            "        os.kill(os.getpid(), signal.SIGHUP)\n"
            "        time.sleep(10)\n"
            "    except KeyboardInterrupt:\n"
            "        os.kill(os.getpid(), signal.SIGTERM)  # while stopping: noted, ignored\n"
            "        time.sleep(0.2)\n"
            "        print(_signals.received, flush=True)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout, done.stderr) == (0, f"[{signal.SIGHUP.value}, {signal.SIGTERM.value}]\n",
                                                          "")
    assert _signals.STOPS[-1] == signal.SIGHUP


# --- --scheduler: the real connection error, a timeout only when it timed out (M07b) -----------

@pytest.mark.parametrize(("error", "said"), [
    (OSError(101, "Network is unreachable"), "OSError: [Errno 101] Network is unreachable"),
    (MemoryError(), "MemoryError"),
])
def test_a_connection_that_fails_at_once_names_its_error(monkeypatch: pytest.MonkeyPatch, error: Exception,
                                                          said: str) -> None:
    distributed = pytest.importorskip("distributed")

    def refuse(self: object, *args: object, **kwargs: object) -> None:
        raise error

    monkeypatch.setattr(distributed.Client, "__init__", refuse)

    runs = build_runs(parse_spec({"reference": {"freqs": [0.5]}, "systems": ["standard"]}))
    with pytest.raises(NestedCtlError) as caught:
        parallel.execute(runs, scheduler="tcp://10.255.255.1:8786")  # never connected to: the client is mocked
    assert str(caught.value) == f"--scheduler: cannot connect to a Dask scheduler at 'tcp://10.255.255.1:8786': {said}"


def test_a_timeout_is_claimed_only_after_waiting_for_it() -> None:
    exc = OSError("Timed out trying to connect to tcp://127.0.0.1:1 after 5 s")
    exc.__cause__ = OSError("in <distributed.comm.tcp.TCPConnector object at 0x1>: ConnectionRefusedError: "
                            "[Errno 111] Connection refused")
    assert parallel._connect_error("tcp://127.0.0.1:1", exc, parallel.DASK_TIMEOUT) == (
        "--scheduler: no Dask scheduler answers at 'tcp://127.0.0.1:1' within 5 s (last: ConnectionRefusedError: "
        "[Errno 111] Connection refused)")
    assert parallel._connect_error("tcp://127.0.0.1:1", exc, 1.2).startswith(
        "--scheduler: cannot connect to a Dask scheduler at 'tcp://127.0.0.1:1': ConnectionRefusedError")


def test_a_closed_loopback_port_from_the_command_line(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    with socket.socket() as s:  # a loopback port that nothing listens on
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    done = subprocess.run([sys.executable, "-m", "nestedctl", "sweep", "configs/table2.yaml", "--out",
                           str(tmp_path / "o"), "--scheduler", address], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert done.returncode == 1
    first = done.stderr.splitlines()[0]
    # dask retries a refused connection until its timeout; on a loaded machine the first attempt may
    # end the wait early, and the line then names the error without claiming a timeout
    assert first.startswith((f"error: --scheduler: no Dask scheduler answers at {address!r} within 5 s (last: "
                             "ConnectionRefusedError",
                             f"error: --scheduler: no Dask scheduler answers at {address!r} within 5 s (last: "
                             "TimeoutError",  # the last attempt cut short by the deadline (a loaded machine)
                             f"error: --scheduler: cannot connect to a Dask scheduler at {address!r}: "
                             "ConnectionRefusedError")), done.stderr
    assert "MemoryError" not in done.stderr and _leftovers(tmp_path) == []


# --- --jobs from a script without the __main__ guard (L38) -------------------------------------

_SCRIPT = """import nestedctl
spec = {"reference": {"freqs": [0.5, 1.0]}, "systems": ["standard"]}
"""
SCRIPTS = {
    "unguarded": _SCRIPT + "runs = nestedctl.sweep(spec, jobs=2)\nprint(len(runs))\n",
    "guarded": _SCRIPT + "def main():\n    print(len(nestedctl.sweep(spec, jobs=2)))\n\n\n"
                         "if __name__ == '__main__':\n    main()\n",
    # a test of __name__ that the source check takes for a guard, but which lets the workers in: they
    # see that they are starting, end quietly, and the main process says why
    "looks-guarded": _SCRIPT + "if __name__ != 'anything':\n    print(len(nestedctl.sweep(spec, jobs=2)))\n",
}


@needs_two_cores
@pytest.mark.parametrize("script", list(SCRIPTS))
def test_a_script_without_the_main_guard_is_told_what_it_needs(tmp_path: Path, script: str) -> None:
    (tmp_path / f"{script}.py").write_text(SCRIPTS[script])
    done = subprocess.run([sys.executable, f"{script}.py"], capture_output=True, text=True, cwd=tmp_path,
                          timeout=120)
    if script == "guarded":
        assert (done.returncode, done.stdout, done.stderr) == (0, "2\n", "")
        return
    assert done.returncode == 1 and done.stdout == ""
    last = done.stderr.strip().splitlines()[-1]
    where = "the script unguarded.py (line 3)" if script == "unguarded" else "the main script"
    assert last == (f"nestedctl.parallel.ExecutorError: --jobs: {where} calls nestedctl with jobs > 1 from its "
                    "top-level code, outside 'if __name__ == \"__main__\":'; the worker processes start by running "
                    "the main script again (Python's 'spawn'), and there they cannot start workers of their own: "
                    "put that code under the guard, or use jobs=1")
    assert "RuntimeError" not in done.stderr and "bootstrapping" not in done.stderr  # nothing from the workers
