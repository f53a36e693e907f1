"""The lottery: both laws' outcome against the impulse's size, noise-free, on a fine grid.

Both laws stop correcting while the table is still off zero, and the offset
they keep is set by counting air pulses: with the valves closed the table
comes to rest where the net air the valves delivered puts it,

    z_rest = z_rest(0) + (net air) * dz_rest/dm,   net air = T_plant * sum_k u_act[k],

with ``dz_rest/dm`` the rest displacement per kilogram of air
(:func:`table_model.model.rest_position`; one 5 ms quantum: +31.6 um of G+,
-30.1 um of G-, :func:`pulse_offsets`). ``z_rest(0)`` is the rest position of
the initial state (0 at the equilibrium; the impulse adds none: it moves no
air). Which lattice point a run ends on depends on borderline valve decisions
during the transient, so it jumps with the impulse ``J``: this module runs a
scenario's laws with the sensor noise off (:func:`run_lottery`: Fig. 13's
scenario by default; ``cosim lottery``: the experiment's) over a fine grid
of ``J`` at a few plant delays ``L`` and records, per run, the RMSE (2-4 s),
whether it settles (``|z| < 100 um`` for good), the G+ and G- quanta (plant
steps of ``T_plant`` with the valve open), the rest offset predicted from them
and the one measured (``z`` at the end).

:func:`run_lottery` computes the rows, :func:`summarise` the bands where a
law never settles and the share of ``J`` where the proposed law wins,
:func:`write_outputs` writes ``lottery.csv``, ``lottery.json`` and
``lottery.png`` (``cosim lottery``). Units: SI in the rows (m, N s, kg, s).
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

from cosim.host.engines import make_engine
from cosim.layout import LOTTERY_CSV, LOTTERY_FIGURE, LOTTERY_JSON
from cosim.paper.metrics import convergence_time, last_switch, rmse
from cosim.paper.scenarios import SCENARIOS
from plant_fmu.parameters import plant_coefficients
from table_model.model import (BALL_DROP_IMPULSE, DEFAULT_COEFFICIENTS, rest_position,
                               steady_state_per_air_mass)

from .cell_stats import CONVENTIONAL_CASE, PROPOSED_CASE

__all__ = ["IMPULSES", "DELAYS", "METHODS", "rest_offset", "pulse_offsets", "lottery_row",
           "run_lottery", "bands", "QUIET", "summarise", "figure", "write_outputs", "FIELDS",
           "LotteryError"]

#: The impulse grid [N s]: 0.20 ... 1.50 in 0.01 steps (the paper's 0.757 lies between two).
IMPULSES = tuple(round(0.20 + 0.01 * k, 2) for k in range(131))
#: The plant delays [s]; the controllers keep their design L = 20 ms.
DELAYS = (0.015, 0.020, 0.025, 0.030)
#: The laws compared (case keys of the scenario).
METHODS = (PROPOSED_CASE, CONVENTIONAL_CASE)
#: The columns of lottery.csv, in order.
FIELDS = ("scenario", "L", "impulse", "method", "rmse", "settles", "convergence_time",
          "n_plus", "n_minus", "net_air", "rest_predicted", "rest_measured", "last_switch",
          "quiet_for")
#: A run counts as at rest when its valve has been quiet this long at the end [s].
QUIET = 1.0


class LotteryError(ValueError):
    """Bad lottery input (an empty grid, a delay the plant cannot have); one line."""


def pulse_offsets(G_plus, G_minus, T_plant=0.005, coeffs=DEFAULT_COEFFICIENTS):
    """Rest displacement of one G+ and one G- quantum of ``T_plant`` [m].

    Parameters
    ----------
    G_plus, G_minus : float
        The valve's flows [kg/s] (``G_minus < 0``).
    T_plant : float
        One quantum's length [s].
    coeffs : PlantCoefficients

    Returns
    -------
    plus, minus : float
        [m]; about +31.6 um and -30.1 um for 5 ms at the identified model.
    """
    gain = float(steady_state_per_air_mass(coeffs)[0])
    return G_plus * T_plant * gain, G_minus * T_plant * gain


def rest_offset(u_act, T_plant, coeffs=DEFAULT_COEFFICIENTS, x0=(0.0, 0.0, 0.0, 0.0)):
    """Where the table comes to rest after a run: the net air it received, counted in quanta.

    Parameters
    ----------
    u_act : array_like
        The flow acting on the spring at each communication point [kg/s]
        (``u_act[k]`` holds over ``[t_k, t_k + T_plant)``; the last sample,
        at the stop time, acts after the run and is not counted).
    T_plant : float
        Communication step [s]: a multiple of it is the plant's ``L``, so the
        flow is constant over every step.
    coeffs : PlantCoefficients
    x0 : array_like
        Initial state ``[z, dz, p_a, p_b]`` (its own rest position adds).

    Returns
    -------
    dict
        ``n_plus``, ``n_minus``: steps with the flow positive / negative;
        ``net_air`` [kg]; ``rest`` [m], the predicted rest position.
    """
    u = np.asarray(u_act, dtype=float)[:-1]
    net = float(u.sum()) * T_plant
    return {"n_plus": int((u > 0).sum()), "n_minus": int((u < 0).sum()), "net_air": net,
            "rest": rest_position(x0, net, coeffs)}


def lottery_row(data, scenario, L, impulse, method, plant, T_plant, impulse_time):
    """One run's row (see :data:`FIELDS`) from the master's arrays ``data``."""
    coeffs = plant_coefficients(plant)
    x0 = [float(plant.get(f"{s}0", 0.0)) for s in ("z", "dz", "p_a", "p_b")]
    rest = rest_offset(data["u_act"], T_plant, coeffs, x0)
    last = last_switch(data["time"], data["u_act"])
    settle = convergence_time(data["time"], data["z"], impulse_time)     # NaN: never
    settles = math.isfinite(settle)
    return {"scenario": scenario, "L": L, "impulse": impulse, "method": method,
            "rmse": rmse(data["time"], data["z"]), "settles": settles,
            "convergence_time": settle if settles else None, "n_plus": rest["n_plus"],
            "n_minus": rest["n_minus"],
            "net_air": rest["net_air"], "rest_predicted": rest["rest"],
            "rest_measured": float(data["z"][-1]),
            "last_switch": last, "quiet_for": float(data["time"][-1]) - (last or 0.0)}


def run_lottery(engine=None, scenario="impulse", impulses=IMPULSES, delays=DELAYS,
                methods=METHODS, progress=None):
    """Run every law at every impulse and delay, noise-free.

    Parameters
    ----------
    engine : FmuEngine or InProcessEngine, optional
        Default: the Python cores in process.
    scenario : str
        A closed-loop scenario with ``methods`` among its cases; its sensor
        noise is switched off.
    impulses : sequence of float
        [N s], each >= 0.
    delays : sequence of float
        The plant's transport delay [s], each a multiple of the scenario's
        plant step (the quantum count needs whole steps).
    methods : sequence of str
    progress : callable, optional
        ``progress(done, total, label)`` after every run.

    Returns
    -------
    list of dict
        One row per run (:data:`FIELDS`), ordered by delay, impulse, method.

    Raises
    ------
    LotteryError
        Bad input, in one line, before any run.
    """
    if scenario not in SCENARIOS:
        raise LotteryError(f"unknown scenario {scenario!r}; scenarios: {', '.join(SCENARIOS)}")
    cases = {c.key: c for c in SCENARIOS[scenario].cases}
    for method in methods:
        if method not in cases or cases[method].controller is None:
            raise LotteryError(f"scenario {scenario!r} has no closed-loop case {method!r}; its "
                               f"cases: {', '.join(cases)}")
    impulses, delays = [float(j) for j in impulses], [float(d) for d in delays]
    if not impulses or not delays:
        raise LotteryError("the lottery needs at least one impulse and one delay")
    for j in impulses:
        if not math.isfinite(j) or j < 0:
            raise LotteryError(f"impulse {j!r} N s: expected a finite number >= 0")
    for L in delays:
        for method in methods:
            T = cases[method].schedule.T_plant
            if not math.isfinite(L) or L < 0 or abs(L / T - round(L / T)) > 1e-9:
                raise LotteryError(f"delay L = {L!r} s: expected a multiple >= 0 of the plant "
                                   f"step {T:g} s (the pulse count needs whole steps)")
    engine = engine or make_engine("inprocess")
    rows, total = [], len(delays) * len(impulses) * len(methods)
    for L in delays:
        for j in impulses:
            for method in methods:
                case = cases[method]
                plant = {**case.plant, "sensor_noise": False, "L": L, "impulse": j}
                data = engine.run(case.schedule, plant, case.controller)
                rows.append(lottery_row(data, scenario, L, j, method, plant,
                                        case.schedule.T_plant,
                                        float(plant.get("impulse_time", 1.0))))
                if progress is not None:
                    progress(len(rows), total, f"L {L * 1e3:g} ms, J {j:g}, {method}")
    return rows


def bands(values, flags, step=None):
    """The contiguous ranges of ``values`` where ``flags`` is true.

    Parameters
    ----------
    values : sequence of float
        Sorted grid points.
    flags : sequence of bool
    step : float, optional
        The grid's spacing: points further apart than 1.5 steps start a new
        band (default: the smallest spacing).

    Returns
    -------
    list of (float, float)
        ``(first, last)`` grid point of each band.
    """
    values = [float(v) for v in values]
    if step is None:
        gaps = np.diff(values)
        step = float(gaps.min()) if gaps.size else 1.0
    out = []
    for v, f in zip(values, flags):
        if not f:
            continue
        if out and v - out[-1][1] <= 1.5 * step:
            out[-1][1] = v
        else:
            out.append([v, v])
    return [tuple(b) for b in out]


def summarise(rows, paper_impulse=BALL_DROP_IMPULSE):
    """Per delay and law: the bands where it never settles, its RMSE at the paper's J.

    Parameters
    ----------
    rows : list of dict
        :func:`run_lottery`'s.
    paper_impulse : float
        The J to quote (the grid point nearest to it) [N s].

    Returns
    -------
    dict
        ``{"delays": [{"L", "n", "proposed_better" (share of J where the proposed
        RMSE is smaller), "methods": {method: {"settle_share", "never_settles"
        (bands of J), "rmse_median", "rmse_at_paper", "rmse_max"}}}], "lattice":
        {"runs", "max_error"}}``: ``lattice`` compares the predicted and the
        measured rest [m] over the runs whose valve is quiet for the last
        :data:`QUIET` seconds (at rest).
    """
    out = {"paper_impulse": paper_impulse, "delays": []}
    methods = list(dict.fromkeys(r["method"] for r in rows))
    for L in sorted({r["L"] for r in rows}):
        at = {m: sorted((r for r in rows if r["L"] == L and r["method"] == m),
                        key=lambda r: r["impulse"]) for m in methods}
        js = [r["impulse"] for r in at[methods[0]]]
        nearest = min(range(len(js)), key=lambda k: abs(js[k] - paper_impulse))
        entry = {"L": L, "n": len(js), "paper_grid_impulse": js[nearest], "methods": {}}
        for m, rs in at.items():
            r = np.array([x["rmse"] for x in rs])
            entry["methods"][m] = {
                "settle_share": float(np.mean([x["settles"] for x in rs])),
                "never_settles": bands(js, [not x["settles"] for x in rs]),
                "rmse_median": float(np.median(r)), "rmse_max": float(r.max()),
                "rmse_at_paper": float(r[nearest])}
        if {"proposed", "conventional"} <= set(at):
            better = [p["rmse"] < c["rmse"] for p, c in zip(at["proposed"], at["conventional"])]
            entry["proposed_better"] = float(np.mean(better))
        out["delays"].append(entry)
    quiet = [r for r in rows if r["quiet_for"] >= QUIET]
    out["lattice"] = {"runs": len(quiet), "of": len(rows), "quiet": QUIET, "max_error": max(
        (abs(r["rest_predicted"] - r["rest_measured"]) for r in quiet), default=None)}
    return out


_COLOURS = {"proposed": "tab:blue", "conventional": "tab:red", "exact": "tab:green"}


def figure(rows, paper_impulse=BALL_DROP_IMPULSE):
    """RMSE (2-4 s) against J, one panel per delay, the never-settle bands shaded."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import ticker

    delays = sorted({r["L"] for r in rows})
    methods = list(dict.fromkeys(r["method"] for r in rows))
    fig, axes = plt.subplots(len(delays), 1, figsize=(9, 2.4 * len(delays) + 0.8), sharex=True,
                             squeeze=False)
    for ax, L in zip(axes[:, 0], delays):
        for k, m in enumerate(methods):
            rs = sorted((r for r in rows if r["L"] == L and r["method"] == m),
                        key=lambda r: r["impulse"])
            js = [r["impulse"] for r in rs]
            colour = _COLOURS.get(m, f"C{k}")
            ax.semilogy(js, [r["rmse"] * 1e6 for r in rs], color=colour, lw=1.2,
                        label=f"{m} law")
            step = (js[1] - js[0]) if len(js) > 1 else 0.01
            # Bands where it never settles: a strip along the top (proposed) or the bottom
            # of the panel, so that both laws' bands stay readable where they overlap.
            y0, y1 = (0.92, 1.0) if k == 0 else (0.0, 0.08)
            for lo, hi in bands(js, [not r["settles"] for r in rs]):
                ax.axvspan(lo - step / 2, hi + step / 2, ymin=y0, ymax=y1, color=colour,
                           alpha=0.8, lw=0)
                ax.axvspan(lo - step / 2, hi + step / 2, color=colour, alpha=0.08, lw=0)
        ax.axvline(paper_impulse, color="k", ls="--", lw=0.9)
        ax.axhline(100.0, color="0.5", ls=":", lw=0.8)
        ax.set_ylabel("RMSE 2-4 s [um]")
        ax.set_title(f"plant delay L = {L * 1e3:g} ms (controllers designed for 20 ms)",
                     fontsize=9, loc="left")
        ax.grid(True, which="major", alpha=0.3)
    for ax in axes[:, 0]:
        ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(ticker.FuncFormatter(
            lambda v, _: f"{v:g}" if str(f"{v:g}")[0] in "25" else ""))
        ax.text(paper_impulse, 0.97, f" paper's J = {paper_impulse:.3g} N s", fontsize=8,
                va="top", transform=ax.get_xaxis_transform())
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", fontsize=8, ncol=2, frameon=False)
    axes[-1, 0].set_xlabel("impulse J [N s]  (strips and shading: the law never settles, "
                           "|z| stays >= 100 um; dotted: 100 um)")
    scenario = rows[0]["scenario"] if rows else ""
    fig.suptitle(f"The lottery: RMSE against the impulse, noise-free ({scenario} scenario)",
                 fontsize=11, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.975))
    return fig


def write_outputs(rows, out, paper_impulse=BALL_DROP_IMPULSE, provenance=None):
    """``lottery.csv``, ``lottery.json`` (summary and provenance) and ``lottery.png`` in ``out``.

    Returns
    -------
    dict
        ``{"csv", "json", "figure"}``: the paths written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / LOTTERY_CSV, "json": out / LOTTERY_JSON,
             "figure": out / LOTTERY_FIGURE}
    part = paths["csv"].with_suffix(".csv.part")
    with open(part, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, FIELDS)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if r[k] is None else r[k]) for k in FIELDS})
    os.replace(part, paths["csv"])
    summary = summarise(rows, paper_impulse)
    summary["provenance"] = provenance or {}
    summary["rows"] = rows
    part = paths["json"].with_suffix(".json.part")
    part.write_text(json.dumps(summary, indent=1), encoding="utf-8")
    os.replace(part, paths["json"])
    fig = figure(rows, paper_impulse)
    fig.savefig(paths["figure"], dpi=110)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return paths
