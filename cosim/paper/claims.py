"""Metrics of each scenario and the paper's claims they test.

:func:`evaluate` turns a :class:`~cosim.paper.runner.ScenarioResult` into a dict of
metrics with a list of claims, each with the paper's value or statement, the
measured value, and whether it holds. The report is assembled from these.
"""

from __future__ import annotations

import math

import numpy as np

from table_model.model import DEFAULT_COEFFICIENTS, steady_state_per_air_mass

from .metrics import (CONVERGENCE_BAND, RMSE_WINDOW, TAIL_START, convergence_time,
                      estimation_variance_ratio, final_value, last_switch, peak, rmse, switches,
                      switches_after)

__all__ = ["evaluate", "claim", "fewer_by_chance", "PAPER", "SIGNIFICANCE"]

#: The paper's numbers (experiments, Tables 1 and 2; Fig. 19 shows cases 9 and 10, the
#: runs of smallest RMSE; Fig. 18: the conventional input stops by 1.5 s).
PAPER = {
    "rmse_proposed": 4.81e-5, "rmse_conventional": 1.07e-4,
    "convergence_proposed": 0.785, "convergence_conventional": 1.55,
    "none_proposed": 2, "none_conventional": 5,
    "best_rmse_proposed": 1.67e-5, "best_rmse_conventional": 3.16e-5,
    "best_convergence_proposed": 0.760, "best_convergence_conventional": 0.920,
    "input_stops_conventional": 1.5,
}
_BAND = f"{CONVERGENCE_BAND:.0e}".replace("e-0", "e-")   # "1e-4"
#: Largest chance probability at which "fewer runs never settle" counts as shown.
SIGNIFICANCE = 0.05


def claim(ref, statement, paper, measured, holds):
    """One row of the report.

    Parameters
    ----------
    ref : str
        Where the paper says it (figure, table, section).
    statement : str
        The claim, with what is compared and the rule that judges it.
    paper, measured : str
        The paper's value and the simulation's.
    holds : bool or None
        The verdict; None: reported, not judged.
    """
    return {"ref": ref, "claim": statement, "paper": paper, "measured": measured,
            "holds": None if holds is None else bool(holds)}


def _impulse_time(run):
    # The run's own (an override or the disturbance's draw), else the case's.
    return float(run.plant.get("impulse_time", run.case.plant.get("impulse_time", 1.0)))


