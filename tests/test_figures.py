"""The figures' drawing (nestedctl.figures): a chart drawn into its PNG, in the command's own process;
the note while matplotlib builds its font cache; the artists a chart may hold."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from nestedctl.figures import FONT_CACHE_NOTE, Chart, draw, font_cache_missing

ROOT = Path(__file__).resolve().parent.parent


def _chart() -> Chart:
    chart = Chart("Reference frequency (Hz)", "Figure of merit F (%)", "test: figure of merit")
    chart.plot([0.2, 0.5, 1.0], [99.0, 97.5, 93.0], "o-", color="C0", label="standard", lw=1.3, ms=4)
    chart.plot([0.2, 0.5, 1.0], [99.2, 97.0, 94.0], "x", color="C0", ms=7, mew=1.5)
    chart.axhline(95.0, color="k", ls=":", lw=1, label="95 % threshold")
    chart.axvline(0.5, color="k", lw=0.5)
    return chart


_PLOTTER = textwrap.dedent("""
    import sys
    from pathlib import Path
    from nestedctl.figures import Plotter
    from tests.test_figures import _chart
    Plotter(quiet=sys.argv[1] == "quiet").draw(_chart(), Path(sys.argv[2]))
""")


@pytest.mark.parametrize("quiet", [False, True], ids=["noted", "quiet"])
def test_the_plotter_draws_the_same_png_and_notes_a_missing_font_cache(tmp_path: Path, quiet: bool) -> None:
    here, there = tmp_path / "here.png", tmp_path / "there.png"
    draw(_chart(), here)
    env = {**os.environ, "MPLCONFIGDIR": str(tmp_path / "mpl")}  # no font cache yet
    proc = subprocess.run([sys.executable, "-c", _PLOTTER, "quiet" if quiet else "noted", str(there)],
                          capture_output=True, env=env, timeout=120, check=False, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.decode().splitlines() == ([] if quiet else [FONT_CACHE_NOTE])
    assert there.read_bytes() == here.read_bytes()
    assert list((tmp_path / "mpl").glob("fontlist-v*.json"))  # built there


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
