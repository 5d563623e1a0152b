"""The sections of a spec, one pydantic model each: the plant (with its friction curve and belt), the
design model, the design, the reference, the simulation, the controller, the actuator, the sensors, the
outputs and the executor. Every section forbids unknown keys; the fields' types and checks are
:mod:`nestedctl.fields`, the rules they share with the resolver and the batch :mod:`nestedctl.rules`.

Cross-field rules (Tsv < Ts, Tso < Tsv, one of ``tsv``/``tsv_ratio``) are checked in the validator of
the later field, against the earlier fields that are valid, so they run even when other fields are wrong.
No validator reads a file: the resolver (:mod:`nestedctl.spec`) reads a friction table's ``file``, a
trajectory ``file`` and a ``compare`` table.
"""

from __future__ import annotations

import dataclasses
import functools
import operator
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal

from pydantic import Field, ValidationInfo, create_model, field_validator, model_validator
from pydantic_core import PydanticCustomError

from nestedctl.catalog import (
    AIM_KEYS,
    DEFAULT_STEP,
    FRICTION_SITES,
    MEASURE_AT,
    METHODS,
    PAPER_ALPHA,
    PAPER_AMPLITUDE,
    PAPER_BETA,
    PAPER_FREQS,
    PAPER_TABLES,
    PAPER_TS,
    POLE_SOURCES,
    SCORES,
    STEPS_PER_RESONANCE,
    VELOCITY_MODES,
)
from nestedctl.errors import ConfigError
from nestedctl.fields import (
    DISTRIBUTION_TYPES,
    Choice,
    Strict,
    Sweepable,
    SweepableOrNone,
    choice,
    choices_of,
    count,
    distinct,
    fail,
    fail_lines,
    finite,
    one_or_list,
    path_problem,
    pick,
    scalar,
    seed,
    show,
    sweepable,
    values_of,
)
from nestedctl.friction import MODELS, SIGN_CODES, make_model
from nestedctl.rules import resolved_tsv, tso_error, tsv_error

#: Largest reference amplitude (m): the cart of the paper moves 0.05 m; beyond a kilometre the
#: states leave the engine's divergence bound (1e6) for reasons that have nothing to do with the loop.
MAX_AMPLITUDE = 1e3


class Belt(Strict):
    """A two-mass belt drive: motor-side mass and cart coupled by a belt (the designs stay rigid)."""

    f_res: Sweepable = Field(..., description=(
        "Resonance of the belt (Hz): the free mode of the motor-side mass and the cart on the belt. The step "
        f"must resolve it ({STEPS_PER_RESONANCE} steps a period)."))
    zeta: Sweepable = Field(0.05, description="Damping ratio of the belt's mode (>= 0). Default 0.05.")
    mass_ratio: Sweepable = Field(1.0, description=(
        "Cart mass over the motor-side (reflected) mass; their sum is the rigid cart's. Default 1."))
    friction_on: Literal[FRICTION_SITES] = Field("cart", description=(  # type: ignore[valid-type]
        "Where the friction curve acts: cart, motor, or both (split by friction_split). Default cart."))
    friction_split: Sweepable = Field(0.5, description=(
        "With friction_on both: the share of the friction force on the motor side (0-1). Default 0.5."))
    measure: Literal[MEASURE_AT] = Field("motor", description=(  # type: ignore[valid-type]
        "Where position and velocity are measured: motor (an encoder on the motor) or cart. F and P are "
        "those of the cart, unless outputs.score: measured. Default motor."))

    @field_validator("f_res", "mass_ratio", mode="before")
    @classmethod
    def _positive(cls, v: Any) -> Any:
        return sweepable(v, "pos")

    @field_validator("zeta", mode="before")
    @classmethod
    def _zeta(cls, v: Any) -> Any:
        return sweepable(v, "nonneg")

    @field_validator("friction_split", mode="before")
    @classmethod
    def _split(cls, v: Any) -> Any:
        return sweepable(v, "unit")

    @field_validator("friction_on", mode="before")
    @classmethod
    def _on(cls, v: Any) -> Any:
        return pick(v, FRICTION_SITES, "")

    @field_validator("measure", mode="before")
    @classmethod
    def _measure(cls, v: Any) -> Any:
        return pick(v, MEASURE_AT, "")


