"""Issue 21, "The test command fails on a fresh install": a failed kernel build ends in one line, the
README's Quick start says what an install needs, the column names docs/commands.md gives are the files', and the package
data a wheel must carry is declared. (The float comparisons are in their own files; the runs on the
lowest versions and from a wheel are .ci/run's.)"""

from __future__ import annotations

import ast
import fnmatch
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from nestedctl.catalog import PAPER_TABLES
from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"


def _get_a_compiler() -> str:
    """setup.py's GET_A_COMPILER, read with ast (importing setup.py would run setup())."""
    tree = ast.parse((ROOT / "setup.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and [getattr(t, "id", None) for t in node.targets] == ["GET_A_COMPILER"]:
            value = ast.literal_eval(node.value)
            assert isinstance(value, str)
            return value
    raise AssertionError("setup.py has no GET_A_COMPILER")


def _quick_start() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return text.split("## Quick start", 1)[1].split("\n## ", 1)[0]


@pytest.mark.skipif(sys.platform == "win32", reason="MSVC does not take CC")
@pytest.mark.parametrize("cc", ["/nonexistent-cc", "false"], ids=["missing", "failing"])
def test_a_failed_kernel_build_ends_in_one_line_naming_the_compiler_and_what_to_install(
        tmp_path: Path, cc: str) -> None:
    pytest.importorskip("setuptools")
    src = tmp_path / "src"
    shutil.copytree(ROOT / "nestedctl", src / "nestedctl",
                    ignore=shutil.ignore_patterns("*.so", "*.pyd", "__pycache__", "_friction_models.h"))
    for name in ("setup.py", "pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    proc = subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--inplace"], cwd=src,
                          env={**os.environ, "CC": cc}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error: cannot build nestedctl's C kernel (nestedctl/_engine.c) with the C compiler "
                           f"'{cc}' ("), proc.stderr
    for how in ("sudo apt install build-essential python3-dev", "xcode-select --install", "Microsoft C++ Build Tools",
                "name one with CC=..."):
        assert how in last
    assert "Traceback" not in proc.stderr
    assert not list((src / "nestedctl").glob("_engine*.so"))


def test_the_quick_start_states_the_prerequisites_as_the_build_failure_does() -> None:
    quick = _quick_start()
    assert "Prerequisites: Python ≥ 3.11 and a C compiler" in quick
    for system, how in (part.split(": ", 1) for part in _get_a_compiler().split("; ")):
        line = next((ln for ln in quick.splitlines() if ln.startswith(f"- {system}:")), None)
        assert line is not None, system
        assert how in line.replace("`", "").replace("the ", ""), (system, how)
    # no single figure for how long a run takes: a loaded machine takes twice as long
    assert not re.search(r"about \d+(\.\d+)? s\b", quick)
    assert re.search(r"\d+(\.\d+)?-\d+(\.\d+)? min", quick)  # how long the tests take, as a range


def _documented_columns(after: str) -> list[str]:
    """The backquoted column list docs/commands.md gives right after ``after``."""
    text = " ".join((ROOT / "docs" / "commands.md").read_text(encoding="utf-8").split())
    found = re.search(re.escape(after) + r" \(`([^`]+)`", text)
    assert found, after
    return [c.strip() for c in found.group(1).split(",")]


def test_the_commands_page_names_the_columns_simulate_and_evaluate_write(tmp_path: Path) -> None:
    code, _, err = run_cli("simulate", str(CONFIGS / "table2.yaml"), "--system", "nested-reduced", "--freq", "0.5",
                           "--out", str(tmp_path / "sim"))
    assert code == 0, err
    log = tmp_path / "sim" / "nested-reduced_f0.5Hz.csv"
    header = log.read_text().splitlines()[0].split(",")
    assert _documented_columns("For each run it writes a CSV") == header
    code, _, err = run_cli("evaluate", str(log), "--config", str(CONFIGS / "table2.yaml"),
                           "--out", str(tmp_path / "ev"))
    assert code == 0, err
    written = (tmp_path / "ev" / log.name).read_text().splitlines()[0].split(",")
    assert [*_documented_columns("and `<log>.csv`"), "u_V"] == written  # "and `u_V` when the log has u"


def test_the_wheel_declares_the_data_files_the_package_reads() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = config["tool"]["setuptools"]["package-data"]["nestedctl"]
    needed = [f"data/{name}" for name in PAPER_TABLES.values()] + ["py.typed"]
    for name in needed:
        assert (ROOT / "nestedctl" / name).is_file(), name
        assert any(fnmatch.fnmatch(name, p) for p in patterns), (name, patterns)
