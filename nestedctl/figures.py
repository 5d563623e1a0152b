"""Drawing the PNGs: matplotlib's ``Figure`` on the Agg canvas (no pyplot, no backend machinery),
here or in a worker process that imports matplotlib beside the sweep's own imports.

Importing matplotlib takes 0.45-0.65 s on the 2-core machine and drawing a figure 0.12-0.2 s: a
warm ``nestedctl sweep configs/table2.yaml`` spent half its time there (the 24 runs take 0.05 s).
So the console entry point starts the worker (:func:`start_early`, ``python -m nestedctl.figures``)
for a sweep before its own slow imports, and the sweep's :class:`Plotter` (:func:`plotter`) takes
it: the worker imports matplotlib on the second core meanwhile, then draws each :class:`Chart`
record as it is sent, each in a process forked for it (the Table II sweep's two figures side by
side, while the sweep writes its tables), and the sweep waits for it before its results folder is
moved into place. Where no worker is worth it (matplotlib already imported, one core) or one
cannot start or fails, the charts are drawn in this process, and a failure there is
the error the user sees. The worker runs in its own process group: stopping the Plotter stops the
worker and its figures' processes at once (an error or an interrupt of the command).

Only the standard library is imported at the top of this module (the worker's start must not
wait for numpy or pandas); matplotlib is imported on the first drawing.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import subprocess
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Resolution of every PNG (dots per inch).
DPI = 110
#: At most this long for the worker to finish its figures once it has them (seconds); then here.
WORKER_TIMEOUT = 120.0
#: ``NESTEDCTL_FIGURES=here`` draws every figure in the command's own process (no worker);
#: ``worker`` starts one even on one core (benchmarks); unset or ``auto``: a worker where
#: :func:`_worth_a_worker`.
ENV = "NESTEDCTL_FIGURES"


def subplots(*args: Any, figsize: tuple[float, float] | None = None, **kwargs: Any) -> tuple[Any, Any]:
    """pyplot's ``subplots`` on matplotlib's Figure and Agg canvas: importing pyplot (its backend machinery)
    costs about half a second of every command that draws; the PNGs are the same."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(*args, **kwargs)


def save_figure(fig: Any, path: Path, rect: tuple[float, float, float, float] | None = None) -> None:
    """Lay ``fig`` out tightly and write it as a PNG (:data:`DPI`).

    ``tight_layout`` leaves a placeholder layout engine on the figure, which makes ``savefig`` draw
    the whole figure once more, without output, before drawing it for the PNG; the engine is dropped
    first (the subplot positions are set by then): the same pixels, in half the drawing time."""
    if rect is None:
        fig.tight_layout()
    else:
        fig.tight_layout(rect=rect)
    fig.set_layout_engine(None)
    fig.savefig(path, dpi=DPI)


#: Each system's look in every figure: a colour, a marker and a width of its own, the later systems
#: (drawn on top) thinner, with smaller markers and the nested-reduced dashed, so that lines which
#: coincide (the nested variants often do) stay visible one inside the other.
SYSTEM_STYLES: dict[str, dict[str, Any]] = {
    "standard": {"color": "C0", "ls": "-", "lw": 1.4, "marker": "o", "ms": 4.5},
    "nested-measured": {"color": "C1", "ls": "-", "lw": 3.8, "marker": "s", "ms": 8.5, "mfc": "none", "mew": 1.3},
    "nested-observer": {"color": "C2", "ls": "-", "lw": 2.2, "marker": "o", "ms": 6.0, "mfc": "none", "mew": 1.3},
    "nested-reduced": {"color": "C3", "ls": "--", "lw": 1.1, "marker": "o", "ms": 3.0},
}
_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "<", ">", "*")
#: Colours after the ten of matplotlib's cycle (C0-C9): the light halves of its tab20 map.
_LIGHT = ("#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#c7c7c7", "#dbdb8d",
          "#9edae5")


def system_style(system: str, i: int = 0, n: int = 1) -> dict[str, Any]:
    """The look of ``system``'s line (:data:`SYSTEM_STYLES`), or of the ``i``-th of ``n`` other lines
    (:func:`layered`)."""
    return dict(SYSTEM_STYLES[system]) if system in SYSTEM_STYLES else layered(i, n)


def layered(i: int, n: int) -> dict[str, Any]:
    """The look of the ``i``-th of ``n`` lines: its own colour (C0-C9, then 10 lighter ones; recycled only
    beyond 20 lines, which the sweeps never draw) and marker, the earlier lines wider with larger open
    markers, so that the later ones, drawn on top, leave them visible where they coincide."""
    colour = f"C{i}" if i < 10 else _LIGHT[(i - 10) % len(_LIGHT)]
    share = (n - 1 - i) / max(n - 1, 1)
    return {"color": colour, "ls": "-", "lw": round(1.1 + 2.4 * share, 3), "marker": _MARKERS[i % len(_MARKERS)],
            "ms": round(3.5 + 5.0 * share, 3), "mfc": "none" if i < n - 1 else None, "mew": 1.2}


