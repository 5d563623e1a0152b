"""Where results go, and that nothing else is ever lost (issue 8, "Data loss").

The catalogue: each refused output target gives exit code 1 and one line naming ``--out`` (or the
spec's ``outputs.dir`` / ``name``), is refused before any simulation runs, and changes nothing on
disk. The tests after it cover what is written: each command's own folder, the marker, the lock,
clean-up after interrupted or failed writes (a full disk), the umask and byte-stable reruns.
"""

from __future__ import annotations

import errno
import hashlib
import importlib
import json
import os
import stat
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

import nestedctl.fit
import nestedctl.outputs as outputs
import nestedctl.parallel
from nestedctl.errors import OutputError
from nestedctl.folders import FILES, MARKER, marker_text, reserve
from tests.conftest import SMALL, run_cli

STAGING_EXTRA = 29  # ".NAME.partial-PID-XXXXXXXX" is this many bytes longer than NAME (pid up to 10 digits)


def snapshot(root: Path, skip: Path | None = None) -> dict[str, tuple[int, int, str | None]]:
    """Every entry under ``root`` (but ``skip``): its type, permission bits and content hash."""
    seen: dict[str, tuple[int, int, str | None]] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        dirnames[:] = [d for d in dirnames if here / d != skip]
        for name in dirnames + filenames:
            p = here / name
            if p == skip:
                continue
            st = p.lstat()
            digest = hashlib.sha256(p.read_bytes()).hexdigest() if stat.S_ISREG(st.st_mode) else None
            seen[str(p.relative_to(root))] = (stat.S_IFMT(st.st_mode), stat.S_IMODE(st.st_mode), digest)
    return seen


def _ours(folder: Path, command: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / MARKER).write_text(marker_text(command))
    (folder / "results.csv").write_text("a\n1\n")
    (folder / FILES).write_text(json.dumps({"written_by": "nestedctl", "files": ["results.csv"]}))


def _spec(text: str) -> Callable[[Path], None]:
    def setup(w: Path) -> None:
        (w / "other.yaml").write_text(text)
    return setup


@dataclass(frozen=True)
class Case:
    id: str
    args: tuple[str, ...]
    message: str  # the one line on stderr; {tmp} and {limit} are filled in
    setup: Callable[[Path], None] | None = None


def _files(*names: str) -> Callable[[Path], None]:
    def setup(w: Path) -> None:
        for name in names:
            (w / name).parent.mkdir(parents=True, exist_ok=True)
            (w / name).write_text("the user's own file\n")
    return setup


