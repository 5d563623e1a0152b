"""The matrix exponential in numpy alone, for the small matrices of the run path.

The engine needs ``e^{A h}`` of a few small matrices per batch (the reference model's exact step,
a sampled controller's and a plant's zero-order hold). scipy's ``expm`` would do, but importing
``scipy.linalg`` costs 0.1-0.2 s of every command on this machine, more than the Table II runs
themselves; this is the textbook method instead: scaling and squaring with a Taylor polynomial
(Moler and Van Loan, "Nineteen dubious ways...", 2003, method 3). Each matrix is scaled by 2^-s
to a 1-norm of at most 1/2, where the degree-18 Taylor polynomial is exact to double precision
(the first term left out is below 0.5^19 / 19! = 1.6e-23), then squared s times.
``tests/test_engine.py`` checks it against scipy's ``expm`` on the matrices the engine takes and
on random ones.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

DEGREE = 18
TARGET_NORM = 0.5


def expm(a: ArrayLike) -> NDArray[np.float64]:
    """``e^a`` of a square matrix, or of each matrix of a stack ``(..., n, n)``."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim < 2 or a.shape[-1] != a.shape[-2]:
        raise ValueError(f"expm: a square matrix or a stack of them, not the shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("expm: the matrix has non-finite entries")
    n = a.shape[-1]
    flat = a.reshape(-1, n, n)
    norms = np.max(np.sum(np.abs(flat), axis=-2), axis=-1) if n else np.zeros(len(flat))
    scale = np.array([max(0, math.ceil(math.log2(x / TARGET_NORM))) if x > TARGET_NORM else 0 for x in norms])
    out = np.empty_like(flat)
    eye = np.eye(n)
    for s in np.unique(scale).tolist():  # the matrices that need the same number of squarings together
        sel = scale == s
        b = flat[sel] * (0.5 ** s)
        e = eye + b / DEGREE  # Horner: I + b (I + b/2 (I + ... (I + b/18)))
        for k in range(DEGREE - 1, 0, -1):
            e = eye + (b @ e) / k
        for _ in range(s):
            e = e @ e
        out[sel] = e
    return out.reshape(a.shape)
