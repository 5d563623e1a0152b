"""Normalized Bessel pole sets for a 1-second settling time (the paper's Table I).

A pole set for settling time ``T`` is ``p / T``. Table I of the paper (taken from
Franklin, Powell & Workman's *Digital Control*) gives orders 1-3; higher orders are
the same family and are generated here.

How the generated poles are found
---------------------------------
The Bessel polynomial of order ``n`` normalized for unit group delay has the roots
``scipy.signal.besselap(n, norm="delay")``. Scaling all roots by one factor ``c_n``
changes only the time scale, so ``c_n`` is chosen such that the unit-DC-gain system with
poles ``c_n p`` has a **1 % settling time of exactly 1 s** (the last time the step
response leaves the band ``|y - 1| <= 0.01`` is ``t = 1``). ``c_n`` is the settling time
of the delay-normalized system, found on a fine time grid and refined by bisection.

The generated poles agree with Table I to within 0.4 % but not to 4 decimals: the
published values settle (to 1 %) at 0.996-0.997 s, evidently the result of a coarse time
grid in the original computation. Since the paper's design uses the published values,
orders 1-3 return Table I exactly (``source="table"``, the default); ``source="generated"``
returns the computed family for every order. See ``tests/test_poles.py``.
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from nestedctl.errors import DesignError

MAX_ORDER = 10
SETTLING_BAND = 0.01  # 1 % band defining the settling time

#: The paper's Table I: roots of normalized Bessel polynomials, 1-second settling time.
TABLE_I: dict[int, tuple[complex, ...]] = {
    1: (-4.6200 + 0j,),
    2: (-4.0530 + 2.3400j, -4.0530 - 2.3400j),
    3: (-5.0093 + 0j, -3.9668 + 3.7845j, -3.9668 - 3.7845j),
}

PoleSource = Literal["table", "generated"]


def _check_order(order: int) -> None:
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)):
        raise DesignError(f"pole order: {order!r} must be an integer from 1 to {MAX_ORDER}")
    if not 1 <= int(order) <= MAX_ORDER:
        raise DesignError(f"pole order: {order} must be from 1 to {MAX_ORDER}")


def check_positive(name: str, value: float, unit: str = "") -> float:
    """Return ``value`` as a float if it is positive and finite, else raise :class:`DesignError`."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DesignError(f"{name}: {value!r} must be a positive number{unit}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise DesignError(f"{name}: {value!r} must be a positive finite number{unit}")
    return v


def check_settling_time(name: str, value: float) -> float:
    """Return ``value`` as a float if it is a positive finite settling time, else raise."""
    return check_positive(name, value, " of seconds")


def _step_error(poles: NDArray[np.complex128], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """``|y(t) - 1|`` for the unit-DC-gain all-pole system with distinct ``poles``.

    Exact, by partial fractions: ``y(t) = 1 + sum_i R_i exp(p_i t)`` with
    ``R_i = prod(-p) / (p_i prod_{j != i} (p_i - p_j))``.
    """
    k = np.prod(-poles)
    res = np.array([k / (pi * np.prod([pi - pj for j, pj in enumerate(poles) if j != i]))
                    for i, pi in enumerate(poles)])
    y = 1.0 + np.real(np.exp(np.outer(t, poles)) @ res)
    return np.asarray(np.abs(y - 1.0))


def _settling_time_1pct(poles: NDArray[np.complex128]) -> float:
    """1 % settling time of the unit-DC-gain all-pole system with ``poles``."""
    t_end = 20.0 / float(np.min(-np.real(poles)))
    grid = np.linspace(0.0, t_end, 200_001)
    outside = np.nonzero(_step_error(poles, grid) > SETTLING_BAND)[0]
    lo, hi = float(grid[outside[-1]]), float(grid[outside[-1] + 1])
    for _ in range(60):  # bisection on the exact response between the two grid points
        mid = 0.5 * (lo + hi)
        if _step_error(poles, np.array([mid]))[0] > SETTLING_BAND:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@cache
def _generated(order: int) -> tuple[complex, ...]:
    from scipy import signal  # noqa: PLC0415 - only for the generated family: scipy.signal is a slow import

    _, p, _ = signal.besselap(order, norm="delay")
    c = _settling_time_1pct(np.asarray(p, dtype=complex))
    return tuple(_sort(np.asarray(p, dtype=complex) * c))


def _sort(p: NDArray[Any]) -> NDArray[np.complex128]:
    """Sort poles by real part, then imaginary part (deterministic order)."""
    return np.asarray(sorted(p, key=lambda z: (round(z.real, 12), round(z.imag, 12))))


def bessel_poles(order: int, settling_time: float = 1.0, source: PoleSource = "table") -> NDArray[np.complex128]:
    """Bessel poles of ``order`` for a given settling time.

    Parameters
    ----------
    order : int
        Number of poles, 1 to 10.
    settling_time : float
        Desired 1 % settling time ``T`` in seconds; the poles are ``p / T``.
    source : {"table", "generated"}
        ``"table"`` returns the paper's Table I for orders 1-3 (and the generated family
        above); ``"generated"`` always returns the computed family (see module docs).

    Returns
    -------
    numpy.ndarray
        Complex poles, sorted by real then imaginary part.

    Examples
    --------
    >>> bessel_poles(2, 0.25)
    array([-16.212-9.36j, -16.212+9.36j])
    """
    _check_order(order)
    ts = check_settling_time("settling time", settling_time)
    if source not in ("table", "generated"):
        raise DesignError(f"pole source: {source!r} must be 'table' or 'generated'")
    order = int(order)
    base = TABLE_I[order] if (source == "table" and order in TABLE_I) else _generated(order)
    return _sort(np.asarray(base, dtype=complex) / ts)