CATALOGUE = [
    Case("foreign-folder", ("sweep", "small.yaml", "--out", "mine"),
         "error: --out: 'mine' exists and was not written by nestedctl; choose a new folder or remove it",
         _files("mine/notes.txt")),
    Case("foreign-manifest", ("sweep", "small.yaml", "--out", "mine"),
         "error: --out: 'mine' exists and was not written by nestedctl; choose a new folder or remove it",
         _files("mine/manifest.json")),
    Case("foreign-default-folder", ("simulate", "small.yaml"),
         "error: outputs.dir: 'results/small-simulate' exists and was not written by nestedctl; choose a new "
         "folder or remove it (or give --out)", _files("results/small-simulate/notes.txt")),
    Case("current-folder", ("sweep", "small.yaml", "--out", "."),
         "error: --out: '.' is the current folder; choose a new folder for the results"),
    Case("parent-folder", ("simulate", "small.yaml", "--out", ".."),
         "error: --out: '..' is a parent of the current folder; choose a new folder for the results"),
    Case("home-folder", ("sweep", "small.yaml", "--out", "{tmp}/home"),
         "error: --out: '{tmp}/home' is the home folder; choose a new folder for the results"),
    Case("root", ("sweep", "small.yaml", "--out", "/"),
         "error: --out: '/' is the root of the file system; choose a new folder for the results"),
    Case("repository", ("sweep", "small.yaml", "--out", "repo"),
         "error: --out: 'repo' holds a .git (a repository); choose a new folder for the results",
         _files("repo/.git/HEAD")),
    Case("spec-resolves-to-current-folder", ("sweep", "other.yaml"),
         "error: outputs.dir: '../work' is the current folder; choose a new folder for the results",
         _spec("name: work\noutputs: {dir: ..}\n")),
    Case("simulate-into-sweep", ("simulate", "small.yaml", "--out", "res"),
         "error: --out: 'res' holds the results of 'nestedctl sweep', which 'nestedctl simulate' does not "
         "replace; choose another folder", lambda w: _ours(w / "res", "sweep")),
    Case("sweep-into-simulate", ("sweep", "small.yaml"),
         "error: outputs.dir: 'results/small' holds the results of 'nestedctl simulate', which 'nestedctl "
         "sweep' does not replace; choose another folder", lambda w: _ours(w / "results" / "small", "simulate")),
    Case("fit-into-sweep", ("fit-friction", "small.yaml", "--compare", "table2", "--out", "res"),
         "error: --out: 'res' holds the results of 'nestedctl sweep', which 'nestedctl fit-friction' does not "
         "replace; choose another folder", lambda w: _ours(w / "res", "sweep")),
    Case("out-is-a-file", ("sweep", "small.yaml", "--out", "notes.txt"),
         "error: --out: 'notes.txt' exists and is not a folder; choose a new folder or remove it",
         _files("notes.txt")),
    Case("parent-is-a-file", ("sweep", "small.yaml", "--out", "notes.txt/res"),
         "error: --out: cannot create 'notes.txt': a file of that name exists", _files("notes.txt")),
    Case("friction-out-is-a-folder", ("friction", "small.yaml", "--out", "pics.png"),
         "error: --out: 'pics.png' is a folder; give a file name ending in .png", _files("pics.png/a.txt")),
    Case("name-too-long-out", ("sweep", "small.yaml", "--out", "a" * 250),
         "error: --out: the name 'aaaaaaaaaaaaaaaaaaaaaaaa...' is too long for the file system (250 bytes; at "
         "most {limit} here, leaving room for the staging folder beside it)"),
    # a spec's name is checked when the spec is read (so validate finds it too)
    Case("name-too-long-spec", ("simulate", "other.yaml"),
         "error: name: '" + "b" * 27 + "..." + "b" * 28 + "' is 250 bytes long, more than the 200 a results folder "
         "name may have",
         _spec("name: " + "b" * 250 + "\n")),
    Case("nul-byte-spec", ("sweep", "other.yaml"),
         "error: name: 'a\\x00b' holds a NUL byte, which no file name may hold", _spec('name: "a\\0b"\n')),
]