class Controller(Strict):
    """How the controller runs: in continuous time (the paper's simulations) or sampled (a digital rig)."""

    sample_period: SweepableOrNone = Field(None, description=(
        "Sample period T of a digital controller (s), a whole number of simulation steps; u is held between "
        "samples (zero-order hold). Default: none, the continuous-time controller."))
    method: Choice = Field("zoh", description=(
        "How the continuous controller is discretized (python-control's sample_system): zoh, foh, tustin, "
        "euler, backward_diff; a list sweeps them. Default zoh."))
    delay: int | list[int] = Field(0, description=(
        "Computation delay in samples: 1 applies each sample's u at the next sample, 0 at once. Default 0."))

    @field_validator("sample_period", mode="before")
    @classmethod
    def _period(cls, v: Any) -> Any:
        return sweepable(v, "pos", nullable=True)

    @field_validator("method", mode="before")
    @classmethod
    def _method(cls, v: Any) -> Any:
        return choice(v, METHODS, "a discretization method")

    @field_validator("delay", mode="before")
    @classmethod
    def _delay(cls, v: Any) -> Any:
        raw = v if isinstance(v, list) else [v]
        if not raw:
            raise fail("an empty list; give 0 or 1")
        for x in raw:
            if isinstance(x, bool) or x not in (0, 1) or not isinstance(x, int):
                raise fail(f"{show(x)} must be 0 or 1 (samples)")
        distinct(raw)
        return v


class Actuator(Strict):
    """The amplifier between the controller and the motor."""

    u_max: SweepableOrNone = Field(None, description=(
        "Saturation of the plant input, |u| <= u_max (V). Default: none. The integrators have no anti-windup."))
    dac_resolution: SweepableOrNone = Field(None, description=(
        "Step of the DAC (V): u is rounded to it (needs controller.sample_period). Default: none."))
    lag: SweepableOrNone = Field(None, description=(
        "Time constant (s) of the actuator's first-order lag: an amplifier or current loop of bandwidth "
        "1/(2 pi lag), or a motor's electrical time constant; the input reaches the cart through it. "
        "Default: none (at once)."))

    @field_validator("u_max", "dac_resolution", "lag", mode="before")
    @classmethod
    def _positive(cls, v: Any) -> Any:
        return sweepable(v, "pos", nullable=True)


class Sensors(Strict):
    """The measurements of a sampled controller (every key but the defaults needs controller.sample_period)."""

    position_resolution: SweepableOrNone = Field(None, description=(
        "Encoder resolution (m per count): the measured position is rounded to it. Default: exact."))
    velocity: Choice = Field("ideal", description=(
        "The measured velocity: ideal (the true one), difference (backward difference of the measured "
        "position over T, what most rigs do) or filtered (that difference through a first-order low-pass "
        "of time constant velocity_filter). Default ideal."))
    velocity_filter: SweepableOrNone = Field(None, validate_default=True, description=(
        "Time constant of the velocity filter (s), for velocity: filtered."))
    position_noise: Sweepable = Field(0.0, description=(
        "Standard deviation of Gaussian noise on the measured position (m). Default 0."))
    velocity_noise: Sweepable = Field(0.0, description=(
        "Standard deviation of Gaussian noise on the measured velocity (m/s), with velocity: ideal. Default 0."))
    noise_seed: int = Field(0, description=(
        "Seed of the measurement noise; each run has its own stream, the same on every rerun. Default 0."))

    @field_validator("position_resolution", "velocity_filter", mode="before")
    @classmethod
    def _positive(cls, v: Any) -> Any:
        return sweepable(v, "pos", nullable=True)

    @field_validator("position_noise", "velocity_noise", mode="before")
    @classmethod
    def _noise(cls, v: Any) -> Any:
        return sweepable(v, "nonneg")

    @field_validator("velocity", mode="before")
    @classmethod
    def _velocity(cls, v: Any) -> Any:
        return choice(v, VELOCITY_MODES, "a velocity measurement")

    @field_validator("velocity_filter", mode="after")
    @classmethod
    def _filter_given(cls, v: Any, info: ValidationInfo) -> Any:
        modes = choices_of(info.data.get("velocity", "ideal"))
        if "filtered" in modes and v is None:
            raise fail("required with velocity: filtered (the filter's time constant, s)")
        if "filtered" not in modes and v is not None:
            raise fail(f"given, but velocity is {modes[0]} (the filter is used with velocity: filtered)")
        return v

    @field_validator("noise_seed", mode="before")
    @classmethod
    def _seed(cls, v: Any) -> Any:
        return seed(v)