#: The Axes methods a :class:`Chart` draws.
_METHODS = ("plot", "axhline", "axvline", "bar", "text")


@dataclass
class Chart:
    """A one-axes figure as plain data (lists of floats and strings), so that it pickles small and
    draws without pandas: lines and markers, bars, reference lines, text, labels, an optional legend.

    The legend is drawn outside the axes, on their right (``legend_loc`` ``"outside"``), so that it
    covers no data; any other value is a ``loc`` of matplotlib's legend. ``xticks`` (positions and
    labels), ``ylim`` (either end None: matplotlib's) and ``xscale`` are applied when given."""

    xlabel: str
    ylabel: str
    title: str
    size: tuple[float, float] = (7.0, 4.5)
    legend: bool = True
    #: ``(Axes method, positional arguments, keyword arguments)``, drawn in this order (the legend's)
    artists: list[tuple[str, tuple[Any, ...], dict[str, Any]]] = field(default_factory=list)
    legend_loc: str = "outside"
    xticks: tuple[list[float], list[str]] | None = None
    ylim: tuple[float | None, float | None] | None = None
    xscale: str | None = None

    def plot(self, x: Iterable[Any], y: Iterable[Any], fmt: str = "-", **kwargs: Any) -> None:
        """Like ``Axes.plot(x, y, fmt, **kwargs)`` (no ``fmt`` when it is empty: the style in ``kwargs``)."""
        xy = ([float(v) for v in x], [float(v) for v in y])
        self.artists.append(("plot", (*xy, fmt) if fmt else xy, kwargs))

    def bar(self, x: Iterable[Any], height: Iterable[Any], **kwargs: Any) -> None:
        """Like ``Axes.bar(x, height, **kwargs)``."""
        self.artists.append(("bar", ([float(v) for v in x], [float(v) for v in height]), kwargs))

    def text(self, x: float, y: float, s: str, **kwargs: Any) -> None:
        """Like ``Axes.text(x, y, s, **kwargs)``."""
        self.artists.append(("text", (float(x), float(y), str(s)), kwargs))

    def axhline(self, y: float, **kwargs: Any) -> None:
        self.artists.append(("axhline", (float(y),), kwargs))

    def axvline(self, x: float, **kwargs: Any) -> None:
        self.artists.append(("axvline", (float(x),), kwargs))


@dataclass
class Charts:
    """Charts side by side in one figure (a row of panels), under one title; each panel's legend as
    the panel says (typically the last panel's only, outside on its right)."""

    title: str
    panels: list[Chart]
    size: tuple[float, float] = (12.0, 4.5)
    sharey: bool = True


def _draw_on(ax: Any, chart: Chart, title_size: float = 10) -> None:
    for method, args, kwargs in chart.artists:
        getattr(ax, method)(*args, **kwargs)
    ax.set_xlabel(chart.xlabel)
    ax.set_ylabel(chart.ylabel)
    ax.set_title(chart.title, fontsize=title_size)
    ax.grid(True, lw=0.3)
    ax.set_axisbelow(True)  # the grid behind bars too
    if chart.xscale is not None:
        ax.set_xscale(chart.xscale)
    if chart.xticks is not None:
        ax.set_xticks(chart.xticks[0], chart.xticks[1])
    if chart.ylim is not None:
        ax.set_ylim(*chart.ylim)
    if chart.legend:
        if chart.legend_loc == "outside":
            ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
        else:
            ax.legend(fontsize=8, loc=chart.legend_loc)


def draw(chart: Chart | Charts, path: Path) -> None:
    """Draw ``chart`` (one axes, or a row of them) into the PNG file ``path``."""
    panels = chart.panels if isinstance(chart, Charts) else [chart]
    for panel in panels:
        for method, _, _ in panel.artists:
            if method not in _METHODS:
                raise ValueError(f"a chart draws {', '.join(_METHODS)}, not {method!r}")
    if isinstance(chart, Charts):
        fig, axes = subplots(1, len(panels), figsize=chart.size, sharey=chart.sharey, squeeze=False)
        for ax, panel in zip(axes[0], panels, strict=True):
            _draw_on(ax, panel)
            if chart.sharey and ax is not axes[0][0]:
                ax.set_ylabel("")
        fig.suptitle(chart.title, fontsize=10)
    else:
        fig, ax = subplots(figsize=chart.size)
        _draw_on(ax, chart)
    save_figure(fig, path)
    fig.clear()


