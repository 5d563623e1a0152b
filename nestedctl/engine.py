"""The fixed-step closed-loop integrator: a C kernel (``nestedctl/_engine.c``) and its Python side.

A run is the interconnection of a plant block and a controller block (:mod:`nestedctl.blocks`):

    X' = M X + n r(t) + bu u - sum_s coef_s e_{row_s} F(X[vel_s], z_s)

``X`` holds the plant's states (the rigid cart's ``x1, x2``, or the belt drive's four), in
continuous mode the controller's four slots (``xa, x3, o1, o2``; unused ones zero) and a friction
(LuGre bristle) state per friction site. For the ideal loop this is the paper's form,
``X = [x1, x2, xa, x3, o1, o2, z]`` with ``M`` from :func:`nestedctl.loops.closed_loop`. A sampled
controller runs its difference equations every ``ns`` steps, with the measurements, the actuator
and the held input described in ``_engine.c``; :class:`Batch` documents every array.

Method: classical 4th-order Runge-Kutta with a fixed step ``h``; ``r(t) = A sin(w t)`` at
the stage times comes from rotating (sin, cos) by ``w h / 2`` (re-synchronized with exact
sin/cos every :data:`RESYNC` steps; the drift in between is ~1e-13). ``M`` is applied as its
nonzero entries only (8 to 20 of 49); the Stribeck bump ``exp(-|v/vs|^delta)`` comes from
a shared cubic-Hermite table (error < 1e-10, see :func:`bump_table`); ``tanh`` is skipped
where it is exactly +-1; divergence is looked for every :data:`CHECK_EVERY` steps.

The reference model output ``yr`` is propagated exactly on the same grid by the matrix
exponential of the reference model augmented with the sine generator (Van Loan), so ``yr``
carries no integration error at all; a step, move or trajectory (and a discrete design's reference
model, at its samples) comes instead as tables of ``r`` at the stages and exact ``yr`` at the steps.

The metrics are accumulated on the fly over the last two periods (trapezoidal rule, the
partial first interval interpolated), so memory does not grow with the number of steps.
Time series are recorded only when asked, decimated by ``rec_every``.

The kernel is compiled ahead of time, at ``pip install``, by the machine's C compiler (see
``setup.py``), and loaded with ctypes, which releases the GIL during a call: the blocks of a
batch are taken one at a time, from a shared counter, by :data:`threads` Python threads (one per core).
Runs are integrated in lockstep blocks of :func:`lanes` runs (``NC_LANES``) with the same step count,
friction model and pattern of ``M`` (:func:`make_blocks`), so that the compiler vectorizes
across the runs of a block; each run's arithmetic is the one of the run alone.
The sizes, slots and codes both sides spell, and the batch structure, are written once, in
:mod:`nestedctl._engine_layout` (this module's names for them are its), and generated from there into
the kernel's header at build time; :func:`kernel` refuses a kernel built from another layout.

A call integrates a slice of steps ``[k_start, k_stop)`` of every run and keeps each run's
state in arrays (:func:`initial_state`), so that the caller can cut a long batch into calls
of bounded wall time (and see Ctrl-C between them) with results identical to one call.
"""

from __future__ import annotations

import ctypes
import importlib.util
import math
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nestedctl.errors import NestedCtlError
from nestedctl.friction import CODE_STRIBECK, N_PARAMS, P_SIGN

