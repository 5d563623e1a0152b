"""Make rig_standard_0.5Hz.csv: a log as the rig of configs/table3.yaml writes it.

``nestedctl simulate`` runs the standard system at 0.5 Hz on the simulated rig (1 ms controller,
20 um encoder, belt); its log is then written in the rig logger's units: time in ms, the
reference and the encoder's position in counts of 20 um, the plant input in V. Run from the
repository's root: ``python docs/examples/make_rig_log.py``.
"""

import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

RESOLUTION = 2e-5  # m per count (configs/table3.yaml: sensors.position_resolution)
HERE = Path(__file__).resolve().parent

with tempfile.TemporaryDirectory() as tmp:
    subprocess.run(["nestedctl", "simulate", "configs/table3.yaml", "--system", "standard", "--freq", "0.5",
                    "--out", f"{tmp}/sim", "--quiet"], check=True)
    sim = pd.read_csv(f"{tmp}/sim/standard_f0.5Hz.csv")
rig = pd.DataFrame({"time_ms": np.round(sim["t_s"] * 1000).astype(int),
                    "ref_counts": np.round(sim["r_m"] / RESOLUTION).astype(int),
                    "enc_counts": np.round(sim["ymeas_m"] / RESOLUTION).astype(int),
                    "volts": sim["u_V"].round(4)})
rig.to_csv(HERE / "rig_standard_0.5Hz.csv", index=False)
