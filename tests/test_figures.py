"""The figures' drawing (nestedctl.figures): a chart drawn by the worker process is the PNG drawn here;
a worker that fails or is stopped leaves the drawing to this process; the worker started early by the
console entry point is taken by the sweep or stopped; an interrupted sweep leaves no worker behind."""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import nestedctl.figures as figures
from nestedctl.figures import FONT_CACHE_NOTE, Chart, Plotter, draw, font_cache_missing
from tests.conftest import LONG_SPEC, live_processes, wait_until_writing

ROOT = Path(__file__).resolve().parent.parent


def _chart() -> Chart:
    chart = Chart("Reference frequency (Hz)", "Figure of merit F (%)", "test: figure of merit")
    chart.plot([0.2, 0.5, 1.0], [99.0, 97.5, 93.0], "o-", color="C0", label="standard", lw=1.3, ms=4)
    chart.plot([0.2, 0.5, 1.0], [99.2, 97.0, 94.0], "x", color="C0", ms=7, mew=1.5)
    chart.axhline(95.0, color="k", ls=":", lw=1, label="95 % threshold")
    chart.axvline(0.5, color="k", lw=0.5)
    return chart


def _worker(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "nestedctl.figures", *args], stdin=subprocess.PIPE,
                            process_group=0)


def test_the_worker_draws_the_same_png_and_notes_a_missing_font_cache(tmp_path: Path) -> None:
    here, there = tmp_path / "here.png", tmp_path / "there.png"
    draw(_chart(), here)
    env = {**os.environ, "MPLCONFIGDIR": str(tmp_path / "mpl")}  # no font cache yet
    proc = subprocess.run([sys.executable, "-m", "nestedctl.figures"], input=pickle.dumps((_chart(), there)),
                          capture_output=True, env=env, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.decode().splitlines() == [FONT_CACHE_NOTE]
    assert there.read_bytes() == here.read_bytes()
    assert list((tmp_path / "mpl").glob("fontlist-v*.json"))  # the worker built it there


def test_the_worker_ends_silently_when_stdin_closes(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "nestedctl.figures", "--quiet"], input=b"", capture_output=True,
                          timeout=120, check=False, cwd=tmp_path)
    assert (proc.returncode, proc.stderr, list(tmp_path.iterdir())) == (0, b"", [])


def test_a_worker_cut_off_mid_chart_exits_1(tmp_path: Path) -> None:
    data = pickle.dumps((_chart(), tmp_path / "a.png"))
    proc = subprocess.run([sys.executable, "-m", "nestedctl.figures", "--quiet"], input=data[:-5],
                          capture_output=True, timeout=120, check=False)
    assert (proc.returncode, proc.stderr) == (1, b"")
    assert not (tmp_path / "a.png").exists()


def test_a_worker_that_cannot_write_exits_1_and_this_process_raises_the_error(tmp_path: Path) -> None:
    missing = tmp_path / "no-such-folder" / "a.png"
    plotter = Plotter(_worker("--quiet"))
    plotter.draw(_chart(), missing)
    with pytest.raises(FileNotFoundError):  # drawn here again: the error the user sees (an OutputError in a sweep)
        plotter.finish()
    assert plotter.worker is None


def test_a_failed_worker_leaves_the_charts_to_this_process(tmp_path: Path) -> None:
    failing = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.buffer.read(); sys.exit(1)"],
                               stdin=subprocess.PIPE)
    plotter = Plotter(failing)
    plotter.draw(_chart(), tmp_path / "a.png")
    assert not (tmp_path / "a.png").exists()  # queued for the worker
    plotter.finish()
    draw(_chart(), tmp_path / "b.png")
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    assert failing.returncode == 1 and plotter.worker is None


def test_close_stops_a_busy_worker_at_once(tmp_path: Path) -> None:
    busy = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], stdin=subprocess.PIPE)
    plotter = Plotter(busy)
    plotter.draw(_chart(), tmp_path / "a.png")
    started = time.monotonic()
    plotter.close()
    assert time.monotonic() - started < 5
    assert busy.returncode is not None and busy.returncode != 0
    assert not (tmp_path / "a.png").exists()


def test_pending_stops_the_worker_on_an_error(tmp_path: Path) -> None:
    busy = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], stdin=subprocess.PIPE)
    plotter = Plotter(busy)
    with pytest.raises(KeyboardInterrupt), plotter.pending():
        plotter.draw(_chart(), tmp_path / "a.png")
        raise KeyboardInterrupt
    assert busy.returncode is not None and plotter.worker is None


def _wait_gone(field: int, value: int, within: float = 10.0) -> list[int]:
    deadline = time.monotonic() + within  # a killed process of another parent is reaped by init
    while live_processes(field, value) and time.monotonic() < deadline:
        time.sleep(0.05)
    return live_processes(field, value)


needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")


@needs_proc
def test_close_stops_the_worker_and_its_figure_processes(tmp_path: Path) -> None:
    worker = _worker("--quiet")
    plotter = Plotter(worker)
    slow = Chart("x", "y", "a slow chart")
    slow.plot(range(400_000), [float(i % 7) for i in range(400_000)], "o-", ms=1)  # a second or so to draw
    plotter.draw(slow, tmp_path / "slow.png")
    deadline = time.monotonic() + 60
    while len(live_processes(2, worker.pid)) < 2 and time.monotonic() < deadline:  # the worker and the figure's process
        time.sleep(0.01)
    assert len(live_processes(2, worker.pid)) >= 2
    plotter.close()
    assert worker.returncode is not None
    assert _wait_gone(2, worker.pid) == []
    assert not (tmp_path / "slow.png").exists()


def test_the_worker_draws_each_chart(tmp_path: Path) -> None:
    worker = _worker("--quiet")
    plotter = Plotter(worker)
    for i in range(3):
        plotter.draw(_chart(), tmp_path / f"{i}.png")
    plotter.finish()
    draw(_chart(), tmp_path / "here.png")
    assert worker.returncode == 0
    assert {(tmp_path / f"{i}.png").read_bytes() for i in range(3)} == {(tmp_path / "here.png").read_bytes()}


def test_font_cache_missing_looks_in_mplconfigdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MPLCONFIGDIR", str(tmp_path))
    assert font_cache_missing()
    (tmp_path / "fontlist-v390.json").write_text("{}")
    assert not font_cache_missing()
    monkeypatch.delenv("MPLCONFIGDIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert font_cache_missing()
    (tmp_path / "xdg" / "matplotlib").mkdir(parents=True)
    (tmp_path / "xdg" / "matplotlib" / "fontlist-v390.json").write_text("{}")
    assert not font_cache_missing()


def test_a_chart_draws_only_lines(tmp_path: Path) -> None:
    chart = _chart()
    chart.artists.append(("imshow", ([[1.0]],), {}))
    with pytest.raises(ValueError, match="a chart draws plot, axhline, axvline, bar, text, not 'imshow'"):
        draw(chart, tmp_path / "a.png")
    assert not (tmp_path / "a.png").exists()


@pytest.mark.parametrize(("cores", "env", "worth"),
                         [(2, None, True), (1, None, False), (4, None, True), (1, "worker", True), (2, "here", False),
                          (2, "auto", True)],
                         ids=["two", "one-core", "four", "forced", "here", "auto"])
def test_a_worker_where_two_cores_are_there(monkeypatch: pytest.MonkeyPatch, cores: int, env: str | None,
                                            worth: bool) -> None:
    monkeypatch.delitem(sys.modules, "matplotlib.figure", raising=False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(cores)))
    monkeypatch.setattr(os, "getloadavg", lambda: (1.9, 1.9, 1.9))  # a busy machine: a worker all the same
    if env is None:
        monkeypatch.delenv(figures.ENV, raising=False)
    else:
        monkeypatch.setenv(figures.ENV, env)
    assert figures._worth_a_worker() is worth
    monkeypatch.setitem(sys.modules, "matplotlib.figure", sys)  # matplotlib already here: drawn here
    assert figures._worth_a_worker() is False


@pytest.mark.parametrize(("argv", "started"),
                         [(["nestedctl", "sweep", "x.yaml"], True), (["nestedctl", "sweep", "x.yaml", "-q"], True),
                          (["nestedctl", "simulate", "x.yaml"], False), (["nestedctl", "sweep", "--help"], False),
                          (["nestedctl"], False)], ids=["sweep", "quiet", "simulate", "help", "bare"])
def test_start_early_only_for_a_sweep(monkeypatch: pytest.MonkeyPatch, argv: list[str], started: bool) -> None:
    spawned: list[bool] = []
    monkeypatch.setattr(figures, "_worth_a_worker", lambda: True)
    monkeypatch.setattr(figures, "_start", lambda quiet: spawned.append(quiet) or None)
    figures.start_early(argv)
    assert spawned == ([("-q" in argv)] if started else [])