# the kernel's Python<->C contract, written once there (setup.py generates _engine_layout.h from it); its
# names are engine's too (``X as X``: re-exported), on a few lines (isort would give each its own line)
# isort: off
from nestedctl import _engine_layout
from nestedctl._engine_layout import (ABI as ABI, BATCH as BATCH, BUMP_N as BUMP_N, C_COS as C_COS, C_E as C_E,
    C_SIN as C_SIN, C_UH as C_UH, C_UN as C_UN, C_VF as C_VF, C_W as C_W, C_YMP as C_YMP, C_YR as C_YR, CH_R as CH_R,
    CH_U as CH_U, CH_X3 as CH_X3, CH_X3FB as CH_X3FB, CH_Y as CH_Y, CH_YM as CH_YM, CH_YR as CH_YR,
    CHECK_EVERY as CHECK_EVERY, EXPLODE_LIMIT as EXPLODE_LIMIT, HW as HW, LAYOUT as LAYOUT, N_ACC as N_ACC,
    N_CARRY as N_CARRY, N_CH as N_CH, N_CIN as N_CIN, N_COUT as N_COUT, N_HW as N_HW, N_LAYOUT as N_LAYOUT,
    N_SITES as N_SITES, NARROW as NARROW, NC as NC, NX as NX, NY as NY, REF_SINE as REF_SINE,
    REF_TABLES as REF_TABLES, RESYNC as RESYNC, STATUS_EXPLODED as STATUS_EXPLODED,
    STATUS_NONFINITE as STATUS_NONFINITE, STATUS_OK as STATUS_OK, STATUS_SKIPPED as STATUS_SKIPPED,
    TANH_SATURATES as TANH_SATURATES, VEL_CODES as VEL_CODES)
# isort: on


BUMP_CUTOFF = 41.45  # exp(-41.45) = 1e-18: beyond q_max the bump is 0


def initial_state(n_runs: int, n_rec: int) -> tuple[NDArray[Any], ...]:
    """The state of ``n_runs`` runs at t = 0, for :func:`integrate`.

    Returns ``(xs, ys, carry, xcs, acc, rec, status, fail_step)``: everything at rest, the sine
    generator at (sin, cos) = (0, 1), no input held, no metric accumulated, status OK, no failing step.
    """
    xs = np.zeros((n_runs, NX))
    ys = np.zeros((n_runs, NY))
    ys[:, NY - 1] = 1.0  # sine generator: s = 0, c = 1 at t = 0
    carry = np.zeros((n_runs, N_CARRY))
    carry[:, C_COS] = 1.0
    xcs = np.zeros((n_runs, NC))
    acc = np.zeros((n_runs, N_ACC))
    rec = np.zeros((n_runs, N_CH, n_rec))
    status = np.full(n_runs, STATUS_OK, dtype=np.int64)
    fail_step = np.full(n_runs, -1, dtype=np.int64)
    return xs, ys, carry, xcs, acc, rec, status, fail_step


