"""Issue 21, files the tool did not write: a rerun keeps the user's files (O19), folders are
nestedctl's by their marker only (O20), only the staging copies a killed run recorded are removed
(O21), a PNG the user made is kept unless --force (M01), a symbolic link given as --out is written
through and kept (C04/M05), an unwritable parent (O09/X08/N22), a removed working folder (V01) and a
full disk while writing (one line, nothing half-written)."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from nestedctl.errors import OutputError
from nestedctl.folders import FILES, MARKER, file_written_by, marker_text, reserve, staged_dir, written_by
from tests.conftest import SMALL, run_cli
from tests.test_catalogue_outputs import _disk_full, snapshot

FOREIGN_PNG = b"\x89PNG\r\n\x1a\n the user's own picture"


@pytest.fixture
def earlier(work: Path) -> Path:
    """A complete earlier sweep in work/res, with a file and a folder of the user's added."""
    assert run_cli("sweep", "small.yaml", "--out", "res", "-q")[0] == 0
    (work / "res" / "my_notes.txt").write_text("the user's notes\n")
    (work / "res" / "plots").mkdir()
    (work / "res" / "plots" / "mine.png").write_bytes(FOREIGN_PNG)
    return work / "res"


def _dead_pid() -> int:
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True)
    return int(done.stdout)


# --- O19: a rerun replaces only what nestedctl wrote ------------------------------------------


def test_a_rerun_keeps_the_users_files_and_says_so(work: Path, earlier: Path) -> None:
    listed = json.loads((earlier / FILES).read_text())
    assert listed["written_by"] == "nestedctl" and "runs.csv" in listed["files"]
    assert "my_notes.txt" not in listed["files"]
    (earlier / "runs.csv").write_text("stale\n")  # nestedctl's own file: replaced
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 0, err
    assert err.splitlines() == ["note: --out: kept 2 entries in 'res' that nestedctl did not write: my_notes.txt, "
                                "plots"]
    assert (earlier / "my_notes.txt").read_text() == "the user's notes\n"
    assert (earlier / "plots" / "mine.png").read_bytes() == FOREIGN_PNG
    assert (earlier / "runs.csv").read_text() != "stale\n" and written_by(earlier) == "sweep"
    assert sorted(p.name for p in work.iterdir()) == ["res", "small.yaml"]  # no staging copy, no lock left


def test_files_nestedctl_listed_are_replaced_even_if_the_new_run_does_not_write_them(work: Path) -> None:
    assert run_cli("sweep", "small.yaml", "--out", "res", "-q")[0] == 0
    listed = json.loads((work / "res" / FILES).read_text())
    (work / "res" / "old_series.csv").write_text("from an earlier run\n")  # as a --timeseries run wrote it
    (work / "res" / FILES).write_text(json.dumps({**listed, "files": [*listed["files"], "old_series.csv"]}))
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 0 and err == ""
    assert not (work / "res" / "old_series.csv").exists()


def test_a_folder_without_the_list_keeps_what_the_new_run_does_not_write(work: Path) -> None:
    res = work / "res"  # written before the list existed: the marker only (as results/table2 in git)
    res.mkdir()
    (res / MARKER).write_text(marker_text("sweep"))
    (res / "runs.csv").write_text("old\n")
    (res / "notes.txt").write_text("mine\n")
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 0
    assert err.splitlines() == ["note: --out: kept 1 entry in 'res' that this run did not write: notes.txt"]
    assert (res / "notes.txt").read_text() == "mine\n" and (res / "runs.csv").read_text() != "old\n"


def test_a_users_file_named_like_a_new_result_is_refused(work: Path, tmp_path: Path, earlier: Path) -> None:
    listed = json.loads((earlier / FILES).read_text())
    (earlier / FILES).write_text(json.dumps({**listed, "files": [f for f in listed["files"] if f != "table.md"]}))
    before = snapshot(tmp_path)
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 1
    assert err.splitlines() == ["error: --out: 'res/table.md' was not written by nestedctl, and the new results hold "
                                "a file of that name; move it away and run again; nothing was written (earlier "
                                "results there are untouched)"]
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("when", ["moving-aside", "moving-in"])
def test_an_interrupt_during_the_move_keeps_the_earlier_results_and_the_users_files(
        work: Path, tmp_path: Path, earlier: Path, monkeypatch: pytest.MonkeyPatch, when: str) -> None:
    before = snapshot(tmp_path)
    real = Path.rename

    def interrupted(self: Path, target: Path) -> Path:
        moving = "moving-aside" if self.name == "res" else "moving-in" if self.name.startswith(".res.partial-") else ""
        if moving == when:
            raise KeyboardInterrupt
        return real(self, target)

    monkeypatch.setattr(Path, "rename", interrupted)
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res")
    assert code == 130 and err.startswith("error: interrupted")
    assert snapshot(tmp_path) == before


