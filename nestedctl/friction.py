"""Friction models ``F(v)`` for the plant ``x2' = -F(x2) + beta u`` (force in N, v in m/s).

Each model is a frozen dataclass with its parameters (units in the docstring) and is
selected in a spec by its ``name``. Forces are per unit mass, as in the paper's plant
model (6) (``F(x2) = alpha x2`` is the linear plant).

The sign discontinuity
----------------------
``sgn(v)`` in the Coulomb and Stribeck terms is treated according to ``sign``:

``tanh`` (default)
    ``tanh(v / v_eps)``, a smooth sign with velocity scale ``v_eps`` (m/s). The curve is
    Lipschitz, so the fixed-step RK4 engine converges; its stiffness near v = 0 is about
    ``Fs / v_eps`` (1/s), which bounds the step (the engine checks it). Results converge
    as ``v_eps`` shrinks (``tests/test_friction.py``).
``karnopp``
    Karnopp's stick-slip model: inside the band ``|v| < dv`` the friction balances the
    applied force up to the breakaway level ``Fs`` (the cart sticks); outside it the curve
    is used with the exact sign. The right-hand side is discontinuous, so the
    integration error is first order in the step inside stick-slip episodes.
``sat``
    ``clip(v / dv, -1, 1)``, a saturated-linear sign: the force passes through zero on a
    straight ramp of half-width ``dv`` (m/s) and is continuous and piecewise smooth (a kink
    at ``|v| = dv``). Below ``dv`` the cart behaves like a plant with the extra viscous
    coefficient ``level / dv``, which is how a curve drawn from a vector of points with
    breakpoints every ``dv`` crosses zero. Unlike ``tanh``, ``dv`` here is part of the curve
    (a physical width), not a numerical regularization; the slope through zero,
    ``Fs / dv + sigma``, bounds the step (the engine checks it).
``exact``
    ``numpy.sign``: for reference only; chattering at v = 0 is not regularized.

LuGre (Canudas de Wit et al., 1995) is dynamic: bristle state ``z`` with
``z' = v - sigma0 |v| z / g(v)``, ``F = sigma0 z + sigma1 z' + sigma2 v``,
``g(v) = Fc + (Fs - Fc) exp(-|v/vs|^delta)``. Two rates: near v = 0 the bristles are a spring,
eigenvalues of magnitude ``sqrt(sigma0)`` (underdamped) to ``sigma1 + sigma2``
(:meth:`LuGre.stiffness`), which fixed-step RK4 integrates like the rest of the loop (the engine refuses
``h * lambda > 2.5``, inside RK4's bound 2.78); and the relaxation rate ``a = sigma0 |v| / g``, up to
``sigma0 v_max / min g`` (:meth:`LuGre.relaxation`, 2e5 1/s in configs/lugre.yaml). Where ``h`` times the
relaxation rate is within that bound the bristle state is an RK4 state like any other; beyond it the
kernel integrates ``z`` with an exponential (ETD) RK4 scheme that is exact for the relaxation at a
frozen rate, so that the relaxation does not set the step (docs/numerics.md).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nestedctl.errors import ConfigError

SignMode = Literal["tanh", "karnopp", "exact", "sat"]
SIGN_CODES: dict[str, int] = {"tanh": 0, "karnopp": 1, "exact": 2, "sat": 3}

# kernel model codes (see nestedctl.engine)
CODE_VISCOUS, CODE_STRIBECK, CODE_TABLE, CODE_LUGRE = 0, 1, 2, 3
# layout of the kernel parameter vector
P_SIGMA, P_FC, P_FS, P_VS, P_DELTA, P_VEPS, P_S0, P_S1, P_S2, P_SIGN, P_ZEXP = range(11)
N_PARAMS = 11
# P_ZEXP: 1 when the kernel integrates the model's state (LuGre's bristles) with the exponential scheme
# (set per run by the batch: see FrictionBase.relaxation), 0 for plain RK4
# Each model's compiled force sits beside its Python model: the class attributes CODE (its kernel code)
# and C_FORCE (the body of a C function of the kernel parameters ``p``, the velocity ``v``, the force
# without friction ``applied`` (for a stick model), the bristle state ``z`` (its derivative into ``*dz``,
# set to 0 before), a table ``tv, tf, tn`` and the Stribeck-bump table ``bt, bm``; the kernel's
# ``bump()``, ``sat()`` and ``table_force()`` and the constants above are in scope). setup.py reads them
# (with ast, nothing imported) into nestedctl/_friction_models.h at build time, so a new model is added
# here only: a class with ``kernel()`` giving (CODE, parameters), a new code above, and C_FORCE.
# What the simulation needs to know of a model beyond that is an attribute of its class too
# (:class:`FrictionBase`): nothing outside this module matches models by name or code.

Array = NDArray[np.float64]
#: The sign treatments whose crossing through zero has a width, and the parameter that holds it.
CROSSING_PARAMETER: dict[str, str] = {"tanh": "v_eps", "sat": "dv"}


def _check_nonneg(errors: list[str], where: str, name: str, value: float, positive: bool = False) -> None:
    if type(value) is float and (0.0 < value < math.inf if positive else 0.0 <= value < math.inf):
        return  # the common case, at once (a Monte Carlo builds a model per sample)
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        errors.append(f"{where}.{name}: {value!r} must be a finite number")
    elif positive and value <= 0:
        errors.append(f"{where}.{name}: {value!r} must be > 0")
    elif value < 0:
        errors.append(f"{where}.{name}: {value!r} must be >= 0 (friction coefficients are not negative)")


class FrictionBase:
    """What the simulation asks of a friction model, with the defaults of a static curve.

    has_state : the model has a dynamic state (LuGre's bristles), integrated by the kernel.
    uses_bump : its force takes the Stribeck bump ``exp(-|v/vs|^delta)`` from the kernel's table
        (:attr:`bump_exponent` is its ``delta``).
    viscous_param : the parameter that holds its viscous coefficient (``None`` there: the plant's
        alpha); ``None`` for a model with no viscous term of its own (a table gives the whole curve).
    crossing_width : the width (m/s) of its sign's crossing through zero (``None``: none).
    points : a tabulated curve's ``(v, F)`` (``None``: not a table), handed to the kernel as such.
    kernel(plant_alpha) : its kernel code and parameter row (:data:`N_PARAMS` slots ``P_*``).
    viscous_slope(plant_alpha), stiffness(plant_alpha) : the slopes of the linear checks.
    relaxation(plant_alpha), exact_stiffness(plant_alpha) : the rate of a state's relaxation the kernel can
        integrate exactly, and what bounds the step when it does (the batch picks the scheme per run).
    """

    name: ClassVar[str]
    CODE: ClassVar[int]
    has_state: ClassVar[bool] = False
    uses_bump: ClassVar[bool] = False
    viscous_param: ClassVar[str | None] = None

    @property
    def bump_exponent(self) -> float | None:
        """The shape exponent of the Stribeck bump the kernel tabulates for this model (None: no bump)."""
        return float(getattr(self, "delta")) if self.uses_bump else None  # noqa: B009  (a subclass field)

    @property
    def crossing_width(self) -> float | None:
        return None

    @property
    def points(self) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        return None

    def viscous(self, plant_alpha: float) -> float:
        """The viscous coefficient: the model's own (:attr:`viscous_param`), or the plant's alpha when not given."""
        own = None if self.viscous_param is None else getattr(self, self.viscous_param)
        return plant_alpha if own is None else float(own)

    def viscous_slope(self, plant_alpha: float) -> float:
        """The slope dF/dv at large |v| (the viscous part), for the closed loop's linearization."""
        return self.viscous(plant_alpha)

    def force(self, v: ArrayLike, plant_alpha: float) -> Array:
        raise NotImplementedError

    def kernel(self, plant_alpha: float) -> tuple[int, Array]:
        """The kernel's model code and parameter row (``P_*`` slots of :data:`N_PARAMS`)."""
        raise NotImplementedError

    def stiffness(self, plant_alpha: float, v_max: float = 1.0) -> float:
        """Largest magnitude (1/s) of the friction dynamics' eigenvalues, for the step check (see
        :func:`stiffness`): here the largest slope ``|dF/dv|`` over ``|v| <= v_max`` on a grid."""
        return self._grid_slope(plant_alpha, [v_max])

    def relaxation(self, plant_alpha: float, v_max: float = 1.0) -> float:
        """The largest rate (1/s) of the model's state's relaxation, which the kernel can integrate exactly
        instead of by RK4 (not in :meth:`stiffness`); 0 for a model without a state."""
        return 0.0

    def exact_stiffness(self, plant_alpha: float) -> float:
        """What bounds the step (1/s, as :meth:`stiffness`) when the kernel integrates the state's relaxation
        exactly; a model without a state: :meth:`stiffness`."""
        return self.stiffness(plant_alpha)

    def _grid_slope(self, plant_alpha: float, widths: list[float]) -> float:
        """The largest finite-difference slope of the curve on grids of 4001 points over ``|v| <= w``."""
        slope = 0.0
        for w in widths:
            v = np.linspace(-w, w, 4001)
            f = self.force(v, plant_alpha)
            slope = max(slope, float(np.max(np.abs(np.diff(f) / np.diff(v)))))
        return slope


@dataclass(frozen=True)
class Viscous(FrictionBase):
    """Viscous friction ``F(v) = alpha v`` -- the linear plant of eq. (6).

    alpha : viscous coefficient (N s/m per unit mass); ``None`` takes the plant's alpha.
    """

    name: ClassVar[str] = "viscous"
    viscous_param: ClassVar[str | None] = "alpha"
    alpha: float | None = None

    def validate(self, where: str) -> list[str]:
        errs: list[str] = []
        if self.alpha is not None:
            _check_nonneg(errs, where, "alpha", self.alpha)
        return errs

    CODE: ClassVar[int] = CODE_VISCOUS
    C_FORCE: ClassVar[str] = "return p[P_SIGMA] * v;"

    def kernel(self, plant_alpha: float) -> tuple[int, Array]:
        p = np.zeros(N_PARAMS)
        p[P_SIGMA] = self.viscous(plant_alpha)
        return self.CODE, p

    def force(self, v: ArrayLike, plant_alpha: float) -> Array:
        return np.asarray(v, dtype=float) * self.viscous(plant_alpha)


#: The default curve, the sharp-crossing stand-in for the paper's Fig. 3 (given there only as
#: a picture), with the default tanh sign at v_eps = 1e-3: fitted to the paper's Table II less
#: its two cells below 50 % with ``nestedctl fit-friction configs/table2-sharp.yaml --compare
#: table2 --params Fc,Fs,vs,sigma,delta --min-f 50 --f-max 100`` (Fc ~ 1e-10, Fs 0.5732,
#: vs 0.1466, sigma 1.310, delta 3.139), rounded to 3 significant figures (Fc to 0). It misses
#: the standard system at 1.5 and 2 Hz; configs/table2.yaml reproduces all of Table II with a
#: saturated-linear crossing (``sign="sat"``, ``dv`` 1.08 cm/s) instead. See docs/studies/friction-curve.md.
FIG3 = {"Fc": 0.0, "Fs": 0.573, "vs": 0.147, "sigma": 1.31, "delta": 3.14}


@dataclass(frozen=True)
class Stribeck(FrictionBase):
    """Stribeck friction ``F(v) = sgn(v) (Fc + (Fs - Fc) exp(-|v/vs|^delta)) + sigma v``.

    Fc : Coulomb level (N); Fs : static (breakaway) level (N), ``Fs >= Fc``;
    vs : Stribeck velocity (m/s); delta : shape exponent;
    sigma : viscous coefficient (N s/m), ``None`` takes the plant's alpha;
    sign, v_eps, dv : treatment of ``sgn`` (module docs): tanh scale ``v_eps`` (m/s),
    Karnopp band or sat ramp half-width ``dv`` (m/s).

    The defaults are the Fig. 3 stand-in :data:`FIG3` (with ``sign="tanh"``, ``v_eps = 1e-3``).
    """

    name: ClassVar[str] = "stribeck"
    uses_bump: ClassVar[bool] = True
    viscous_param: ClassVar[str | None] = "sigma"
    Fc: float = FIG3["Fc"]
    Fs: float = FIG3["Fs"]
    vs: float = FIG3["vs"]
    delta: float = FIG3["delta"]
    sigma: float | None = FIG3["sigma"]
    sign: SignMode = "tanh"
    v_eps: float = 1e-3
    dv: float = 1e-4

    def validate(self, where: str) -> list[str]:
        errs: list[str] = []
        for n in ("Fc", "Fs"):
            _check_nonneg(errs, where, n, getattr(self, n))
        for n in ("vs", "delta", "v_eps", "dv"):
            _check_nonneg(errs, where, n, getattr(self, n), positive=True)
        if self.sigma is not None:
            _check_nonneg(errs, where, "sigma", self.sigma)
        if not errs and self.Fs < self.Fc:
            errs.append(f"{where}.Fs: {self.Fs:g} must be >= Fc ({self.Fc:g})")
        if self.sign not in SIGN_CODES:
            errs.append(f"{where}.sign: {self.sign!r} must be one of {', '.join(SIGN_CODES)}")
        return errs

    @property
    def crossing_width(self) -> float | None:
        """The width (m/s) of the sign's crossing: ``v_eps`` of tanh, ``dv`` of sat (Karnopp's stick band
        and the exact sign have none)."""
        param = CROSSING_PARAMETER.get(self.sign)
        return None if param is None else float(getattr(self, param))

    CODE: ClassVar[int] = CODE_STRIBECK
    C_FORCE: ClassVar[str] = """
    double level = p[P_FC] + (p[P_FS] - p[P_FC]) * bump(v / p[P_VS], p[P_DELTA], bt, bm);
    double mode = p[P_SIGN];
    if (mode == 0.0) { /* tanh regularized sign; tanh is exactly +-1 in double beyond |x| = 19.1 */
        double x = v / p[P_VEPS];
        double sgn = fabs(x) < TANH_SATURATES ? tanh(x) : copysign(1.0, x);
        return sgn * level + p[P_SIGMA] * v;
    }
    if (mode == 3.0) /* saturated-linear sign clip(v / dv, -1, 1) */
        return sat(v / p[P_VEPS]) * level + p[P_SIGMA] * v;
    if (mode == 1.0 && fabs(v) < p[P_VEPS]) { /* Karnopp stick-slip, band |v| < dv */
        if (fabs(applied) <= p[P_FS])
            return applied;
        return copysign(p[P_FS], applied);
    }
    double s = v == 0.0 ? 0.0 : copysign(1.0, v);
    return s * level + p[P_SIGMA] * v;"""

    def kernel(self, plant_alpha: float) -> tuple[int, Array]:
        p = np.zeros(N_PARAMS)
        p[P_SIGMA] = self.viscous(plant_alpha)
        p[P_FC], p[P_FS], p[P_VS], p[P_DELTA] = self.Fc, self.Fs, self.vs, self.delta
        p[P_VEPS] = self.dv if self.sign in ("karnopp", "sat") else self.v_eps
        p[P_SIGN] = SIGN_CODES[self.sign]
        return self.CODE, p

    def stiffness(self, plant_alpha: float, v_max: float = 1.0) -> float:
        """The sign's slope ``Fs / width`` (a curve with the exact or Karnopp sign: the viscous slope, the
        jump itself being no dynamics), the bump's steepest slope and the viscous slope: an upper
        bound for ``delta >= 1``, a fine-grid estimate otherwise."""
        width = self.crossing_width
        if width is None:
            return self.viscous(plant_alpha)
        if self.delta >= 1.0:
            # an upper bound, no grid: the sign's slope Fs / v_eps (sat: Fs / dv), the bump's
            # steepest slope (Fs - Fc) max|d/dq exp(-q^delta)| / vs, and the viscous slope
            d = self.delta
            u = (d - 1.0) / d
            bump = d * u ** ((d - 1.0) / d) * math.exp(-u)
            return float(max(self.Fs, self.Fc) / width + abs(self.Fs - self.Fc) * bump / self.vs
                         + self.viscous(plant_alpha))
        return self._grid_slope(plant_alpha, [v_max, min(v_max, 20.0 * width), min(v_max, 4.0 * self.vs)])

    def _sgn(self, v: Array) -> Array:
        if self.sign == "tanh":
            return np.tanh(v / self.v_eps)
        if self.sign == "sat":
            return np.clip(v / self.dv, -1.0, 1.0)
        return np.sign(v)

    def force(self, v: ArrayLike, plant_alpha: float) -> Array:
        v = np.asarray(v, dtype=float)
        level = self.Fc + (self.Fs - self.Fc) * np.exp(-np.abs(v / self.vs) ** self.delta)
        return np.asarray(self._sgn(v) * level + self.viscous(plant_alpha) * v, dtype=float)


@dataclass(frozen=True)
class CoulombViscous(Stribeck):
    """Coulomb plus viscous friction ``F(v) = Fc sgn(v) + sigma v`` (a Stribeck curve with Fs = Fc).

    Fc : Coulomb level (N); sigma : viscous coefficient (N s/m, ``None``: the plant's alpha);
    sign, v_eps, dv : as for ``stribeck``.
    """

    name: ClassVar[str] = "coulomb-viscous"
    Fc: float = 0.3
    Fs: float = field(default=-1.0, repr=False)  # tied to Fc, not a user parameter
    vs: float = field(default=1.0, repr=False)
    delta: float = field(default=2.0, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "Fs", self.Fc)


@dataclass(frozen=True)
class Table(FrictionBase):
    """A friction curve given as points (velocity m/s, force N), linearly interpolated.

    Outside the points, the end segments are extended linearly. ``v`` must be strictly
    increasing, with at least 3 points. Given inline (``v``, ``F``) or as ``file``, a CSV with
    columns ``v,F`` (resolved relative to the spec's folder).
    """

    name: ClassVar[str] = "table"
    v: tuple[float, ...] = ()
    F: tuple[float, ...] = ()
    file: str | None = None

    MIN_POINTS: ClassVar[int] = 3

    def validate(self, where: str) -> list[str]:
        errs: list[str] = []
        v, f = np.asarray(self.v, dtype=float), np.asarray(self.F, dtype=float)
        if v.size != f.size:
            errs.append(f"{where}: v has {v.size} points but F has {f.size}")
        elif v.size < self.MIN_POINTS:
            errs.append(f"{where}: a friction table needs at least {self.MIN_POINTS} points, got {v.size}")
        elif not (np.all(np.isfinite(v)) and np.all(np.isfinite(f))):
            errs.append(f"{where}: v and F must be finite numbers")
        elif np.any(np.diff(v) <= 0):
            i = int(np.nonzero(np.diff(v) <= 0)[0][0])
            errs.append(f"{where}.v: velocities must be strictly increasing, but v[{i + 1}] = "
                        f"{v[i + 1]:g} follows v[{i}] = {v[i]:g}")
        return errs

    CODE: ClassVar[int] = CODE_TABLE
    C_FORCE: ClassVar[str] = "return table_force(tv, tf, tn, v);"

    def kernel(self, plant_alpha: float) -> tuple[int, Array]:
        return self.CODE, np.zeros(N_PARAMS)

    @property
    def points(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The curve's points ``(v, F)``, which the kernel interpolates itself."""
        return self.v, self.F

    def viscous_slope(self, plant_alpha: float) -> float:
        """The mean slope of the two end segments (the curve's viscous part)."""
        v, f = self.v, self.F
        return 0.5 * ((f[1] - f[0]) / (v[1] - v[0]) + (f[-1] - f[-2]) / (v[-1] - v[-2]))

    def stiffness(self, plant_alpha: float, v_max: float = 1.0) -> float:
        """The steepest segment's slope (exact)."""
        return float(np.max(np.abs(np.diff(self.F) / np.diff(self.v))))

    def force(self, v: ArrayLike, plant_alpha: float) -> Array:
        vv, ff = np.asarray(self.v), np.asarray(self.F)
        x = np.asarray(v, dtype=float)
        out: Array = np.atleast_1d(np.interp(x, vv, ff)).astype(float)
        x = np.atleast_1d(x)
        lo, hi = x < vv[0], x > vv[-1]
        out[lo] = ff[0] + (x[lo] - vv[0]) * (ff[1] - ff[0]) / (vv[1] - vv[0])
        out[hi] = ff[-1] + (x[hi] - vv[-1]) * (ff[-1] - ff[-2]) / (vv[-1] - vv[-2])
        return out

    @staticmethod
    def read_csv(path: Path, where: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Read a two-column ``v,F`` CSV (a header line is allowed)."""
        try:
            with path.open(newline="") as fh:
                rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
        except OSError as exc:
            raise ConfigError(f"{where}.file: cannot read {str(path)!r}: {exc.strerror}") from None
        if rows and not _is_number(rows[0][0]):
            rows = rows[1:]
        try:
            v = tuple(float(r[0]) for r in rows)
            f = tuple(float(r[1]) for r in rows)
        except (ValueError, IndexError):
            raise ConfigError(f"{where}.file: {str(path)!r} must have two numeric columns v,F") from None
        return v, f


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class LuGre(FrictionBase):
    """Dynamic LuGre friction (Canudas de Wit et al. 1995), the paper's ref. [6].

    sigma0 : bristle stiffness (N/m); sigma1 : bristle damping (N s/m);
    sigma2 : viscous coefficient (N s/m, ``None``: the plant's alpha);
    Fc, Fs : Coulomb and static levels (N); vs : Stribeck velocity (m/s); delta : shape
    exponent of ``g(v) = Fc + (Fs - Fc) exp(-|v/vs|^delta)`` (2 in the original paper).
    The steady-state curve is ``sgn(v) g(v) + sigma2 v``.
    """

    name: ClassVar[str] = "lugre"
    has_state: ClassVar[bool] = True
    uses_bump: ClassVar[bool] = True
    viscous_param: ClassVar[str | None] = "sigma2"
    sigma0: float = 1e4
    sigma1: float = 100.0
    sigma2: float | None = None
    Fc: float = 0.3
    Fs: float = 0.5
    vs: float = 0.05
    delta: float = 2.0

    def validate(self, where: str) -> list[str]:
        errs: list[str] = []
        _check_nonneg(errs, where, "sigma0", self.sigma0, positive=True)
        _check_nonneg(errs, where, "delta", self.delta, positive=True)
        _check_nonneg(errs, where, "sigma1", self.sigma1)
        if self.sigma2 is not None:
            _check_nonneg(errs, where, "sigma2", self.sigma2)
        _check_nonneg(errs, where, "Fc", self.Fc, positive=True)
        _check_nonneg(errs, where, "Fs", self.Fs, positive=True)
        _check_nonneg(errs, where, "vs", self.vs, positive=True)
        if not errs and self.Fs < self.Fc:
            errs.append(f"{where}.Fs: {self.Fs:g} must be >= Fc ({self.Fc:g})")
        return errs

    CODE: ClassVar[int] = CODE_LUGRE
    C_FORCE: ClassVar[str] = """
    double g = p[P_FC] + (p[P_FS] - p[P_FC]) * bump(v / p[P_VS], p[P_DELTA], bt, bm);
    double d = v - p[P_S0] * fabs(v) * z / g;
    *dz = d;
    return p[P_S0] * z + p[P_S1] * d + p[P_SIGMA] * v;"""

    def kernel(self, plant_alpha: float) -> tuple[int, Array]:
        p = np.zeros(N_PARAMS)
        p[P_SIGMA] = self.viscous(plant_alpha)
        p[P_FC], p[P_FS], p[P_VS], p[P_DELTA] = self.Fc, self.Fs, self.vs, self.delta
        p[P_S0], p[P_S1] = self.sigma0, self.sigma1
        return self.CODE, p

    def stiffness(self, plant_alpha: float, v_max: float = 1.0) -> float:
        """The bristle dynamics' eigenvalue magnitude at v = 0: the spring ``sigma0`` with the damping
        ``sigma1 + sigma2`` (``sqrt(sigma0)`` when underdamped), which RK4 integrates under either scheme.
        The relaxation rate is :meth:`relaxation` (the batch integrates it exactly where RK4 could not)."""
        lam = np.linalg.eigvals(np.array([[0.0, 1.0], [-self.sigma0, -(self.sigma1 + self.viscous(plant_alpha))]]))
        return float(np.max(np.abs(lam)))

    #: The weight of the damping ``sigma1 + sigma2`` in :meth:`exact_stiffness`: under the exponential
    #: scheme, the damping of the bristles' fast mode while sliding is explicit, stable to ``h sigma1`` of
    #: about 2 (measured, docs/numerics.md); 1.4 makes the check ``h (sigma1 + sigma2) <= 2.5 / 1.4 = 1.79``.
    EXACT_DAMPING_WEIGHT: ClassVar[float] = 1.4

    def exact_stiffness(self, plant_alpha: float) -> float:
        """The bound of the step with the relaxation integrated exactly: the spring's eigenvalues at v = 0
        (:meth:`stiffness`), and the damping ``sigma1 + sigma2`` weighted by :attr:`EXACT_DAMPING_WEIGHT`."""
        return max(self.stiffness(plant_alpha), self.EXACT_DAMPING_WEIGHT * (self.sigma1 + self.viscous(plant_alpha)))

    def relaxation(self, plant_alpha: float, v_max: float = 1.0) -> float:
        """The bristles' largest relaxation rate ``sigma0 v_max / min g`` (1/s) over ``|v| <= v_max``."""
        g_min = self.Fc + (self.Fs - self.Fc) * math.exp(-((v_max / self.vs) ** self.delta))
        return float(self.sigma0 * v_max / g_min)

    def force(self, v: ArrayLike, plant_alpha: float) -> Array:
        v = np.asarray(v, dtype=float)
        level = self.Fc + (self.Fs - self.Fc) * np.exp(-(np.abs(v / self.vs) ** self.delta))
        return np.asarray(np.sign(v) * level + self.viscous(plant_alpha) * v, dtype=float)


FrictionModel = Viscous | Stribeck | CoulombViscous | Table | LuGre
MODELS: dict[str, type] = {m.name: m for m in (Viscous, Stribeck, CoulombViscous, Table, LuGre)}

#: User-settable parameters of each model (CoulombViscous ties Fs to Fc).
PARAMETERS: dict[str, tuple[str, ...]] = {
    name: tuple(f.name for f in fields(cls) if f.repr) for name, cls in MODELS.items()
}


def viscous_slope(model: FrictionModel, plant_alpha: float) -> float:
    """The slope dF/dv at large |v| (the viscous part), for the closed loop's linearization."""
    return model.viscous_slope(plant_alpha)


@lru_cache(maxsize=1024)
def stiffness(model: FrictionModel, plant_alpha: float, v_max: float = 1.0) -> float:
    """Largest magnitude (1/s) of the friction dynamics' eigenvalues, for the step check (cached).

    Static curves: the largest slope ``|dF/dv|`` over ``|v| <= v_max`` (exact for a table; for
    the smooth curves, a bound or finite differences on grids resolving ``v_eps`` and ``vs``).
    LuGre: the bristle dynamics' eigenvalue magnitude at v = 0 (its relaxation rate,
    :meth:`FrictionBase.relaxation`, is checked apart, by the batch). Each model's
    :meth:`FrictionBase.stiffness`.
    """
    return model.stiffness(plant_alpha, v_max)


def make_model(name: str, params: dict[str, Any], where: str) -> FrictionModel:
    """Build a friction model from a spec section; raise :class:`ConfigError` listing every problem."""
    if name not in MODELS:
        raise ConfigError(f"{where}.model: unknown friction model {name!r}; "
                          f"choose one of {', '.join(MODELS)}")
    allowed = PARAMETERS[name]
    errs = [f"{where}.{k}: unknown parameter for friction model {name!r} (allowed: {', '.join(allowed)})"
            for k in params if k not in allowed]
    if errs:
        raise ConfigError(errs)
    kwargs = dict(params)
    if name == "table":
        for k in ("v", "F"):
            if k in kwargs:
                vals = kwargs[k]
                if not isinstance(vals, (list, tuple)) or not all(
                        isinstance(x, (int, float)) and not isinstance(x, bool) for x in vals):
                    raise ConfigError(f"{where}.{k}: must be a list of numbers")
                kwargs[k] = tuple(float(x) for x in vals)
    else:
        for k, val in kwargs.items():
            if k == "sign":
                continue
            if val is not None and (isinstance(val, bool) or not isinstance(val, (int, float))):
                errs.append(f"{where}.{k}: {val!r} must be a number")
            elif val is not None:
                kwargs[k] = float(val)
        if errs:
            raise ConfigError(errs)
    model: FrictionModel = MODELS[name](**kwargs)
    errs = model.validate(where)
    if errs:
        raise ConfigError(errs)
    return model
