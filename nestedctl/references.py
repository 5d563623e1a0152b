"""Reference signals r(t) and the exact output of a reference model driven by them.

Four signals (``reference.signal`` of a spec):

- :class:`Sine`: ``r = A sin(2 pi f t)``, the paper's reference (periodic, period ``1/f``);
- :class:`Step`: ``r = size`` from ``start`` on, 0 before;
- :class:`Trapezoid`: one move of ``distance`` from ``start`` at constant ``acceleration`` up
  to ``speed``, cruising, decelerating to rest, then holding (triangular when the speed is
  not reached); piecewise quadratic in t, continuous with its first derivative;
- :class:`Samples`: a trajectory given at sample times (a CSV file), linear between them (a
  first-order hold), its first value before the first sample and its last value after the end.

:func:`exact_output` integrates a reference model ``x' = Ar x + br r``, ``y = cr x`` from rest at
t = 0 exactly at given times: each interval between consecutive grid points (and the signal's
breakpoints, which are added to the grid) is one transition ``expm`` of Van Loan's augmented
generator -- the model together with the oscillator of a sine, or with the chain of
integrators of a quadratic piece ``r, r', r''`` (a first-order hold is the linear piece).
The transitions are computed once per distinct interval length, by a batched
scaling-and-squaring Taylor exponential (:func:`expm_batch`), and chained by a chunked scan
(about sqrt(N) vectorized steps, not N Python steps): 10,000 grid points take a few
milliseconds.

:func:`stage_samples` gives r at the RK4 stage times ``k h / 2`` of a fixed-step run.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from nestedctl.errors import ConfigError
from nestedctl.files import read_text

Array = NDArray[np.float64]

SIGNALS = ("sine", "step", "trapezoid", "file")
#: Taylor degree and the 1-norm each matrix is scaled to before squaring (:func:`expm_batch`).
TAYLOR_DEGREE = 18
TAYLOR_THETA = 1.0
#: Intervals propagated at a time by :func:`exact_output` (memory: about 1 kB each).
BLOCK = 1 << 16


@runtime_checkable
class Signal(Protocol):
    """What every reference signal offers (see the module docstring)."""

    @property
    def period(self) -> float | None:
        """The period (s), None if the signal is not periodic."""

    @property
    def start(self) -> float:
        """When the signal starts (s): its metric window starts here unless it is periodic."""

    def __call__(self, t: ArrayLike) -> Array:
        """r at the times ``t`` (vectorized; right-continuous at a jump)."""

    def default_window(self, duration: float) -> tuple[float, float]:
        """The metric window of a run of ``duration`` s."""


def _window(signal: Signal, duration: float) -> tuple[float, float]:
    if signal.period is not None:
        return (duration - signal.period, duration)
    return (min(signal.start, duration), duration)


class _Piecewise:
    """A signal that is a polynomial of degree <= 2 between its breakpoints."""

    @property
    def breakpoints(self) -> Array:
        raise NotImplementedError

    def derivatives(self, t: Array) -> tuple[Array, Array, Array]:
        """r, r', r'' at ``t``, taken from the right (the piece that starts at ``t``)."""
        raise NotImplementedError

    def __call__(self, t: ArrayLike) -> Array:
        return self.derivatives(np.asarray(t, dtype=float))[0]


@dataclass(frozen=True)
class Sine:
    """``r = amplitude sin(2 pi freq t)`` (m, Hz)."""

    amplitude: float
    freq: float

    @property
    def period(self) -> float:
        return 1.0 / self.freq

    @property
    def start(self) -> float:
        return 0.0

    def __call__(self, t: ArrayLike) -> Array:
        return np.asarray(self.amplitude * np.sin(2.0 * math.pi * self.freq * np.asarray(t, dtype=float)))

    def default_window(self, duration: float) -> tuple[float, float]:
        """The last whole period ``[duration - 1/f, duration]``."""
        return _window(self, duration)


