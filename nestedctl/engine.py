"""The fixed-step closed-loop integrator: a C kernel (``nestedctl/_engine.c``) and its Python side.

Every architecture is the same closed loop once written in state-space form

    X' = M X + n r(t) - e2 F(x2, z)        (X = [x1, x2, xa, x3, o1, o2, z])

where ``x1, x2`` are the cart's position and velocity, ``xa`` the position integrator,
``x3`` the velocity integrator, ``o1, o2`` observer states and ``z`` the LuGre bristle
state; unused states have zero rows. Row 1 of ``M`` is ``beta * urow`` (the plant input
``u = urow . X``), so ``(M X + n r)[1]`` is the applied force ``beta u``. ``nestedctl.loops``
builds ``M, n`` from the design; this module only integrates.

Method: classical 4th-order Runge-Kutta with a fixed step ``h``; ``r(t) = A sin(w t)`` at
the stage times comes from rotating (sin, cos) by ``w h / 2`` (re-synchronized with exact
sin/cos every :data:`RESYNC` steps; the drift in between is ~1e-13). ``M`` is applied as its
nonzero entries only (8 to 20 of 49); the Stribeck bump ``exp(-|v/vs|^delta)`` comes from
a shared cubic-Hermite table (error < 1e-10, see :func:`bump_table`); ``tanh`` is skipped
where it is exactly +-1; divergence is looked for every :data:`CHECK_EVERY` steps.

The reference model output ``yr`` is propagated exactly on the same grid by the matrix
exponential of the reference model augmented with the sine generator (Van Loan), so ``yr``
carries no integration error at all.

The metrics are accumulated on the fly over the last two periods (trapezoidal rule, the
partial first interval interpolated), so memory does not grow with the number of steps.
Time series are recorded only when asked, decimated by ``rec_every``.

The kernel is compiled ahead of time, at ``pip install``, by the machine's C compiler (see
``setup.py``), and loaded with ctypes, which releases the GIL during a call: a batch is
split across :data:`threads` Python threads (one per core), each integrating its own blocks.
Runs are integrated in lockstep blocks of :data:`LANES` runs with the same step count,
friction model and pattern of ``M`` (:func:`make_blocks`), so that the compiler vectorizes
across the runs of a block; each run's arithmetic is the one of the run alone.

A call integrates a slice of steps ``[k_start, k_stop)`` of every run and keeps each run's
state in arrays (:func:`initial_state`), so that the caller can cut a long batch into calls
of bounded wall time (and see Ctrl-C between them) with results identical to one call.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nestedctl.errors import NestedCtlError

NX = 7  # closed-loop state length
NY = 6  # augmented reference-model state length (4 + sine generator)
N_CH = 6  # recorded channels: r, y, yr, u, x3, x3fb
CH_R, CH_Y, CH_YR, CH_U, CH_X3, CH_X3FB = range(N_CH)
# metric accumulators per run: [int e^2, int yr^2, max|e|, max|u|] for the last and the
# previous period
N_ACC = 8
# state carried between calls besides x and the reference model: the rotated (sin, cos) of the
# reference, and the error and reference output at the last step
N_CARRY = 4
C_SIN, C_COS, C_E, C_YR = range(N_CARRY)
STATUS_OK, STATUS_NONFINITE, STATUS_EXPLODED = 0, 1, 2
EXPLODE_LIMIT = 1e6  # |state| beyond this is divergence
TANH_SATURATES = 20.0
RESYNC = 1024  # recompute sin/cos exactly every this many steps (the rotation drifts ~1e-16 a step)
BUMP_N = 4096  # intervals of the Stribeck-bump table
BUMP_CUTOFF = 41.45  # exp(-41.45) = 1e-18: beyond q_max the bump is 0
CHECK_EVERY = 16  # look for non-finite or exploding states every this many steps


def initial_state(n_runs: int, n_rec: int) -> tuple[NDArray[Any], ...]:
    """The state of ``n_runs`` runs at t = 0, for :func:`integrate`.

    Returns ``(xs, ys, carry, acc, rec, status, fail_step)``: everything at rest, the sine
    generator at (sin, cos) = (0, 1), no metric accumulated, status OK, no failing step.
    """
    xs = np.zeros((n_runs, NX))
    ys = np.zeros((n_runs, NY))
    ys[:, NY - 1] = 1.0  # sine generator: s = 0, c = 1 at t = 0
    carry = np.zeros((n_runs, N_CARRY))
    carry[:, C_COS] = 1.0
    acc = np.zeros((n_runs, N_ACC))
    rec = np.zeros((n_runs, N_CH, n_rec))
    status = np.full(n_runs, STATUS_OK, dtype=np.int64)
    fail_step = np.full(n_runs, -1, dtype=np.int64)
    return xs, ys, carry, acc, rec, status, fail_step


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


#: The kernel's interface version (``NC_ABI`` in _engine.c): a stale build is refused.
ABI = 1
_I64P = ctypes.POINTER(ctypes.c_int64)
_F64P = ctypes.POINTER(ctypes.c_double)


class _CBatch(ctypes.Structure):
    """``nc_batch`` of _engine.c, field for field."""

    _fields_ = [("n_runs", ctypes.c_int64), ("M", _F64P), ("nvec", _F64P), ("urow", _F64P), ("x3row", _F64P),
                ("fbrow", _F64P), ("fcode", _I64P), ("fpar", _F64P), ("tv", _F64P), ("tf", _F64P),
                ("tmax", ctypes.c_int64), ("tn", _I64P), ("phi", _F64P), ("amp", _F64P), ("omega", _F64P),
                ("h", _F64P), ("nsteps", _I64P), ("wprev", _F64P), ("wlast", _F64P), ("rec_every", ctypes.c_int64),
                ("n_rec", ctypes.c_int64), ("bump", _F64P), ("bump_meta", _F64P), ("bump_idx", _I64P),
                ("xs", _F64P), ("ys", _F64P), ("carry", _F64P), ("acc", _F64P), ("rec", _F64P),
                ("status", _I64P), ("fail_step", _I64P)]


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
            lib.nc_integrate.argtypes = [ctypes.POINTER(_CBatch), _I64P, ctypes.c_int64, ctypes.c_int64,
                                         ctypes.c_int64]
            lib.nc_integrate.restype = ctypes.c_int
            lib.nc_friction.argtypes = [ctypes.c_int64, _F64P, _F64P, _F64P, ctypes.c_int64, _F64P, _F64P,
                                        ctypes.c_double, ctypes.c_double, ctypes.c_double, _F64P]
            lib.nc_friction.restype = ctypes.c_double
            lib.nc_bump.argtypes = [ctypes.c_int64, _F64P, _F64P, ctypes.c_double, _F64P, _F64P]
            lib.nc_bump.restype = None
            _lib.append(lib)
    return _lib[0]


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

    Per run b: ``M[b]`` (NX, NX), ``nvec[b]``, ``urow[b]``, ``x3row[b]``, ``fbrow[b]`` (NX);
    friction ``fcode[b]``, ``fpar[b]``, table ``tv[b, :tn[b]]``, ``tf[b, :tn[b]]``; exact
    reference-model step ``phi[b]`` (NY, NY) (output = its state 0); reference amplitude and
    angular frequency; step ``h[b]`` and ``nsteps[b]``; metric windows start at ``wprev[b]``
    and ``wlast[b]`` (s); Stribeck-bump table ``bump[bump_idx[b]]`` with ``bump_meta[...]``;
    series recorded every ``rec_every`` steps into ``n_rec`` samples.

    The run's state is kept between calls (from :func:`initial_state`), so that a long batch
    is integrated as a sequence of calls of bounded wall time, with the very same arithmetic
    as in one call: ``xs`` (B, NX) the closed-loop state, ``ys`` (B, NY) the reference model
    with its sine generator, ``carry`` (B, N_CARRY) the rotated (sin, cos) of the reference
    and the previous error and reference output, ``acc`` (B, N_ACC) the metric accumulators,
    ``rec`` (B, N_CH, n_rec) the recorded series, ``status`` and ``fail_step`` (B,).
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
    xs: NDArray[np.float64] = field(init=False)
    ys: NDArray[np.float64] = field(init=False)
    carry: NDArray[np.float64] = field(init=False)
    acc: NDArray[np.float64] = field(init=False)
    rec: NDArray[np.float64] = field(init=False)
    status: NDArray[np.int64] = field(init=False)
    fail_step: NDArray[np.int64] = field(init=False)
    blocks: list[NDArray[np.int64]] = field(init=False, repr=False)
    _c: _CBatch = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.nsteps)
        self.xs, self.ys, self.carry, self.acc, self.rec, self.status, self.fail_step = initial_state(n, self.n_rec)
        shapes = {"M": (n, NX, NX), "nvec": (n, NX), "urow": (n, NX), "x3row": (n, NX), "fbrow": (n, NX),
                  "fcode": (n,), "fpar": (n, 10), "tn": (n,), "phi": (n, NY, NY), "amp": (n,), "omega": (n,),
                  "h": (n,), "wprev": (n,), "wlast": (n,), "bump_idx": (n,)}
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
        self.blocks = split_blocks(make_blocks(self.fcode, self.fpar, self.nsteps, self.M, self.nvec),
                                   self.nsteps, threads)
        self._c = _CBatch(n, *(_f64(getattr(self, k)) for k in ("M", "nvec", "urow", "x3row", "fbrow")),
                          _i64(self.fcode), _f64(self.fpar), _f64(self.tv), _f64(self.tf), self.tv.shape[1],
                          _i64(self.tn), *(_f64(getattr(self, k)) for k in ("phi", "amp", "omega", "h")),
                          _i64(self.nsteps), _f64(self.wprev), _f64(self.wlast), self.rec_every, self.n_rec,
                          _f64(self.bump), _f64(self.bump_meta), _i64(self.bump_idx),
                          *(_f64(getattr(self, k)) for k in ("xs", "ys", "carry", "acc", "rec")),
                          _i64(self.status), _i64(self.fail_step))


#: Runs in a narrow block (``NC_NARROW`` in _engine.c): a group's last few runs go into these.
NARROW = 4


def make_blocks(fcode: NDArray[np.int64], fpar: NDArray[np.float64], nsteps: NDArray[np.int64],
                M: NDArray[np.float64], nvec: NDArray[np.float64]) -> NDArray[np.int64]:
    """The runs sorted into lockstep blocks of :func:`lanes` runs, ``(n_blocks, lanes)``, -1 padded.

    The runs of a block share the step count, the friction model (and sign mode) and the
    nonzero pattern of ``M`` and ``n``, so that they run the same code on the same states.
    A group's runs fill full blocks; its last few (up to ``lanes - NARROW``) go into narrow
    blocks of :data:`NARROW` runs, which the kernel runs with that many lanes.
    """
    n_lanes = lanes()
    n = len(nsteps)
    if n == 0:
        return np.zeros((0, n_lanes), dtype=np.int64)
    pattern = np.packbits(np.concatenate([(M != 0.0).reshape(n, -1), nvec != 0.0], axis=1), axis=1)
    keys = np.column_stack([fcode, np.where(fcode == 1, fpar[:, 9], 0.0), nsteps, pattern])
    _, group = np.unique(keys, axis=0, return_inverse=True)
    order = np.lexsort((np.arange(n), group.ravel()))
    rows: list[NDArray[np.int64]] = []
    sorted_group = group.ravel()[order]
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


def split_blocks(blocks: NDArray[np.int64], nsteps: NDArray[np.int64], parts: int) -> list[NDArray[np.int64]]:
    """``blocks`` dealt into at most ``parts`` shares of about equal work (run-steps), one per thread."""
    parts = max(1, min(parts, len(blocks)))
    if parts == 1:
        return [np.ascontiguousarray(blocks)]
    work = np.array([int(nsteps[row[row >= 0]].sum()) for row in blocks])
    load = [0] * parts
    shares: list[list[int]] = [[] for _ in range(parts)]
    for i in np.argsort(-work, kind="stable"):  # the largest first, each to the least loaded share
        j = load.index(min(load))
        shares[j].append(int(i))
        load[j] += int(work[i])
    return [np.ascontiguousarray(blocks[sorted(s)]) for s in shares if s]


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


#: Threads a batch is split across (one per core this process may use); set it to 1 where each
#: process is one worker of a pool (nestedctl.parallel).
threads = _cores()
_pool: list[ThreadPoolExecutor] = []


def _call(batch: Batch, blocks: NDArray[np.int64], k_start: int, k_stop: int) -> None:
    rc = kernel().nc_integrate(ctypes.byref(batch._c), _i64(blocks), len(blocks), k_start, k_stop)
    if rc != 0:
        raise RuntimeError("nc_integrate: a block's runs do not share one step count")


def integrate(batch: Batch, k_start: int, k_stop: int) -> None:
    """Integrate steps ``[k_start, k_stop)`` of every run of ``batch``, in place; see :class:`Batch`.

    A run that has failed, or has done its ``nsteps[b]``, is left as it is. The batch's block
    shares run on as many threads (this one and a pool's), the GIL released in the kernel.
    """
    shares = batch.blocks
    if len(shares) == 1:
        _call(batch, shares[0], k_start, k_stop)
        return
    if not _pool:
        with _lock:
            if not _pool:
                _pool.append(ThreadPoolExecutor(max_workers=max(1, _cores() - 1), thread_name_prefix="nestedctl"))
    futures: list[Future[None]] = [_pool[0].submit(_call, batch, s, k_start, k_stop) for s in shares[1:]]
    _call(batch, shares[0], k_start, k_stop)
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


def _bump(q: Any, delta: float, bt: NDArray[np.float64], bm: NDArray[np.float64]) -> Any:
    """The kernel's Stribeck bump ``exp(-|q|^delta)`` at ``q`` (a number or an array)."""
    qa = np.ascontiguousarray(q, dtype=np.float64)
    out = np.empty_like(qa)
    bt = np.ascontiguousarray(bt, dtype=np.float64)
    bm = np.ascontiguousarray(bm, dtype=np.float64)
    kernel().nc_bump(qa.size, _f64(qa), _f64(out), delta, _f64(bt), _f64(bm))
    return float(out) if qa.ndim == 0 else out