def test_the_sweep_takes_the_early_worker_and_a_command_that_does_not_is_stopped(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(figures, "_worth_a_worker", lambda: True)  # matplotlib is imported in this process
    try:
        figures.start_early(["nestedctl", "sweep", "x.yaml", "-q"])
        early = figures._early
        assert early is not None
        with figures.plotter(quiet=True) as plots:
            assert plots.worker is early and figures._early is None
            plots.draw(_chart(), tmp_path / "a.png")
            plots.finish()
        assert early.returncode == 0 and (tmp_path / "a.png").exists()
        figures.start_early(["nestedctl", "sweep", "x.yaml", "-q"])  # not taken: stopped
        untaken = figures._early
        assert untaken is not None
        figures.stop_early()
        assert untaken.returncode is not None and figures._early is None
    finally:
        figures.stop_early()


@needs_proc
def test_an_interrupt_before_the_command_stops_the_early_worker(tmp_path: Path) -> None:
    script = ("import os, signal, sys, time\n"
              "from nestedctl import _signals, figures\n"
              "_signals.install()\n"
              "_signals.before_exit.append(figures.stop_early)\n"
              "figures.start_early(['nestedctl', 'sweep', 'x.yaml'])\n"
              "def blocked(pid):  # SIGINT and SIGTERM bits of the process's blocked-signal mask\n"
              "    with open(f'/proc/{pid}/status') as f:\n"
              "        return int(next(l for l in f if l.startswith('SigBlk')).split()[1], 16) & 0x4002\n"
              "pid = figures._early.pid\n"
              "deadline = time.monotonic() + 20  # the worker unblocks what start_early held back\n"
              "while blocked(pid) and time.monotonic() < deadline:\n"
              "    time.sleep(0.01)\n"
              "print(pid, blocked(os.getpid()), blocked(pid), flush=True)\n"
              "os.kill(os.getpid(), signal.SIGINT)\n"
              "time.sleep(30)\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=False,
                          env={**os.environ, figures.ENV: "worker"})
    assert proc.returncode == 130
    assert proc.stderr == "error: interrupted (SIGINT); nothing was written\n"
    pid, main_mask, worker_mask = (int(x) for x in proc.stdout.split())
    assert (main_mask, worker_mask) == (0, 0)  # neither keeps Ctrl-C or SIGTERM blocked
    assert _wait_gone(2, pid) == []  # the worker's process group


SMALL = """
name: small
plant:
  friction: {model: stribeck}
reference: {freqs: [0.5, 1.0]}
systems: [standard, nested-observer]
"""

def _sweep(spec: Path, out: Path, mode: str, **kwargs: object) -> subprocess.Popen[str]:
    """``nestedctl sweep`` through the console entry point's module (the worker started early)."""
    return subprocess.Popen([sys.executable, "-m", "nestedctl", "sweep", str(spec), "--out", str(out), "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env={**os.environ, figures.ENV: mode}, **kwargs)  # type: ignore[call-overload]


def test_a_sweep_writes_the_same_figures_by_the_worker_as_here(tmp_path: Path) -> None:
    (tmp_path / "small.yaml").write_text(SMALL)
    for mode in ("worker", "here"):
        proc = _sweep(tmp_path / "small.yaml", tmp_path / mode, mode)
        _, err = proc.communicate(timeout=120)
        assert (proc.returncode, err) == (0, "")
    for name in ("merit.png", "peak_error.png", "runs.csv", "table.csv"):
        assert (tmp_path / "worker" / name).read_bytes() == (tmp_path / "here" / name).read_bytes(), name


@needs_proc
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_sweep_leaves_no_worker(tmp_path: Path, sig: signal.Signals) -> None:
    (tmp_path / "long.yaml").write_text(LONG_SPEC)
    proc = _sweep(tmp_path / "long.yaml", tmp_path / "out", "worker", start_new_session=True)
    try:
        deadline = time.monotonic() + 60  # the sweep and its figures' worker (its own process group)
        while len(live_processes(3, proc.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(live_processes(3, proc.pid)) >= 2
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
    assert _wait_gone(3, proc.pid) == []  # the session: the worker too
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.yaml"]


def test_the_worker_skips_the_property_tables_and_draws_the_same_png(tmp_path: Path) -> None:
    script = textwrap.dedent("""
        import sys
        from pathlib import Path
        from nestedctl import figures
        if sys.argv[1] == "skip":
            figures._skip_property_docs()
        from matplotlib.lines import Line2D
        chart = figures.Chart("x", "y", "t")
        chart.plot([0.0, 1.0, 2.0], [1.0, 3.0, 2.0], "o-", color="C0", label="a")
        chart.axhline(2.0, color="k", ls=":", label="b")
        figures.draw(chart, Path(sys.argv[2]))
        print("Properties:" in (Line2D.set.__doc__ or ""))
    """)
    shown = {}
    for how in ("skip", "full"):
        done = subprocess.run([sys.executable, "-c", script, how, str(tmp_path / f"{how}.png")], capture_output=True,
                              text=True, cwd=ROOT, check=True)
        shown[how] = done.stdout.strip()
    assert shown == {"skip": "False", "full": "True"}
    assert (tmp_path / "skip.png").read_bytes() == (tmp_path / "full.png").read_bytes()
