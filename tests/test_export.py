"""``nestedctl export``: the C, Python and JSON forms give the discrete controller's outputs."""

from __future__ import annotations

import ast
import ctypes
import importlib.util
import json
import shutil
import subprocess
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import control
import numpy as np
import pytest

from nestedctl import schema
from nestedctl.api import spec_u_max as _spec_u_max
from nestedctl.catalog import ARCHITECTURES as SYSTEMS
from nestedctl.design import nested_design
from nestedctl.discrete import discrete_nested_design, discrete_standard_design, discretized_controller
from nestedctl.export import load_controller
from tests.conftest import run_cli

CC = shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")
T = 0.002
#: Relative agreement (to the largest |u|) of the double forms with python-control, and of the float build.
DOUBLE_RTOL = 1e-12
FLOAT_RTOL = 1e-5


def inputs(n: int = 600, seed: int = 7) -> np.ndarray:
    """A recorded input sequence: random r, y (m) and v (m/s), n x 3."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.normal(0, 0.1, n), rng.normal(0, 0.1, n), rng.normal(0, 0.3, n)])


def reference_u(ctrl: control.StateSpace, w: np.ndarray) -> np.ndarray:
    return np.asarray(control.forced_response(ctrl, U=w.T).outputs).ravel()


def discrete_controller(system: str, T: float = T) -> control.StateSpace:
    if system == "standard":
        return discrete_standard_design(T=T).controller()
    return discrete_nested_design(T=T).controller(system)


def export(tmp_path: Path, system: str, *args: str, name: str = "out") -> Path:
    out = tmp_path / name
    code, stdout, err = run_cli("export", "--system", system, "--sample-period", str(T), "--out", str(out), *args)
    assert code == 0, err
    assert f"wrote {out}/" in stdout
    return out


def build(tmp_path: Path, c_file: Path) -> ctypes.CDLL:
    assert CC is not None
    lib = tmp_path / (c_file.stem + ".so")
    subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-shared", "-fPIC",
                    "-o", str(lib), str(c_file)], check=True, capture_output=True, timeout=60)
    return ctypes.CDLL(str(lib))


def run_c(lib: ctypes.CDLL, name: str, nx: int, w: np.ndarray, single: bool = False) -> np.ndarray:
    real = ctypes.c_float if single else ctypes.c_double

    class State(ctypes.Structure):
        _fields_ = [("x", real * nx)]

    init, step = getattr(lib, f"{name}_init"), getattr(lib, f"{name}_step")
    init.argtypes, init.restype = [ctypes.POINTER(State)], None
    step.argtypes, step.restype = [ctypes.POINTER(State), real, real, real], real
    state = State()
    for i in range(nx):
        state.x[i] = 1234.0  # init() must clear it
    init(ctypes.byref(state))
    return np.array([step(ctypes.byref(state), *row) for row in w])


def load_module(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_python(module: Any, w: np.ndarray) -> np.ndarray:
    x = module.init()
    return np.array([module.step(x, float(r), float(y), float(v)) for r, y, v in w])


def assert_close(got: np.ndarray, want: np.ndarray, rtol: float) -> None:
    scale = float(np.max(np.abs(want)))
    assert scale > 0.1  # the controller did something
    np.testing.assert_allclose(got, want, rtol=0, atol=rtol * scale)


@needs_cc
@pytest.mark.parametrize("system", SYSTEMS)
def test_the_c_code_gives_the_discrete_controllers_outputs(tmp_path: Path, system: str) -> None:
    out = export(tmp_path, system, "--format", "c")
    name = "nestedctl_" + system.replace("-", "_")
    ctrl = discrete_controller(system)
    w = inputs()
    want = reference_u(ctrl, w)
    assert_close(run_c(build(tmp_path, out / f"{name}.c"), name, ctrl.nstates, w), want, DOUBLE_RTOL)
    header = (out / f"{name}.h").read_text()
    assert "the discrete design" in header and f"{system} controller" in header and "r, y, v" in header


@needs_cc
@pytest.mark.parametrize("system", ["standard", "nested-reduced"])
def test_the_float_build_agrees_to_single_precision(tmp_path: Path, system: str) -> None:
    out = export(tmp_path, system, "--format", "c", "--float")
    name = "nestedctl_" + system.replace("-", "_")
    text = (out / f"{name}.c").read_text()
    assert "double" not in text and "float" in text
    ctrl = discrete_controller(system)
    w = inputs()
    want = reference_u(ctrl, w)
    got = run_c(build(tmp_path, out / f"{name}.c"), name, ctrl.nstates, w, single=True)
    assert_close(got, want, FLOAT_RTOL)
    assert np.max(np.abs(got - want)) > 0  # it is single precision


@needs_cc
@pytest.mark.parametrize("method", ["zoh", "tustin", "foh"])
def test_a_discretized_continuous_controller_exports_too(tmp_path: Path, method: str) -> None:
    out = export(tmp_path, "nested-observer", "--format", "c", "--format", "python", "--method", method)
    ctrl = discretized_controller(nested_design(), "nested-observer", T, method)
    w = inputs()
    want = reference_u(ctrl, w)
    name = "nestedctl_nested_observer"
    assert_close(run_c(build(tmp_path, out / f"{name}.c"), name, ctrl.nstates, w), want, DOUBLE_RTOL)
    assert_close(run_python(load_module(out / f"{name}.py"), w), want, DOUBLE_RTOL)
    assert f"discretized by {method}" in (out / f"{name}.h").read_text()


@pytest.mark.parametrize("system", SYSTEMS)
def test_the_python_module_gives_the_discrete_controllers_outputs(tmp_path: Path, system: str) -> None:
    out = export(tmp_path, system, "--format", "python")
    path = out / f"nestedctl_{system.replace('-', '_')}.py"
    tree = ast.parse(path.read_text())
    assert not [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]  # self-contained
    module = load_module(path)
    ctrl = discrete_controller(system)
    assert module.SAMPLE_PERIOD == T and tuple(ctrl.state_labels) == module.STATES and module.U_MAX is None
    w = inputs()
    assert_close(run_python(module, w), reference_u(ctrl, w), DOUBLE_RTOL)


@pytest.mark.parametrize("system", SYSTEMS)
def test_json_round_trips_exactly(tmp_path: Path, system: str) -> None:
    out = export(tmp_path, system, "--format", "json", "--u-max", "12")
    path = out / f"nestedctl_{system.replace('-', '_')}.json"
    loaded = load_controller(path)
    ctrl = discrete_controller(system)
    for mine, theirs in ((loaded.A, ctrl.A), (loaded.B, ctrl.B), (loaded.C, ctrl.C), (loaded.D, ctrl.D)):
        assert np.array_equal(mine, np.asarray(theirs))
    assert loaded.T == T and loaded.u_max == 12.0 and loaded.states == tuple(ctrl.state_labels)
    assert np.array_equal(loaded.x0, np.zeros(ctrl.nstates))
    assert loaded.design["system"] == system and loaded.design["domain"] == "discrete"
    assert loaded.design["method"] is None and loaded.design["alpha"] == 1.3 and loaded.design["tsv"] == 0.25
    data = json.loads(path.read_text())
    assert [i["name"] for i in data["inputs"]] == ["r", "y", "v"] and [i["unit"] for i in data["inputs"]] == \
        ["m", "m", "m/s"]
    assert data["outputs"] == [{"name": "u", "unit": "V"}]
    ss = loaded.statespace()
    assert ss.dt == T and list(ss.input_labels) == ["r", "y", "v"]


@needs_cc
def test_saturation_is_applied_in_step(tmp_path: Path) -> None:
    out = export(tmp_path, "nested-measured", "--format", "c", "--format", "python", "--u-max", "0.5")
    name = "nestedctl_nested_measured"
    ctrl = discrete_controller("nested-measured")
    w = inputs()
    want = np.clip(reference_u(ctrl, w), -0.5, 0.5)  # the states are not clamped, so clipping u is all
    assert np.sum(np.abs(want) == 0.5) > 10
    np.testing.assert_allclose(run_c(build(tmp_path, out / f"{name}.c"), name, ctrl.nstates, w), want,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(run_python(load_module(out / f"{name}.py"), w), want, rtol=0, atol=1e-12)
    assert "#define NESTEDCTL_NESTED_MEASURED_U_MAX 0.5" in (out / f"{name}.h").read_text()


def test_export_takes_the_design_from_a_config(tmp_path: Path) -> None:
    cfg = tmp_path / "spec.yaml"
    cfg.write_text("plant: {alpha: 1.0, beta: 2.0}\ndesign: {ts: 2.0, tsv: 0.4}\n")
    out = export(tmp_path, "standard", "--config", str(cfg), "--ts", "1.5")
    loaded = load_controller(out / "nestedctl_standard.json")
    assert (loaded.design["alpha"], loaded.design["beta"], loaded.design["ts"]) == (1.0, 2.0, 1.5)
    want = discrete_standard_design(1.0, 2.0, 1.5, T).controller()
    assert np.array_equal(loaded.A, want.A) and np.array_equal(loaded.D, want.D)
    # a second export replaces the folder whole
    out2 = export(tmp_path, "nested-reduced", "--format", "python")
    assert out2 == out and sorted(p.name for p in out.iterdir()) == [".nestedctl", ".nestedctl-files",
                                                                    "nestedctl_nested_reduced.py"]


def test_the_spec_saturation_limit_is_read_when_the_spec_has_one() -> None:
    assert _spec_u_max(SimpleNamespace(values={"actuator.u_max": (7.5,)})) == 7.5
    assert _spec_u_max(SimpleNamespace(values={}, actuator=SimpleNamespace(u_max=3))) == 3.0
    assert _spec_u_max(SimpleNamespace(values={})) is None


BAD = [
    (["--alpha", "0"], "error: model.alpha: 0.0 must be > 0"),
    (["--beta", "-1.3"], "error: model.beta: -1.3 must be > 0"),
    (["--beta", "inf"], "error: model.beta: inf must be a finite number"),
    (["--ts", "nan"], "error: design.ts: nan must be a finite number"),
    (["--ts", "-1"], "error: design.ts: -1.0 must be > 0"),
    (["--tsv", "-0.25"], "error: design.tsv: -0.25 must be > 0"),
    (["--tsv", "1.5"], "error: design.tsv: 1.5 must be smaller than design.ts (1)"),
    (["--tsv", "0.2", "--tso", "0.3"], "error: design.tso: 0.3 must be smaller than design.tsv (0.2)"),
    (["--tso", "inf"], "error: design.tso: inf must be a finite number"),
    (["--tso", "0"], "error: design.tso: 0.0 must be > 0"),
    (["--sample-period", "0"], "error: --sample-period: 0.0 must be > 0"),
    (["--sample-period", "-0.001"], "error: --sample-period: -0.001 must be > 0"),
    (["--sample-period", "nan"], "error: --sample-period: nan must be a finite number"),
    (["--sample-period", "inf"], "error: --sample-period: inf must be a finite number"),
    (["--sample-period", "0.2"], "error: --sample-period: 0.2 s is too long for the observer's poles: s = "
                                 "-48.64-28.08j 1/s has |Im(s)| T = 5.62 >= pi, so z = exp(s T) would stand for a "
                                 "slower pole (sample_period < 0.112 s)"),
    (["--system", "nested"], "error: --system: 'nested' must be one of standard, nested-measured, nested-observer, "
                             "nested-reduced"),
    (["--method", "bilinear"], "error: --method: 'bilinear' must be one of zoh, foh, tustin, euler, backward_diff"),
    (["--format", "xml"], "error: --format: 'xml' must be one of json, c, python"),
    (["--format", "c", "--format", "pdf"], "error: --format: 'pdf' must be one of json, c, python"),
    (["--u-max", "0"], "error: --u-max: 0.0 must be > 0"),
    (["--u-max", "nan"], "error: --u-max: nan must be a finite number"),
    (["--config", "does-not-exist.yaml"], "error: does-not-exist.yaml: no such file"),
]


@pytest.mark.parametrize(("args", "message"), BAD, ids=lambda x: " ".join(x) if isinstance(x, list) else "")
def test_bad_input_exits_1_with_one_line_and_writes_nothing(tmp_path: Path, args: list[str], message: str) -> None:
    base = {"--system": "nested-reduced", "--sample-period": "0.001"}
    for i in range(0, len(args), 2):
        base.pop(args[i], None)
    extra = [x for kv in base.items() for x in kv]
    out = tmp_path / "out"
    code, stdout, err = run_cli("export", *extra, *args, "--out", str(out))
    assert (code, stdout, err.strip()) == (1, "", message)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_a_foreign_out_folder_is_refused(tmp_path: Path) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    code, _, err = run_cli("export", "--system", "standard", "--sample-period", "0.001", "--out", str(mine))
    assert code == 1
    assert err.strip() == (f"error: --out: {str(mine)!r} exists and was not written by nestedctl; "
                           "choose a new folder or remove it")
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    (mine / "notes.txt").unlink()
    (mine / ".nestedctl").write_text('{"written_by": "nestedctl", "command": "sweep"}\n')
    code, _, err = run_cli("export", "--system", "standard", "--sample-period", "0.001", "--out", str(mine))
    assert code == 1
    assert err.strip() == (f"error: --out: {str(mine)!r} holds the results of 'nestedctl sweep', which "
                           "'nestedctl export' does not replace; choose another folder")


def test_export_help_says_what_it_writes() -> None:
    code, out, _ = run_cli("export", "--help")
    assert code == 0
    for words in ("difference equations", "initial state zeros", "--method", "discrete design", "--float", "--u-max"):
        assert words in out


def test_the_specs_actuator_u_max_is_the_default_limit(tmp_path: Path) -> None:
    if not hasattr(schema, "Actuator"):
        pytest.skip("the spec has no actuator.u_max before the engine work (issue 11) is merged")
    cfg = tmp_path / "spec.yaml"
    cfg.write_text("actuator: {u_max: 6.0}\n")
    out = export(tmp_path, "standard", "--config", str(cfg))
    assert load_controller(out / "nestedctl_standard.json").u_max == 6.0
    out = export(tmp_path, "standard", "--config", str(cfg), "--u-max", "2.5", name="given")
    assert load_controller(out / "nestedctl_standard.json").u_max == 2.5
    cfg.write_text("actuator: {u_max: [5.0, 6.0]}\n")
    code, _, err = run_cli("export", "--config", str(cfg), "--system", "standard", "--sample-period", "0.001",
                           "--out", str(tmp_path / "swept"))
    assert (code, err.strip()) == (1, "error: actuator.u_max: the spec sweeps it; 'export' writes one controller, "
                                      "give a single value")