class Plant(Strict):
    """The simulated plant ``x2' = -F(x2) + beta u`` (the paper's eq. 6 with F(x2) = alpha x2)."""

    alpha: Sweepable = Field(PAPER_ALPHA, description=(
        "Viscous coefficient alpha of the plant (1/s): the viscous term of friction models that have no "
        "viscous coefficient of their own (viscous, table); under stribeck, coulomb-viscous and lugre the "
        "model's sigma (sigma2) is the viscous term, and alpha then acts only where that is left empty. "
        "Default 1.3 (the paper's)."))
    beta: Sweepable = Field(PAPER_BETA, description="Input gain beta of the plant (m/s^2 per V). Default 1.3.")
    friction: Friction | None = Field(None, description=(
        "The friction curve F(v) (force per unit mass, N, against velocity, m/s). Default: none, the "
        "linear plant (viscous friction alpha v)."))
    belt: Belt | None = Field(None, description=(
        "A two-mass belt drive instead of the rigid cart: {f_res, zeta, mass_ratio, friction_on, measure}. "
        "Default: none, the rigid cart of eq. (6)."))

    @field_validator("alpha", "beta", mode="before")
    @classmethod
    def _positive(cls, v: Any) -> Any:
        return sweepable(v, "pos")


class Model(Strict):
    """The linear design model ``x2' = -alpha x2 + beta u`` the controllers are designed from."""

    alpha: SweepableOrNone = Field(None, description=(
        "Viscous coefficient alpha of the design model (1/s). Default: the plant's alpha."))
    beta: SweepableOrNone = Field(None, description="Input gain beta of the design model (m/s^2 per V). "
                                                    "Default: the plant's beta.")

    @field_validator("alpha", "beta", mode="before")
    @classmethod
    def _positive(cls, v: Any) -> Any:
        return sweepable(v, "pos", nullable=True)


def _grid(info: ValidationInfo, *names: str) -> list[list[float | None]] | None:
    """The listed values of earlier fields (None where a field is invalid or drawn)."""
    out: list[list[float | None]] = []
    for n in names:
        if n not in info.data:
            return None
        v = info.data[n]
        if isinstance(v, DISTRIBUTION_TYPES):
            return None
        out.append([None] if v is None else list(values_of(v)))
    return out


