"""What the tool knows, defined once: the architectures, the discretization methods, the velocity
modes, the paper's constants and the run-length constants.

Every other module takes these names from here; none of them keeps a copy. This module imports
nothing of nestedctl's, so that every layer may read it (``docs/architecture.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

#: The package's version (pyproject.toml reads it from here: [tool.setuptools.dynamic]).
VERSION = "0.1.0"


@dataclass(frozen=True)
class Architecture:
    """One of the four closed loops of Table II.

    name : as the specs, the tables and the CLI spell it. states : the controller's states, in the
    order of its realization (``xa`` position-error integrator, ``x3`` velocity integrator, ``o1``,
    ``o2`` observer states). feedback : the ``x3`` the outer loop is fed (None for the standard
    system, which has no inner loop). meaning : one line for tables and help. colour : its colour in
    every figure (matplotlib's cycle).
    """

    name: str
    states: tuple[str, ...]
    feedback: str | None
    meaning: str
    colour: str

    @property
    def nested(self) -> bool:
        """Whether this is one of the nested velocity/position systems (Sec. III)."""
        return self.feedback is not None


#: The four architectures, in the paper's order (Table II's columns).
ARCHITECTURE_RECORDS: tuple[Architecture, ...] = (
    Architecture("standard", ("xa",), None,
                 "integral state feedback on the position (Sec. II)", "C0"),
    Architecture("nested-measured", ("xa", "x3"), "x3",
                 "nested velocity/position loops, the velocity integrator x3 fed back (Sec. III)", "C1"),
    Architecture("nested-observer", ("xa", "x3", "o1", "o2"), "o2",
                 "nested loops, x3 estimated by the full-order observer (eq. 13)", "C2"),
    Architecture("nested-reduced", ("xa", "x3", "o1"), "o1 + l x2",
                 "nested loops, x3 estimated by the reduced-order observer", "C3"),
)
ArchitectureName = Literal["standard", "nested-measured", "nested-observer", "nested-reduced"]
ARCHITECTURES: tuple[str, ...] = tuple(a.name for a in ARCHITECTURE_RECORDS)
NESTED: tuple[str, ...] = tuple(a.name for a in ARCHITECTURE_RECORDS if a.nested)
BY_NAME: dict[str, Architecture] = {a.name: a for a in ARCHITECTURE_RECORDS}
#: The controller's states per architecture.
CONTROLLER_STATES: dict[str, tuple[str, ...]] = {a.name: a.states for a in ARCHITECTURE_RECORDS}
#: The most states a controller has.
MAX_CONTROLLER_STATES = max(len(a.states) for a in ARCHITECTURE_RECORDS)

#: Ways of discretizing a continuous controller: those of python-control's ``sample_system`` (scipy's
#: ``cont2discrete``) that apply to a controller with a direct feedthrough (``impulse`` does not), in
#: python-control's order.
METHODS: tuple[str, ...] = ("zoh", "foh", "tustin", "euler", "backward_diff")
#: Methods whose discrete state is a transformed copy of the continuous one.
TRANSFORMED_STATE_METHODS: tuple[str, ...] = ("tustin", "backward_diff", "foh")
#: Velocity measurement of a sampled controller: the true velocity, the backward difference of the
#: measured position over T, or that difference through a first-order low-pass (a "dirty derivative").
VELOCITY_MODES: tuple[str, ...] = ("ideal", "difference", "filtered")
#: Where a belt drive's friction acts, and where its position is measured.
FRICTION_SITES: tuple[str, ...] = ("cart", "motor", "both")
MEASURE_AT: tuple[str, ...] = ("motor", "cart")
#: What F and P are scored from (outputs.score): the exact (true) cart position, or the measured one (the
#: position sensor's reading, as a rig's own log has it).
SCORES: tuple[str, ...] = ("exact", "measured")
#: Where the pole sets come from: Table I of the paper, or computed Bessel polynomials.
POLE_SOURCES: tuple[str, ...] = ("table", "generated")

# ----------------------------------------------------------------------------- the paper
#: The design model (eq. 6) and the settling times of Sec. III: Tsv = Ts / 4, Tso = Tsv / 3.
PAPER_ALPHA = 1.3
PAPER_BETA = 1.3
PAPER_TS = 1.0
PAPER_TSV_RATIO = 0.25
PAPER_TSO_RATIO = 1.0 / 3.0
#: Table II's reference: r = 0.05 sin(2 pi f t) at these frequencies (Hz).
PAPER_FREQS: tuple[float, ...] = (0.2, 0.5, 0.8, 1.0, 1.5, 2.0)
PAPER_AMPLITUDE = 0.05
#: The paper's tables shipped with the package (nestedctl/data), by the name a spec gives.
PAPER_TABLES: dict[str, str] = {"table2": "table2.csv", "table3": "table3.csv"}
#: What a table compares, as outputs.aims names it: a quantity of every system (F, P_mm) or one column
#: of the paper's layout (F_<system>, P_<system>_mm, the system's dashes as underscores).
AIM_KEYS: tuple[str, ...] = ("F", "P_mm", *(f"F_{a.replace('-', '_')}" for a in ARCHITECTURES),
                             *(f"P_{a.replace('-', '_')}_mm" for a in NESTED))

# ----------------------------------------------------------------------------- runs
#: Default fixed step (s). With the Table II curve (sat sign, dv = 1.08 cm/s) halving it
#: changes no Table II F or P by more than 1e-4 (with the sharp tanh curve, v_eps = 1e-3 m/s,
#: 2e-5 points of F and 3e-5 mm of P); a linear plant tracks its reference model to
#: 2e-12 m. Stiffer models (smaller v_eps, LuGre, Karnopp) need smaller steps: the step
#: check refuses a step beyond RK4's stability bound and says which step would do.
DEFAULT_STEP = 1e-3
#: The paper's figures show 8 s; the default duration is max(8 s, 3 Ts + 2 / f).
MIN_DURATION = 8.0
SETTLE_FACTOR = 3.0
#: A belt resonance needs this many integration steps per period (RK4 on a lightly damped mode).
STEPS_PER_RESONANCE = 10
