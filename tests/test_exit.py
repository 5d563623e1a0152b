"""The command line's exit (nestedctl.__main__.leave): the status, the message and every line of output
as ``sys.exit`` gives them, the atexit functions run, without the interpreter's tear-down."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


_LEAVE = textwrap.dedent("""
    import atexit, sys
    from nestedctl.__main__ import leave
    atexit.register(lambda: print("atexit ran"))
    print("printed", end="")  # buffered: leave flushes it
    leave(eval(sys.argv[1]))
""")


@pytest.mark.parametrize(("code", "status", "err"), [("None", 0, ""), ("0", 0, ""), ("3", 3, ""),
                                                      ("'error: a message'", 1, "error: a message\n")])
def test_leave_exits_as_sys_exit_does(code: str, status: int, err: str) -> None:
    done = subprocess.run([sys.executable, "-c", _LEAVE, code], capture_output=True, text=True, cwd=ROOT)
    assert (done.returncode, done.stdout, done.stderr) == (status, "printedatexit ran\n", err)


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
    import os

    r, w = os.pipe()
    os.close(r)
    try:
        done = subprocess.run([sys.executable, "-m", "nestedctl", "design", "--tsv", "0.25"], stdout=w,
                              stderr=subprocess.PIPE, text=True, cwd=ROOT)
    finally:
        os.close(w)
    assert done.returncode == 0 and done.stderr == ""
