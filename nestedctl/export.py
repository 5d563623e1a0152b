"""Controllers as difference equations for a rig: JSON, a C ``.h``/``.c`` pair, a Python module.

Every form holds the same controller: ``x[k+1] = A x[k] + B w[k]``, ``u[k] = C x[k] + D w[k]``
with ``w = [r, y, v]`` (r and y in m, v in m/s), u in V, the initial state zero, the sample
period, the saturation limit (if any: ``u`` is clipped to ``[-u_max, u_max]``; the states are
not) and the design it came from. The generated code computes ``x[k+1]`` as
``x[k] + ((A - I) x[k] + B w[k])``, which keeps the precision of states that change little per
sample (A near I) -- in doubles and, above all, in floats.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from nestedctl import blocks
from nestedctl.controllers import ControllerBlock
from nestedctl.discrete import INPUTS, OUTPUTS, state_meaning
from nestedctl.errors import ConfigError
from nestedctl.files import read_text
from nestedctl.friction import make_model, viscous_slope
from nestedctl.rig import sampled_loop_problem
from nestedctl.spec import Experiment, hardware

if TYPE_CHECKING:
    import control

Array = NDArray[np.float64]
#: Written into every JSON export; load_controller refuses others.
JSON_KIND = "nestedctl controller"
JSON_VERSION = 1
#: What each architecture is, for the files' headers.
SYSTEM_MEANING = {
    "standard": "the standard integral tracking system, Sec. II",
    "nested-measured": "the nested velocity/position system with the velocity integrator x3 fed back, Sec. III",
    "nested-observer": "the nested system with the full-order observer of x3 fed back",
    "nested-reduced": "the nested system with the reduced-order observer of x3 fed back",
}


@dataclass(frozen=True)
class ControllerExport:
    """A discrete controller as exported.

    Attributes
    ----------
    system : the architecture (standard, nested-measured, nested-observer, nested-reduced).
    T : sample period (s).
    A, B, C, D : ``x[k+1] = A x[k] + B [r, y, v]``, ``u[k] = C x[k] + D [r, y, v]``
        (A n x n, B n x 3, C 1 x n, D 1 x 3).
    states : the state names (see :func:`nestedctl.discrete.state_meaning`).
    x0 : the initial state (zeros).
    u_max : the saturation limit (V), or None.
    design : how the controller was made: alpha, beta, ts, tsv, tso, pole_source, domain
        ("discrete" or "continuous"), method (None for the discrete design, else the
        discretization of the continuous controller), nestedctl's version.
    closed_loop : the sampled loop it closes with the spec's plant (:func:`sampled_loop`): its
        largest eigenvalue magnitude ``max_abs_z`` and the plant and rig it was computed with.
    """

    system: str
    T: float
    A: Array
    B: Array
    C: Array
    D: Array
    states: tuple[str, ...]
    x0: Array
    u_max: float | None
    design: dict[str, Any] = field(default_factory=dict)
    closed_loop: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The C/Python name: ``nestedctl_<system>`` with ``_`` for ``-``."""
        return "nestedctl_" + self.system.replace("-", "_")

    @property
    def description(self) -> str:
        d = self.design
        how = ("the discrete design (ZOH design model, discrete integrators, poles z = exp(s T))"
               if d.get("method") is None else
               f"the continuous design's controller discretized by {d['method']} (python-control sample_system)")
        return (f"{self.system} controller, {SYSTEM_MEANING.get(self.system, 'a controller')} (Vaccaro, "
                f"'Friction Compensation Without a Friction Model', ACC 2012); sample period T = {self.T!r} s; "
                f"{how}")

    def meaning(self, state: str) -> str:
        """What the controller state ``state`` is."""
        return state_meaning(state, self.system, self.design.get("method"))

    def statespace(self) -> control.StateSpace:
        """The controller as a python-control ``StateSpace`` (dt = T) from (r, y, v) to u."""
        import control  # noqa: PLC0415 - python-control costs more start-up than numpy, pandas and matplotlib together

        return control.ss(self.A, self.B, self.C, self.D, dt=self.T, inputs=[n for n, _ in INPUTS],
                          outputs=[n for n, _ in OUTPUTS], states=list(self.states), name=f"{self.system} controller")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready data (every float exact: JSON numbers hold Python's repr)."""
        return {
            "kind": JSON_KIND, "version": JSON_VERSION,
            "description": self.description,
            "equations": "x[k+1] = A x[k] + B w[k], u[k] = C x[k] + D w[k], w = [r, y, v]; "
                         "u clipped to [-u_max, u_max] if u_max is not null (the states are not)",
            "system": self.system, "sample_period_s": self.T,
            "inputs": [{"name": n, "unit": u} for n, u in INPUTS],
            "outputs": [{"name": n, "unit": u} for n, u in OUTPUTS],
            "states": [{"name": s, "meaning": self.meaning(s)} for s in self.states],
            "A": _lists(self.A), "B": _lists(self.B), "C": _lists(self.C), "D": _lists(self.D),
            "x0": [float(x) for x in self.x0], "u_max": self.u_max, "design": self.design,
            **({"closed_loop": self.closed_loop} if self.closed_loop else {}),
        }


def _lists(m: Array) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.atleast_2d(m)]