def test_a_signal_during_the_move_undoes_it(work: Path, tmp_path: Path, earlier: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    before = snapshot(tmp_path)
    real = Path.rename

    def signalled(self: Path, target: Path) -> Path:
        done = real(self, target)
        if self.name.startswith(".res.partial-"):  # the new results are in place: then SIGINT arrives
            os.kill(os.getpid(), signal.SIGINT)
        return done

    monkeypatch.setattr(Path, "rename", signalled)
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res")
    assert code == 130 and err.startswith("error: interrupted")
    assert snapshot(tmp_path) == before  # held during the move, undone, then acted on


KILLED_IN_THE_MOVE = """
import os, sys
from pathlib import Path
from nestedctl.folders import reserve, staged_dir
target = Path(sys.argv[1])
real = Path.rename
def killed(self, to):
    done = real(self, to)
    if self == target:  # the earlier results moved aside, the user's files in the staging folder
        os._exit(9)
    return done
with reserve(target, "sweep"):
    with staged_dir(target) as tmp:
        (tmp / "runs.csv").write_text("new\\n")
        Path.rename = killed
"""


def test_a_run_killed_in_the_middle_of_its_move_is_repaired_by_the_next(work: Path, earlier: Path) -> None:
    done = subprocess.run([sys.executable, "-c", KILLED_IN_THE_MOVE, str(earlier)], capture_output=True, text=True)
    assert done.returncode == 9, done.stderr
    assert not earlier.exists() and (work / ".res.lock").exists()  # killed between the two renames
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 0, err
    assert (earlier / "my_notes.txt").read_text() == "the user's notes\n"
    assert (earlier / "plots" / "mine.png").read_bytes() == FOREIGN_PNG
    assert sorted(p.name for p in work.iterdir()) == ["res", "small.yaml"]


# --- O20: the marker only ------------------------------------------------------------------------


def test_a_users_manifest_does_not_make_a_folder_nestedctls(work: Path, tmp_path: Path) -> None:
    decoy = work / "decoy2"
    decoy.mkdir()
    (decoy / "notes.txt").write_text("mine\n")
    (decoy / "manifest.json").write_text(json.dumps({"spec": {}, "spec_sha256": "0" * 64, "status": "complete"}))
    (work / "fit").mkdir()
    (work / "fit" / "fit.json").write_text(json.dumps({"model": 1, "fitted": 1, "initial": 1, "against": 1}))
    assert written_by(decoy) is None and written_by(work / "fit") is None
    before = snapshot(tmp_path)
    for command, folder in (("sweep", "decoy2"), ("fit-friction", "fit")):
        extra = ("--compare", "table2") if command == "fit-friction" else ()
        code, _, err = run_cli(command, "small.yaml", *extra, "--out", folder)
        assert code == 1
        assert err.splitlines() == [f"error: --out: '{folder}' exists and was not written by nestedctl; choose a new "
                                    "folder or remove it"]
    assert snapshot(tmp_path) == before


# --- O21: only what a killed run recorded ---------------------------------------------------------


def test_user_entries_named_like_staging_copies_are_kept(work: Path) -> None:
    (work / ".res.partial-1-abcdefgh").mkdir()
    (work / ".res.partial-1-abcdefgh" / "keep.txt").write_text("mine\n")
    (work / ".res.old-1").write_text("mine too\n")
    (work / ".res.partial-abcdefgh").mkdir()
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 0, err
    assert (work / ".res.partial-1-abcdefgh" / "keep.txt").read_text() == "mine\n"
    assert (work / ".res.old-1").read_text() == "mine too\n"
    assert sorted(p.name for p in work.iterdir()) == [".res.old-1", ".res.partial-1-abcdefgh", ".res.partial-abcdefgh",
                                                      "res", "small.yaml"]


KILLED_WHILE_WRITING = """
import os, sys
from pathlib import Path
from nestedctl.folders import reserve, staged_dir
target = Path(sys.argv[1])
with reserve(target, "sweep"):
    with staged_dir(target) as tmp:
        (tmp / "runs.csv").write_text("half\\n")
        print(tmp.name, flush=True)
        os._exit(9)
"""


def test_what_a_killed_run_left_is_removed_by_the_next_run(work: Path) -> None:
    done = subprocess.run([sys.executable, "-c", KILLED_WHILE_WRITING, str(work / "res")], capture_output=True,
                          text=True)
    assert done.returncode == 9, done.stderr
    staging = done.stdout.strip()
    assert (work / staging / "runs.csv").exists()
    record = json.loads((work / ".res.lock").read_text())
    assert record["written_by"] == "nestedctl" and record["staging"] == [staging]
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 0, err
    assert sorted(p.name for p in work.iterdir()) == ["res", "small.yaml"]  # the staging folder and the lock


def test_a_stale_lock_of_a_dead_process_is_cleaned(work: Path) -> None:
    (work / ".res.lock").write_text(json.dumps({"written_by": "nestedctl", "pid": _dead_pid(), "staging": []}))
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 0, err
    assert sorted(p.name for p in work.iterdir()) == ["res", "small.yaml"]


@pytest.mark.parametrize("kind", ["file", "symlink"])
def test_a_users_file_named_like_the_lock_is_kept(work: Path, tmp_path: Path, kind: str) -> None:
    lock = work / ".res.lock"
    if kind == "file":
        lock.write_text("the user's own file\n")
    else:
        lock.symlink_to("small.yaml")
    before = snapshot(tmp_path)
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 1
    assert err.splitlines() == [f"error: --out: '{lock}', beside 'res', is named like nestedctl's lock file but was "
                                "not written by it; move it away or choose another target"]
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize(("args", "spec", "shown"), [
    (("--out", ".res.partial-1-abcdefgh"), None, "--out: '.res.partial-1-abcdefgh'"),
    (("--out", "sub/.res.old-1"), None, "--out: '.res.old-1'"),
    ((), "name: .res.lock\n", "name: '.res.lock'"),
], ids=["out-partial", "out-old", "name-lock"])
def test_a_target_named_like_a_lock_or_staging_copy_is_refused(work: Path, tmp_path: Path, args: tuple[str, ...],
                                                               spec: str | None, shown: str) -> None:
    if spec is not None:
        (work / "small.yaml").write_text(SMALL.replace("name: small\n", spec))
    before = snapshot(tmp_path)
    code, _, err = run_cli("sweep", "small.yaml", *args, "-q")
    assert code == 1
    assert err.splitlines() == [f"error: {shown} is named like one of nestedctl's lock files or staging copies "
                                "(.NAME.lock, .NAME.partial-*, .NAME.old-*); choose another name"]
    assert snapshot(tmp_path) == before


# --- M01: a single file nestedctl did not write ------------------------------------------------------


def test_friction_keeps_a_png_it_did_not_write_unless_forced(work: Path, tmp_path: Path) -> None:
    (work / "decoy").mkdir()
    picture = work / "decoy" / "picture.png"
    picture.write_bytes(FOREIGN_PNG)
    before = snapshot(tmp_path)
    code, stdout, err = run_cli("friction", "small.yaml", "--out", "decoy/picture.png")
    assert code == 1 and stdout == ""
    assert err.splitlines() == ["error: --out: 'decoy/picture.png' exists and was not written by nestedctl; choose "
                                "another file name, or give --force to replace it"]
    assert snapshot(tmp_path) == before
    code, stdout, err = run_cli("friction", "small.yaml", "--out", "decoy/picture.png", "--force")
    assert code == 0 and stdout == "wrote decoy/picture.png\n", err
    assert file_written_by(picture) == "friction" and picture.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    code, _, err = run_cli("friction", "small.yaml", "--out", "decoy/picture.png")  # its own now: no --force
    assert code == 0, err
    assert sorted(p.name for p in (work / "decoy").iterdir()) == ["picture.png"]


def test_the_stamp_is_a_valid_png_text_chunk(work: Path) -> None:
    assert run_cli("friction", "small.yaml", "--out", "f.png")[0] == 0
    with Image.open(work / "f.png") as im:
        im.load()  # every chunk's CRC checked
        assert json.loads(im.info["nestedctl"]) == {"written_by": "nestedctl", "command": "friction"}
    assert file_written_by(work / "small.yaml") is None


# --- C04/M05: a symbolic link given as --out ----------------------------------------------------


def test_a_link_to_a_results_folder_is_written_through(work: Path) -> None:
    assert run_cli("sweep", "small.yaml", "--out", "realres", "-q")[0] == 0
    (work / "realres" / "runs.csv").write_text("old\n")
    (work / "linkres").symlink_to("realres")
    code, _, err = run_cli("sweep", "small.yaml", "--out", "linkres", "-q")
    assert code == 0, err
    assert (work / "linkres").is_symlink() and os.readlink(work / "linkres") == "realres"
    assert (work / "realres" / "runs.csv").read_text() != "old\n"
    assert sorted(p.name for p in work.iterdir()) == ["linkres", "realres", "small.yaml"]


def test_a_link_to_a_users_png_is_kept_and_its_target_refused(work: Path, tmp_path: Path) -> None:
    (work / "decoy").mkdir()
    (work / "decoy" / "picture.png").write_bytes(FOREIGN_PNG)
    (work / "lnk").mkdir()
    (work / "lnk" / "pic.png").symlink_to("../decoy/picture.png")
    before = snapshot(tmp_path)
    code, _, err = run_cli("friction", "small.yaml", "--out", "lnk/pic.png")
    assert code == 1
    assert err.splitlines() == [f"error: --out: 'lnk/pic.png' (a link to '{work}/decoy/picture.png') exists and was "
                                "not written by nestedctl; choose another file name, or give --force to replace it"]
    assert snapshot(tmp_path) == before
    code, _, err = run_cli("friction", "small.yaml", "--out", "lnk/pic.png", "--force")
    assert code == 0, err
    assert (work / "lnk" / "pic.png").is_symlink() and file_written_by(work / "decoy" / "picture.png") == "friction"


def test_a_link_to_nothing_is_refused(work: Path, tmp_path: Path) -> None:
    (work / "dangling").symlink_to("nowhere")
    before = snapshot(tmp_path)
    code, _, err = run_cli("sweep", "small.yaml", "--out", "dangling", "-q")
    assert code == 1
    assert err.splitlines() == ["error: --out: 'dangling' is a symbolic link to 'nowhere', which does not exist; "
                                "choose another target or fix the link"]
    assert snapshot(tmp_path) == before


# --- O09/X08/N22: a parent nothing can be created in ------------------------------------------------


@pytest.mark.skipif(not Path("/proc/self").exists(), reason="needs /proc")
@pytest.mark.parametrize(("args", "spec", "message"), [
    (("export", "--system", "standard", "--sample-period", "0.001", "--out", "/proc/nc-export"), None,
     "--out: cannot create '/proc/nc-export'"),
    (("friction", "small.yaml", "--out", "/proc/nc/pic.png"), None, "--out: cannot create '/proc/nc'"),
    (("sweep", "small.yaml", "-q"), "outputs: {dir: /proc}\n", "outputs.dir: cannot create '/proc/small'"),
], ids=["export", "friction", "outputs-dir"])
def test_a_parent_that_is_not_writable(work: Path, args: tuple[str, ...], spec: str | None, message: str) -> None:
    if spec is not None:
        (work / "small.yaml").write_text(SMALL + spec)
    code, _, err = run_cli(*args)
    assert code == 1
    [line] = err.splitlines()
    # root is told when creating fails; a user who is not root before anything is tried
    assert line.startswith(f"error: {message}: '/proc' is not writable") or \
        line == f"error: {message.split(':')[0]}: '/proc' is not writable"
    assert "lock" not in line


# --- V01: the working folder was removed -------------------------------------------------------------


@pytest.mark.parametrize("args", [("sweep", "{spec}", "-q"), ("friction", "{spec}", "--out", "x.png"), ("design",)],
                         ids=["sweep", "friction", "design"])
def test_a_removed_working_folder_is_one_line(work: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              args: tuple[str, ...]) -> None:
    gone = tmp_path / "gone"
    gone.mkdir()
    monkeypatch.chdir(gone)
    gone.rmdir()
    code, stdout, err = run_cli(*(a.format(spec=work / "small.yaml") for a in args))
    assert code == 1 and stdout == ""
    assert err.splitlines() == ["error: the working folder no longer exists (it was removed or moved); change to an "
                                "existing folder and run the command again"]


def test_a_removed_working_folder_in_the_library(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    gone = tmp_path / "gone"
    gone.mkdir()
    monkeypatch.chdir(gone)
    gone.rmdir()
    with pytest.raises(OutputError, match=r"^--out: 'res': the working folder no longer exists"), \
            reserve(Path("res"), "sweep", "--out"):
        pass


# --- a full disk or an unwritable folder while writing ------------------------------------------------


def test_a_full_disk_for_the_lock_record_is_one_line(work: Path, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    before = snapshot(tmp_path)
    monkeypatch.setattr(os, "pwrite", _disk_full)
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 1
    assert err.splitlines() == [f"error: --out: cannot write the lock file '{work}/.res.lock': No space left on "
                                "device; nothing was written"]
    assert snapshot(tmp_path) == before


def test_a_folder_made_unwritable_while_computing(work: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = os.mkdir

    def read_only(path: object, *args: object, **kwargs: object) -> None:
        if Path(str(path)).name.startswith(".res.partial-"):
            raise OSError(errno.EROFS, "Read-only file system")
        real(path, *args, **kwargs)  # type: ignore[call-overload]

    monkeypatch.setattr(os, "mkdir", read_only)
    before = snapshot(tmp_path)
    with pytest.raises(OutputError, match=rf"^--out: cannot write in '{work}': Read-only file system$"), \
            reserve(work / "res", "sweep", "--out"), staged_dir(work / "res"):
        pass
    assert snapshot(tmp_path) == before
