# numba kernels index arrays of float64; mypy sees those as Any
# mypy: disable-error-code="no-any-return"
"""The numba engine nestedctl had before its C kernel: kept only as the benchmark's baseline.

A verbatim copy of ``nestedctl/engine.py`` at the last numba commit (ea1cc9c), plus
:func:`integrate_batch`, which runs it on a :class:`nestedctl.engine.Batch` in place of the
C kernel. numba is not a dependency of nestedctl: ``benchmarks/bench_sim.py`` uses this
module only where numba happens to be installed.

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

A call integrates a slice of steps ``[k_start, k_stop)`` of every run and keeps each run's
state in arrays (:func:`initial_state`), so that the caller can cut a long batch into calls
of bounded wall time (and see Ctrl-C between them) with results identical to one call.
:func:`needs_compiling` tells whether the first call will compile the kernel (about 30 s)
or load it from numba's cache.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba as nb
import numpy as np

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


def initial_state(n_runs: int, n_rec: int) -> tuple[np.ndarray, ...]:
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


def needs_compiling(kernel: Any = None) -> bool:
    """Whether the next call of the numba ``kernel`` (default: :func:`integrate`) compiles it.

    False when this process has it compiled already or numba's cache holds a fresh entry for
    it (same source, numba version and CPU); True otherwise. Reads numba's cache index
    (numba's internals: where they are not as expected, the answer is False, so that a note
    based on it is never wrong).
    """
    kernel = integrate if kernel is None else kernel
    try:
        if kernel.signatures:
            return False
        cache = kernel._cache
        index = cache._cache_file._load_index()
        codegen = kernel.targetctx.codegen()
        return not any(cache._index_key(key[0], codegen) == key for key in index)
    except Exception:  # an unknown numba layout: say nothing rather than something wrong
        return False


#: Called (once per process) just before a call that will compile the kernel; the CLI sets it
#: to print a note, the library itself prints nothing.
on_compile: Callable[[], None] | None = None
_announced: list[bool] = []


def announce_compiling() -> None:
    """Call :data:`on_compile` if it is set and the kernel is not compiled nor cached yet (once)."""
    if on_compile is not None and not _announced and needs_compiling():
        _announced.append(True)
        on_compile()


@nb.njit(cache=True, inline="always")
def _table_force(tv: np.ndarray, tf: np.ndarray, tn: int, v: float) -> float:
    if v <= tv[0]:
        return tf[0] + (v - tv[0]) * (tf[1] - tf[0]) / (tv[1] - tv[0])
    if v >= tv[tn - 1]:
        return tf[tn - 1] + (v - tv[tn - 1]) * (tf[tn - 1] - tf[tn - 2]) / (tv[tn - 1] - tv[tn - 2])
    lo, hi = 0, tn - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if tv[mid] <= v:
            lo = mid
        else:
            hi = mid
    return tf[lo] + (v - tv[lo]) * (tf[hi] - tf[lo]) / (tv[hi] - tv[lo])


def bump_table(delta: float) -> tuple[np.ndarray, np.ndarray]:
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


@nb.njit(cache=True, inline="always")
def _bump(q: float, delta: float, bt: np.ndarray, bm: np.ndarray) -> float:
    """exp(-|q|^delta), the Stribeck bump: from the table ``bt`` (see bump_table), else exactly."""
    a = abs(q)
    if bm[0] > 0.0:
        if a >= bm[0]:
            return 0.0
        s = a * bm[1]
        i = int(s)
        t = s - i
        u = 1.0 - t
        return ((1.0 + 2.0 * t) * u * u * bt[0, i] + t * u * u * bt[1, i]
                + t * t * (3.0 - 2.0 * t) * bt[0, i + 1] - t * t * u * bt[1, i + 1])
    if a == 0.0:
        return 1.0
    return math.exp(-math.exp(delta * math.log(a)))


@nb.njit(cache=True, inline="always")
def _sat(x: float) -> float:
    """clip(x, -1, 1): the saturated-linear sign."""
    if x >= 1.0:
        return 1.0
    if x <= -1.0:
        return -1.0
    return x


@nb.njit(cache=True, inline="always")
def _friction(code: int, p: np.ndarray, tv: np.ndarray, tf: np.ndarray, tn: int, bt: np.ndarray, bm: np.ndarray,
              v: float, applied: float, z: float) -> tuple[float, float]:
    """Friction force and bristle-state derivative. See nestedctl.friction for the models."""
    if code == 0:  # viscous
        return p[0] * v, 0.0
    if code == 1:  # Stribeck (Coulomb-viscous when Fs = Fc)
        level = p[1] + (p[2] - p[1]) * _bump(v / p[3], p[4], bt, bm)
        mode = p[9]
        if mode == 0.0:  # tanh regularized sign; tanh is exactly +-1 in double beyond |x| = 19.1
            x = v / p[5]
            sgn = math.tanh(x) if abs(x) < TANH_SATURATES else math.copysign(1.0, x)
            return sgn * level + p[0] * v, 0.0
        if mode == 3.0:  # saturated-linear sign clip(v / dv, -1, 1)
            return _sat(v / p[5]) * level + p[0] * v, 0.0
        if mode == 1.0 and abs(v) < p[5]:  # Karnopp stick-slip, band |v| < dv
            if abs(applied) <= p[2]:
                return applied, 0.0
            return math.copysign(p[2], applied), 0.0
        s = 0.0 if v == 0.0 else math.copysign(1.0, v)
        return s * level + p[0] * v, 0.0
    if code == 2:  # table
        return _table_force(tv, tf, tn, v), 0.0
    # LuGre
    g = p[1] + (p[2] - p[1]) * _bump(v / p[3], p[4], bt, bm)
    dz = v - p[6] * abs(v) * z / g
    return p[6] * z + p[7] * dz + p[0] * v, dz


@nb.njit(cache=True, inline="always")
def _deriv(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, nnz: int, nx: int, nv: np.ndarray, code: int,
           p: np.ndarray, tv: np.ndarray, tf: np.ndarray, tn: int, bt: np.ndarray, bm: np.ndarray,
           x: np.ndarray, r: float, out: np.ndarray) -> None:
    """out = M x + n r - e2 F: M as its nonzero entries (rows, cols, vals)[:nnz], states [:nx]."""
    for i in range(nx):
        out[i] = nv[i] * r
    for k in range(nnz):
        out[rows[k]] += vals[k] * x[cols[k]]
    f, dz = _friction(code, p, tv, tf, tn, bt, bm, x[1], out[1], x[6])
    out[1] -= f
    if nx == NX:
        out[6] = dz


@nb.njit(cache=True, inline="always")
def _accumulate(acc: np.ndarray, k0: int, t0: float, t1: float, w0: float, w1: float,
                e0: float, e1: float, yr0: float, yr1: float, u1: float) -> None:
    """Add the step interval [t0, t1] clipped to the window [w0, w1] to acc[k0:k0+4].

    Trapezoidal rule on e^2 and yr^2, linearly interpolated where the window cuts the
    interval; maxima of |e| and |u| at the grid points inside the window.
    """
    a = t0 if t0 > w0 else w0
    c = t1 if t1 < w1 else w1
    if c <= a:
        return
    dt = t1 - t0
    e00, e11, y00, y11 = e0 * e0, e1 * e1, yr0 * yr0, yr1 * yr1
    ta = (a - t0) / dt
    tc = (c - t0) / dt
    acc[k0] += 0.5 * (c - a) * (2.0 * e00 + (ta + tc) * (e11 - e00))
    acc[k0 + 1] += 0.5 * (c - a) * (2.0 * y00 + (ta + tc) * (y11 - y00))
    if t1 <= w1 + 1e-9 * dt:
        if abs(e1) > acc[k0 + 2]:
            acc[k0 + 2] = abs(e1)
        if abs(u1) > acc[k0 + 3]:
            acc[k0 + 3] = abs(u1)


@nb.njit(cache=True, parallel=True)
def integrate(M: np.ndarray, nvec: np.ndarray, urow: np.ndarray, x3row: np.ndarray, fbrow: np.ndarray,
              fcode: np.ndarray, fpar: np.ndarray, tv: np.ndarray, tf: np.ndarray, tn: np.ndarray,
              phi: np.ndarray, amp: np.ndarray, omega: np.ndarray, h: np.ndarray, nsteps: np.ndarray,
              wprev: np.ndarray, wlast: np.ndarray, rec_every: int, bump: np.ndarray, bump_meta: np.ndarray,
              bump_idx: np.ndarray, k_start: int, k_stop: int, xs: np.ndarray, ys: np.ndarray, carry: np.ndarray,
              acc: np.ndarray, rec: np.ndarray, status: np.ndarray, fail_step: np.ndarray) -> None:
    """Integrate steps ``[k_start, k_stop)`` of every run of a batch; see the module docstring.

    Per run b: ``M[b]`` (NX, NX), ``nvec[b]``, ``urow[b]``, ``x3row[b]``, ``fbrow[b]`` (NX);
    friction ``fcode[b]``, ``fpar[b]``, table ``tv[b, :tn[b]]``, ``tf[b, :tn[b]]``; exact
    reference-model step ``phi[b]`` (NY, NY) (output = its state 0); reference amplitude and
    angular frequency; step ``h[b]`` and ``nsteps[b]``; metric windows start at ``wprev[b]``
    and ``wlast[b]`` (s); Stribeck-bump table ``bump[bump_idx[b]]`` with ``bump_meta[...]``.

    The run's state is kept between calls (from :func:`initial_state`), so that a long batch
    is integrated as a sequence of calls of bounded wall time, with the very same arithmetic
    as in one call: ``xs`` (B, NX) the closed-loop state, ``ys`` (B, NY) the reference model
    with its sine generator, ``carry`` (B, N_CARRY) the rotated (sin, cos) of the reference
    and the previous error and reference output, ``acc`` (B, N_ACC) the metric accumulators,
    ``rec`` (B, N_CH, n_rec) the recorded series, ``status`` and ``fail_step`` (B,). A run
    that has failed, or has done its ``nsteps[b]``, is left as it is.
    """
    nb_runs = M.shape[0]
    n_rec = rec.shape[2]
    for b in nb.prange(nb_runs):
        k_end = min(k_stop, nsteps[b])
        if status[b] == STATUS_OK and k_start < k_end:
            Mb = M[b]
            nv = nvec[b]
            code = fcode[b]
            p = fpar[b]
            tvb = tv[b]
            tfb = tf[b]
            tnb = tn[b]
            ph = phi[b]
            A = amp[b]
            w = omega[b]
            hb = h[b]
            btb = bump[bump_idx[b]]
            bmb = bump_meta[bump_idx[b]]
            x = xs[b]
            yrs = ys[b]
            xt = np.zeros(NX)
            k1 = np.zeros(NX)
            k2 = np.zeros(NX)
            k3 = np.zeros(NX)
            k4 = np.zeros(NX)
            yrn = np.zeros(NY)
            rows = np.zeros(NX * NX, dtype=np.int64)
            cols = np.zeros(NX * NX, dtype=np.int64)
            vals = np.zeros(NX * NX)
            nnz = 0
            nx = 2 if code != 3 else NX  # states in use: up to the last nonzero of M (LuGre: all)
            for i in range(NX):
                for j in range(NX):
                    if Mb[i, j] != 0.0:
                        rows[nnz] = i
                        cols[nnz] = j
                        vals[nnz] = Mb[i, j]
                        nnz += 1
                        nx = max(nx, i + 1, j + 1)
                if nv[i] != 0.0:
                    nx = max(nx, i + 1)
            w_first = wprev[b]
            # r(t) = A sin(w t) at the stage times by rotation (exact sin/cos every RESYNC steps)
            sh = math.sin(0.5 * w * hb)
            chh = math.cos(0.5 * w * hb)
            s0 = carry[b, C_SIN]
            c0 = carry[b, C_COS]
            e_prev = carry[b, C_E]
            yr_prev = carry[b, C_YR]
            for k in range(k_start, k_end):
                t0 = k * hb
                t1 = (k + 1) * hb
                if k % RESYNC == 0:
                    s0 = math.sin(w * t0)
                    c0 = math.cos(w * t0)
                s_h = s0 * chh + c0 * sh
                c_h = c0 * chh - s0 * sh
                s1 = s_h * chh + c_h * sh
                c1 = c_h * chh - s_h * sh
                r0 = A * s0
                rh = A * s_h
                r1 = A * s1
                s0 = s1
                c0 = c1
                _deriv(rows, cols, vals, nnz, nx, nv, code, p, tvb, tfb, tnb, btb, bmb, x, r0, k1)
                for i in range(nx):
                    xt[i] = x[i] + 0.5 * hb * k1[i]
                _deriv(rows, cols, vals, nnz, nx, nv, code, p, tvb, tfb, tnb, btb, bmb, xt, rh, k2)
                for i in range(nx):
                    xt[i] = x[i] + 0.5 * hb * k2[i]
                _deriv(rows, cols, vals, nnz, nx, nv, code, p, tvb, tfb, tnb, btb, bmb, xt, rh, k3)
                for i in range(nx):
                    xt[i] = x[i] + hb * k3[i]
                _deriv(rows, cols, vals, nnz, nx, nv, code, p, tvb, tfb, tnb, btb, bmb, xt, r1, k4)
                for i in range(nx):
                    x[i] += hb / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                if k % CHECK_EVERY == 0 or k == nsteps[b] - 1:
                    bad = False
                    for i in range(nx):
                        if not math.isfinite(x[i]):
                            status[b] = STATUS_NONFINITE
                            bad = True
                        elif abs(x[i]) > EXPLODE_LIMIT:
                            status[b] = STATUS_EXPLODED
                            bad = True
                    if bad:
                        fail_step[b] = k + 1
                        break
                # exact reference model step; the sine generator (last two states) is rotated exactly
                for i in range(NY - 2):
                    acc_y = 0.0
                    for j in range(NY):
                        acc_y += ph[i, j] * yrs[j]
                    yrn[i] = acc_y
                for i in range(NY - 2):
                    yrs[i] = yrn[i]
                yrs[NY - 2] = s1
                yrs[NY - 1] = c1
                yr1 = yrs[0]
                e1 = yr1 - x[0]
                recording = n_rec > 0 and (k + 1) % rec_every == 0
                u1 = 0.0
                if t1 > w_first or recording:
                    for i in range(nx):
                        u1 += urow[b, i] * x[i]
                if t1 > w_first:
                    _accumulate(acc[b], 0, t0, t1, wlast[b], np.inf, e_prev, e1, yr_prev, yr1, u1)
                    _accumulate(acc[b], 4, t0, t1, w_first, wlast[b], e_prev, e1, yr_prev, yr1, u1)
                e_prev = e1
                yr_prev = yr1
                if recording:
                    j = (k + 1) // rec_every
                    if j < n_rec:
                        x3 = 0.0
                        fb = 0.0
                        for i in range(nx):
                            x3 += x3row[b, i] * x[i]
                            fb += fbrow[b, i] * x[i]
                        rec[b, CH_R, j] = r1
                        rec[b, CH_Y, j] = x[0]
                        rec[b, CH_YR, j] = yr1
                        rec[b, CH_U, j] = u1
                        rec[b, CH_X3, j] = x3
                        rec[b, CH_X3FB, j] = fb
            carry[b, C_SIN] = s0
            carry[b, C_COS] = c0
            carry[b, C_E] = e_prev
            carry[b, C_YR] = yr_prev


def integrate_batch(batch: Any, k_start: int, k_stop: int) -> None:
    """:func:`integrate` on a :class:`nestedctl.engine.Batch` (drop-in for ``nestedctl.engine.integrate``)."""
    b = batch
    integrate(b.M, b.nvec, b.urow, b.x3row, b.fbrow, b.fcode, b.fpar, b.tv, b.tf, b.tn, b.phi, b.amp, b.omega, b.h,
              b.nsteps, b.wprev, b.wlast, b.rec_every, b.bump, b.bump_meta, b.bump_idx, k_start, k_stop, b.xs, b.ys,
              b.carry, b.acc, b.rec, b.status, b.fail_step)