class Design(Strict):
    """The controllers: Bessel poles scaled by settling times (the paper's Table I)."""

    ts: Sweepable = Field(PAPER_TS, description=(
        "Settling time Ts of the position loop (s): the standard loop's poles are s3/Ts, the outer loop's "
        "[s2/Tsv, s2/Ts]. Default 1 (the paper's)."))
    tsv: SweepableOrNone = Field(None, description=(
        "Settling time Tsv of the inner velocity loop (s), poles s2/Tsv; must be < Ts. Default: "
        "tsv_ratio Ts, i.e. Ts/4 = 0.25 s (the paper's)."))
    tsv_ratio: SweepableOrNone = Field(None, description=(
        "Tsv as a fraction of Ts (0 < x < 1), instead of tsv. Default 1/4."))
    tso: SweepableOrNone = Field(None, description=(
        "Settling time Tso of the observers (s): full-order s2/Tso, reduced-order s1/Tso; must be < Tsv. "
        "Default: tso_ratio Tsv, i.e. Tsv/3."))
    tso_ratio: SweepableOrNone = Field(None, description=(
        "Tso as a fraction of Tsv (0 < x < 1), instead of tso. Default 1/3."))
    domain: Literal["continuous", "discrete"] = Field("continuous", description=(
        "continuous (the paper's design, sampled as controller.method says when controller.sample_period is "
        "given) or discrete (designed in discrete time at design.sample_period: ZOH design model, discrete "
        "integrators, poles z = exp(sT); F and P then against the discrete reference model at the samples). "
        "Default continuous."))
    sample_period: float | None = Field(None, description=(
        "With domain discrete: the sample period T of the design and of the controller (s), a whole number "
        "of simulation steps; controller.sample_period defaults to it."))
    poles: Literal["table", "generated"] = Field("table", description=(
        "Bessel pole sets: table (the paper's Table I, orders 1-3) or generated (computed, 1 % settling "
        "time exactly 1 s). Default table."))

    @field_validator("ts", mode="before")
    @classmethod
    def _ts(cls, v: Any) -> Any:
        return sweepable(v, "pos")

    @field_validator("tsv", mode="before")
    @classmethod
    def _tsv(cls, v: Any, info: ValidationInfo) -> Any:
        out = sweepable(v, "pos", nullable=True)
        grid = _grid(info, "ts")
        if grid is not None and out is not None and not isinstance(out, DISTRIBUTION_TYPES):
            for ts in grid[0]:
                for tsv in values_of(out):
                    err = tsv_error(float(ts), tsv, None)  # type: ignore[arg-type]
                    if err:
                        raise fail(err[1])
        return out

    @field_validator("tsv_ratio", "tso_ratio", mode="before")
    @classmethod
    def _ratio(cls, v: Any, info: ValidationInfo) -> Any:
        """A ratio instead of its settling time (tsv_ratio for tsv, tso_ratio for tso), not both."""
        out = sweepable(v, "ratio", nullable=True)
        time = str(info.field_name).removesuffix("_ratio")
        if out is not None and info.data.get(time) is not None:
            raise fail(f"give either design.{time} or design.{info.field_name}, not both")
        return out

    @field_validator("tso", mode="before")
    @classmethod
    def _tso(cls, v: Any, info: ValidationInfo) -> Any:
        out = sweepable(v, "pos", nullable=True)
        grid = _grid(info, "ts", "tsv", "tsv_ratio")
        if grid is not None and out is not None and not isinstance(out, DISTRIBUTION_TYPES):
            for ts in grid[0]:
                for tsv in grid[1]:
                    for ratio in grid[2]:
                        t = resolved_tsv(float(ts), tsv, ratio)  # type: ignore[arg-type]
                        for tso in values_of(out):
                            err = tso_error(t, tso)
                            if err:
                                raise fail(err[1])
        return out


    @field_validator("poles", mode="before")
    @classmethod
    def _poles(cls, v: Any) -> Any:
        return pick(v, POLE_SOURCES, "")

    @field_validator("domain", mode="before")
    @classmethod
    def _domain(cls, v: Any) -> Any:
        return pick(v, ("continuous", "discrete"), "")

    @field_validator("sample_period", mode="before")
    @classmethod
    def _sample_period(cls, v: Any, info: ValidationInfo) -> Any:
        out = scalar(v, "pos", nullable=True)
        if out is not None and info.data.get("domain", "continuous") != "discrete":
            raise fail("given, but design.domain is continuous (the continuous design is sampled at "
                        "controller.sample_period)")
        return out


