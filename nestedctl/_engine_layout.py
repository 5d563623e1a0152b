"""The Python↔C contract of the kernel, written once: sizes, slots, codes and the batch structure.

Both sides spell these: :mod:`nestedctl.engine` imports them from here, and ``setup.py`` writes
:func:`header` into ``nestedctl/_engine_layout.h`` at build time (git-ignored, as the friction
models' header is), which ``nestedctl/_engine.c`` includes instead of #defines of its own. This file
imports nothing (not numpy, not the package), so that ``setup.py`` can run it by its path before
anything is installed; ``tests/test_engine_layout.py`` checks that the header and the compiled
kernel agree with it, and :func:`nestedctl.engine.kernel` refuses a kernel built from another one.

What goes into the header:

- every module-level ``int`` or ``float`` whose name is in capitals, in the order written here, under
  its own name (``ABI``, ``LANES`` and ``NARROW`` as ``NC_ABI``, ``NC_LANES``, ``NC_NARROW``);
- a slot of :data:`LAYOUT` as ``LY_<NAME>``, of :data:`HW` as ``HW_<NAME>``, a velocity mode of
  :data:`VEL_CODES` as ``VEL_<NAME>`` (the index or code as the value);
- :data:`BATCH` as the C structure ``nc_batch``, field for field (``engine._CBatch`` is built from it);
- the lists the kernel's query functions answer with (``nc_layout``, ``nc_layout_real``,
  ``nc_batch_layout``: :func:`integers`, :func:`reals`, ``sizeof`` and every ``offsetof``).
"""

from __future__ import annotations

#: The kernel's interface version (``NC_ABI``): a build of another version is refused.
ABI = 7
#: Runs per lockstep block (``NC_LANES``); the Python side asks the kernel (engine.lanes).
LANES = 16
#: Runs in a narrow block (``NC_NARROW``): a group's last few runs go into these.
NARROW = 4
NX = 11  # the longest closed-loop state: belt plant (4), the actuator lag, controller slots (4), two friction states
NY = 6  # augmented reference-model state length (4 + sine generator)
NC = 4  # the most states of a sampled controller
N_CIN = 3  # the sampled controller's inputs w = [r, y_m, v_m]
N_COUT = 3  # the sampled controller's outputs u, x3, x3fb
N_SITES = 2  # the most friction sites (coef[b] holds one coefficient per site)
N_CH = 7  # recorded channels: r, y, yr, u, x3, x3fb, the measured position
CH_R, CH_Y, CH_YR, CH_U, CH_X3, CH_X3FB, CH_YM = range(N_CH)
# metric accumulators per run: [int e^2, int yr^2, max|e|, max|u|] for the last and the
# previous period
N_ACC = 8
# state carried between calls besides x and the reference model: the rotated (sin, cos) of the
# reference, the error and reference output at the last step, and the sampled controller's held
# input, delayed input, last measured position, filtered velocity and last input w = [r, y_m, v_m]
C_SIN, C_COS, C_E, C_YR, C_UH, C_UN, C_YMP, C_VF, C_W = range(9)
N_CARRY = C_W + N_CIN
#: The integers of a run's layout (``layout[b]``), shared by the runs of a block.
LAYOUT = ("iy", "sites", "iv0", "ir0", "iz0", "iv1", "ir1", "iz1", "ns", "nxc", "delay", "vel", "sat", "ref",
          "mevery", "imy", "imv", "score")
N_LAYOUT = len(LAYOUT)
#: The per-run hardware figures (``hw[b]``).
HW = ("u_max", "dac", "q_pos", "vf_a", "noise_y", "noise_v", "T")
N_HW = len(HW)
#: The velocity measurement (layout ``vel``) of a sampled controller.
VEL_CODES = {"ideal": 0, "difference": 1, "filtered": 2}
REF_SINE, REF_TABLES = 0, 1  # layout ``ref``: the exact sine step phi, or r and yr from tables
STATUS_OK, STATUS_NONFINITE, STATUS_EXPLODED = 0, 1, 2
STATUS_SKIPPED = 3  # not integrated (found unstable before the run)
EXPLODE_LIMIT = 1e6  # |state| beyond this is divergence
TANH_SATURATES = 20.0  # tanh is exactly +-1 in double beyond |x| = 19.1
RESYNC = 1024  # recompute sin/cos exactly every this many steps (the rotation drifts ~1e-16 a step)
BUMP_N = 4096  # intervals of the Stribeck-bump table
CHECK_EVERY = 16  # look for non-finite or exploding states every this many steps