def _fmt(x, digits=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "none"
    return f"{x:.{digits}g}"


def _sooner(a, b):
    """Convergence time ``a`` is shorter than ``b`` [s]; NaN ("none") is never."""
    if math.isnan(a):
        return False
    return math.isnan(b) or a < b


def fewer_by_chance(k_a, k_b, n):
    """One-sided Fisher exact test: chance that group A shows ``k_a`` or fewer events.

    Two groups of ``n`` runs each have ``k_a`` and ``k_b`` events (runs that never
    settle). Under "both groups are alike", the ``k_a + k_b`` events fall on the
    ``2 n`` runs at random; the result is the probability that group A gets at most
    ``k_a`` of them (hypergeometric tail).

    Parameters
    ----------
    k_a, k_b : int
        Event counts, ``0 <= k <= n``.
    n : int
        Runs per group, ``n >= 1``.

    Returns
    -------
    float
        The p-value, in (0, 1].
    """
    if n < 1 or not (0 <= k_a <= n and 0 <= k_b <= n):
        raise ValueError(f"counts k_a = {k_a}, k_b = {k_b} must lie in 0..n with n = {n} >= 1")
    total = k_a + k_b
    ways = [math.comb(total, x) * math.comb(2 * n - total, n - x) for x in range(k_a + 1)]
    return sum(ways) / math.comb(2 * n, n)


def _window(data, window=RMSE_WINDOW):
    t = np.asarray(data["time"])
    return np.asarray(data["z"])[(t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)]


def _closed_loop_metrics(run):
    d = run.data
    z = _window(d)
    # RMSE^2 = mean^2 + std^2 over the window: a constant offset or a vibration.
    return {"rmse": rmse(d["time"], d["z"]), "offset": float(np.mean(z)),
            "ripple": float(np.std(z)),
            "convergence_time": convergence_time(d["time"], d["z"], _impulse_time(run)),
            "peak": peak(d["z"]), "switches": switches(d), "tail_switches": _tail_switches(d)}


def _tail_switches(data):
    """Valve switchings after 3 s: a valve that has settled makes none."""
    return switches_after(data["time"], data["u"], TAIL_START)


def _pulse(result):
    m = {}
    for run in result.runs:
        d = run.data
        pulse = run.case.open_loop
        air = pulse.level * pulse.duration
        moved = np.nonzero(d["u_act"])[0]
        m[run.case.key] = {"peak": peak(d["z"]), "final": final_value(d["z"]),
                           "analytic_steady_state": float(air * steady_state_per_air_mass(
                               DEFAULT_COEFFICIENTS)[0]),
                           "delay": (float(d["time"][moved[0]] - pulse.start) if len(moved)
                                     else None)}
    a, b = m["pulse_5ms"], m["pulse_20ms"]
    peak_ratio, final_ratio = b["peak"] / a["peak"], b["final"] / a["final"]
    err = max(abs(r["final"] / r["analytic_steady_state"] - 1) for r in (a, b))
    m["claims"] = [
        claim("Fig. 6, 7", "peak displacement about 4 times larger for a 20 ms pulse",
              "about 4", f"{peak_ratio:.3f}", 3.5 <= peak_ratio <= 4.5),
        claim("Fig. 6, 7", "steady-state displacement about 4 times larger for 20 ms",
              "about 4 (input 5.4e-6 vs 1.35e-6 kg)", f"{final_ratio:.4f}",
              3.5 <= final_ratio <= 4.5),
        claim("Sec. 6.3", "a pulse of air leaves a permanent displacement (integral property); "
              "steady state = analytic integrator value", "qualitative",
              f"{a['final']:.4g} m (5 ms), rel. error {err:.1e}", err < 1e-6),
        claim("Sec. 2", "the response starts L = 20 ms after the pulse", "L = 20 ms",
              "none" if a["delay"] is None else f"{a['delay'] * 1e3:.1f} ms",
              a["delay"] is not None and abs(a["delay"] - 0.02) < 1e-9),
    ]
    return m


def _single_rate(result):
    m = {run.case.key: _closed_loop_metrics(run) for run in result.runs}
    d5, d20 = m["conventional_5ms_discrete"], m["conventional_20ms_discrete"]
    c5, c20 = m["conventional_5ms_continuous"], m["conventional_20ms_continuous"]
    m["claims"] = [
        claim("Fig. 8, 9", "damping deteriorates at 20 ms (discrete actuator): slower "
              "convergence", "qualitative",
              f"{_fmt(d5['convergence_time'])} s (5 ms) vs "
              f"{_fmt(d20['convergence_time'])} s (20 ms)",
              _sooner(d5["convergence_time"], d20["convergence_time"])),
        claim("Fig. 8, 9", "... and a larger residual error (RMSE of z, 2-4 s)", "qualitative",
              f"{d5['rmse']:.3g} m vs {d20['rmse']:.3g} m (mostly a constant offset, "
              f"{d5['offset']:.3g} vs {d20['offset']:.3g} m: the dead band times the "
              f"integrating plant; ripple std {d5['ripple']:.2g} vs {d20['ripple']:.2g} m)",
              d20["rmse"] > d5["rmse"]),
        claim("Sec. 3", "the cause is the input resolution: with a continuous actuator 20 ms "
              "converges about as fast as 5 ms (within 20 %)", "qualitative",
              f"{_fmt(c5['convergence_time'])} s vs {_fmt(c20['convergence_time'])} s",
              abs(c20["convergence_time"] / c5["convergence_time"] - 1) < 0.2),
    ]
    return m


def _impulse(result):
    m = {run.case.key: _closed_loop_metrics(run) for run in result.runs}
    p, c, e = m["proposed"], m["conventional"], m["exact"]
    m["claims"] = [
        claim("Fig. 13", "proposed method better than conventional: smaller RMSE (2-4 s)",
              "qualitative", f"{p['rmse']:.3g} m vs {c['rmse']:.3g} m (mostly a constant offset, "
              f"{p['offset']:.3g} vs {c['offset']:.3g} m)", p["rmse"] < c["rmse"]),
        claim("Fig. 13", "... and faster convergence (|z| < 1e-4 m)", "qualitative",
              f"{_fmt(p['convergence_time'])} s vs {_fmt(c['convergence_time'])} s",
              _sooner(p["convergence_time"], c["convergence_time"])),
        claim("beyond the paper", "the gradient search performs like the exact MPC "
              "(RMSE within 10 %)", "-", f"{p['rmse']:.3g} m vs {e['rmse']:.3g} m",
              abs(p["rmse"] / e["rmse"] - 1) < 0.1),
    ]
    return m


def _lag(run, name, window=0.5, max_lag=0.06):
    """Delay [s] of the estimate of ``name`` behind the truth, after the impulse.

    The shift s (a multiple of the plant step) that minimises the mean square
    of ``x_hat(t_i) - x(t_i - s)`` over the measurement instants ``t_i`` in
    ``[impulse, impulse + window]``.
    """
    d = run.data
    ratio = run.case.schedule.ratio
    t0 = _impulse_time(run)
    at = np.nonzero((np.arange(len(d["time"])) % ratio == 0) & (d["time"] >= t0)
                    & (d["time"] <= t0 + window))[0]
    errors = []
    for s in range(int(round(max_lag / run.case.schedule.T_plant)) + 1):
        errors.append(np.mean((d[f"{name}_hat"][at] - d[name][at - s]) ** 2))
    return int(np.argmin(errors)) * run.case.schedule.T_plant


def _kalman(result):
    run = result.runs[0]
    d = run.data
    at = np.arange(len(d["time"])) % run.case.schedule.ratio == 0   # measurement instants
    m = {"variance_ratio": {}, "lag": {}}
    for name in ("z", "dz", "p_a", "p_b"):
        m["variance_ratio"][name] = estimation_variance_ratio(
            d[name][at], d[f"{name}_hat"][at], d[f"{name}_meas"][at])
        m["lag"][name] = _lag(run, name)
    t0 = _impulse_time(run)
    window = at & (d["time"] >= t0) & (d["time"] <= t0 + 0.5)
    diff = d["z_hat"][window] - d["z_meas"][window]
    follow = float(np.sqrt(np.mean(diff ** 2)) / np.sqrt(np.mean(d["z"][window] ** 2)))
    worst = float(np.max(np.abs(diff)) / peak(d["z"]))
    m["z_estimate_vs_measurement"] = {"rms_relative": follow, "max_relative": worst}
    m.update(_closed_loop_metrics(run))
    vr, lag = m["variance_ratio"], m["lag"]
    m["claims"] = [
        claim("Fig. 16", "the Kalman filter removes the pressure-sensor noise "
              "(error variance, estimate vs measurement)", "noise removed",
              f"p_a {vr['p_a']:.3f}, p_b {vr['p_b']:.3f}", vr["p_a"] < 0.2 and vr["p_b"] < 0.2),
        claim("Fig. 16", "dz, p_a and p_b are estimated with a small lag (after the impulse)",
              "small lag", f"{lag['dz'] * 1e3:.0f}, {lag['p_a'] * 1e3:.0f}, "
              f"{lag['p_b'] * 1e3:.0f} ms", max(lag["dz"], lag["p_a"], lag["p_b"]) <= 0.04),
        claim("Fig. 16", "z has little noise: the estimate is almost the same as the "
              "measurement (RMS difference over the 0.5 s after the impulse, relative to the RMS "
              "of z; within 5 %)", "almost the same",
              f"{follow:.1%} (largest {worst:.1%}, at the impulse: the filter lags it by one "
              "sample)", follow < 0.05),
    ]
    return m


def _last_switch(data):
    """When the valve last changes [s] (None: never); the last sample's command is unset."""
    return last_switch(data["time"][:-1], np.nan_to_num(np.asarray(data["u"][:-1], float)))


def _experiment(result):
    m = {}
    for key in ("proposed", "conventional"):
        runs = result.of_case(key)
        rm = [rmse(r.data["time"], r.data["z"]) for r in runs]
        ct = [convergence_time(r.data["time"], r.data["z"], _impulse_time(r)) for r in runs]
        settled = [c for c in ct if not math.isnan(c)]
        m[key] = {"rmse": rm, "convergence_time": ct,
                  "rmse_mean": float(np.mean(rm)),
                  "convergence_mean": float(np.mean(settled)) if settled else math.nan,
                  "none": len(ct) - len(settled),
                  "best_run": int(np.argmin(rm)) + 1,
                  "last_switch": [_last_switch(r.data) for r in runs],
                  "tail_switches": [_tail_switches(r.data) for r in runs]}
    p, c = m["proposed"], m["conventional"]
    n = len(p["rmse"])
    if len(c["rmse"]) != n:
        raise ValueError(f"the methods have {n} and {len(c['rmse'])} runs; the comparison of "
                         "counts needs as many runs of each")
    m["claims"] = [
        claim("Tab. 1", "average RMSE of z (2-4 s), proposed vs conventional",
              f"{PAPER['rmse_proposed']:.3g} vs {PAPER['rmse_conventional']:.3g} m",
              f"{p['rmse_mean']:.3g} vs {c['rmse_mean']:.3g} m", p["rmse_mean"] < c["rmse_mean"]),
        claim("Tab. 2", "average convergence time of the runs that settle, proposed vs "
              "conventional", f"{PAPER['convergence_proposed']} vs "
              f"{PAPER['convergence_conventional']} s",
              f"{_fmt(p['convergence_mean'])} vs {_fmt(c['convergence_mean'])} s (averages of "
              f"the {n - p['none']} and {n - c['none']} of {n} runs that settle)",
              None if math.isnan(c["convergence_mean"]) else
              p["convergence_mean"] < c["convergence_mean"]),
        *_none_claims(p["none"], c["none"], n),
        _best_run_claim(p, c),
        _input_stops_claim(p["last_switch"], c["last_switch"]),
    ]
    return m


def _none_claims(none_p, none_c, n):
    """Tab. 2's "none" counts: the ordering, judged; the counts themselves, reported."""
    chance = fewer_by_chance(none_p, none_c, n)
    paper_chance = fewer_by_chance(PAPER["none_proposed"], PAPER["none_conventional"], 10)
    same = (none_p, none_c) == (PAPER["none_proposed"], PAPER["none_conventional"])
    return [
        claim("Tab. 2", f"runs that never settle (|z| < {_BAND} m not reached for "
              f"good by the end of the run), of {n}: fewer for the proposed method, beyond "
              f"chance (one-sided Fisher exact test, p < {SIGNIFICANCE:g})",
              f"{PAPER['none_proposed']} vs {PAPER['none_conventional']} (p = "
              f"{paper_chance:.2g})", f"{none_p} vs {none_c} (p = {chance:.2g})",
              none_p < none_c and chance < SIGNIFICANCE),
        claim("Tab. 2", "... and the counts are the paper's", f"{PAPER['none_proposed']} vs "
              f"{PAPER['none_conventional']}", f"{none_p} vs {none_c}: "
              + ("the same" if same else "not the same")
              + " (reported, not judged: the runs share the paper's settings, not its "
              "device's noise and dynamics)", None),
    ]


def _best_run_claim(p, c):
    """Fig. 19: the best run (smallest RMSE) of each method, RMSE and convergence time."""
    i, j = p["best_run"] - 1, c["best_run"] - 1
    rp, rc = p["rmse"][i], c["rmse"][j]
    tp, tc = p["convergence_time"][i], c["convergence_time"][j]
    smaller, sooner = rp < rc, _sooner(tp, tc)
    misses = [what for what, ok in (("the conventional one has the smaller RMSE", smaller),
                                    ("the proposed one does not settle sooner", sooner))
              if not ok]
    return claim(
        "Fig. 19", "the best run of each method (smallest RMSE, 2-4 s): the proposed one has "
        "the smaller RMSE and settles sooner",
        f"{PAPER['best_rmse_proposed']:.3g} vs {PAPER['best_rmse_conventional']:.3g} m, "
        f"{PAPER['best_convergence_proposed']:.2f} vs "
        f"{PAPER['best_convergence_conventional']:.2f} s (cases 9 and 10)",
        f"{rp:.3g} vs {rc:.3g} m, {_fmt(tp)} vs {_fmt(tc)} s (runs {i + 1} and {j + 1})"
        + (f": {' and '.join(misses)}" if misses else ""),
        smaller and sooner)


def _input_stops_claim(last_p, last_c):
    """Fig. 17, 18: when the valve last switches in each run."""
    limit = PAPER["input_stops_conventional"]
    latest_c = max((t for t in last_c if t is not None), default=None)
    late_p = [t for t in last_p if t is not None and t > limit]
    return claim(
        "Fig. 17, 18", f"the conventional method's valve stops switching by {limit:g} s in "
        f"every run; the proposed method's still switches after {limit:g} s",
        f"conventional within {limit:g} s, proposed after {limit:g} s",
        f"conventional: last switch {_fmt(latest_c)} s (latest of {len(last_c)} runs); "
        f"proposed: {len(late_p)} of {len(last_p)} runs switch after {limit:g} s"
        + (f" (latest {max(late_p):.3g} s)" if late_p else ""),
        (latest_c is None or latest_c <= limit) and len(late_p) > 0)


_EVALUATE = {"pulse": _pulse, "single-rate": _single_rate, "impulse": _impulse,
             "kalman": _kalman, "experiment": _experiment}


def evaluate(result):
    """Metrics and claims of a scenario's runs.

    Parameters
    ----------
    result : ScenarioResult
        The runs of one scenario; each run's ``data`` holds the samples the scenario's
        rules read (``time``, ``z``, ``u``, and per scenario ``u_act`` or the measured and
        estimated states).

    Returns
    -------
    dict
        Metrics per case, ``"claims"`` (a list of :func:`claim` rows) and ``"settings"``.
    """
    metrics = _EVALUATE[result.scenario.name](result)
    metrics["settings"] = {"convergence_band_m": CONVERGENCE_BAND, "rmse_window_s": RMSE_WINDOW}
    return metrics
