"""Make the logs of the identify example: a simulated rig, logged in its own units.

The rig is ``rig.yaml`` with the plant below, which ``rig.yaml`` does not hold (identify is to find
it; ``tests/test_identify.py`` checks that it does). Four runs, as docs/identify.md advises:

* ``steps.csv``: open loop, voltage pulses of +-0.8 V (alpha and beta, and the friction levels);
* ``standard_slow.csv``: the standard system on a 2 cm sine at 0.2 Hz (the friction at low speed);
* ``standard_move.csv``: the standard system on a 10 cm move at 5 cm/s (friction at constant speed);
* ``nested-reduced_1Hz.csv``: the nested system (reduced-order observer) on the 5 cm sine at 1 Hz.

Each is written as the rig's logger writes it: time in ms, the reference and the encoder in counts
of 10 um (the encoder's noise, 3 um rms, before its rounding), the amplifier's input in V. Run from
the repository's root: ``python docs/examples/identify/make_logs.py``.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from nestedctl.batch import driven, simulate
from nestedctl.references import Samples
from nestedctl.spec import build_runs, parse_spec

HERE = Path(__file__).resolve().parent
#: The rig's plant: what identify is to find.
TRUTH = {"plant.alpha": 0.9, "plant.beta": 1.05, "plant.friction.Fc": 0.08, "plant.friction.Fs": 0.35,
         "plant.friction.vs": 0.12}
RESOLUTION = 1e-5  # m per count (rig.yaml: sensors.position_resolution)
NOISE = 3e-6  # m rms on the encoder, before its rounding
T = 1e-3


def rig(reference: dict, duration: float, system: str) -> dict:
    doc = yaml.safe_load((HERE / "rig.yaml").read_text())
    for path, value in TRUTH.items():
        node = doc
        *parents, leaf = path.split(".")
        for part in parents:
            node = node[part]
        node[leaf] = value
    doc.update(reference=reference, systems=[system], simulation={"duration": duration})
    return doc


def write(name: str, t: np.ndarray, y: np.ndarray, u: np.ndarray, r: np.ndarray | None,
          rng: np.random.Generator) -> None:
    cols = {"time_ms": np.round(t * 1e3).astype(int)}
    if r is not None:
        cols["ref_counts"] = np.round(r / RESOLUTION, 2)
    cols["enc_counts"] = np.round((y + rng.normal(0.0, NOISE, len(y))) / RESOLUTION).astype(int)
    cols["dac_V"] = np.round(u, 4)
    pd.DataFrame(cols).to_csv(HERE / f"{name}.csv", index=False)


def closed(name: str, reference: dict, duration: float, system: str, rng: np.random.Generator) -> None:
    run = build_runs(parse_spec(rig(reference, duration, system), name="rig"))[0]
    s = simulate([run], record_every=1)[0].series
    write(name, s.t, s.y, s.u, s.r, rng)


def steps(rng: np.random.Generator) -> None:
    run = build_runs(parse_spec(rig({"amplitude": 0.05, "freqs": [1.0]}, 4.0, "standard"), name="rig"))[0]
    t = np.arange(0.0, 4.0 + T / 2, T)
    u = 0.8 * ((t >= 0.2) & (t < 0.8)) - 0.8 * ((t >= 1.6) & (t < 2.2)) + 1.2 * ((t >= 3.0) & (t < 3.3))
    s = simulate([driven(run, Samples(t, u), 4.0, hold=T)], record_every=1)[0].series
    write("steps", s.t, s.y, u, None, rng)  # u as the rig logs it: the value applied from each sample on


if __name__ == "__main__":
    rng = np.random.default_rng(2012)
    steps(rng)
    closed("standard_slow", {"amplitude": 0.02, "freqs": [0.2]}, 8.0, "standard", rng)
    closed("standard_move", {"signal": "trapezoid", "distance": 0.1, "speed": 0.05, "acceleration": 0.5,
                             "start": 0.5}, 4.0, "standard", rng)
    closed("nested-reduced_1Hz", {"amplitude": 0.05, "freqs": [1.0]}, 5.0, "nested-reduced", rng)
