"""The actuator-limit analysis (nestedctl/analyses/actuator_limit.py), added through the registry:
configs/actuator-limit.yaml swept over actuator.u_max, its table checked against the runs and against
the unlimited loop simulated on its own."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import yaml

from nestedctl.analyses.actuator_limit import DROP, KEY, ActuatorLimit
from nestedctl.analyses.base import Options
from nestedctl.analyses.registry import REGISTRY
from nestedctl.analyses.runs import results_frame
from nestedctl.batch import simulate
from nestedctl.experiment import run_sweep
from nestedctl.spec import build_runs, load_spec, parse_spec

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "actuator-limit.yaml"
#: F (points) may rise by this much as u_max shrinks: F is printed to 1e-4, and where the limit never
#: binds the runs are the same loop (F identical); 1e-3 allows the rounding and nothing more.
TOL = 1e-3


def test_the_actuator_limit_is_the_largest_u_max_one_point_below_the_unlimited_loop(tmp_path: Path) -> None:
    spec = load_spec(CONFIG)
    run_sweep(spec, tmp_path / "o")
    runs = pd.read_csv(tmp_path / "o" / "runs.csv")
    limits = pd.read_csv(tmp_path / "o" / "actuator_limit.csv")
    assert len(runs) == spec.n_runs and "F_unlimited" not in runs.columns  # the twins are not listed
    assert (tmp_path / "o" / "actuator_limit.md").read_text().startswith("# actuator-limit: the actuator limit")

    # the unlimited loop on its own: the same spec without actuator.u_max
    raw = yaml.safe_load(CONFIG.read_text())
    del raw["actuator"]
    free = results_frame(simulate(build_runs(parse_spec(raw))))
    assert len(limits) == len(free) == 4
    found_none = found_some = False
    for _, row in limits.iterrows():
        at = free[(free["system"] == row["system"]) & (free["freq_hz"] == row["freq_hz"])]
        assert math.isclose(row["F_unlimited"], float(at["F"].iloc[0]), abs_tol=1e-4)
        sub = runs[(runs["system"] == row["system"]) & (runs["freq_hz"] == row["freq_hz"])]
        sub = sub.sort_values(KEY, ascending=False)
        dropped = sub[~(sub["F"] > row["F_unlimited"] - DROP)]
        if dropped.empty:
            assert math.isnan(row["u_max_limit_V"])
            found_none = True
            down_to = sub
        else:
            assert row["u_max_limit_V"] == dropped[KEY].iloc[0] == max(dropped[KEY])
            assert row["F_at_limit"] == dropped["F"].iloc[0] <= row["F_unlimited"] - DROP
            assert (sub[sub[KEY] > row["u_max_limit_V"]]["F"] > row["F_unlimited"] - DROP).all()
            found_some = True
            down_to = sub[sub[KEY] >= row["u_max_limit_V"]]
        # non-increasing as the limit shrinks, down to the limit (below it the integrators wind up, no
        # anti-windup, and F is erratic: no claim there)
        assert (down_to["F"].diff().dropna() <= TOL).all(), (row["system"], row["freq_hz"])
    assert found_none and found_some  # the config shows both: a limit, and none within the grid


def test_the_actuator_limit_is_the_last_analysis_and_applies_only_to_a_swept_u_max() -> None:
    assert [cls.name for cls in REGISTRY] == ["paper layout", "bandwidth", "robustness", "sampling",
                                              "belt modes", "time series", "actuator limit"]
    assert ActuatorLimit.applies(load_spec(CONFIG), Options())
    assert not ActuatorLimit.applies(parse_spec({"actuator": {"u_max": 6.0}}), Options())