class Reference(Strict):
    """The reference r(t): the paper's sine (one run per frequency), a step, a trapezoidal move or a
    trajectory file (see :mod:`nestedctl.references`)."""

    signal: Literal["sine", "step", "trapezoid", "file"] = Field("sine", description=(
        "The reference signal: sine (amplitude sin(2 pi f t), one run per frequency), step (amplitude from "
        "start on), trapezoid (a move of distance at most speed and acceleration from start, then at rest) or "
        "file (a CSV trajectory t, r, linear between samples). Default sine."))
    amplitude: Sweepable = Field(PAPER_AMPLITUDE, description=(
        "Amplitude A of the sine, or the size of the step (m). Default 0.05."))
    freqs: list[float] = Field(list(PAPER_FREQS), json_schema_extra=one_or_list, description=(
        "Reference frequencies f (Hz), each a run. Default the paper's 0.2, 0.5, 0.8, 1, 1.5, 2."))
    start: float = Field(0.0, description="When the step or the move starts (s). Default 0.")
    distance: float | None = Field(None, description="trapezoid: the move's distance (m, signed).")
    speed: float | None = Field(None, description="trapezoid: the move's largest speed (m/s).")
    acceleration: float | None = Field(None, description="trapezoid: the move's acceleration and deceleration (m/s^2).")
    file: str | None = Field(None, description=(
        "file: a CSV trajectory with columns t (s, increasing, from 0) and r (m), linear between samples "
        "and held after the last; a relative path is read from the spec's folder."))
    window: tuple[float, float] | None = Field(None, description=(
        "[start, end] (s): the window of F and P. Default the last whole period of a sine, from the signal's "
        "start to the end of the run otherwise."))

    #: The parameters that belong to each signal (beyond amplitude, which the sine and the step use: idle_keys).
    PARAMETERS: ClassVar[dict[str, tuple[str, ...]]] = {
        "sine": (), "step": ("start",), "trapezoid": ("start", "distance", "speed", "acceleration"),
        "file": ("file",)}

    @field_validator("amplitude", mode="before")
    @classmethod
    def _amplitude(cls, v: Any) -> Any:
        out = sweepable(v, "pos")
        for a in values_of(out):
            if a > MAX_AMPLITUDE:
                raise fail(f"{a:g} m is beyond a physical range (at most {MAX_AMPLITUDE:g} m; the paper's is "
                            f"{PAPER_AMPLITUDE:g} m)")
        return out

    @field_validator("freqs", mode="before")
    @classmethod
    def _freqs(cls, v: Any) -> Any:
        raw = v if isinstance(v, list) else [v]
        if not raw:
            raise fail("an empty list; give at least one frequency (Hz)")
        out = []
        for f in raw:
            try:
                x = finite(f)
            except PydanticCustomError:
                x = -1.0
            if not x > 0:
                raise fail(f"{show(f)} must be a frequency > 0 Hz")
            out.append(x)
        if len(set(out)) != len(out):
            raise fail(f"{show(raw)} lists a frequency twice")
        return out

    @field_validator("start", mode="before")
    @classmethod
    def _start(cls, v: Any) -> Any:
        x = finite(v)
        if x < 0:
            raise fail(f"{show(v)} must be a time >= 0 s (a run starts at t = 0)")
        return x

    @field_validator("distance", "speed", "acceleration", mode="before")
    @classmethod
    def _move(cls, v: Any, info: ValidationInfo) -> Any:
        if v is None:
            return v
        x = finite(v)
        if info.field_name == "distance":
            if x == 0 or abs(x) > MAX_AMPLITUDE:
                raise fail(f"{show(v)} must be a distance other than 0, at most {MAX_AMPLITUDE:g} m either way")
        elif x <= 0:
            raise fail(f"{show(v)} must be > 0")
        return x

    @field_validator("file", mode="before")
    @classmethod
    def _file(cls, v: Any) -> Any:
        if v is None:
            return v
        if not isinstance(v, str) or not v:
            raise fail(f"{show(v)} must be the path of a CSV file")
        problem = path_problem(v)
        if problem:
            raise fail(problem)
        return v

    @field_validator("window", mode="before")
    @classmethod
    def _window(cls, v: Any) -> Any:
        if v is None:
            return v
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise fail(f"{show(v)} must be a list [start, end] of two times (s)")
        a, b = (finite(x) for x in v)
        if a < 0:
            raise fail(f"{show(v)}: the start {a:g} s must be >= 0")
        if not b > a:
            raise fail(f"{show(v)}: the end {b:g} s must come after the start {a:g} s")
        return (a, b)

    @model_validator(mode="after")
    def _signal(self) -> Reference:
        """The parameters the signal needs and none it does not use (the resolver reads the trajectory file)."""
        kind = self.signal
        lines = []
        for key in ("start", "distance", "speed", "acceleration", "file"):
            if key in self.model_fields_set and key not in self.PARAMETERS[kind]:
                users = [s for s, keys in self.PARAMETERS.items() if key in keys]
                lines.append(f"reference.{key}: only for signal: {' or '.join(users)} (reference.signal is {kind})")
        for key in ("distance", "speed", "acceleration") if kind == "trapezoid" else ("file",) if kind == "file" \
                else ():
            if getattr(self, key) is None:
                lines.append(f"reference.{key}: required for signal: {kind}")
        if lines:
            raise fail_lines(lines)
        return self