def bump_table(delta: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cubic-Hermite table of the Stribeck bump ``g(q) = exp(-|q|^delta)``.

    Returns ``(table, meta)``: ``table[0]`` the values and ``table[1]`` the derivatives times
    the spacing on ``BUMP_N + 1`` points over ``0 <= q <= q_max``, where ``g(q_max) = 1e-18``
    (beyond it ``g`` is taken as 0), and ``meta = (q_max, 1 / spacing)``. One table serves
    every run with the same ``delta``; interpolation replaces a ``log`` and two ``exp``
    (the largest cost of a step) with a few multiplications, at an error below 1e-10
    (``tests/test_engine.py``). Exponents for which ``g`` is not smooth enough at 0 for that
    (non-integer ``delta < 3``) get ``meta = (0, 0)``: the exact formula.
    """
    if not (delta >= 3.0 or delta in (1.0, 2.0)):
        return np.zeros((2, BUMP_N + 1)), np.zeros(2)
    q_max = BUMP_CUTOFF ** (1.0 / delta)
    q = np.linspace(0.0, q_max, BUMP_N + 1)
    dq = q[1] - q[0]
    g = np.exp(-(q**delta))
    dg = -delta * q ** (delta - 1.0) * g if delta > 1.0 else -g
    return np.vstack([g, dg * dq]), np.array([q_max, 1.0 / dq])




# --- the compiled kernel -----------------------------------------------------------------------

class KernelMissingError(NestedCtlError, RuntimeError):
    """The compiled kernel is not installed (or is not the one this source expects)."""


_I64P = ctypes.POINTER(ctypes.c_int64)
_F64P = ctypes.POINTER(ctypes.c_double)
_U64P = ctypes.POINTER(ctypes.c_uint64)


#: The ctypes type of each C type of :data:`BATCH`.
_CTYPES: dict[str, Any] = {"int64_t": ctypes.c_int64, "const double *": _F64P, "double *": _F64P,
                           "const int64_t *": _I64P, "int64_t *": _I64P, "uint64_t *": _U64P}


class _CBatch(ctypes.Structure):
    """``nc_batch`` of _engine.c, field for field: both are generated from :data:`BATCH`."""

    _fields_ = [(name, _CTYPES[ctype]) for name, ctype, _ in BATCH]


_lib: list[ctypes.CDLL] = []
_lock = threading.Lock()


def kernel() -> ctypes.CDLL:
    """The compiled kernel (loaded once); :class:`KernelMissingError` if it is not installed."""
    if _lib:
        return _lib[0]
    with _lock:
        if not _lib:
            spec = importlib.util.find_spec("nestedctl._engine")
            path = spec.origin if spec is not None else None
            try:
                if path is None:
                    raise OSError("not found")
                lib = ctypes.CDLL(path)
                abi = lib.nc_abi()
            except (OSError, AttributeError) as exc:
                raise KernelMissingError(
                    f"the compiled simulation kernel nestedctl._engine is missing or broken ({exc}); reinstall "
                    "nestedctl to build it: pip install -e .") from None
            if abi != ABI:
                raise KernelMissingError(f"the compiled simulation kernel is out of date (interface {abi}, this "
                                         f"source needs {ABI}); reinstall nestedctl to rebuild it: pip install -e .")
            differs = _layout_differs(lib)
            if differs:
                raise KernelMissingError(f"the compiled simulation kernel is out of date (its layout differs from "
                                         f"this source's: {differs}); reinstall nestedctl to rebuild it: "
                                         "pip install -e .")
            lib.nc_integrate.argtypes = [ctypes.POINTER(_CBatch), _I64P, ctypes.c_int64, ctypes.c_int64,
                                         ctypes.c_int64, _I64P]
            lib.nc_integrate.restype = ctypes.c_int
            lib.nc_friction.argtypes = [ctypes.c_int64, _F64P, _F64P, _F64P, ctypes.c_int64, _F64P, _F64P,
                                        ctypes.c_double, ctypes.c_double, ctypes.c_double, _F64P]
            lib.nc_friction.restype = ctypes.c_double
            lib.nc_bump.argtypes = [ctypes.c_int64, _F64P, _F64P, ctypes.c_double, _F64P, _F64P]
            lib.nc_bump.restype = None
            lib.nc_normals.argtypes = [ctypes.c_uint64, ctypes.c_int64, _F64P]
            lib.nc_normals.restype = None
            _lib.append(lib)
    return _lib[0]


def compiled_layout(lib: ctypes.CDLL | None = None) -> tuple[list[int], list[float], list[int]]:
    """What the compiled kernel was built with: the values of :func:`nestedctl._engine_layout.integers`
    and :func:`~nestedctl._engine_layout.reals`, in their order, and ``sizeof(nc_batch)`` followed by the
    offset of each field of :data:`BATCH` (for :func:`kernel` and tests/test_engine_layout.py)."""
    lib = kernel() if lib is None else lib
    out: list[list[Any]] = []
    for fn, ctype in ((lib.nc_layout, ctypes.c_int64), (lib.nc_layout_real, ctypes.c_double),
                      (lib.nc_batch_layout, ctypes.c_int64)):
        fn.restype = ctypes.c_int64
        fn.argtypes = [ctypes.POINTER(ctype), ctypes.c_int64]
        n = fn(None, 0)
        buf = (ctype * n)()
        fn(buf, n)
        out.append(list(buf))
    return out[0], out[1], out[2]


def _layout_differs(lib: ctypes.CDLL) -> str:
    """The first thing the kernel ``lib`` was built with that differs from this source's layout, or ''."""
    ints, reals, batch = compiled_layout(lib)
    names = [*_engine_layout.integers(), *_engine_layout.reals()]
    ours = [*_engine_layout.integers().values(), *_engine_layout.reals().values()]
    if len(ints) + len(reals) != len(ours):
        return f"{len(ints) + len(reals)} constants, this source's {len(ours)}"
    for name, got, want in zip(names, [*ints, *reals], ours, strict=True):
        if got != want:
            return f"{name} {got}, this source's {want}"
    want_batch = [ctypes.sizeof(_CBatch), *(getattr(_CBatch, name).offset for name, _, _ in BATCH)]
    if batch != want_batch:
        return "the batch structure nc_batch"
    return ""


def lanes() -> int:
    """Runs per lockstep block of the compiled kernel."""
    return int(kernel().nc_lanes())


def _f64(a: NDArray[Any]) -> Any:
    assert a.dtype == np.float64 and a.flags.c_contiguous, (a.dtype, a.flags)
    return a.ctypes.data_as(_F64P)


def _i64(a: NDArray[Any]) -> Any:
    assert a.dtype == np.int64 and a.flags.c_contiguous, (a.dtype, a.flags)
    return a.ctypes.data_as(_I64P)


@dataclass
class Batch:
    """A batch of runs for the kernel: one structure of arrays, each indexed by run first.

    Per run b, the loop (``nestedctl.blocks``): ``M[b]`` (NX, NX), ``nvec[b]`` (the reference's
    column), ``bu[b]`` (the held or saturated input's column), ``urow[b]``, ``x3row[b]``,
    ``fbrow[b]`` (NX: the continuous controller's output rows); ``layout[b]`` (:data:`LAYOUT`,
    shared by the runs of a block: output, measured position and velocity and friction-site
    indices, the steps per controller sample ``ns`` (0: continuous), the sampled controller's states,
    delay, velocity measurement, saturation, reference mode, metric spacing); ``coef[b]`` the friction
    sites' coefficients; ``hw[b]`` (:data:`HW`: u_max, DAC step, encoder step, velocity-filter factor,
    noise levels, T); the sampled controller ``cA[b]`` (NC, NC), ``cB[b]`` (NC, N_CIN),
    ``cC[b]`` (N_COUT, NC), ``cD[b]`` (N_COUT, N_CIN) with outputs (u, x3, x3fb) and inputs (r, y_m, v_m).
    Friction ``fcode[b]``, ``fpar[b]``, table ``tv[b, :tn[b]]``, ``tf[b, :tn[b]]``. Reference: the
    exact reference-model step ``phi[b]`` (NY, NY) of the sine, its amplitude and angular frequency;
    or (layout ``ref`` 1) ``r`` at each step's start, middle and end (``3 k``, ``3 k + 1``, ``3 k + 2``; the
    end as the left limit, so that a jump at a grid point starts the next step) from ``rtab[rt_idx[b]]``
    and ``yr`` at the steps
    from ``yrtab[yt_idx[b]]``. Step ``h[b]`` and ``nsteps[b]``; metric windows start at ``wprev[b]``
    and ``wlast[b]`` (s); Stribeck-bump table ``bump[bump_idx[b]]`` with ``bump_meta[...]``; series
    recorded every ``rec_every`` steps into ``n_rec`` samples; the noise stream's seed ``seed[b]``.

    The run's state is kept between calls (from :func:`initial_state`), so that a long batch
    is integrated as a sequence of calls of bounded wall time, with the very same arithmetic
    as in one call: ``xs`` (B, NX) the closed-loop state, ``ys`` (B, NY) the reference model
    with its sine generator, ``carry`` (B, N_CARRY), ``xcs`` (B, NC) the sampled controller's
    state, ``rng`` (B,) the noise streams, ``acc`` (B, N_ACC) the metric accumulators, ``rec``
    (B, N_CH, n_rec) the recorded series, ``status`` and ``fail_step`` (B,).
    """

    M: NDArray[np.float64]
    nvec: NDArray[np.float64]
    urow: NDArray[np.float64]
    x3row: NDArray[np.float64]
    fbrow: NDArray[np.float64]
    fcode: NDArray[np.int64]
    fpar: NDArray[np.float64]
    tv: NDArray[np.float64]
    tf: NDArray[np.float64]
    tn: NDArray[np.int64]
    phi: NDArray[np.float64]
    amp: NDArray[np.float64]
    omega: NDArray[np.float64]
    h: NDArray[np.float64]
    nsteps: NDArray[np.int64]
    wprev: NDArray[np.float64]
    wlast: NDArray[np.float64]
    rec_every: int
    n_rec: int
    bump: NDArray[np.float64]
    bump_meta: NDArray[np.float64]
    bump_idx: NDArray[np.int64]
    layout: NDArray[np.int64] | None = None
    bu: NDArray[np.float64] | None = None
    coef: NDArray[np.float64] | None = None
    hw: NDArray[np.float64] | None = None
    cA: NDArray[np.float64] | None = None
    cB: NDArray[np.float64] | None = None
    cC: NDArray[np.float64] | None = None
    cD: NDArray[np.float64] | None = None
    rtab: NDArray[np.float64] | None = None
    rt_idx: NDArray[np.int64] | None = None
    yrtab: NDArray[np.float64] | None = None
    yt_idx: NDArray[np.int64] | None = None
    seed: NDArray[np.uint64] | None = None
    xs: NDArray[np.float64] = field(init=False)
    ys: NDArray[np.float64] = field(init=False)
    carry: NDArray[np.float64] = field(init=False)
    xcs: NDArray[np.float64] = field(init=False)
    rng: NDArray[np.uint64] = field(init=False)
    acc: NDArray[np.float64] = field(init=False)
    rec: NDArray[np.float64] = field(init=False)
    status: NDArray[np.int64] = field(init=False)
    fail_step: NDArray[np.int64] = field(init=False)
    blocks: NDArray[np.int64] = field(init=False, repr=False)
    _c: _CBatch = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.nsteps)
        (self.xs, self.ys, self.carry, self.xcs, self.acc, self.rec, self.status,
         self.fail_step) = initial_state(n, self.n_rec)
        self._fill_defaults(n)
        self._check_shapes(n)
        self._check_tables()
        layout = self.layout
        assert layout is not None
        self.blocks = by_work(make_blocks(self.fcode, self.fpar, self.nsteps, self.M, self.nvec, layout),
                              self.nsteps)
        self._c = self._struct(n)

    def _fill_defaults(self, n: int) -> None:
        """The arrays not given: the ideal loop's (the rigid cart's layout, no held input, no sampled controller)."""
        if self.layout is None:
            self.layout = np.tile(default_layout(), (n, 1))
        if self.bu is None:
            self.bu = np.zeros((n, NX))
        if self.coef is None:
            self.coef = np.ones((n, N_SITES))
        if self.hw is None:
            self.hw = np.tile(default_hw(), (n, 1))
        ctrl_shapes: tuple[tuple[str, tuple[int, ...]], ...] = (
            ("cA", (n, NC, NC)), ("cB", (n, NC, N_CIN)), ("cC", (n, N_COUT, NC)), ("cD", (n, N_COUT, N_CIN)))
        for name, shape in ctrl_shapes:
            if getattr(self, name) is None:
                setattr(self, name, np.zeros(shape))
        if self.rtab is None:
            self.rtab, self.rt_idx = np.zeros((1, 1)), np.zeros(n, dtype=np.int64)
        if self.yrtab is None:
            self.yrtab, self.yt_idx = np.zeros((1, 1)), np.zeros(n, dtype=np.int64)
        self.rng = np.zeros(n, dtype=np.uint64) if self.seed is None else np.array(self.seed, dtype=np.uint64)

    def _check_shapes(self, n: int) -> None:
        shapes: dict[str, tuple[int, ...]] = {
                  "M": (n, NX, NX), "nvec": (n, NX), "bu": (n, NX), "urow": (n, NX), "x3row": (n, NX),
                  "fbrow": (n, NX), "layout": (n, N_LAYOUT), "coef": (n, N_SITES), "hw": (n, N_HW),
                  "fcode": (n,), "fpar": (n, N_PARAMS), "tn": (n,), "phi": (n, NY, NY), "amp": (n,),
                  "omega": (n,), "h": (n,), "wprev": (n,), "wlast": (n,), "bump_idx": (n,), "rt_idx": (n,),
                  "yt_idx": (n,), "rng": (n,)}
        for name, shape in shapes.items():
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"Batch.{name}: shape {got}, expected {shape}")
        if self.tv.shape != self.tf.shape or self.tv.shape[0] != n or self.tv.shape[1] < 2:
            raise ValueError(f"Batch.tv, tf: shapes {self.tv.shape}, {self.tf.shape}")
        if self.bump.shape[1:] != (2, BUMP_N + 1) or self.bump_meta.shape != (len(self.bump), 2):
            raise ValueError(f"Batch.bump: shape {self.bump.shape}")
        if np.any(self.bump_idx < 0) or np.any(self.bump_idx >= len(self.bump)):
            raise ValueError("Batch.bump_idx: outside the bump tables")
        if self.rec_every < 1 or self.n_rec < 0:
            raise ValueError(f"Batch.rec_every {self.rec_every}, n_rec {self.n_rec}")

    def _check_tables(self) -> None:
        """The reference tables are long enough for the runs that read them, and the indices inside them."""
        layout, rtab, yrtab, rt_idx, yt_idx = self.layout, self.rtab, self.yrtab, self.rt_idx, self.yt_idx
        assert layout is not None and rtab is not None and yrtab is not None and rt_idx is not None
        assert yt_idx is not None
        tables = layout[:, LAYOUT.index("ref")] == REF_TABLES
        if tables.any():
            need_r = 3 * int(self.nsteps[tables].max())
            need_y = int(self.nsteps[tables].max()) + 1
            if rtab.shape[1] < need_r or yrtab.shape[1] < need_y:
                raise ValueError(f"Batch.rtab, yrtab: {rtab.shape}, {yrtab.shape} shorter than the runs")
            if (np.any(rt_idx[tables] >= len(rtab)) or np.any(yt_idx[tables] >= len(yrtab))
                    or np.any(rt_idx < 0) or np.any(yt_idx < 0)):
                raise ValueError("Batch.rt_idx, yt_idx: outside the tables")

    def _struct(self, n: int) -> _CBatch:
        """The kernel's view of the batch: a pointer to each array, in :data:`BATCH`'s order."""
        layout, rtab, yrtab, rt_idx, yt_idx = self.layout, self.rtab, self.yrtab, self.rt_idx, self.yt_idx
        assert layout is not None and rtab is not None and yrtab is not None and rt_idx is not None
        assert yt_idx is not None and self.coef is not None and self.hw is not None
        arrays = ("M", "nvec", "bu", "urow", "x3row", "fbrow")
        return _CBatch(n, *(_f64(getattr(self, k)) for k in arrays), _i64(layout), _f64(self.coef),
                       _f64(self.hw), *(_f64(getattr(self, k)) for k in ("cA", "cB", "cC", "cD")),
                       _i64(self.fcode), _f64(self.fpar), _f64(self.tv), _f64(self.tf), self.tv.shape[1],
                       _i64(self.tn), *(_f64(getattr(self, k)) for k in ("phi", "amp", "omega", "h")),
                       _i64(self.nsteps), _f64(self.wprev), _f64(self.wlast), self.rec_every, self.n_rec,
                       _f64(self.bump), _f64(self.bump_meta), _i64(self.bump_idx),
                       _f64(rtab), _i64(rt_idx), rtab.shape[1], _f64(yrtab), _i64(yt_idx), yrtab.shape[1],
                       *(_f64(getattr(self, k)) for k in ("xs", "ys", "carry", "xcs")),
                       self.rng.ctypes.data_as(_U64P), _f64(self.acc), _f64(self.rec),
                       _i64(self.status), _i64(self.fail_step))