def controller_export(ctrl: control.StateSpace, system: str, design: dict[str, Any],
                      u_max: float | None = None) -> ControllerExport:
    """Wrap a discrete controller ``StateSpace`` (dt > 0, inputs r, y, v, output u) for export."""
    A, B, C, D = (np.array(m, dtype=float) for m in (ctrl.A, ctrl.B, ctrl.C, ctrl.D))
    n = A.shape[0]
    if B.shape != (n, 3) or C.shape != (1, n) or D.shape != (1, 3):
        raise ValueError(f"controller: expected 3 inputs and 1 output, got B {B.shape}, C {C.shape}, D {D.shape}")
    for name, m in (("A", A), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(m)):
            raise ConfigError(f"controller: its {name} matrix is not finite")
        m.setflags(write=False)
    x0 = np.zeros(n)
    x0.setflags(write=False)
    return ControllerExport(system, float(ctrl.dt), A, B, C, D, tuple(str(s) for s in ctrl.state_labels), x0,
                            None if u_max is None else float(u_max), dict(design))


def sampled_loop(exp: ControllerExport, spec: Experiment) -> tuple[dict[str, Any], str | None]:
    """The loop ``exp`` closes with ``spec``'s plant (its first parameter point: plant.alpha, plant.beta,
    the friction's viscous slope, a belt) and rig (the velocity measurement, a delay), sampled at
    ``exp.T``: as sweep checks a run's loop before simulating it (the same loop matrix,
    :func:`nestedctl.blocks.loop_eigenvalues`, and the same verdict,
    :func:`nestedctl.rig.sampled_loop_problem`).

    Returns ``({"max_abs_z": ..., "plant": {...}}, problem)``: problem is None for a stable loop, else
    ``"the sampled loop is unstable (largest |z| = ...)"``."""
    point = next(spec.points())
    friction = make_model(spec.friction_model, {k.split(".")[-1]: v for k, v in point.items()
                                                if k.startswith("plant.friction.")}, "plant.friction")
    hw = hardware(point | {"controller.sample_period": exp.T})
    plant = blocks.plant_block(float(point["plant.beta"]), hw.belt, hw.lag)
    slope = float(viscous_slope(friction, float(point["plant.alpha"])))
    method = exp.design.get("method") or "discrete design"
    n = exp.A.shape[0]
    ctrl = ControllerBlock(exp.system, exp.A, exp.B, exp.C, exp.D, exp.states, tuple(range(n)), exp.T,
                                  method)
    z = blocks.loop_eigenvalues(plant, np.full(len(plant.sites), slope), ctrl, hw.velocity, hw.velocity_tau,
                                hw.delay)
    big = float(np.max(np.abs(z)))
    info: dict[str, Any] = {
        "max_abs_z": big,
        "plant": {"alpha": float(point["plant.alpha"]), "beta": float(point["plant.beta"]),
                  "friction": spec.friction_model, "viscous_slope": slope,
                  "belt": hw.belt is not None, "velocity": hw.velocity, "delay": hw.delay},
        "definition": "the largest |z| of the loop at the sample instants (plant under a zero-order hold, "
                      "friction replaced by its viscous slope); stable below 1",
    }
    return info, sampled_loop_problem(big, exp.T, method, hw.delay)


