"""The Python API: build a spec, run it, get tables and time series back (no files unless asked).

For notebooks and scripts::

    import nestedctl
    spec = nestedctl.Spec(plant={"friction": {"model": "stribeck"}}, reference={"freqs": [0.5, 1.0]})
    runs = nestedctl.sweep(spec)                     # a DataFrame, one row per run (runs.csv)
    series = nestedctl.simulate(spec, system="nested-reduced", freq=0.5)   # {run name: DataFrame}

A spec may be a :class:`nestedctl.Spec`, a mapping in the YAML layout, or the path of a YAML
file. Invalid input raises :class:`nestedctl.errors.ConfigError` (one message per problem).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from nestedctl.schema import Spec
from nestedctl.spec import Experiment, build_runs, load_spec, parse_spec

SpecLike = Spec | Mapping[str, Any] | str | Path | Experiment


def experiment(spec: SpecLike) -> Experiment:
    """Resolve a spec (model, mapping or YAML path) into its runs' parameters."""
    if isinstance(spec, Experiment):
        return spec
    if isinstance(spec, (str, Path)):
        return load_spec(spec)
    if isinstance(spec, Spec):
        src = spec.source
        return parse_spec(spec, name=src.stem if src else "experiment", base=src.parent if src else None, path=src)
    return parse_spec(dict(spec))


def sweep(spec: SpecLike, *, out: str | Path | None = None, jobs: int = 1,
          progress: Callable[[int], None] | None = None) -> pd.DataFrame:
    """Run every run of ``spec``; return one row per run (the columns of runs.csv).

    Nothing is written unless ``out`` names a folder: then everything ``nestedctl sweep --out``
    writes goes there (tables, plots, manifest).

    Examples
    --------
    >>> runs = sweep({"systems": ["nested-reduced"], "reference": {"freqs": [0.5]}})
    >>> list(runs.columns[:4]), len(runs)
    (['system', 'freq_hz', 'F', 'P_mm'], 1)
    """
    if out is not None and (not isinstance(out, (str, Path)) or str(out) == ""):
        from nestedctl.errors import OutputError

        raise OutputError(f"out=: {out!r} is not a folder name; give the folder to write into, or None for no files")
    exp = experiment(spec)
    if out is not None:
        from nestedctl.experiment import run_sweep

        # messages name out=, the argument the caller gave (not the spec's outputs.dir)
        return run_sweep(exp, Path(out), progress=progress, jobs=jobs, what="out=", name_what="out=").runs
    from nestedctl.experiment import results_frame
    from nestedctl.parallel import execute

    return results_frame(execute(build_runs(exp), jobs, progress=progress))


def simulate(spec: SpecLike, *, system: str | None = None, freq: float | None = None,
             record_every: int | None = None) -> dict[str, pd.DataFrame]:
    """Simulate ``spec``'s runs (or those of one ``system`` / ``freq``) and return their time series.

    Returns ``{run name: DataFrame}`` with the columns of ``nestedctl simulate``'s CSVs (t_s, r_m,
    y_m, yr_m, e_m, u_V, x3, x3_fb); each frame's ``attrs`` hold the run's F (%) and P (mm).
    ``record_every`` (steps) defaults to the spec's ``simulation.record_every``.
    """
    from nestedctl.batch import simulate as run_batch
    from nestedctl.errors import ConfigError
    from nestedctl.experiment import run_name
    from nestedctl.outputs import series_frame

    exp = experiment(spec)
    runs = [r for r in build_runs(exp) if (system is None or r.system == system)
            and (freq is None or abs(r.freq - freq) < 1e-9)]
    if not runs:
        raise ConfigError(f"no run of the spec has system {system!r} and frequency {freq!r} "
                          f"(systems: {', '.join(exp.systems)}; frequencies: {', '.join(f'{f:g}' for f in exp.freqs)})")
    out: dict[str, pd.DataFrame] = {}
    for res in run_batch(runs, record_every=exp.record_every if record_every is None else record_every):
        assert res.series is not None
        frame = series_frame(res.series)
        frame.attrs.update({"F": float(res.F), "P_mm": float(res.P_mm), "run": res.run.describe()})
        out[run_name(res.run)] = frame
    return out