def default_layout() -> NDArray[np.int64]:
    """The layout of the ideal loop: the rigid cart (output x1, friction on x2, LuGre state 6), continuous."""
    lay = np.zeros(N_LAYOUT, dtype=np.int64)
    lay[LAYOUT.index("sites")] = 1
    lay[LAYOUT.index("iv0")], lay[LAYOUT.index("ir0")], lay[LAYOUT.index("iz0")] = 1, 1, 6
    lay[LAYOUT.index("iv1")], lay[LAYOUT.index("ir1")], lay[LAYOUT.index("iz1")] = 1, 1, 6
    lay[LAYOUT.index("mevery")] = 1
    lay[LAYOUT.index("imv")] = 1
    return lay


def default_hw() -> NDArray[np.float64]:
    """No saturation, no DAC, exact sensors."""
    hw = np.zeros(N_HW)
    hw[HW.index("u_max")] = math.inf
    return hw


def make_blocks(fcode: NDArray[np.int64], fpar: NDArray[np.float64], nsteps: NDArray[np.int64],
                M: NDArray[np.float64], nvec: NDArray[np.float64],
                layout: NDArray[np.int64] | None = None) -> NDArray[np.int64]:
    """The runs sorted into lockstep blocks of :func:`lanes` runs, ``(n_blocks, lanes)``, -1 padded.

    The runs of a block share the step count, the friction model (and sign mode) and the
    nonzero pattern of ``M`` and ``n``, so that they run the same code on the same states.
    The runs of a block also share their :data:`LAYOUT` (plant, controller sampling, sensors).
    A group's runs fill full blocks; its last few (up to ``lanes - NARROW``) go into narrow
    blocks of :data:`NARROW` runs, which the kernel runs with that many lanes.
    """
    n_lanes = lanes()
    n = len(nsteps)
    if n == 0:
        return np.zeros((0, n_lanes), dtype=np.int64)
    pattern = np.packbits(np.concatenate([(M != 0.0).reshape(n, -1), nvec != 0.0], axis=1), axis=1)
    keys = np.column_stack([fcode, np.where(fcode == CODE_STRIBECK, fpar[:, P_SIGN], 0.0), nsteps, pattern]
                           + ([] if layout is None else [layout]))
    # the groups numbered in the order they first appear (a dict of the rows' bytes: np.unique(axis=0)
    # sorted the rows as records, 20 ms a chunk of 4,096 runs)
    row_bytes = np.ascontiguousarray(keys, dtype=np.float64).view(np.dtype((np.void, 8 * keys.shape[1]))).ravel()
    first: dict[Any, int] = {}
    group = np.fromiter((first.setdefault(r, len(first)) for r in row_bytes.tolist()), dtype=np.int64, count=n)
    order = np.lexsort((np.arange(n), group))
    rows: list[NDArray[np.int64]] = []
    sorted_group = group[order]
    cuts = np.flatnonzero(np.diff(sorted_group)) + 1
    for members in np.split(order, cuts):
        full = len(members) // n_lanes
        if len(members) - full * n_lanes > n_lanes - NARROW:
            full += 1
        # full blocks, then the rest in narrow ones (a narrow block costs NARROW lanes, not n_lanes)
        parts = [members[i:i + n_lanes] for i in range(0, min(len(members), full * n_lanes), n_lanes)]
        parts += [members[i:i + NARROW] for i in range(full * n_lanes, len(members), NARROW)]
        for part in parts:
            row = np.full(n_lanes, -1, dtype=np.int64)
            row[:len(part)] = part
            rows.append(row)
    return np.stack(rows)