class Simulation(Strict):
    """The fixed-step RK4 integration of each run."""

    step: Sweepable = Field(DEFAULT_STEP, description=(
        "Fixed RK4 step h (s). Default 1e-3; halving it changes no Table II F or P by more than 1e-4."))
    duration: SweepableOrNone = Field(None, description=(
        "Simulated time per run (s). Default max(8, 3 Ts + 2/f) per frequency; F and P are taken over the "
        "last period."))
    on_unstable: Literal["error", "skip"] = Field("error", description=(
        "An unstable loop or a diverging run: error (stop with its message) or skip (record it with NaN "
        "figures and a status, for studies that map a stability boundary). Default error."))
    record_every: int = Field(10, description=(
        "Time-series decimation for simulate and sweep --timeseries (steps between samples). Default 10."))

    @field_validator("step", mode="before")
    @classmethod
    def _step(cls, v: Any) -> Any:
        return sweepable(v, "pos")

    @field_validator("duration", mode="before")
    @classmethod
    def _duration(cls, v: Any) -> Any:
        return sweepable(v, "pos", nullable=True)

    @field_validator("on_unstable", mode="before")
    @classmethod
    def _on_unstable(cls, v: Any) -> Any:
        return pick(v, ("error", "skip"), "")

    @field_validator("record_every", mode="before")
    @classmethod
    def _record_every(cls, v: Any) -> Any:
        return count(v)


class Outputs(Strict):
    """Where results go and what they are compared with."""

    dir: str = Field("results", description="Parent folder of <name>/ (relative to the working folder). "
                                            "Default results.")
    compare: str | None = Field(None, description=(
        "A published table to compare with: table2 (the paper's simulation), table3 (its hardware) or a "
        "CSV file in the same layout. Default none."))
    timeseries: bool = Field(False, description="sweep: also write every run's time series and plot. Default false.")
    score: Literal[SCORES] = Field("exact", description=(  # type: ignore[valid-type]
        "What F and P are computed from: exact (the true cart position) or measured (the position sensor's "
        "reading, as a rig's log has it: on the side plant.belt.measure says; with a sampled controller the "
        "encoder's reading at each sample instant, sensors.position_resolution and position_noise included, "
        "scored at the sample instants). The tables say which. Default exact."))
    aims: dict[str, float] | None = Field(None, description=(
        "How far each compared cell may be from the table (ours - table, either sign), by quantity (F in "
        "points, P_mm in mm) or by column of the paper's layout (F_standard, P_nested_reduced_mm, ...; a "
        "column's aim before its quantity's): the comparison lists the cells beyond their aims. Needs "
        "outputs.compare. Default none."))

    @field_validator("aims", mode="before")
    @classmethod
    def _aims(cls, v: Any) -> Any:
        if v is None:
            return v
        if not isinstance(v, dict) or not v:
            raise fail(f"{show(v)} must map F, P_mm or a column (F_standard, ...) to a tolerance, e.g. "
                       "{F: 0.5, F_standard: 3, P_mm: 0.4}")
        for key, tol in v.items():
            if key not in AIM_KEYS:
                raise fail(f"{show(key)} is neither F, P_mm nor a column of the paper's layout; choose from "
                           f"{', '.join(AIM_KEYS)}", str(key))
            try:
                scalar(tol, "pos")
            except PydanticCustomError as exc:
                raise fail(str(exc), str(key)) from None
        return {str(k): float(t) for k, t in v.items()}

    @model_validator(mode="after")
    def _aims_compare(self) -> Outputs:
        if self.aims is not None and self.compare is None:
            raise fail("aims need a table to compare with: give outputs.compare (table2, table3 or a CSV file)")
        return self

    @field_validator("dir", mode="before")
    @classmethod
    def _dir(cls, v: Any) -> Any:
        if not isinstance(v, str) or not v:
            raise fail(f"{show(v)} must be a folder name")
        problem = path_problem(v)
        if problem:
            raise fail(problem)
        return v

    @field_validator("compare", mode="before")
    @classmethod
    def _compare(cls, v: Any) -> Any:
        """A table's name or a path (the resolver reads the file, so that a bad one is found before any run)."""
        if v is not None and (not isinstance(v, str) or not v):
            raise fail(f"{show(v)} must be table2, table3 or a CSV file")
        problem = None if v is None or v in PAPER_TABLES else path_problem(v)
        if problem:
            raise fail(problem)
        return v

    @field_validator("score", mode="before")
    @classmethod
    def _score(cls, v: Any) -> Any:
        if v is True:  # YAML reads a bare `true` as a boolean: the word the issue first used
            raise fail("true (a YAML boolean) must be exact (the true cart position) or measured")
        return pick(v, SCORES, "")

    @field_validator("timeseries", mode="before")
    @classmethod
    def _timeseries(cls, v: Any) -> Any:
        if not isinstance(v, bool):
            raise fail(f"{show(v)} must be true or false")
        return v