@dataclass(frozen=True)
class Step(_Piecewise):
    """``r = size`` for ``t >= start``, 0 before (m, s)."""

    size: float
    start: float = 0.0

    @property
    def period(self) -> None:
        return None

    @property
    def breakpoints(self) -> Array:
        return np.array([self.start])

    def derivatives(self, t: Array) -> tuple[Array, Array, Array]:
        zero = np.zeros_like(t)
        return np.where(t >= self.start, self.size, 0.0), zero, zero

    def default_window(self, duration: float) -> tuple[float, float]:
        """From the step to the end: ``[start, duration]``."""
        return _window(self, duration)


@dataclass(frozen=True)
class Trapezoid(_Piecewise):
    """One move of ``distance`` (m, signed) from ``start`` (s) with at most ``speed`` (m/s) and
    ``acceleration`` (m/s^2), then at rest: acceleration, cruise, deceleration (no cruise and a
    lower peak speed, ``sqrt(|distance| acceleration)``, when the speed is not reached)."""

    distance: float
    speed: float
    acceleration: float
    start: float = 0.0

    def __post_init__(self) -> None:
        if not (self.speed > 0 and math.isfinite(self.speed)):
            raise ValueError(f"speed {self.speed!r} must be > 0")
        if not (self.acceleration > 0 and math.isfinite(self.acceleration)):
            raise ValueError(f"acceleration {self.acceleration!r} must be > 0")
        if not math.isfinite(self.distance):
            raise ValueError(f"distance {self.distance!r} must be finite")

    @property
    def period(self) -> None:
        return None

    @property
    def peak_speed(self) -> float:
        return min(self.speed, math.sqrt(abs(self.distance) * self.acceleration))

    @property
    def times(self) -> tuple[float, float, float]:
        """Durations of the acceleration, the cruise and the whole move (s)."""
        v = self.peak_speed
        ta = v / self.acceleration
        tc = abs(self.distance) / v - ta if v > 0 else 0.0
        tc = max(tc, 0.0)
        return ta, tc, 2.0 * ta + tc

    @property
    def breakpoints(self) -> Array:
        ta, tc, total = self.times
        return self.start + np.array([0.0, ta, ta + tc, total])

    def derivatives(self, t: Array) -> tuple[Array, Array, Array]:
        ta, tc, total = self.times
        a, v, sgn = self.acceleration, self.peak_speed, math.copysign(1.0, self.distance)
        d = abs(self.distance)
        s = t - self.start
        r = np.zeros_like(t)
        dr = np.zeros_like(t)
        ddr = np.zeros_like(t)
        acc = (s >= 0) & (s < ta)
        cruise = (s >= ta) & (s < ta + tc)
        dec = (s >= ta + tc) & (s < total)
        done = s >= total
        r[acc] = 0.5 * a * s[acc] ** 2
        dr[acc] = a * s[acc]
        ddr[acc] = a
        r[cruise] = 0.5 * a * ta**2 + v * (s[cruise] - ta)
        dr[cruise] = v
        q = total - s[dec]  # time left
        r[dec] = d - 0.5 * a * q**2
        dr[dec] = a * q
        ddr[dec] = -a
        r[done] = d
        return sgn * r, sgn * dr, sgn * ddr

    def default_window(self, duration: float) -> tuple[float, float]:
        """From the start of the move to the end: ``[start, duration]``."""
        return _window(self, duration)


