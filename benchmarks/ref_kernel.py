"""The reference C build of the benchmark's loop (``ref_kernel.c``): compiled here with the machine's
C compiler, run on the batch nestedctl's kernel has just integrated, on every core.

``measure(batch, flags, F)`` returns the reference's run-steps/s for each build ("plain":
-O3 -march=native; "fast": the same with -ffast-math) and the largest |F difference| from
nestedctl's figures (a check that the reference integrates the same loop). The batch's friction
sign is the saturated-linear one or tanh; tanh is skipped where |v / v_eps| >= the kernel's
TANH_SATURATES (nestedctl/_engine_layout.py), as the kernel skips it.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from nestedctl._engine_layout import TANH_SATURATES
from nestedctl.friction import P_SIGN, SIGN_CODES

HERE = Path(__file__).resolve().parent
NXR = 6
LANES = 16
BUILDS = {"plain": ["-O3", "-march=native"], "fast": ["-O3", "-march=native", "-ffast-math"]}


class _Batch(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int64), ("M", ctypes.c_void_p), ("nvec", ctypes.c_void_p), ("fr", ctypes.c_void_p),
                ("bump", ctypes.c_void_p), ("qmax", ctypes.c_double), ("qinv", ctypes.c_double),
                ("phi", ctypes.c_void_p), ("amp", ctypes.c_void_p), ("omega", ctypes.c_void_p),
                ("h", ctypes.c_void_p), ("wprev", ctypes.c_void_p), ("wlast", ctypes.c_void_p),
                ("nsteps", ctypes.c_int64), ("acc", ctypes.c_void_p), ("finite", ctypes.c_void_p),
                ("sign", ctypes.c_int64)]


def _compile(tmp: Path, name: str, flags: list[str]) -> ctypes.CDLL:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no C compiler")
    out = tmp / f"ref_{name}.so"
    subprocess.run([cc, "-std=c99", *flags, f"-DTANH_SATURATES={TANH_SATURATES!r}", "-fPIC", "-shared", "-o", str(out),
                    str(HERE / "ref_kernel.c"), "-lm"], check=True)
    lib = ctypes.CDLL(str(out))
    lib.ref_run.argtypes = [ctypes.POINTER(_Batch), ctypes.c_int64, ctypes.c_int64]
    lib.ref_run.restype = None
    return lib


def measure(batch: Any, builds: str, F_ours: list[float]) -> dict[str, Any]:
    """Run the reference builds named in ``builds`` ("plain,fast") on ``batch`` (an engine.Batch of the
    ideal loop, Stribeck friction with the saturated or the tanh sign, one step count, one bump table)."""
    n = (len(batch.h) // LANES) * LANES
    nsteps = int(batch.nsteps[0])
    sign = int(batch.fpar[0, P_SIGN])
    if not (np.all(batch.nsteps[:n] == nsteps) and np.all(batch.bump_idx[:n] == batch.bump_idx[0])
            and np.all(batch.fpar[:n, P_SIGN] == sign) and sign in (SIGN_CODES["sat"], SIGN_CODES["tanh"])
            and batch.bump_meta[batch.bump_idx[0], 0] > 0.0):
        raise RuntimeError("the reference handles one step count, one bump table and one sign, saturated or tanh")
    if np.any(batch.M[:n, NXR:, :]) or np.any(batch.M[:n, :, NXR:]):
        raise RuntimeError("the reference handles the rigid cart's 6 states only")
    keep: list[np.ndarray] = []

    def arr(a: np.ndarray) -> int:
        a = np.ascontiguousarray(a, dtype=float)
        keep.append(a)
        return int(a.ctypes.data)

    p = batch.fpar[:n]
    fr = np.column_stack([p[:, 1], p[:, 2] - p[:, 1], 1.0 / p[:, 3], 1.0 / p[:, 5], p[:, 0]])
    acc = np.zeros((n, 4))
    finite = np.zeros(n, dtype=np.int64)
    table = batch.bump[batch.bump_idx[0]]
    qmax, qinv = (float(x) for x in batch.bump_meta[batch.bump_idx[0]])
    B = _Batch(n, arr(batch.M[:n, :NXR, :NXR]), arr(batch.nvec[:n, :NXR]), arr(fr), arr(table), qmax, qinv,
               arr(batch.phi[:n]), arr(batch.amp[:n]), arr(batch.omega[:n]), arr(batch.h[:n]), arr(batch.wprev[:n]),
               arr(batch.wlast[:n]), nsteps, int(acc.ctypes.data), int(finite.ctypes.data), sign)
    cores = len(os.sched_getaffinity(0))
    bounds = np.linspace(0, n // LANES, cores + 1).round().astype(int) * LANES
    out: dict[str, Any] = {"runs": n, "cores": cores, "sign": next(k for k, v in SIGN_CODES.items() if v == sign)}
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(cores) as pool:
        for name in builds.split(","):
            lib = _compile(Path(tmp), name, BUILDS[name])
            acc[:] = 0.0
            start = time.perf_counter()
            list(pool.map(lambda i, lib=lib: lib.ref_run(ctypes.byref(B), int(bounds[i]), int(bounds[i + 1])),
                          range(cores)))
            wall = time.perf_counter() - start
            F = 100.0 * (1.0 - acc[:, 0] / acc[:, 1])
            out[name] = {"run_steps_per_s": n * nsteps / wall, "wall_s": wall,
                         "max_abs_F_difference": float(np.max(np.abs(F - np.asarray(F_ours[:n])))),
                         "all_finite": bool(finite.all())}
    return out
