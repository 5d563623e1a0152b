"""Catalogue of bad inputs (issue 8): each is refused with exit code 1, its exact one-line
message on stderr, no traceback, and nothing written or changed anywhere.

Each case writes its files into a fresh folder, runs the command there (cwd = that folder) and
compares a snapshot of the folder's tree before and after.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from nestedctl import __version__
from nestedctl.spec import load_spec
from tests.conftest import run_cli

SYSTEMS = "standard, nested-measured, nested-observer, nested-reduced"
TOO_SHORT = "that pole placement handles accurately in double precision"
STEP_CAP = "more than the 1e+12 steps one run may take"


def _yaml_bomb(levels: int = 8) -> str:
    """ "Billion laughs": each level lists the one before ten times (10**8 values once expanded)."""
    lines = ["  l0: &l0 [1.3, 1.4]"]
    lines += [f"  l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 10) + "]" for i in range(1, levels)]
    return "description: &laughs\n" + "\n".join(lines) + f"\nplant: {{beta: *l{levels - 1}}}\n"


def _floats(n: int, start: float, step: float) -> str:
    return "[" + ", ".join(f"{start + step * i:.6g}" for i in range(n)) + "]"


@dataclass(frozen=True)
class Case:
    id: str
    args: list[str]
    lines: list[str]
    files: dict[str, str | bytes] = field(default_factory=dict)
    fifo: str | None = None


CASES = [
    # tracebacks turned into one line
    Case("non-utf8-spec", ["validate", "s.yaml"], ["s.yaml: is not UTF-8 text (byte 0xff at position 6)"],
         {"s.yaml": b"name: \xff\xfe\n"}),
    Case("non-utf8-friction-table", ["sweep", "s.yaml"],
         ["plant.friction.file: 'curve.csv': is not UTF-8 text (byte 0xff at position 13)"],
         {"s.yaml": "plant: {friction: {model: table, file: curve.csv}}\n",
          "curve.csv": b"v,F\n-1,-1\n0,0\xff\n1,1\n"}),
    Case("non-utf8-compare-table", ["sweep", "s.yaml"],
         ["outputs.compare: 't.csv': is not UTF-8 text (byte 0xe9 at position 24)"],
         {"s.yaml": "outputs: {compare: t.csv}\n", "t.csv": b"freq_hz,F_standard\n0.2,9\xe9\n"}),
    Case("compare-non-numeric-cell", ["sweep", "s.yaml"],
         ["outputs.compare: 't.csv' line 3, column F_standard: 'abc' is not a number"],
         {"s.yaml": "outputs: {compare: t.csv}\n", "t.csv": "freq_hz,F_standard\n0.2,98.1\n0.5,abc\n"}),
    Case("compare-bad-frequency", ["validate", "s.yaml"],
         ["outputs.compare: 't.csv' line 2, column freq_hz: 'x' must be a frequency > 0 Hz"],
         {"s.yaml": "outputs: {compare: t.csv}\n", "t.csv": "freq_hz,F_standard\nx,98.1\n"}),
    Case("against-non-numeric-cell", ["fit-friction", "s.yaml", "--compare", "t.csv"],
         ["--compare: 't.csv' line 2, column P_nested_reduced_mm: '1,4' is not a number"],
         {"s.yaml": "plant: {friction: {model: stribeck}}\n",
          "t.csv": 'freq_hz,F_nested_reduced,P_nested_reduced_mm\n0.2,99.9,"1,4"\n'}),
    Case("400-digit-integer", ["validate", "s.yaml"],
         ["plant.beta: 111111111111111111...1111111111111111111 must be a finite number "
          "(it is beyond double precision)"],
         {"s.yaml": f"plant: {{beta: {'1' * 400}}}\n"}),
    Case("400-digit-friction-parameter", ["validate", "s.yaml"],
         ["plant.friction.Fs: 999999999999999999...9999999999999999999 must be a finite number "
          "(it is beyond double precision)"],
         {"s.yaml": f"plant: {{friction: {{model: stribeck, Fs: {'9' * 400}}}}}\n"}),
    Case("step-1e-300", ["sweep", "s.yaml"],
         [f"simulation.step: 1e-300 s makes a run of 13 s take 1.3e+301 steps, {STEP_CAP}"],
         {"s.yaml": "simulation: {step: 1.0e-300}\n"}),
    Case("freq-1e-300", ["sweep", "s.yaml"],
         ["reference.freqs: 1e-300 Hz makes a run last 2e+300 s (the settling time plus two periods), "
          f"2e+303 steps of 0.001 s, {STEP_CAP}"],
         {"s.yaml": "reference: {freqs: [1.0e-300]}\n"}),
    Case("sign-mapping", ["sweep", "s.yaml"],
         ["plant.friction.sign: {'a': 1} must be one of tanh, karnopp, exact, sat"],
         {"s.yaml": "plant: {friction: {model: stribeck, sign: {a: 1}}}\n"}),
    Case("systems-nested-list", ["validate", "s.yaml"], [f"systems: ['a'] is not a system; choose from {SYSTEMS}"],
         {"s.yaml": "systems: [[a]]\n"}),
    Case("model-list", ["validate", "s.yaml"],
         ["plant.friction.model: unknown friction model ['x']; choose one of viscous, stribeck, coulomb-viscous, "
          "table, lugre"], {"s.yaml": "plant: {friction: {model: [x]}}\n"}),
    Case("poles-mapping", ["validate", "s.yaml"], ["design.poles: {} must be one of table, generated"],
         {"s.yaml": "design: {poles: {}}\n"}),
    Case("distribution-list", ["validate", "s.yaml"],
         ["plant.beta.distribution: ['uniform'] must be one of uniform, normal, lognormal"],
         {"s.yaml": "samples: 3\nplant: {beta: {distribution: [uniform], low: 1, high: 2}}\n"}),
    Case("name-too-long", ["sweep", "s.yaml"],
         [f"name: '{'a' * 27}...{'a' * 28}' has a component of 300 bytes, more than the 255 a file name may have"],
         {"s.yaml": f"name: {'a' * 300}\n"}),
    Case("name-long-for-staging", ["sweep", "s.yaml"],
         [f"name: '{'b' * 27}...{'b' * 28}' is 230 bytes long, more than the 200 a results folder name may have"],
         {"s.yaml": f"name: {'b' * 230}\n"}),
    Case("name-nul", ["sweep", "s.yaml"], ["name: 'a\\x00b' holds a NUL byte, which no file name may hold"],
         {"s.yaml": 'name: "a\\0b"\n'}),
    Case("name-separator", ["sweep", "s.yaml"], ["name: 'a/b' must be a plain folder name, without / or \\"],
         {"s.yaml": "name: a/b\n"}),
    Case("outputs-dir-nul", ["sweep", "s.yaml"],
         ["outputs.dir: 'out\\x00' holds a NUL byte, which no file name may hold"],
         {"s.yaml": 'outputs: {dir: "out\\0"}\n'}),
    Case("friction-file-nul", ["validate", "s.yaml"],
         ["plant.friction.file: 'c\\x00.csv' holds a NUL byte, which no file name may hold"],
         {"s.yaml": 'plant: {friction: {model: table, file: "c\\0.csv"}}\n'}),
    Case("record-every-beyond-run", ["simulate", "s.yaml"],
         ["simulation.record_every: 100000000000 is more than the 8,000 steps of the shortest run, so the series "
          "would hold only its first sample"],
         {"s.yaml": "simulation: {record_every: 100000000000}\nsystems: [standard]\nreference: {freqs: [1]}\n"}),
    Case("design-ts-1e-300", ["design", "--ts", "1e-300"],
         [f"design.ts: 1e-300 s is too short: its poles (up to 5.48e+300 1/s) are beyond the 20000 1/s {TOO_SHORT} "
          "(ts >= 0.00027 s)"]),
    # budgets, counted before anything is drawn or built
    Case("list-sweep-960-million-runs", ["sweep", "s.yaml"],
         ["the spec resolves to 960,000,000 runs (about 1,920 GB of run records in memory), more than the "
          "2,000,000 one sweep may hold; split the sweep"],
         {"s.yaml": f"plant: {{beta: {_floats(1000, 0.5, 0.001)}}}\ndesign: {{ts: {_floats(1000, 1.0, 0.001)}, "
                    f"tsv_ratio: {_floats(40, 0.1, 0.01)}}}\n"}),
    Case("samples-1e7", ["sweep", "s.yaml"],
         ["the spec resolves to 240,000,000 runs (about 480 GB of run records in memory), more than the "
          "2,000,000 one sweep may hold; split the sweep"],
         {"s.yaml": "samples: 10000000\nplant: {beta: {distribution: uniform, low: 1, high: 2}}\n"}),
    Case("samples-1e9", ["validate", "s.yaml"],
         ["the spec resolves to 2.4e+10 runs (about 48,000 GB of run records in memory), more than the "
          "2,000,000 one sweep may hold; split the sweep"],
         {"s.yaml": "samples: 1000000000\nplant: {beta: {distribution: uniform, low: 1, high: 2}}\n"}),
    Case("work-budget", ["sweep", "s.yaml"],
         ["the spec asks for 2.12e+11 run-steps (240,000 runs), about 5.4 h at the engine's 11 M run-steps/s: beyond "
          "the budget of 2e+10 run-steps (about 30 min); use fewer runs or a larger simulation.step, or pass --force "
          "to run it anyway"],
         {"s.yaml": "samples: 10000\nplant: {beta: {distribution: uniform, low: 1, high: 2}}\n"
                    "simulation: {step: 1.0e-5}\n"}),
    Case("work-budget-simulate", ["simulate", "s.yaml", "--system", "standard"],
         ["the spec asks for 2.3e+10 run-steps (1 run), about 35 min at the engine's 11 M run-steps/s: beyond the "
          "budget of 2e+10 run-steps (about 30 min); use fewer runs or a larger simulation.step, or pass --force to "
          "run it anyway"],
         {"s.yaml": "simulation: {step: 1.0e-9, record_every: 1000000}\nreference: {freqs: [0.1]}\n"}),
    Case("simulate-run-cap", ["simulate", "s.yaml"],
         ["simulate: the spec selects 4,000 runs, which would write 8,001 files (a CSV and a plot per run; at most "
          "500 runs); choose runs with --system and --freq, or use 'nestedctl sweep' for F and P alone"],
         {"s.yaml": "samples: 1000\nplant: {beta: {distribution: uniform, low: 1, high: 2}}\n"
                    "reference: {freqs: [0.5]}\n"}),
    Case("simulate-series-memory", ["simulate", "s.yaml", "--system", "standard"],
         ["simulation.record_every: 1 records 13,000,000 samples in all, about 0.624 GB of time series (at most "
          "0.5 GB); record less often (a larger simulation.record_every) or select fewer runs"],
         {"s.yaml": "simulation: {step: 1.0e-6, record_every: 1}\nreference: {freqs: [0.2]}\n"}),
    # YAML and files that are not what they seem
    Case("yaml-billion-laughs", ["validate", "s.yaml"],
         ["s.yaml: the document expands (through YAML aliases) to more than 1,000,000 values, more than a spec may "
          "hold"], {"s.yaml": _yaml_bomb()}),
    Case("yaml-recursive-alias", ["validate", "s.yaml"],
         ["s.yaml: a YAML alias refers to a node that contains it (a recursive document)"],
         {"s.yaml": "plant:\n  beta: &a [1.0, *a]\n"}),
    Case("yaml-nested-too-deeply", ["validate", "s.yaml"], ["s.yaml: the YAML is nested too deeply"],
         {"s.yaml": "plant: {beta: " + "[" * 50_000 + "]" * 50_000 + "}\n"}),
    Case("spec-fifo", ["sweep", "s.yaml"], ["s.yaml: is a FIFO, not a regular file; give a file"], fifo="s.yaml"),
    Case("spec-dev-zero", ["validate", "/dev/zero"], ["/dev/zero: is a device, not a regular file; give a file"]),
    Case("spec-too-big", ["validate", "s.yaml"],
         ["s.yaml: is 10.5 MB, more than the 10 MB a spec or table file may be"],
         {"s.yaml": "# padding\n" + " " * 10_500_000}),
    Case("friction-table-fifo", ["validate", "s.yaml"],
         ["plant.friction.file: 'curve.csv': is a FIFO, not a regular file; give a file"],
         {"s.yaml": "plant: {friction: {model: table, file: curve.csv}}\n"}, fifo="curve.csv"),
    Case("compare-table-fifo", ["validate", "s.yaml"],
         ["outputs.compare: 't.csv': is a FIFO, not a regular file; give a file"],
         {"s.yaml": "outputs: {compare: t.csv}\n"}, fifo="t.csv"),
    # misleading messages, now saying what is wrong
    Case("design-ts-1e-6-in-spec", ["sweep", "s.yaml"],
         [f"design.ts: 1e-06 s is too short: its poles (up to 5.48e+06 1/s) are beyond the 20000 1/s {TOO_SHORT} "
          "(ts >= 0.00027 s)"], {"s.yaml": "design: {ts: 1.0e-6}\n"}),
    Case("design-alpha-1e300", ["design", "--alpha", "1e300"],
         ["model.alpha: 1e+300 1/s is beyond the design's range: the model's pole at -alpha is faster than the "
          f"20000 1/s {TOO_SHORT}"]),
    Case("design-alpha-ts", ["design", "--alpha", "5000", "--ts", "2"],
         ["model.alpha: 5000 1/s is beyond the design's range: alpha * ts = 1e+04, more than 1000 (the model's "
          "velocity time constant 1/alpha would be over 1000 times shorter than the settling time ts, a spread pole "
          "placement cannot handle in double precision)"]),
    Case("design-tso-tiny", ["design", "--tso", "1e-9"],
         ["design.tso: 1e-09 s is too short: its observer poles (up to 4.68e+09 1/s) are beyond the 1e+06 1/s "
          f"{TOO_SHORT} (tso >= 4.7e-06 s)"]),
    Case("design-beta-1e300", ["design", "--beta", "1e300"],
         ["model.beta: 1e+300 is beyond the design's range of input gains (1e-12 to 1e+12 m/s^2 per V): the gains "
          "scale as 1/beta"]),
    Case("design-tso-ratio-in-spec", ["validate", "s.yaml"],
         ["design.tso_ratio: 1e-05 makes tso 2.5e-06 s, too short: its observer poles (up to 1.87e+06 1/s) are beyond "
          f"the 1e+06 1/s {TOO_SHORT} (tso >= 4.7e-06 s)"], {"s.yaml": "design: {tso_ratio: 1.0e-5}\n"}),
    Case("amplitude-1e12", ["sweep", "s.yaml"],
         ["reference.amplitude: 1e+12 m is beyond a physical range (at most 1000 m; the paper's is 0.05 m)"],
         {"s.yaml": "reference: {amplitude: 1.0e12}\n"}),
    Case("duplicate-sweep-values", ["sweep", "s.yaml"], ["plant.beta: lists 1.3 twice; each swept value must differ"],
         {"s.yaml": "plant: {beta: [1.3, 1.3]}\n"}),
    Case("duplicate-friction-values", ["sweep", "s.yaml"],
         ["plant.friction.Fs: lists 0.5 twice; each swept value must differ",
          "plant.friction.sign: lists 'tanh' twice; each swept value must differ"],
         {"s.yaml": "plant: {friction: {model: stribeck, Fs: [0.5, 0.6, 0.5], sign: [tanh, tanh]}}\n"}),
    Case("alpha-varied-under-stribeck", ["sweep", "s.yaml"],
         ["plant.alpha: varied, but under friction model 'stribeck' the plant's viscous term is plant.friction.sigma "
          "(1.31), so plant.alpha does not change the plant; vary plant.friction.sigma instead, or set it to null to "
          "take plant.alpha (model.alpha varies the design model)"],
         {"s.yaml": "samples: 4\nplant:\n  alpha: {distribution: uniform, low: 0.91, high: 1.69}\n"
                    "  friction: {model: stribeck}\nmodel: {alpha: 1.3}\n"}),
    Case("alpha-varied-under-lugre-sigma2", ["validate", "s.yaml"],
         ["plant.alpha: varied, but under friction model 'lugre' the plant's viscous term is plant.friction.sigma2 "
          "(1.31), so plant.alpha does not change the plant; vary plant.friction.sigma2 instead, or set it to null to "
          "take plant.alpha (model.alpha varies the design model)"],
         {"s.yaml": "plant: {alpha: [1.0, 1.3], friction: {model: lugre, sigma2: 1.31}}\n"
                    "simulation: {step: 1.0e-5}\n"}),
    Case("alpha-varied-under-table", ["validate", "s.yaml"],
         ["plant.alpha: varied, but the friction table gives the whole curve F(v), so plant.alpha does not change the "
          "plant; vary the table (model.alpha varies the design model)"],
         {"s.yaml": "plant: {alpha: [1.0, 1.3], friction: {model: table, v: [-1, 0, 1], F: [-1, 0, 1]}}\n"}),
]


def _snapshot(root: Path) -> dict[str, tuple[int, int, str]]:
    """Every entry under ``root``: (mode, size, sha256 of a regular file's content)."""
    out: dict[str, tuple[int, int, str]] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = p.lstat()
            digest = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() and not p.is_symlink() else ""
            out[str(p.relative_to(root))] = (st.st_mode, st.st_size, digest)
    return out


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_line_exit_1_and_changes_nothing(case: Case, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    for name, content in case.files.items():
        if isinstance(content, bytes):
            (tmp_path / name).write_bytes(content)
        else:
            (tmp_path / name).write_text(content)
    if case.fifo:
        os.mkfifo(tmp_path / case.fifo)
    monkeypatch.chdir(tmp_path)
    before = _snapshot(tmp_path)
    code, out, err = run_cli(*case.args)
    assert code == 1, (out, err)
    assert "Traceback" not in err
    assert err.splitlines() == [f"error: {line}" for line in case.lines]
    assert _snapshot(tmp_path) == before


def test_force_lifts_the_budget_and_validate_prints_the_estimate(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.yaml").write_text("samples: 10000\nplant: {beta: {distribution: uniform, low: 1, high: 2}}\n"
                                     "simulation: {step: 1.0e-5}\n")
    code, out, _ = run_cli("validate", "s.yaml", "--force")
    assert code == 0
    assert ("estimate: 240,000 runs, 2.12e+11 run-steps: about 5.4 h of simulation at 11 M run-steps/s (the budget "
            "without --force: 2e+10 run-steps)") in out
    code, out, _ = run_cli("validate", "s.yaml")
    assert code == 1
    (tmp_path / "s.yaml").write_text("reference: {freqs: [1]}\nsystems: [standard]\n")
    code, out, _ = run_cli("validate", "s.yaml")
    assert code == 0 and "estimate: 1 run, 8,000 run-steps: about 0.00073 s of simulation" in out


def test_the_shipped_specs_are_within_the_budget() -> None:
    for path in sorted((Path(__file__).resolve().parent.parent / "configs").glob("*.yaml")):
        load_spec(path)  # raises beyond the budget


def test_an_empty_spec_prints_no_nan_no_warning_and_no_claims(tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "empty.yaml").write_text("")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, out, err = run_cli("sweep", "empty.yaml", "--out", "out")
    assert code == 0, err
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert "nan" not in (out + err).lower() and "FAILED" not in out and "claims" not in out
    assert "nan" not in (tmp_path / "out" / "manifest.json").read_text()


def test_claims_that_cannot_be_evaluated_say_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # a linear plant compared with table2 at the paper's frequencies: no peak error to cut
    monkeypatch.chdir(tmp_path)
    (tmp_path / "linear.yaml").write_text("outputs: {compare: table2}\n")
    code, out, err = run_cli("sweep", "linear.yaml", "--out", "out")
    assert code == 0, err
    assert "the paper's claims about its Table II (the spec compares with table2 at the paper's frequencies):" in out
    assert ("[cannot be evaluated] at 0.2 Hz the reduced-order observer cuts the peak error of x3-measured by at "
            "least 35% (cannot be evaluated: x3-measured's peak error is 0 mm, nothing to cut (a plant without "
            "friction?))") in out
    assert "nan" not in (out + err).lower()
    assert "cannot be evaluated" in (tmp_path / "out" / "comparison.md").read_text()


def test_claims_are_not_checked_for_a_study_that_is_not_the_papers(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "other.yaml").write_text("plant: {friction: {model: stribeck}}\nreference: {freqs: [0.5, 1.0]}\n"
                                         "outputs: {compare: table2}\n")
    code, out, _ = run_cli("sweep", "other.yaml", "--out", "out")
    assert code == 0
    assert "[FAILED]" not in out and "[checked]" not in out
    assert ("the paper's claims about its Table II are not checked: the spec's frequencies are not the paper's "
            "(0.2, 0.5, 0.8, 1, 1.5, 2 Hz)") in out


def test_lapack_prints_nothing_for_an_absurd_alpha() -> None:
    # LAPACK writes "** On entry to DLASCL ..." to the process's stdout, which CliRunner cannot see
    proc = subprocess.run([sys.executable, "-m", "nestedctl.cli", "design", "--alpha", "1e300"],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 1 and proc.stdout == ""
    assert proc.stderr.startswith("error: model.alpha: 1e+300 1/s is beyond the design's range")


def test_bad_option_types_keep_clicks_exit_2_with_usage() -> None:
    code, _, err = run_cli("design", "--ts", "fast")
    assert code == 2
    assert err.startswith("Usage: nestedctl design [OPTIONS]") and "Invalid value for '--ts'" in err


def test_version() -> None:
    code, out, _ = run_cli("--version")
    assert code == 0 and out.strip() == f"nestedctl {__version__}"