@dataclass(frozen=True)
class Samples(_Piecewise):
    """A trajectory ``r`` at increasing times ``t`` (s, m): linear between the samples (first-order
    hold), the first value before the first sample, the last value after the end."""

    t: Array = field(repr=False)
    r: Array = field(repr=False)
    source: str = ""

    def __post_init__(self) -> None:
        t, r = np.array(self.t, dtype=float), np.array(self.r, dtype=float)  # copies, read-only below: frozen
        if t.ndim != 1 or t.shape != r.shape or len(t) < 2:
            raise ValueError("a trajectory needs two or more samples of t and r, of the same length")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
            raise ValueError("a trajectory's times and values must be finite")
        if not np.all(np.diff(t) > 0):
            raise ValueError("a trajectory's times must be increasing")
        t.setflags(write=False)
        r.setflags(write=False)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "r", r)

    @property
    def period(self) -> None:
        return None

    @property
    def start(self) -> float:
        return float(self.t[0])

    @property
    def breakpoints(self) -> Array:
        return self.t

    def derivatives(self, t: Array) -> tuple[Array, Array, Array]:
        slope = np.diff(self.r) / np.diff(self.t)
        i = np.searchsorted(self.t, t, side="right") - 1  # the sample at or before t
        inside = (i >= 0) & (i < len(self.t) - 1)
        j = np.clip(i, 0, len(slope) - 1)
        dr = np.where(inside, slope[j], 0.0)
        base = np.where(i < 0, self.r[0], self.r[np.clip(i, 0, len(self.r) - 1)])
        r = np.where(inside, self.r[j] + slope[j] * (t - self.t[j]), base)
        return r, dr, np.zeros_like(t)

    def default_window(self, duration: float) -> tuple[float, float]:
        """From the trajectory's first sample to the end."""
        return _window(self, duration)

    @classmethod
    def from_csv(cls, path: Path, where: str = "reference.file") -> Samples:
        """Read a trajectory CSV with a header naming its columns ``t`` (or ``t_s``) and ``r`` (or
        ``r_m``). Raises :class:`ConfigError` ``<where>: ...`` naming the line of a bad value."""
        text = read_text(path, f"{where}: {str(path)!r}")


        try:
            df = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False)
        except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            reason = " ".join(str(exc).split())  # pandas ends its message with a newline: one line
            raise ConfigError(f"{where}: {str(path)!r} is not a readable CSV file ({reason})") from None
        cols = {c.strip(): c for c in df.columns}
        picked = []
        for names in (("t", "t_s"), ("r", "r_m")):
            name = next((cols[n] for n in names if n in cols), None)
            if name is None:
                raise ConfigError(f"{where}: {str(path)!r} has no column {names[0]} (or {names[1]}); "
                                  f"its columns: {', '.join(map(str, df.columns)) or 'none'}")
            picked.append(name)
        values = []
        for name in picked:
            num = pd.to_numeric(df[name].str.strip(), errors="coerce").to_numpy(dtype=float)
            bad = np.flatnonzero(~np.isfinite(num))
            if bad.size:
                i = int(bad[0])
                raise ConfigError(f"{where}: {str(path)!r} line {i + 2}, column {name}: {df[name].iloc[i]!r} "
                                  "is not a finite number")
            values.append(num)
        t, r = values
        if len(t) < 2:
            raise ConfigError(f"{where}: {str(path)!r} has {len(t)} sample(s); a trajectory needs two or more")
        if t[0] < 0:
            raise ConfigError(f"{where}: {str(path)!r} line 2, column {picked[0]}: the first time {t[0]:g} s "
                              "is negative; a run starts at t = 0")
        back = np.flatnonzero(np.diff(t) <= 0)
        if back.size:
            i = int(back[0]) + 1
            raise ConfigError(f"{where}: {str(path)!r} line {i + 2}, column {picked[0]}: time {t[i]:g} s does "
                              f"not increase (after {t[i - 1]:g} s)")
        return cls(t, r, str(path))


# ----------------------------------------------------------------------------- exact response