def font_cache_missing() -> bool:
    """Whether matplotlib has no font cache yet (its first import then scans the system's fonts).

    Looks where matplotlib keeps it (``MPLCONFIGDIR``, else ``$XDG_CACHE_HOME/matplotlib``, else
    ``~/.cache/matplotlib``) without importing matplotlib.
    """
    env = os.environ.get("MPLCONFIGDIR")
    if env:
        folder = Path(env)
    else:
        cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        folder = Path(cache) / "matplotlib"
    try:
        return not any(folder.glob("fontlist-v*.json"))
    except OSError:
        return True


FONT_CACHE_NOTE = "note: matplotlib is building its font cache (once, on its first use here); the figures follow"


class Plotter:
    """Draws charts, by its worker process if it has one, else in this process.

    :meth:`draw` sends a chart to the worker at once (it draws while this process goes on) or,
    without one, draws it here; :meth:`finish` waits for the worker's figures, and draws them
    here if the worker failed; :meth:`close` stops the worker at once (its figures unfinished).
    :meth:`pending` is the span of a folder's figures: finished on success, stopped on any error.
    """

    def __init__(self, worker: subprocess.Popen[bytes] | None = None, quiet: bool = False) -> None:
        self.worker = worker
        self.quiet = quiet
        self.sent: list[tuple[Chart | Charts, Path]] = []  # drawn here should the worker fail
        self.failed = False

    def draw(self, chart: Chart | Charts, path: Path) -> None:
        if self.worker is None:
            self._note()
            draw(chart, path)
            return
        import pickle  # here: the other commands start without it

        item = (chart, Path(os.path.abspath(path)))
        self.sent.append(item)
        if not self.failed:
            try:
                assert self.worker.stdin is not None
                pickle.dump(item, self.worker.stdin)
                self.worker.stdin.flush()
            except OSError:  # it ended: the figures are drawn here by finish()
                self.failed = True

    def _note(self) -> None:
        if not self.quiet and "matplotlib.font_manager" not in sys.modules and font_cache_missing():
            print(FONT_CACHE_NOTE, file=sys.stderr, flush=True)

    def finish(self) -> None:
        """Every chart sent is in its file when this returns (or its error is raised); the worker is done."""
        sent, self.sent = self.sent, []
        worker, self.worker = self.worker, None
        if worker is None:
            return
        ok = False
        try:
            assert worker.stdin is not None
            worker.stdin.close()
            ok = worker.wait(timeout=WORKER_TIMEOUT) == 0 and not self.failed
        except (OSError, subprocess.TimeoutExpired):
            ok = False
        finally:
            _stop(worker)
        if not ok:  # drawn here: a failure is raised where the user sees it (a full disk, say)
            for chart, path in sent:
                draw(chart, path)

    def close(self) -> None:
        worker, self.worker = self.worker, None
        self.sent = []
        if worker is not None:
            _stop(worker)

    @contextlib.contextmanager
    def pending(self) -> Iterator[Plotter]:
        """Finish the figures when the body completes; stop the worker (before the caller removes
        the folder it draws into) on any error or interrupt."""
        try:
            yield self
        except BaseException:
            self.close()
            raise
        self.finish()


def _stop(worker: subprocess.Popen[bytes]) -> None:
    """Stop ``worker`` and the processes it forked (its process group), and reap it."""
    with contextlib.suppress(OSError):
        if worker.stdin is not None:
            worker.stdin.close()
    if worker.poll() is None:
        with contextlib.suppress(OSError):  # its group: the worker and a figure's process
            if os.getpgid(worker.pid) == worker.pid:
                os.killpg(worker.pid, signal.SIGKILL)
        with contextlib.suppress(OSError):
            worker.kill()
    with contextlib.suppress(OSError):
        worker.wait()


def _worth_a_worker() -> bool:
    """A worker gains where matplotlib is not imported yet and the process may use two cores.

    However busy the machine: with one and with two other processes spinning on the two cores,
    a warm Table II sweep took 1.43 and 1.73 s (median of 6-8) with the worker against 1.59 and
    2.35 s with its figures drawn here (the worker's and the sweep's imports get their shares of
    both cores side by side). An earlier version started none at a load average of 1.5 or more.
    """
    choice = os.environ.get(ENV, "auto")
    if choice == "here" or "matplotlib.figure" in sys.modules or not sys.executable:
        return False
    if choice == "worker":
        return True
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return cores >= 2