@pytest.fixture
def no_computation(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every simulation entry point fail: a refusal must come before any computation."""
    def computed(*args: object, **kwargs: object) -> None:
        raise AssertionError("the computation ran before the output target was checked")

    for module, name in ((nestedctl.parallel, "execute"), (importlib.import_module("nestedctl.batch"), "simulate"),
                         (nestedctl.fit, "fit_friction")):
        monkeypatch.setattr(module, name, computed)


@pytest.mark.parametrize("case", CATALOGUE, ids=[c.id for c in CATALOGUE])
@pytest.mark.usefixtures("no_computation")
def test_refused_output_targets(case: Case, work: Path, tmp_path: Path) -> None:
    if case.setup is not None:
        case.setup(work)
    before = snapshot(tmp_path)
    code, stdout, err = run_cli(*(a.format(tmp=tmp_path) for a in case.args))
    assert code == 1
    limit = os.pathconf(tmp_path, "PC_NAME_MAX") - STAGING_EXTRA
    assert err.splitlines() == [case.message.format(tmp=tmp_path, limit=limit)]
    assert stdout == ""
    assert snapshot(tmp_path) == before


@pytest.mark.usefixtures("no_computation")
def test_unwritable_output_folder(work: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (work / "ro").mkdir()
    (work / "ro").chmod(0o555)
    if os.geteuid() == 0:  # root may write anywhere: let the check see the folder as others would
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode: real(p, mode) and Path(p).name != "ro")
    before = snapshot(tmp_path)
    code, _, err = run_cli("sweep", "small.yaml", "--out", "ro/res")
    assert code == 1 and err.splitlines() == ["error: --out: 'ro' is not writable"]
    assert snapshot(tmp_path) == before


@pytest.fixture
def locked(work: Path) -> Iterator[subprocess.Popen[str]]:
    """Another process holding the lock on work/res (as a sweep writing it would), until stdin closes."""
    code = ("import sys\nfrom nestedctl.folders import reserve\nwith reserve(sys.argv[1], 'sweep'):\n"
            "    print('held', flush=True)\n    sys.stdin.read()\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(work / "res")], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline() == "held\n"
    yield proc
    if proc.poll() is None:
        proc.communicate(timeout=30)


@pytest.mark.usefixtures("no_computation")
def test_a_second_run_on_a_locked_target_is_refused_at_once(work: Path, tmp_path: Path,
                                                            locked: subprocess.Popen[str]) -> None:
    before = snapshot(tmp_path)
    assert (work / ".res.lock").exists()
    for command in ("sweep", "simulate"):
        code, _, err = run_cli(command, "small.yaml", "--out", "res")
        assert code == 1
        assert err.splitlines() == ["error: --out: another nestedctl run is writing 'res'; wait for it to finish "
                                    "or choose another folder"]
    assert snapshot(tmp_path) == before
    locked.communicate(timeout=30)  # the other run ends: its lock file goes with it
    assert locked.returncode == 0 and not (work / ".res.lock").exists()


def test_the_lock_is_free_again_after_the_other_run(work: Path, locked: subprocess.Popen[str]) -> None:
    locked.communicate(timeout=30)
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 0, err
    assert sorted(p.name for p in work.iterdir()) == ["res", "small.yaml"]


def test_a_nul_byte_in_the_out_path(work: Path) -> None:
    # Click refuses it first on the command line (exit 2, its usage block); the library says it in one line
    with pytest.raises(OutputError) as info, reserve(Path("a\0b"), "sweep", "--out"):
        pass
    assert str(info.value) == "--out: 'a\\x00b' holds a NUL byte"
    assert sorted(p.name for p in work.iterdir()) == ["small.yaml"]


def test_the_same_process_cannot_reserve_a_target_twice(work: Path) -> None:
    with (reserve(work / "res", "sweep", "--out"),
          pytest.raises(OutputError, match="another nestedctl run is writing"), reserve(work / "res", "sweep")):
        pass
    assert not (work / ".res.lock").exists()


# --- what is written, and where ---------------------------------------------------------------


def test_each_command_writes_its_own_place(work: Path) -> None:
    assert run_cli("sweep", "small.yaml", "-q")[0] == 0
    swept = snapshot(work / "results" / "small")
    code, stdout, err = run_cli("simulate", "small.yaml")
    assert code == 0, err
    assert stdout.splitlines()[-1] == "wrote results/small-simulate/"
    code, stdout, _ = run_cli("friction", "small.yaml")
    assert code == 0 and stdout == "wrote results/small-friction.png\n"
    assert snapshot(work / "results" / "small") == swept  # the sweep's results are untouched
    assert sorted(p.name for p in (work / "results").iterdir()) == ["small", "small-friction.png", "small-simulate"]
    for folder, command in (("small", "sweep"), ("small-simulate", "simulate")):
        assert json.loads((work / "results" / folder / MARKER).read_text()) == {"written_by": "nestedctl",
                                                                               "command": command}


def test_fit_friction_writes_its_own_folder(work: Path) -> None:
    (work / "fit.yaml").write_text(SMALL.replace("model: stribeck}", "model: stribeck, Fc: 0.1}"))
    code, _, err = run_cli("fit-friction", "fit.yaml", "--compare", "table2", "--params", "Fs", "--max-evals",
                           "2", "-q")
    assert code == 0, err
    folder = work / "results" / "small-fit-friction"
    assert json.loads((folder / MARKER).read_text())["command"] == "fit-friction"
    assert {"fit.json", "residuals.csv", "friction.png"} <= {p.name for p in folder.iterdir()}


def test_friction_creates_a_missing_folder(work: Path) -> None:
    before = snapshot(work)
    code, stdout, err = run_cli("friction", "small.yaml", "--out", "new/dir/curve.png")
    assert code == 0, err
    assert stdout == "wrote new/dir/curve.png\n"
    assert (work / "new" / "dir" / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert snapshot(work, skip=work / "new") == before
    assert sorted(str(p.relative_to(work)) for p in (work / "new").rglob("*")) == ["new/dir", "new/dir/curve.png"]


# a folder with a manifest.json but no marker is refused since issue 21 (O20: tests/test_i21_outputs.py)
@pytest.mark.parametrize("setup", ["empty", "own-marker"])
def test_replaceable_folders(work: Path, setup: str) -> None:
    out = work / "res"
    out.mkdir()
    if setup == "own-marker":
        _ours(out, "sweep")
    before = snapshot(work, skip=out)
    code, stdout, err = run_cli("sweep", "small.yaml", "--out", "res")
    assert code == 0, err
    assert stdout.splitlines()[-1] == "wrote res/"
    assert (out / "runs.csv").exists() and not (out / "old.csv").exists() and not (out / "results.csv").exists()
    assert snapshot(work, skip=out) == before


def test_stale_staging_folders_are_removed_by_the_next_run(work: Path) -> None:
    # since issue 21 (O21) only the copies a killed run recorded in its lock file are removed
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    pid = dead.stdout.strip()
    assert run_cli("friction", "small.yaml", "--out", "small-friction.png")[0] == 0
    for name in (f".res.partial-{pid}-x", f".res.old-{pid}"):
        (work / name).mkdir()
        (work / name / "runs.csv").write_text("half\n")
    (work / ".resx.partial-1-x").mkdir()  # another target's: not ours to remove
    (work / ".res.partial-1.partial-2-x").mkdir()  # the staging folder of a target named "res.partial-1"
    (work / f".small-friction.png.partial-{pid}-x.png").write_bytes(b"half")
    for target, names in (("res", [f".res.partial-{pid}-x", f".res.old-{pid}"]),
                          ("small-friction.png", [f".small-friction.png.partial-{pid}-x.png"])):
        record = {"written_by": "nestedctl", "pid": int(pid), "staging": names}
        (work / f".{target}.lock").write_text(json.dumps(record))
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res", "-q")
    assert code == 0, err
    code, _, err = run_cli("friction", "small.yaml", "--out", "small-friction.png")
    assert code == 0, err
    assert sorted(p.name for p in work.iterdir()) == [".res.partial-1.partial-2-x", ".resx.partial-1-x", "res",
                                                      "small-friction.png", "small.yaml"]


@pytest.fixture
def earlier(work: Path) -> Path:
    """A complete earlier sweep in work/res."""
    assert run_cli("sweep", "small.yaml", "--out", "res", "-q")[0] == 0
    return work / "res"


def _disk_full(*args: object, **kwargs: object) -> None:
    raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.parametrize(("command", "patch", "target"), [
    ("sweep", "nestedctl.outputs.write_csv", "res"),
    ("simulate", "nestedctl.outputs.write_csv", "res-sim"),
    ("friction", "nestedctl.outputs.plot_friction", "res.png"),
    ("sweep", "nestedctl.folders._listing", "res"),  # while writing the list of nestedctl's files
    ("friction", "nestedctl.folders._stamp_png", "res.png"),  # while marking the PNG as nestedctl's
], ids=["sweep", "simulate", "friction", "sweep-the-list", "friction-the-stamp"])
def test_a_full_disk_is_one_line_and_leaves_the_earlier_results(work: Path, tmp_path: Path, earlier: Path,
                                                                monkeypatch: pytest.MonkeyPatch, command: str,
                                                                patch: str, target: str) -> None:
    assert command == "sweep" or run_cli(command, "small.yaml", "--out", target)[0] == 0
    before = snapshot(tmp_path)
    monkeypatch.setattr(patch, _disk_full)
    code, _, err = run_cli(command, "small.yaml", "--out", target)
    assert code == 1
    assert err.splitlines() == [f"error: --out: cannot write the results into '{target}': No space left on device; "
                                "nothing was written (earlier results there are untouched)"]
    assert snapshot(tmp_path) == before


def test_a_full_disk_on_a_new_folder_writes_nothing(work: Path, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    before = snapshot(tmp_path)
    monkeypatch.setattr("nestedctl.outputs.write_csv", _disk_full)
    code, _, err = run_cli("sweep", "small.yaml")
    assert code == 1
    assert err.splitlines() == ["error: outputs.dir: cannot write the results into 'results/small': No space left "
                                "on device; nothing was written"]
    assert snapshot(tmp_path) == before  # not even the results/ folder is left


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt], ids=["exception", "interrupt"])
def test_a_failure_while_writing_leaves_nothing_behind(work: Path, tmp_path: Path, earlier: Path,
                                                       monkeypatch: pytest.MonkeyPatch, error: type) -> None:
    before = snapshot(tmp_path)

    def broken(*args: object, **kwargs: object) -> None:
        raise error("while writing")

    monkeypatch.setattr("nestedctl.analyses.paper.table_markdown", broken)
    if error is KeyboardInterrupt:
        code, _, err = run_cli("sweep", "small.yaml", "--out", "res")
        assert code == 130
        assert err.splitlines() == ["error: interrupted (SIGINT); nothing was written to res (earlier results "
                                    "there are untouched)"]
    else:
        with pytest.raises(RuntimeError, match="while writing"):
            run_cli("sweep", "small.yaml", "--out", "res")
    assert snapshot(tmp_path) == before


def test_an_interrupt_while_moving_restores_the_earlier_results(work: Path, tmp_path: Path, earlier: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    before = snapshot(tmp_path)
    real = Path.rename

    def interrupted(self: Path, target: Path) -> Path:
        if self.name.startswith(".res.partial-"):  # after the earlier results were moved aside
            raise KeyboardInterrupt
        return real(self, target)

    monkeypatch.setattr(Path, "rename", interrupted)
    code, _, err = run_cli("sweep", "small.yaml", "--out", "res")
    assert code == 130 and err.startswith("error: interrupted")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize(("umask", "folder", "file"), [(0o022, 0o755, 0o644), (0o002, 0o775, 0o664)],
                         ids=["umask-022", "umask-002"])
def test_results_take_the_users_umask(work: Path, umask: int, folder: int, file: int) -> None:
    old = os.umask(umask)
    try:
        assert run_cli("sweep", "small.yaml", "-q")[0] == 0
        assert run_cli("friction", "small.yaml")[0] == 0
    finally:
        os.umask(old)
    res = work / "results"
    assert stat.S_IMODE((res / "small").stat().st_mode) == folder
    assert stat.S_IMODE((res / "small" / "runs.csv").stat().st_mode) == file
    assert stat.S_IMODE((res / "small-friction.png").stat().st_mode) == file


def test_a_rerun_is_byte_identical_but_for_run_json(work: Path) -> None:
    out = work / "results" / "small"
    assert run_cli("sweep", "small.yaml", "-q")[0] == 0
    first = snapshot(out)
    run1 = json.loads((out / "run.json").read_text())
    assert run_cli("sweep", "small.yaml", "-q")[0] == 0
    second = snapshot(out)
    assert first.keys() == second.keys() >= {"manifest.json", MARKER, "run.json", "runs.csv", "merit.png"}
    assert {k for k in first if first[k] != second[k]} <= {"run.json"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert not {"started", "finished", "wall_time_s", "git_commit", "versions", "spec_file"} & manifest.keys()
    assert {"started", "finished", "wall_time_s", "git", "versions", "spec_file"} <= run1.keys()
    assert set(run1["git"]) == {"commit", "dirty"}


def test_the_dirty_flag(monkeypatch: pytest.MonkeyPatch) -> None:
    answers = {("rev-parse", "HEAD"): "abc123\n", ("status", "--porcelain"): " M nestedctl/cli.py\n"}
    monkeypatch.setattr(outputs, "_git", lambda *args: answers[args])
    assert outputs._git_state() == {"commit": "abc123", "dirty": True}
    answers[("status", "--porcelain")] = ""
    assert outputs._git_state() == {"commit": "abc123", "dirty": False}
    monkeypatch.setattr(outputs, "_git", lambda *args: None)  # not a git checkout (an installed package)
    assert outputs._git_state() == {"commit": None, "dirty": None}


def test_the_committed_table2_results_are_ours() -> None:
    folder = Path(__file__).parent.parent / "results" / "table2"
    assert json.loads((folder / MARKER).read_text()) == {"written_by": "nestedctl", "command": "sweep"}