def expm_batch(m: Array) -> Array:
    """``expm`` of each matrix of the stack ``m`` (``(N, n, n)``), vectorized over the stack.

    Scaling and squaring: each matrix is scaled by its own ``2**-s`` to a 1-norm of at most
    :data:`TAYLOR_THETA`, its Taylor polynomial of degree :data:`TAYLOR_DEGREE` is evaluated by
    Paterson-Stockmeyer (seven batched products, no solve), then squared ``s`` times. The
    truncation error is below ``1 / 19!`` (8e-18) of the norm. The tests compare it with scipy's
    expm (which takes a stack one matrix at a time, some 100 times slower here).
    """
    m = np.asarray(m, dtype=float)
    n = m.shape[-1]
    norm = np.abs(m).sum(axis=-2).max(axis=-1)
    with np.errstate(divide="ignore"):
        s = np.where(norm > TAYLOR_THETA, np.ceil(np.log2(np.maximum(norm, 1e-300) / TAYLOR_THETA)), 0.0)
    s = s.astype(np.int64)
    x = m / np.ldexp(1.0, s)[:, None, None]
    x2 = x @ x
    powers = np.stack([np.broadcast_to(np.eye(n), x.shape), x, x2, x2 @ x]).reshape(4, -1)
    y = x2 @ x2  # x^4
    nblocks = TAYLOR_DEGREE // 4 + 1
    coef = np.zeros((nblocks, 4))  # block j holds the terms 4j .. 4j + 3, as multiples of x^0 .. x^3
    for k in range(TAYLOR_DEGREE + 1):
        coef[k // 4, k % 4] = 1.0 / math.factorial(k)
    blocks = (coef @ powers).reshape(nblocks, *x.shape)  # every block in one product
    out = blocks[-1]
    for j in range(nblocks - 2, -1, -1):
        out = blocks[j] + y @ out
    for i in range(int(s.max(initial=0))):
        more = s > i
        out[more] = out[more] @ out[more]
    return np.asarray(out)


def _scan(phi: Array, g: Array, z0: Array) -> Array:
    """States ``z[k+1] = phi[k] z[k] + g[k]`` from ``z[0] = z0`` for k = 0..N-1 (returns all N+1).

    Chunked: the N steps are cut into about sqrt(N) chunks; each chunk is run from zero (and
    its transition product formed) for all chunks at once, then the chunks' starting states are
    chained, then combined: about 3 sqrt(N) vectorized steps instead of N scalar ones.
    """
    n_steps, dim = g.shape
    out = np.empty((n_steps + 1, dim))
    out[0] = z0
    if n_steps == 0:
        return out
    size = max(1, math.isqrt(n_steps))
    chunks = -(-n_steps // size)
    pad = chunks * size - n_steps
    if pad:  # identity steps at the end
        phi = np.concatenate([phi, np.broadcast_to(np.eye(dim), (pad, dim, dim))])
        g = np.concatenate([g, np.zeros((pad, dim))])
    phi_c = phi.reshape(chunks, size, dim, dim)
    g_c = g.reshape(chunks, size, dim)
    prod = np.empty((chunks, size, dim, dim))  # phi[j] ... phi[first of chunk]
    local = np.empty((chunks, size, dim))  # the state from zero at the chunk's start
    p = phi_c[:, 0]
    v = g_c[:, 0]
    prod[:, 0], local[:, 0] = p, v
    for i in range(1, size):
        p = phi_c[:, i] @ p
        v = (phi_c[:, i] @ v[:, :, None])[:, :, 0] + g_c[:, i]
        prod[:, i], local[:, i] = p, v
    starts = np.empty((chunks, dim))  # the state at each chunk's start
    z = np.asarray(z0, dtype=float)
    for c in range(chunks):
        starts[c] = z
        z = prod[c, -1] @ z + local[c, -1]
    states = (prod @ starts[:, None, :, None])[..., 0] + local
    out[1:] = states.reshape(chunks * size, dim)[:n_steps]
    return out


def _transitions(gen: Array, dt: Array) -> Array:
    """``expm(gen * dt[k])`` for each interval, one exponential per distinct length."""
    lengths, inverse = np.unique(dt, return_inverse=True)
    return expm_batch(gen[None, :, :] * lengths[:, None, None])[inverse.reshape(-1)]


def exact_output(Ar: ArrayLike, br: ArrayLike, cr: ArrayLike, signal: Signal, t: ArrayLike) -> Array:
    """The output ``y = cr x`` of ``x' = Ar x + br r(t)``, ``x(0) = 0``, exactly at the times ``t``.

    Parameters
    ----------
    Ar, br, cr : the reference model (n x n, n, n), e.g. a design's ``Ar, br, cr`` (eq. 7 or 11).
    signal : a :class:`Sine`, :class:`Step`, :class:`Trapezoid` or :class:`Samples` (first-order hold).
    t : nondecreasing times >= 0 (s); any spacing (an irregular log's times).

    Notes
    -----
    Exact up to rounding: the sine is generated by its own oscillator states and each
    polynomial piece by a chain of integrators, in one Van Loan exponential per distinct
    interval length; the signal's breakpoints (a step, the corners of a move, the samples of a
    trajectory) are added to the grid so that r is one polynomial on every interval.
    """
    A = np.atleast_2d(np.asarray(Ar, dtype=float))
    b = np.asarray(br, dtype=float).reshape(-1)
    c = np.asarray(cr, dtype=float).reshape(-1)
    n = A.shape[0]
    if A.shape != (n, n) or b.shape != (n,) or c.shape != (n,):
        raise ValueError(f"reference model shapes {A.shape}, {b.shape}, {c.shape}: need (n, n), (n,), (n,)")
    times = np.asarray(t, dtype=float).reshape(-1)
    if times.size == 0:
        return np.zeros(0)
    if not np.all(np.isfinite(times)) or times[0] < 0 or np.any(np.diff(times) < 0):
        raise ValueError("exact_output: t must be finite, >= 0 and nondecreasing")
    if isinstance(signal, Sine):
        return _sine_output(A, b, c, signal, times)
    if not isinstance(signal, _Piecewise):
        raise TypeError(f"exact_output: unsupported signal {signal!r}")
    return _piecewise_output(A, b, c, signal, times)


def _sine_output(A: Array, b: Array, c: Array, signal: Sine, times: Array) -> Array:
    """:func:`exact_output` of a sine: the model with the sine's oscillator states (``s, c``)."""
    n = A.shape[0]
    w = 2.0 * math.pi * signal.freq
    gen = np.zeros((n + 2, n + 2))
    gen[:n, :n] = A
    gen[:n, n] = signal.amplitude * b  # r = A s
    gen[n, n + 1] = w  # s' = w c
    gen[n + 1, n] = -w  # c' = -w s
    grid = np.concatenate([[0.0], times])
    z = np.zeros(n + 2)
    z[n + 1] = 1.0
    y = np.empty(len(times))
    for k0 in range(0, len(times), BLOCK):  # blocks of intervals: bounded memory for long logs
        dt = np.diff(grid[k0:k0 + BLOCK + 1])
        states = _scan(_transitions(gen, dt), np.zeros((len(dt), n + 2)), z)
        y[k0:k0 + len(dt)] = states[1:, :n] @ c
        z = states[-1]
    return y


def _piecewise_output(A: Array, b: Array, c: Array, signal: _Piecewise, times: Array) -> Array:
    """:func:`exact_output` of a piecewise polynomial: the model with the chain of integrators ``r, r', r''``
    of each piece, the signal's breakpoints added to the grid."""
    n = A.shape[0]
    bp = signal.breakpoints
    bp = bp[(bp > 0) & (bp < times[-1])]
    grid, where = np.unique(np.concatenate([[0.0], times, bp]), return_inverse=True)
    where = where.reshape(-1)[1:len(times) + 1]
    # x' = A x + b r with r, r', r'' a chain: [x; r; r'; r''] has generator [[A, b e1'], [0, J]]
    gen = np.zeros((n + 3, n + 3))
    gen[:n, :n] = A
    gen[:n, n] = b
    gen[n, n + 1] = gen[n + 1, n + 2] = 1.0
    x = np.zeros(n)
    out = np.empty(len(grid))
    out[0] = 0.0
    for k0 in range(0, len(grid) - 1, BLOCK):
        left = grid[k0:k0 + BLOCK + 1]
        dt = np.diff(left)
        big = _transitions(gen, dt)
        # each interval's polynomial, taken at its midpoint (robust where a breakpoint is rounded)
        # and shifted to its left end: r(a) = r(m) - r'(m) h/2 + r'' h^2/8, r'(a) = r'(m) - r'' h/2
        half = 0.5 * dt
        rm, dm, r2 = signal.derivatives(left[:-1] + half)
        r0 = rm - dm * half + 0.5 * r2 * half * half
        r1 = dm - r2 * half
        forcing = (big[:, :n, n:] @ np.stack([r0, r1, r2], axis=1)[:, :, None])[:, :, 0]
        states = _scan(np.ascontiguousarray(big[:, :n, :n]), forcing, x)
        out[k0 + 1:k0 + 1 + len(dt)] = states[1:] @ c
        x = states[-1]
    return np.asarray(out[where])


def stage_samples(signal: Signal, h: float, nsteps: int) -> Array:
    """r at the RK4 stage times ``t = k h / 2``, k = 0 .. 2 nsteps, as one array of 2 nsteps + 1.

    Step k of a fixed-step RK4 run (from ``k h`` to ``(k + 1) h``) takes its stage inputs at
    indices ``2k`` (start), ``2k + 1`` (the two midpoint stages) and ``2k + 2`` (end). At a jump
    the value is the one after it (r is right-continuous).
    """
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"stage_samples: step {h!r} must be > 0")
    if nsteps < 0:
        raise ValueError(f"stage_samples: nsteps {nsteps!r} must be >= 0")
    return signal(np.arange(2 * nsteps + 1, dtype=float) * (0.5 * h))


def default_window(signal: Signal, duration: float) -> tuple[float, float]:
    """The metric window of a run of ``duration`` s: the last whole period of a periodic signal,
    from the signal's start to the end otherwise."""
    return signal.default_window(duration)


def make_signal(kind: str, *, amplitude: float = 0.05, freq: float | None = None, start: float = 0.0,
                distance: float | None = None, speed: float | None = None, acceleration: float | None = None,
                samples: Samples | None = None) -> Signal:
    """The signal ``kind`` (one of :data:`SIGNALS`) from a spec's reference parameters.

    ``amplitude`` is the sine's amplitude and the step's size; ``freq`` the sine's frequency;
    ``samples`` the trajectory of a ``file`` signal (see :meth:`Samples.from_csv`).
    """
    if kind == "sine":
        if freq is None:
            raise ValueError("a sine reference needs a frequency")
        return Sine(amplitude, freq)
    if kind == "step":
        return Step(amplitude, start)
    if kind == "trapezoid":
        if distance is None or speed is None or acceleration is None:
            raise ValueError("a trapezoid reference needs distance, speed and acceleration")
        return Trapezoid(distance, speed, acceleration, start)
    if kind == "file":
        if samples is None:
            raise ValueError("a file reference needs its samples")
        return samples
    raise ValueError(f"unknown reference signal {kind!r} (one of {', '.join(SIGNALS)})")


def signal_of(values: dict[str, Any], freq: float | None = None, base: Path | None = None) -> Signal:
    """The reference signal of one parameter point of a resolved spec (``Experiment.points()``:
    ``reference.signal``, ``reference.amplitude``, ...), a relative ``reference.file`` read from
    ``base`` (the spec's folder). ``freq`` is the run's frequency (a sine's)."""
    kind = values.get("reference.signal") or "sine"
    samples = None
    if kind == "file":
        file = values.get("reference.file")
        if not isinstance(file, str):
            raise ConfigError("reference.file: required for signal: file")
        path = Path(file)
        if not path.is_absolute() and base is not None:
            path = base / path
        samples = Samples.from_csv(path)
    return make_signal(kind, amplitude=float(values.get("reference.amplitude", 0.05)), freq=freq,
                       start=float(values.get("reference.start") or 0.0), distance=values.get("reference.distance"),
                       speed=values.get("reference.speed"), acceleration=values.get("reference.acceleration"),
                       samples=samples)