def _start(quiet: bool) -> subprocess.Popen[bytes] | None:
    args = [sys.executable, "-m", "nestedctl.figures", "--parent", str(os.getpid())] + (["--quiet"] if quiet else [])
    try:
        return subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, process_group=0)
    except OSError:
        return None


_STOPS = {signal.SIGINT, signal.SIGTERM} | ({signal.SIGHUP} if hasattr(signal, "SIGHUP") else set())
#: The worker :func:`start_early` started, until :func:`plotter` takes it (or :func:`stop_early` stops it).
_early: subprocess.Popen[bytes] | None = None


def start_early(argv: Sequence[str]) -> None:
    """Start the worker now, before the command line imports Typer, pydantic and the rest (0.1-0.2 s
    sooner than the command itself could), where ``argv`` is a ``sweep`` that draws and a worker is
    worth it. The console entry point calls this; :func:`plotter` takes the worker."""
    global _early
    args = list(argv[1:])
    if _early is None and args[:1] == ["sweep"] and not {"--help", "-h"} & set(args) and _worth_a_worker():
        # Ctrl-C / SIGTERM held back until the worker is recorded (the handler then stops it), so
        # that no signal between the fork and the assignment leaves it to run on its own
        held = signal.pthread_sigmask(signal.SIG_BLOCK, _STOPS)
        try:
            _early = _start(quiet=bool({"--quiet", "-q"} & set(args)))
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)


def stop_early() -> None:
    """Stop a worker :func:`start_early` started that no :func:`plotter` took (a command that failed
    before drawing, an interrupt before it started)."""
    global _early
    worker, _early = _early, None
    if worker is not None:
        _stop(worker)


@contextlib.contextmanager
def plotter(quiet: bool = False) -> Iterator[Plotter]:
    """A :class:`Plotter` with a worker process (the one :func:`start_early` started, else one
    started now if it is worth one); the worker is stopped on exit (and on any error or interrupt,
    at once)."""
    global _early
    proc, _early = _early, None
    if proc is None and _worth_a_worker():
        proc = _start(quiet)
    p = Plotter(proc, quiet)
    try:
        yield p
    finally:
        p.close()


def _skip_property_docs() -> None:
    """In the worker only: matplotlib's import writes a table of each Artist class's properties into the
    docstrings (``matplotlib.artist.kwdoc``, some 120 calls, 0.09 s of its 0.45 s); nobody reads them
    there, so they are left empty. Docstrings only: the PNGs are the same (tests/test_figures.py)."""
    import matplotlib.artist

    if callable(getattr(matplotlib.artist, "kwdoc", None)):
        matplotlib.artist.kwdoc = lambda artist: ""


def _worker_main(argv: Sequence[str]) -> int:
    """The worker: import matplotlib, then draw each pickled ``(chart, path)`` read from stdin, each
    in a process forked for it (the figures side by side, while the sweep makes and writes its tables).

    Exit 0 when every file is written; 1 (silently) on any failure: the parent then draws them
    itself. Ctrl-C is the parent's to handle: it stops the worker's process group. The worker and
    each figure's process end with their parent (``--parent PID``), however it ends (SIGKILL too).
    """
    import pickle

    from nestedctl import _signals

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOPS)  # a mask held by start_early is inherited
    if "--parent" in argv[:-1]:
        _signals.die_with_parent(int(argv[argv.index("--parent") + 1]))
    forked: list[int] = []
    ok = True
    try:
        if "--quiet" not in argv and font_cache_missing():
            print(FONT_CACHE_NOTE, file=sys.stderr, flush=True)
        # matplotlib imported while the parent imports and runs (a warm-up figure drawn into memory
        # as well saved the forked processes below 0.01-0.02 s of their 0.12-0.13 s a figure: less
        # than it cost whenever the charts came during it)
        _skip_property_docs()
        import matplotlib.backends.backend_agg
        import matplotlib.figure  # noqa: F401

        gc.freeze()  # the forked processes' collections then leave the shared pages alone (no copies)
        while True:
            try:
                chart, path = pickle.load(sys.stdin.buffer)
            except EOFError:
                break
            worker = os.getpid()
            pid = os.fork()
            if pid == 0:  # the figure's process
                code = 1
                try:
                    _signals.die_with_parent(worker)
                    draw(chart, path)
                    code = 0
                finally:
                    os._exit(code)
            forked.append(pid)
    except BaseException:
        ok = False
    for pid in forked:
        try:
            ok = os.waitpid(pid, 0)[1] == 0 and ok
        except OSError:
            ok = False
    return 0 if ok else 1


if __name__ == "__main__":
    code = _worker_main(sys.argv[1:])
    sys.stderr.flush()
    os._exit(code)  # not the interpreter's tear-down of matplotlib's modules: 0.1-0.2 s the sweep would wait