class Executor(Strict):
    """Where the batches run: local processes or a Dask cluster (give one)."""

    jobs: int | None = Field(None, description="Split the runs over this many local processes.")
    dask: str | None = Field(None, description="Run the batches on this Dask scheduler, e.g. tcp://host:8786.")

    @model_validator(mode="before")
    @classmethod
    def _one(cls, v: Any) -> Any:
        if not isinstance(v, dict) or any(k not in ("jobs", "dask") for k in v) or len(v) > 1:
            raise fail(f"{show(v)} must be {{jobs: N}} or {{dask: ADDRESS}}")
        return v

    @field_validator("jobs", mode="before")
    @classmethod
    def _jobs(cls, v: Any) -> Any:
        return count(v)

    @field_validator("dask", mode="before")
    @classmethod
    def _dask(cls, v: Any) -> Any:
        if not isinstance(v, str) or not v:
            raise fail(f"{show(v)} must be a scheduler address, e.g. tcp://host:8786")
        return v


# ----------------------------------------------------------------------------- friction

#: Descriptions of the friction models' parameters (units; defaults come from nestedctl.friction).
FRICTION_DOCS: dict[str, str] = {
    "alpha": "viscous coefficient (N s/m per unit mass); empty: the plant's alpha",
    "Fc": "Coulomb level Fc (N)",
    "Fs": "static (breakaway) level Fs (N), >= Fc",
    "vs": "Stribeck velocity vs (m/s)",
    "delta": "Stribeck shape exponent delta",
    "sigma": "viscous coefficient sigma (N s/m); empty: the plant's alpha",
    "sign": "treatment of sgn(v): tanh (smooth, scale v_eps), karnopp (stick band dv), sat (linear ramp "
            "clip(v/dv, -1, 1)), exact",
    "v_eps": "velocity scale of the tanh sign (m/s)",
    "dv": "zero-velocity band of the Karnopp sign, or half-width of the sat sign's ramp (m/s)",
    "v": "velocities of the table's points (m/s), strictly increasing",
    "F": "forces of the table's points (N)",
    "file": "CSV file with columns v,F (relative to the spec's folder), instead of v and F",
    "sigma0": "LuGre bristle stiffness sigma0 (N/m)",
    "sigma1": "LuGre bristle damping sigma1 (N s/m)",
    "sigma2": "LuGre viscous coefficient sigma2 (N s/m); empty: the plant's alpha",
}
FRICTION_WHERE = "plant.friction"


class FrictionSection(Strict):
    """Shared validation of a friction model section (its class is made from the dataclass)."""

    kind: ClassVar[str] = ""

    @model_validator(mode="before")
    @classmethod
    def _table_file(cls, v: Any) -> Any:
        """A table's file instead of its points (read and checked by the resolver: nestedctl.spec.read_files)."""
        if cls.kind != "table" or not isinstance(v, dict) or "file" not in v:
            return v
        if "v" in v or "F" in v:
            raise fail_lines([f"{FRICTION_WHERE}: give the curve either as v and F or as file, not both"])
        file = v["file"]
        if not isinstance(file, str) or not file:
            raise fail_lines([f"{FRICTION_WHERE}.file: {show(file)} must be the path of a CSV file"])
        problem = path_problem(file)
        if problem:
            raise fail_lines([f"{FRICTION_WHERE}.file: {problem}"])
        return v

    @model_validator(mode="after")
    def _physical(self) -> FrictionSection:
        """Each value, with the others at their first values, through the model's own checks."""
        listed: dict[str, list[Any]] = {}
        for k in self.model_fields_set | ({"v", "F"} & set(type(self).model_fields)):
            val = getattr(self, k)
            if k in ("model", "file") or (val is None and k in ("v", "F")):
                continue
            if k in ("v", "F"):
                listed[k] = [tuple(val)]
            elif not isinstance(val, DISTRIBUTION_TYPES):
                listed[k] = list(val) if isinstance(val, list) else [val]
        first = {k: v[0] for k, v in listed.items()}
        errors: list[str] = []
        for key in sorted(listed, key=list(type(self).model_fields).index):
            for val in dict.fromkeys(listed[key]):
                try:
                    make_model(self.kind, first | {key: val}, FRICTION_WHERE)
                except ConfigError as exc:
                    errors.extend(e for e in exc.errors if e not in errors)
                    break
        if errors:
            raise fail_lines(errors)
        return self


