"""The paper's figure of merit F (eq. 8) and peak tracking error P.

``e(t) = yr(t) - y(t)``;  ``F = 100 (1 - int_P e^2 dt / int_P yr^2 dt)`` over one period
``P = 1/f`` of the steady state (the last full period of the run); ``P = max |e|`` over
the same window, reported in mm. "Steady state" is checked, not assumed: the same F over
the period before it must agree within :data:`STEADY_TOL` points, else the run is flagged.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

#: numpy's trapezoidal rule: ``trapezoid`` from numpy 2.0, ``trapz`` (the same function) before.
_trapezoid: Any = np.trapezoid if hasattr(np, "trapezoid") else np.trapz  # type: ignore[attr-defined]

#: Largest change of F (points) between the last two periods for a run to count as periodic.
STEADY_TOL = 0.1


def merit_from_integrals(int_e2: float, int_yr2: float) -> float:
    """``F = 100 (1 - int e^2 / int yr^2)`` (eq. 8) from the two integrals."""
    if int_yr2 <= 0.0:
        return float("nan")
    return 100.0 * (1.0 - int_e2 / int_yr2)


def _window(t: np.ndarray, start: float, stop: float) -> np.ndarray:
    tol = 1e-9 * max(1.0, abs(stop))
    return (t >= start - tol) & (t <= stop + tol)


def figure_of_merit(t: ArrayLike, y: ArrayLike, yr: ArrayLike, freq: float, periods_back: int = 0) -> float:
    """F over one period ending ``periods_back`` periods before the end of the samples.

    Trapezoidal rule over the samples inside the window; the window edges should fall on
    samples (as they do for a grid that holds a whole number of steps per period).

    Examples
    --------
    >>> t = np.linspace(0, 2, 2001); yr = np.sin(2 * np.pi * t)
    >>> figure_of_merit(t, yr, yr, 1.0)
    100.0
    >>> round(figure_of_merit(t, 0.9 * yr, yr, 1.0), 6)  # e = 0.1 yr -> F = 100 (1 - 0.01)
    99.0
    """
    t, y, yr = (np.asarray(a, dtype=float) for a in (t, y, yr))
    stop = t[-1] - periods_back / freq
    m = _window(t, stop - 1.0 / freq, stop)
    e = yr[m] - y[m]
    return merit_from_integrals(float(_trapezoid(e * e, t[m])), float(_trapezoid(yr[m] ** 2, t[m])))


def peak_error_mm(t: ArrayLike, y: ArrayLike, yr: ArrayLike, freq: float) -> float:
    """``P = max |yr - y|`` over the last full period, in mm."""
    t, y, yr = (np.asarray(a, dtype=float) for a in (t, y, yr))
    m = _window(t, t[-1] - 1.0 / freq, t[-1])
    return 1000.0 * float(np.max(np.abs(yr[m] - y[m])))
