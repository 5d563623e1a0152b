"""Drawing the PNGs: matplotlib's ``Figure`` on the Agg canvas (no pyplot, no backend machinery).

A figure is described first as a :class:`Chart` (or a row of them, :class:`Charts`): plain data, which
the tests can look at; :func:`draw` then draws it. matplotlib is imported on the first drawing.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nestedctl.catalog import BY_NAME

#: Resolution of every PNG (dots per inch).
DPI = 110


def subplots(*args: Any, figsize: tuple[float, float] | None = None, **kwargs: Any) -> tuple[Any, Any]:
    """pyplot's ``subplots`` on matplotlib's Figure and Agg canvas: importing pyplot (its backend machinery)
    costs about half a second of every command that draws; the PNGs are the same."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415 - matplotlib costs about 0.3 s of every command that draws nothing (design, validate, export)
    from matplotlib.figure import Figure  # noqa: PLC0415 - as above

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
_C = {name: a.colour for name, a in BY_NAME.items()}
SYSTEM_STYLES: dict[str, dict[str, Any]] = {
    "standard": {"color": _C["standard"], "ls": "-", "lw": 1.4, "marker": "o", "ms": 4.5},
    "nested-measured": {"color": _C["nested-measured"], "ls": "-", "lw": 3.8, "marker": "s", "ms": 8.5,
                        "mfc": "none", "mew": 1.3},
    "nested-observer": {"color": _C["nested-observer"], "ls": "-", "lw": 2.2, "marker": "o", "ms": 6.0,
                        "mfc": "none", "mew": 1.3},
    "nested-reduced": {"color": _C["nested-reduced"], "ls": "--", "lw": 1.1, "marker": "o", "ms": 3.0},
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
    """A one-axes figure as plain data (lists of floats and strings): lines and markers, bars, reference
    lines, text, labels, an optional legend.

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
#: Whether matplotlib had no font cache when this module was first imported: nestedctl's package imports it
#: before python-control, which imports matplotlib (and so builds the cache) at once.
CACHE_MISSING_AT_IMPORT = "matplotlib.font_manager" not in sys.modules and font_cache_missing()
_noted = [False]


class Plotter:
    """Draws charts into their files, here and now (:func:`draw`); before the first one, where matplotlib
    has no font cache yet (its first import then scans the system's fonts for a while), a note on stderr
    (unless ``quiet``). A sweep draws its figures by the Plotter it is given: a subclass may record them."""

    def __init__(self, quiet: bool = False) -> None:
        self.quiet = quiet

    def draw(self, chart: Chart | Charts, path: Path) -> None:
        if not self.quiet and not _noted[0] and (CACHE_MISSING_AT_IMPORT or (
                "matplotlib.font_manager" not in sys.modules and font_cache_missing())):
            _noted[0] = True
            print(FONT_CACHE_NOTE, file=sys.stderr, flush=True)
        draw(chart, path)