def by_work(blocks: NDArray[np.int64], nsteps: NDArray[np.int64]) -> NDArray[np.int64]:
    """``blocks`` in the order the threads take them: the most work (run-steps) first, so that the
    last blocks taken are the short ones and the threads finish together."""
    if len(blocks) < 2:
        return np.ascontiguousarray(blocks)
    work = np.where(blocks >= 0, nsteps[np.maximum(blocks, 0)], 0).sum(axis=1)
    return np.ascontiguousarray(blocks[np.argsort(-work, kind="stable")])


def cores() -> int:
    """The cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


#: Threads a batch is split across (one per core this process may use); set it to 1 where each
#: process is one worker of a pool (nestedctl.parallel).
threads = cores()
_pool: list[ThreadPoolExecutor] = []


def _call(batch: Batch, k_start: int, k_stop: int, nxt: NDArray[np.int64]) -> None:
    blocks = batch.blocks
    rc = kernel().nc_integrate(ctypes.byref(batch._c), _i64(blocks), len(blocks), k_start, k_stop, _i64(nxt))
    if rc != 0:
        raise RuntimeError("nc_integrate: a block's runs do not share one step count")


def integrate(batch: Batch, k_start: int, k_stop: int) -> None:
    """Integrate steps ``[k_start, k_stop)`` of every run of ``batch``, in place; see :class:`Batch`.

    A run that has failed, or has done its ``nsteps[b]``, is left as it is. The batch's blocks are
    taken one at a time by as many threads (this one and a pool's) as :data:`threads`, the GIL
    released in the kernel: a thread the machine slows down takes fewer blocks.
    """
    nxt = np.zeros(1, dtype=np.int64)  # the next block to take, shared by the threads
    n_threads = max(1, min(threads, len(batch.blocks)))
    if n_threads == 1:
        _call(batch, k_start, k_stop, nxt)
        return
    if not _pool:
        with _lock:
            if not _pool:
                _pool.append(ThreadPoolExecutor(max_workers=max(1, cores() - 1), thread_name_prefix="nestedctl"))
    futures: list[Future[None]] = [_pool[0].submit(_call, batch, k_start, k_stop, nxt) for _ in range(n_threads - 1)]
    _call(batch, k_start, k_stop, nxt)
    for f in futures:
        f.result()


def _friction(code: int, p: NDArray[np.float64], tv: NDArray[np.float64], tf: NDArray[np.float64], tn: int,
              bt: NDArray[np.float64], bm: NDArray[np.float64], v: float, applied: float,
              z: float) -> tuple[float, float]:
    """The kernel's friction force and bristle-state derivative at one point (for tests and checks)."""
    dz = ctypes.c_double(0.0)
    arrs = [np.ascontiguousarray(a, dtype=np.float64) for a in (p, tv, tf, bt, bm)]
    f = kernel().nc_friction(code, *(_f64(a) for a in arrs[:3]), tn, _f64(arrs[3]), _f64(arrs[4]), v, applied, z,
                             ctypes.byref(dz))
    return float(f), float(dz.value)


def normals(seed: int, n: int) -> NDArray[np.float64]:
    """The first ``n`` standard normal draws of the kernel's noise stream with this seed (for tests)."""
    out = np.empty(n)
    kernel().nc_normals(seed, n, _f64(out))
    return out


def _bump(q: Any, delta: float, bt: NDArray[np.float64], bm: NDArray[np.float64]) -> Any:
    """The kernel's Stribeck bump ``exp(-|q|^delta)`` at ``q`` (a number or an array)."""
    qa = np.ascontiguousarray(q, dtype=np.float64)
    out = np.empty_like(qa)
    bt = np.ascontiguousarray(bt, dtype=np.float64)
    bm = np.ascontiguousarray(bm, dtype=np.float64)
    kernel().nc_bump(qa.size, _f64(qa), _f64(out), delta, _f64(bt), _f64(bm))
    return float(out) if qa.ndim == 0 else out