def load_controller(path: str | Path) -> ControllerExport:
    """Read a JSON export back (the same matrices, bit for bit). Raises ConfigError for a bad file."""
    path = Path(path)
    text = read_text(path, str(path))  # a regular file of at most 10 MB (a FIFO would block forever)
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ConfigError(f"{path}: not JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("kind") != JSON_KIND:
        raise ConfigError(f"{path}: not a nestedctl controller export (no \"kind\": \"{JSON_KIND}\")")
    try:
        A, B, C, D = (_matrix(data[k], k) for k in "ABCD")
        n = A.shape[0]
        if A.shape != (n, n) or B.shape != (n, 3) or C.shape != (1, n) or D.shape != (1, 3):
            raise ValueError(f"matrix shapes A {A.shape}, B {B.shape}, C {C.shape}, D {D.shape}")
        states = tuple(str(s["name"]) for s in data["states"])
        x0 = np.array(data["x0"], dtype=float)
        T = float(data["sample_period_s"])
        u_max = None if data["u_max"] is None else float(data["u_max"])
        if len(states) != n or x0.shape != (n,) or not (T > 0 and math.isfinite(T)):
            raise ValueError("states, x0 or sample_period_s do not fit the matrices")
        loop = data.get("closed_loop") or {}
        if not isinstance(loop, dict):
            raise ValueError("closed_loop must be an object")
        result = ControllerExport(str(data["system"]), T, A, B, C, D, states, x0, u_max, dict(data["design"]),
                                  dict(loop))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: a bad controller export: {exc}") from None
    return result


def _matrix(value: Any, name: str) -> Array:
    m = np.array(value, dtype=float)
    if m.ndim != 2 or not np.all(np.isfinite(m)):
        raise ValueError(f"{name} must be a finite matrix (a list of rows)")
    return m


def json_text(exp: ControllerExport) -> str:
    return json.dumps(exp.to_dict(), indent=2) + "\n"


# --- C ------------------------------------------------------------------------------------------

def type_range_problem(x: float, single: bool) -> str | None:
    """Why the finite, nonzero ``x`` has no usable C literal in ``float`` (``single``) or ``double``: beyond
    the type's largest value (it would be inf), or so small that it is not a normal number of the type
    (below about 1.2e-38 in float, 2.2e-308 in double; it rounds to 0 or loses its digits). None if it fits."""
    info = np.finfo(np.float32 if single else np.float64)
    kind = "float" if single else "double"
    if abs(x) > float(info.max):
        return f"is beyond the range of C {kind} (at most {float(info.max):.4g})"
    if x != 0 and abs(x) < float(info.tiny):
        return f"is below the smallest normal C {kind} ({float(info.tiny):.4g}; it rounds to 0 or loses its digits)"
    return None


def _c_number(x: float, single: bool, what: str = "a value") -> str:
    """A C literal of the finite ``x`` (every literal is valid C: never inf or nan)."""
    x = float(x)
    if not math.isfinite(x):
        raise ConfigError(f"{what}: {x!r} is not finite and has no C literal")
    if x == 0:
        return "0.0f" if single else "0.0"
    if single and abs(x) > float(np.finfo(np.float32).max):  # it would be inf (and a RuntimeWarning)
        raise ConfigError(f"{what}: {x!r} {type_range_problem(x, single)}; export it without --float (in double)")
    if single:
        return f"{float(np.float32(x))!r}f"
    text = repr(x)
    return text if ("." in text or "e" in text) else text + ".0"


def _c_vector(v: Array, single: bool, what: str = "a value") -> str:
    return "{" + ", ".join(_c_number(x, single, what) for x in v) + "}"


def _c_matrix(m: Array, single: bool, what: str = "a matrix") -> str:
    rows = [_c_vector(row, single, what) for row in np.atleast_2d(m)]
    return "{\n    " + ",\n    ".join(rows) + "\n}"


def _header_comment(exp: ControllerExport, what: str) -> str:
    d = exp.design
    params = ", ".join(f"{k} = {'none' if v is None else v}" for k, v in d.items())
    lines = [
        f"{what} -- generated by nestedctl {d.get('nestedctl', '')} (nestedctl export); do not edit.",
        "",
        exp.description + ".",
        f"Design: {params}.",
        "",
        "Difference equations, one call of step() per sample period T:",
        "  w[k] = [r, y, v]  (r: reference position, m; y: measured position, m; v: measured velocity, m/s)",
        "  u[k] = C x[k] + D w[k]  (plant input, V" + (f"; clipped to [-{exp.u_max:g}, {exp.u_max:g}] V)"
                                                    if exp.u_max is not None else ")"),
        "  x[k+1] = A x[k] + B w[k], computed as x[k] + ((A - I) x[k] + B w[k])",
        "  u[k] uses y[k] and v[k] of the same instant" + (" (D is not zero)." if np.any(exp.D[0, 1:] != 0)
                                                           else "."),
        "Initial state: zeros (init()). States:",
        *[f"  x[{i}] = {s}: {exp.meaning(s)}"
          for i, s in enumerate(exp.states)],
    ]
    return "\n".join(lines)


def c_sources(exp: ControllerExport, single: bool = False) -> tuple[str, str, str]:
    """``(basename, header text, source text)`` of a self-contained C99 controller: a state struct,
    ``<name>_init()`` and ``<name>_step()``, no allocation, ``double`` (``float`` if ``single``)."""
    comment = _c_comment(_header_comment(exp, f"{exp.name}.h / {exp.name}.c"))
    return exp.name, _c_header(exp, single, comment), _c_source(exp, single, comment)


def _c_header(exp: ControllerExport, single: bool, comment: str) -> str:
    name, real = exp.name, ("float" if single else "double")
    up, n = name.upper(), exp.A.shape[0]
    umax = (f"#define {up}_U_MAX {_c_number(exp.u_max, single, 'u_max')}  /* saturation limit, V */\n"
            if exp.u_max is not None else f"/* no saturation limit was given ({up}_U_MAX undefined) */\n")
    return f"""/*
{comment}
 */
#ifndef {up}_H
#define {up}_H

#define {up}_NX {n}  /* number of states */
#define {up}_SAMPLE_PERIOD {_c_number(exp.T, single, 'the sample period')}  /* T, s */
{umax}
typedef {real} {name}_real;

typedef struct {{
    {real} x[{up}_NX];  /* {", ".join(exp.states)} */
}} {name}_state;

/* Set the state to its initial value (zeros). */
void {name}_init({name}_state *s);

/* One sample: the plant input u[k] (V) from r[k], y[k] (m) and v[k] (m/s); advances the state. */
{real} {name}_step({name}_state *s, {real} r, {real} y, {real} v);

#endif /* {up}_H */
"""


def _c_source(exp: ControllerExport, single: bool, comment: str) -> str:
    name, real = exp.name, ("float" if single else "double")
    up, n = name.upper(), exp.A.shape[0]
    eye = np.eye(n)
    saturate = (f"    if (u > {up}_U_MAX) u = {up}_U_MAX;\n    else if (u < -{up}_U_MAX) u = -{up}_U_MAX;\n"
                if exp.u_max is not None else "")
    return f"""/*
{comment}
 */
#include "{name}.h"

/* A - I ({n} x {n}), B ({n} x 3), C (1 x {n}), D (1 x 3); the input order is r, y, v. */
static const {real} A_MINUS_I[{n}][{n}] = {_c_matrix(exp.A - eye, single, "the controller's A - I")};
static const {real} B[{n}][3] = {_c_matrix(exp.B, single, "the controller's B")};
static const {real} C[{n}] = {_c_vector(exp.C[0], single, "the controller's C")};
static const {real} D[3] = {_c_vector(exp.D[0], single, "the controller's D")};

void {name}_init({name}_state *s)
{{
    int i;
    for (i = 0; i < {up}_NX; ++i) s->x[i] = 0;
}}

{real} {name}_step({name}_state *s, {real} r, {real} y, {real} v)
{{
    const {real} w[3] = {{r, y, v}};
    {real} dx[{up}_NX];
    {real} u = 0;
    int i, j;
    for (i = 0; i < {up}_NX; ++i) u += C[i] * s->x[i];
    for (j = 0; j < 3; ++j) u += D[j] * w[j];
    for (i = 0; i < {up}_NX; ++i) {{
        {real} acc = 0;
        for (j = 0; j < {up}_NX; ++j) acc += A_MINUS_I[i][j] * s->x[j];
        for (j = 0; j < 3; ++j) acc += B[i][j] * w[j];
        dx[i] = acc;
    }}
    for (i = 0; i < {up}_NX; ++i) s->x[i] += dx[i];
{saturate}    return u;
}}
"""


def _c_comment(text: str) -> str:
    return "\n".join((" * " + line).rstrip() for line in text.replace("*/", "* /").splitlines())


# --- Python -------------------------------------------------------------------------------------

def python_source(exp: ControllerExport) -> str:
    """A self-contained Python module (no imports) with ``init()`` and ``step(x, r, y, v)``."""
    n = exp.A.shape[0]
    comment = _header_comment(exp, f"{exp.name}.py")

    def mat(m: Array) -> str:
        return "[\n" + "".join(f"    [{', '.join(repr(float(x)) for x in row)}],\n" for row in np.atleast_2d(m)) + "]"

    saturate = ("    if u > U_MAX:\n        u = U_MAX\n    elif u < -U_MAX:\n        u = -U_MAX\n"
                if exp.u_max is not None else "")
    return f'''"""{comment.replace(chr(92), "/")}

Usage: x = init(); then, every sample, u = step(x, r, y, v) (x is updated in place).
"""

SYSTEM = {exp.system!r}
SAMPLE_PERIOD = {float(exp.T)!r}  # T, s
INPUTS = ("r", "y", "v")  # m, m, m/s
OUTPUT = "u"  # V
STATES = {tuple(exp.states)!r}
U_MAX = {exp.u_max!r}  # saturation limit (V), or None
NX = {n}

A = {mat(exp.A)}
B = {mat(exp.B)}
C = {[float(x) for x in exp.C[0]]!r}
D = {[float(x) for x in exp.D[0]]!r}
A_MINUS_I = {mat(exp.A - np.eye(n))}


def init():
    """The initial state (zeros), a list of NX floats."""
    return [0.0] * NX


def step(x, r, y, v):
    """One sample: return u[k] (V) from r[k], y[k] (m), v[k] (m/s); update the state list x in place."""
    w = (r, y, v)
    u = 0.0
    for i in range(NX):
        u += C[i] * x[i]
    for j in range(3):
        u += D[j] * w[j]
    dx = []
    for i in range(NX):
        acc = 0.0
        for j in range(NX):
            acc += A_MINUS_I[i][j] * x[j]
        for j in range(3):
            acc += B[i][j] * w[j]
        dx.append(acc)
    for i in range(NX):
        x[i] += dx[i]
{saturate}    return u
'''


def _json_files(exp: ControllerExport, single: bool) -> dict[str, str]:
    return {f"{exp.name}.json": json_text(exp)}


def _c_files(exp: ControllerExport, single: bool) -> dict[str, str]:
    base, header, source = c_sources(exp, single)
    return {f"{base}.h": header, f"{base}.c": source}


def _python_files(exp: ControllerExport, single: bool) -> dict[str, str]:
    return {f"{exp.name}.py": python_source(exp)}


#: The export formats: each one's files (name: text) for a controller (``single``: C's float type).
#: A new format is one function and one entry here.
EXPORTERS: dict[str, Callable[[ControllerExport, bool], dict[str, str]]] = {
    "json": _json_files,
    "c": _c_files,
    "python": _python_files,
}
#: The export formats, in the order the help lists them.
FORMATS: tuple[str, ...] = tuple(EXPORTERS)


def write_export(exp: ControllerExport, folder: Path, formats: tuple[str, ...], single: bool = False) -> list[str]:
    """Write the chosen formats into ``folder`` (a staging folder); return the file names written."""
    names: list[str] = []
    for fmt in formats:
        if fmt not in EXPORTERS:
            raise ConfigError(f"--format: {fmt!r} must be one of {', '.join(FORMATS)}")
        for name, text in EXPORTERS[fmt](exp, single).items():
            (folder / name).write_text(text, encoding="utf-8")
            names.append(name)
    return names