def _friction_fields(name: str, cls: type) -> tuple[dict[str, Any], list[str], set[str]]:
    """The fields of a friction model's section (from its dataclass), its numeric and its nullable ones."""
    fields: dict[str, Any] = {"model": (Literal[name], Field(description=f"the friction model: {name}"))}
    numeric: list[str] = []
    nullables: set[str] = set()
    for f in dataclasses.fields(cls):
        if not f.repr:
            continue
        doc = FRICTION_DOCS.get(f.name, f.name)
        default = f.default
        if f.name == "sign":
            signs = tuple(SIGN_CODES)
            fields[f.name] = (Literal[signs] | list[Literal[signs]],  # type: ignore[valid-type]
                              Field(default, description=f"{doc}. Default {default}."))
        elif f.name in ("v", "F"):
            fields[f.name] = (list[float] | None, Field(None, description=doc))
        elif f.name == "file":
            fields[f.name] = (str | None, Field(None, description=doc))
        else:
            shown = "empty" if default is None else f"{default:g}"
            nullable = default is None or "None" in str(f.type)  # e.g. sigma: null takes the plant's alpha
            fields[f.name] = (SweepableOrNone if nullable else Sweepable,
                              Field(default, description=f"{doc}. Default {shown}."))
            numeric.append(f.name)
            if nullable:
                nullables.add(f.name)
    return fields, numeric, nullables


def _sign(c: type, v: Any) -> Any:
    signs = v if isinstance(v, list) else [v]
    if not signs:
        raise fail(f"{show(v)} must be one of {', '.join(SIGN_CODES)}")
    for one in signs:
        pick(one, tuple(SIGN_CODES), "")
    distinct(signs)
    return v


def _points(c: type, v: Any, info: ValidationInfo) -> Any:
    try:
        if not isinstance(v, list):
            raise fail("")
        return [finite(x) for x in v]
    except PydanticCustomError:
        raise fail("must be a list of finite numbers") from None


def _friction_class(name: str, cls: type) -> type[FrictionSection]:
    """The section model of friction model ``name`` (dataclass ``cls``): ``<Name>Friction``."""
    fields, numeric, nullables = _friction_fields(name, cls)

    def _numbers(c: type, v: Any, info: ValidationInfo) -> Any:
        return sweepable(v, "any", nullable=info.field_name in nullables)

    validators: dict[str, Any] = {}
    if numeric:
        validators["_numbers"] = field_validator(*numeric, mode="before")(classmethod(_numbers))
    if "sign" in fields:
        validators["_sign"] = field_validator("sign", mode="before")(classmethod(_sign))
    if "v" in fields:
        validators["_points"] = field_validator("v", "F", mode="before")(classmethod(_points))
    title = "".join(p.capitalize() for p in name.split("-"))
    model: type[FrictionSection] = create_model(
        f"{title}Friction", __base__=FrictionSection, __doc__=(cls.__doc__ or name).strip().split("\n")[0],
        __validators__=validators, **fields)
    model.kind = name
    return model


def _friction_models() -> dict[str, type[FrictionSection]]:
    return {name: _friction_class(name, cls) for name, cls in MODELS.items()}


FRICTION_MODELS = _friction_models()
if TYPE_CHECKING:
    Friction = FrictionSection
else:
    Friction = Annotated[functools.reduce(operator.or_, FRICTION_MODELS.values()), Field(discriminator="model")]
Plant.model_rebuild()
