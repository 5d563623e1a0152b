"""Plain-data views of designs, continuous and discrete, for ``nestedctl design`` (table and JSON)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from nestedctl.catalog import ARCHITECTURES as SYSTEMS
from nestedctl.design import NestedDesign, TrackingDesign, sorted_poles
from nestedctl.discrete import (
    CArray,
    DiscreteNestedDesign,
    DiscreteTrackingDesign,
    check_sample_period,
    continuous_system_poles,
    discretized_controller,
    z_poles,
    zoh_closed_loop,
)

if TYPE_CHECKING:
    import control


def _poles(p: Any) -> list[list[float]]:
    return [[float(z.real), float(z.imag)] for z in sorted_poles(p)]


def _fmt_pole(re: float, im: float) -> str:
    if abs(im) < 5e-13:
        return f"{re:.4f}"
    return f"{re:.4f}{'+' if im >= 0 else '-'}{abs(im):.4f}j"


def design_dict(std: TrackingDesign, nested: NestedDesign) -> dict[str, Any]:
    """Every gain and pole of both systems, as JSON-ready data (poles as [re, im] pairs)."""
    d = nested
    return {
        "model": {"alpha": d.alpha, "beta": d.beta},
        "settling_times_s": {"ts": d.ts, "tsv": d.tsv, "tso": d.tso},
        "standard": {"L1": [float(x) for x in std.L1], "L2": std.L2,
                     "requested_poles": _poles(std.poles), "achieved_poles": _poles(std.achieved_poles)},
        "inner": {"L1v": d.L1v, "L2v": d.L2v,
                  "requested_poles": _poles(d.inner.poles), "achieved_poles": _poles(d.inner.achieved_poles)},
        "outer": {"L1": [float(x) for x in d.outer.L1], "L2": d.outer.L2,
                  "requested_poles": _poles(d.outer.poles), "achieved_poles": _poles(d.outer.achieved_poles)},
        "observer": {"K": [float(x) for x in d.observer.K],
                     "requested_poles": _poles(d.observer.poles),
                     "achieved_poles": _poles(d.observer.achieved_poles)},
        "reduced_observer": {"l": d.reduced.l, "requested_poles": _poles([d.reduced.pole]),
                             "achieved_poles": _poles([d.reduced.achieved_pole])},
    }


def design_table(data: dict[str, Any]) -> str:
    """The design as a readable text table."""
    m, s = data["model"], data["settling_times_s"]
    lines = [f"Design model: alpha = {m['alpha']:g}, beta = {m['beta']:g}   "
             f"Ts = {s['ts']:g} s, Tsv = {s['tsv']:g} s, Tso = {s['tso']:.6g} s", ""]
    rows: list[tuple[str, str, str, str]] = []

    def gains(name: str, vals: dict[str, Any]) -> str:
        return ", ".join(f"{k} = {_vec(v)}" for k, v in vals.items())

    def add(title: str, g: dict[str, Any], sec: dict[str, Any]) -> None:
        req = [_fmt_pole(*p) for p in sec["requested_poles"]]
        ach = [_fmt_pole(*p) for p in sec["achieved_poles"]]
        rows.append((title, gains(title, g), req[0], ach[0]))
        for r, a in zip(req[1:], ach[1:], strict=True):
            rows.append(("", "", r, a))

    st, inn, out = data["standard"], data["inner"], data["outer"]
    add("standard loop (s3/Ts)", {"L1": st["L1"], "L2": st["L2"]}, st)
    add("inner velocity loop (s2/Tsv)", {"L1v": inn["L1v"], "L2v": inn["L2v"]}, inn)
    add("outer position loop ([s2/Tsv, s2/Ts])", {"L1": out["L1"], "L2": out["L2"]}, out)
    add("full-order observer (s2/Tso)", {"K": data["observer"]["K"]}, data["observer"])
    add("reduced-order observer (s1/Tso)", {"l": data["reduced_observer"]["l"]}, data["reduced_observer"])
    head = ("loop", "gains", "requested poles", "achieved poles")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(4)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines.append(fmt.format(*head))
    lines.append("  ".join("-" * w for w in widths))
    lines.extend(fmt.format(*r) for r in rows)
    lines.append("")
    lines.append(f"largest |achieved - requested| pole error: {max_pole_error(data):.3g}")
    return "\n".join(line.rstrip() for line in lines)


def _vec(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
    return f"{float(v):.6g}"


def max_pole_error(data: dict[str, Any]) -> float:
    """Largest |achieved - requested| over all loops (for the report's last line)."""
    worst = 0.0
    for key in ("standard", "inner", "outer", "observer", "reduced_observer"):
        req = np.array([complex(*p) for p in data[key]["requested_poles"]])
        ach = np.array([complex(*p) for p in data[key]["achieved_poles"]])
        worst = max(worst, float(np.max(np.abs(req - ach))))
    return worst


# --- discrete designs (nestedctl design --sample-period) ------------------------------------------

def _closed_loops(controllers: dict[str, control.StateSpace], requested: dict[str, CArray], alpha: float,
                  beta: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for system, ctrl in controllers.items():
        ach = sorted_poles(np.linalg.eigvals(np.asarray(zoh_closed_loop(ctrl, alpha, beta).A)))
        req = sorted_poles(requested[system])
        out[system] = {"requested_poles": _poles(req), "achieved_poles": _poles(ach),
                       "requested_abs": [float(abs(z)) for z in req], "achieved_abs": [float(abs(z)) for z in ach]}
    return out


def _loop(gains: dict[str, Any], req: ArrayLike, ach: ArrayLike) -> dict[str, Any]:
    r, a = sorted_poles(req), sorted_poles(ach)
    return {**gains, "requested_poles": _poles(r), "achieved_poles": _poles(a),
            "requested_abs": [float(abs(z)) for z in r], "achieved_abs": [float(abs(z)) for z in a]}


def discrete_design_dict(std: DiscreteTrackingDesign, nested: DiscreteNestedDesign) -> dict[str, Any]:
    """Every discrete gain and z-pole (requested ``exp(s T)``, achieved, and their ``|z|``), JSON-ready."""
    d = nested
    requested = {s: z_poles(continuous_system_poles(s, std.s_poles, d.continuous), d.T) for s in SYSTEMS}
    controllers = {"standard": std.controller(), **{s: d.controller(s) for s in SYSTEMS[1:]}}
    return {
        "domain": "discrete",
        "sample_period_s": d.T,
        "model": {"alpha": d.alpha, "beta": d.beta},
        "settling_times_s": {"ts": d.ts, "tsv": d.tsv, "tso": d.tso},
        "standard": _loop({"L1": [float(x) for x in std.L1], "L2": std.L2}, std.poles, std.achieved_poles),
        "inner": _loop({"L1v": d.L1v, "L2v": d.L2v}, d.inner.poles, d.inner.achieved_poles),
        "outer": _loop({"L1": [float(x) for x in d.outer.L1], "L2": d.outer.L2}, d.outer.poles,
                       d.outer.achieved_poles),
        "observer": _loop({"K": [float(x) for x in d.observer.K]}, d.observer.poles, d.observer.achieved_poles),
        "reduced_observer": _loop({"l": d.reduced.l}, [d.reduced.pole], [d.reduced.achieved_pole]),
        "closed_loops": _closed_loops(controllers, requested, d.alpha, d.beta),
    }


def sampled_design_dict(std: TrackingDesign, nested: NestedDesign, T: float, method: str) -> dict[str, Any]:
    """The continuous design's gains and, per system, the z-poles of its controller discretized by
    ``method`` and closed around the ZOH plant, against ``exp(s T)`` of the continuous loop's poles."""
    T = check_sample_period(T)
    data = design_dict(std, nested)
    controllers = {s: discretized_controller(std if s == "standard" else nested, s, T, method) for s in SYSTEMS}
    requested = {s: z_poles(continuous_system_poles(s, std.poles, nested), T) for s in SYSTEMS}
    return {"domain": "continuous, sampled", "method": method, "sample_period_s": T, **data,
            "closed_loops": _closed_loops(controllers, requested, nested.alpha, nested.beta)}


def _fmt_z(re: float, im: float, digits: int = 6) -> str:
    if abs(im) < 5e-13:
        return f"{re:.{digits}f}"
    return f"{re:.{digits}f}{'+' if im >= 0 else '-'}{abs(im):.{digits}f}j"


def _digits(T: float) -> int:
    """Decimals that show z = exp(s T) near 1 to about four significant digits of s T."""
    return 6 + max(0, round(-math.log10(T)) - 3)


def _table(head: tuple[str, ...], rows: list[tuple[str, ...]]) -> list[str]:
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return [fmt.format(*head), "  ".join("-" * w for w in widths), *(fmt.format(*r).rstrip() for r in rows)]


def _pole_rows(title: str, gains: str, sec: dict[str, Any], d: int) -> list[tuple[str, str, str, str, str, str]]:
    rows = []
    for i, (r, a, ra, aa) in enumerate(zip(sec["requested_poles"], sec["achieved_poles"], sec["requested_abs"],
                                           sec["achieved_abs"], strict=True)):
        rows.append((title if i == 0 else "", gains if i == 0 else "", _fmt_z(r[0], r[1], d),
                     _fmt_z(a[0], a[1], d), f"{ra:.{d}f}", f"{aa:.{d}f}"))
    return rows


def _max_error(sections: list[dict[str, Any]]) -> float:
    worst = 0.0
    for sec in sections:
        req = np.array([complex(*p) for p in sec["requested_poles"]])
        ach = np.array([complex(*p) for p in sec["achieved_poles"]])
        worst = max(worst, float(np.max(np.abs(req - ach))))
    return worst


def discrete_design_table(data: dict[str, Any]) -> str:
    """A discrete or sampled design (:func:`discrete_design_dict`, :func:`sampled_design_dict`) as text."""
    m, s, T = data["model"], data["settling_times_s"], data["sample_period_s"]
    lines = [f"Design model: alpha = {m['alpha']:g}, beta = {m['beta']:g}   Ts = {s['ts']:g} s, "
             f"Tsv = {s['tsv']:g} s, Tso = {s['tso']:.6g} s   sample period T = {T:g} s"]
    d = _digits(T)
    head = ("loop", "gains", "requested z = exp(sT)", "achieved z", "|z| requested", "|z| achieved")
    if data["domain"] == "discrete":
        lines += ["Discrete design: ZOH design model, integrators xa[k+1] = xa[k] + T (r - y), "
                  "x3[k+1] = x3[k] + T (vc - v); poles z = exp(s T)", ""]
        rows: list[tuple[str, ...]] = []
        st, inn, out, obs, red = (data[k] for k in ("standard", "inner", "outer", "observer", "reduced_observer"))
        rows += _pole_rows("standard loop (s3/Ts)", f"L1 = {_vec(st['L1'])}, L2 = {_vec(st['L2'])}", st, d)
        rows += _pole_rows("inner velocity loop (s2/Tsv)", f"L1v = {_vec(inn['L1v'])}, L2v = {_vec(inn['L2v'])}",
                           inn, d)
        rows += _pole_rows("outer position loop ([s2/Tsv, s2/Ts])",
                           f"L1 = {_vec(out['L1'])}, L2 = {_vec(out['L2'])}", out, d)
        rows += _pole_rows("full-order observer (s2/Tso)", f"K = {_vec(obs['K'])}", obs, d)
        rows += _pole_rows("reduced-order observer (s1/Tso)", f"l = {_vec(red['l'])}", red, d)
        lines += _table(head, rows)
        loops = [st, inn, out, obs, red]
    else:
        lines += [f"The continuous design's controllers discretized by {data['method']} (not a discrete design); "
                  "their gains:", ""]
        lines += design_table(data).splitlines()[2:]
        loops = []
    lines += ["", "Closed loops with the ZOH-discretized design model (plant, controller, observer):", ""]
    rows = []
    for system, sec in data["closed_loops"].items():
        rows += [r[:1] + r[2:] for r in _pole_rows(system, "", sec, d)]
    lines += _table(("system", *head[2:]), rows)
    worst = _max_error(loops + list(data["closed_loops"].values()))
    lines += ["", f"largest |achieved - requested| z-pole difference: {worst:.3g}"]
    return "\n".join(line.rstrip() for line in lines)