#: The batch (``nc_batch``): its fields in order, each ``(name, C type, what it holds)``; arrays are
#: indexed by run first (B runs, C order).
BATCH: tuple[tuple[str, str, str], ...] = (
    ("n_runs", "int64_t", ""),
    ("M", "const double *", "(B, NX, NX)"),
    ("nvec", "const double *", "(B, NX)"),
    ("bu", "const double *", "(B, NX) the held or saturated input's column"),
    ("urow", "const double *", "(B, NX) continuous plant input u = urow . X"),
    ("x3row", "const double *", "(B, NX) recorded x3 (continuous)"),
    ("fbrow", "const double *", "(B, NX) recorded feedback (continuous)"),
    ("layout", "const int64_t *", "(B, N_LAYOUT)"),
    ("coef", "const double *", "(B, N_SITES) friction-site coefficients"),
    ("hw", "const double *", "(B, N_HW)"),
    ("cA", "const double *", "(B, NC, NC) sampled controller"),
    ("cB", "const double *", "(B, NC, N_CIN)"),
    ("cC", "const double *", "(B, N_COUT, NC) outputs u, x3, x3fb"),
    ("cD", "const double *", "(B, N_COUT, N_CIN)"),
    ("fcode", "const int64_t *", "(B,)"),
    ("fpar", "const double *", "(B, N_PAR)"),
    ("tv", "const double *", "(B, tmax) table velocities"),
    ("tf", "const double *", "(B, tmax) table forces"),
    ("tmax", "int64_t", ""),
    ("tn", "const int64_t *", "(B,) table lengths"),
    ("phi", "const double *", "(B, NY, NY) exact reference-model step"),
    ("amp", "const double *", "(B,)"),
    ("omega", "const double *", "(B,)"),
    ("h", "const double *", "(B,)"),
    ("nsteps", "const int64_t *", "(B,)"),
    ("wprev", "const double *", "(B,) start of the previous-period window (s)"),
    ("wlast", "const double *", "(B,) start of the last-period window (s)"),
    ("rec_every", "int64_t", ""),
    ("n_rec", "int64_t", ""),
    ("bump", "const double *", "(n_delta, 2, BUMP_N + 1)"),
    ("bump_meta", "const double *", "(n_delta, 2)"),
    ("bump_idx", "const int64_t *", "(B,)"),
    ("rtab", "const double *", "(n_rt, rt_len): r at the start, middle and end of each step, 3 k + 0, 1, 2 "
                               "(LY_REF REF_TABLES)"),
    ("rt_idx", "const int64_t *", "(B,)"),
    ("rt_len", "int64_t", ""),
    ("yrtab", "const double *", "(n_yt, yt_len): yr at the steps k h"),
    ("yt_idx", "const int64_t *", "(B,)"),
    ("yt_len", "int64_t", ""),
    ("xs", "double *", "(B, NX) state, carried between calls"),
    ("ys", "double *", "(B, NY)"),
    ("carry", "double *", "(B, N_CARRY)"),
    ("xcs", "double *", "(B, NC) sampled controller state"),
    ("rng", "uint64_t *", "(B,) noise generator state"),
    ("acc", "double *", "(B, N_ACC)"),
    ("rec", "double *", "(B, N_CH, n_rec)"),
    ("status", "int64_t *", "(B,)"),
    ("fail_step", "int64_t *", "(B,)"),
)

#: What a constant means, where its name does not say (a comment beside it in the header).
NOTES = {
    "NC_NARROW": "the narrow blocks' width (run_block_<NC_NARROW>)",
    "C_UH": "the input held now", "C_UN": "the input computed at the last sample, applied at the next (one-sample "
    "delay)", "C_YMP": "the measured position at the last sample", "C_VF": "the filtered velocity",
    "C_W": "the controller's input w = [r, y_m, v_m] at the last sample (N_CIN)",
    "CH_YM": "the measured position (sampled: the reading of the last sample before the step's end, so at a sample "
    "instant the previous one's: the left limit)",
    "LY_IY": "the tracked output (the cart position)", "LY_SITES": "friction sites, 1 or 2",
    "LY_IV0": "site 0: velocity, row, friction state", "LY_IV1": "site 1: velocity, row, friction state",
    "LY_NS": "steps per sample of the controller, 0: continuous", "LY_NXC": "states of the sampled controller",
    "LY_DELAY": "1: u applied one sample late", "LY_VEL": "velocity measurement: a VEL_* code",
    "LY_SAT": "continuous controller with a saturated input (u through bu)",
    "LY_REF": "REF_SINE: sine (exact reference-model step phi), REF_TABLES: r and yr from tables",
    "LY_MEVERY": "the metrics are accumulated every this many steps (the sample instants of a discrete reference)",
    "LY_IMY": "the measured position", "LY_IMV": "the measured velocity",
    "LY_SCORE": "F and P from 0: the true cart position x[iy], 1: the measured position (x[imy]; sampled: the "
    "encoder's reading at the metric instant, a sample instant)",
    "HW_VF_A": "filter: vf <- a vf + (1 - a) d", "HW_NOISE_Y": "noise std on the position",
    "HW_NOISE_V": "noise std on the velocity (ideal mode)", "HW_T": "sample period",
}

_C_NAMES = {"ABI": "NC_ABI", "LANES": "NC_LANES", "NARROW": "NC_NARROW"}


def integers() -> dict[str, int]:
    """The integer constants of the header, by their C names, in its order (``nc_layout``'s answer)."""
    out: dict[str, int] = {}
    for name, value in list(globals().items()):
        if name.isupper() and type(value) is int:
            out[_C_NAMES.get(name, name)] = value
    out.update({f"LY_{n.upper()}": i for i, n in enumerate(LAYOUT)})
    out.update({f"HW_{n.upper()}": i for i, n in enumerate(HW)})
    out.update({f"VEL_{n.upper()}": code for n, code in VEL_CODES.items()})
    return out


def reals() -> dict[str, float]:
    """The floating-point constants of the header, by name, in its order (``nc_layout_real``'s answer)."""
    return {name: value for name, value in list(globals().items()) if name.isupper() and type(value) is float}


def header() -> str:
    """The text of ``nestedctl/_engine_layout.h``."""

    def define(name: str, value: object) -> str:
        note = NOTES.get(name)
        return f"#define {name} {value!r}" + (f" /* {note} */" if note else "")

    lines = ["/* Generated by setup.py from nestedctl/_engine_layout.py (the kernel's Python<->C contract): "
             "do not edit. */", "#ifndef NC_ENGINE_LAYOUT_H", "#define NC_ENGINE_LAYOUT_H", "#include <stddef.h>",
             "#include <stdint.h>", ""]
    ints, floats = integers(), reals()
    lines += [define(name, value) for name, value in ints.items()]
    lines += [define(name, value) for name, value in floats.items()]
    lines += ["", "/* The batch: one structure of arrays, each indexed by run first (C order); engine._CBatch is "
              "built from the same list. */", "typedef struct {"]
    for name, ctype, what in BATCH:
        lines.append(f"    {ctype}{'' if ctype.endswith('*') else ' '}{name};" + (f" /* {what} */" if what else ""))
    lines += ["} nc_batch;", "",
              "/* What the kernel's query functions answer with (tests/test_engine_layout.py, engine.kernel()). */",
              f"#define NC_LAYOUT_INTEGERS {', '.join(ints)}", f"#define NC_LAYOUT_N_INTEGERS {len(ints)}",
              f"#define NC_LAYOUT_REALS {', '.join(floats)}", f"#define NC_LAYOUT_N_REALS {len(floats)}",
              "#define NC_BATCH_OFFSETS " + ", ".join(f"(int64_t)offsetof(nc_batch, {name})" for name, _, _ in BATCH),
              f"#define NC_BATCH_N_FIELDS {len(BATCH)}", "#endif", ""]
    return "\n".join(lines)
