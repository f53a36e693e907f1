"""Metrics of each scenario and the paper's claims they test.

:func:`evaluate` turns a :class:`~cosim.runner.ScenarioResult` into a dict of
metrics with a list of claims, each with the paper's value or statement, the
measured value, and whether it holds. The report is assembled from these.
"""

from __future__ import annotations

import math

import numpy as np

from plant_fmu.model import DEFAULT_COEFFICIENTS, steady_state_per_air_mass

from .metrics import (CONVERGENCE_BAND, RMSE_WINDOW, convergence_time,
                      estimation_variance_ratio, final_value, peak, rmse)

__all__ = ["evaluate", "claim", "PAPER"]

#: The paper's numbers (experiments, Tables 1 and 2).
PAPER = {
    "rmse_proposed": 4.81e-5, "rmse_conventional": 1.07e-4,
    "convergence_proposed": 0.785, "convergence_conventional": 1.55,
    "none_proposed": 2, "none_conventional": 5,
}


def claim(ref, statement, paper, measured, holds):
    """One row of the report."""
    return {"ref": ref, "claim": statement, "paper": paper, "measured": measured,
            "holds": None if holds is None else bool(holds)}


def _impulse_time(run):
    return float(run.case.plant.get("impulse_time", 1.0))


def _fmt(x, digits=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "none"
    return f"{x:.{digits}g}"


def _switches(data):
    u = np.asarray(data["u"][:-1])
    return int(np.count_nonzero(np.diff(u)))


def _closed_loop_metrics(run):
    d = run.data
    return {"rmse": rmse(d["time"], d["z"]),
            "convergence_time": convergence_time(d["time"], d["z"], _impulse_time(run)),
            "peak": peak(d["z"]), "switches": _switches(d)}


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
                           "delay": float(d["time"][moved[0]] - pulse.start) if len(moved) else None}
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
              f"{a['delay'] * 1e3:.1f} ms", a["delay"] is not None and abs(a["delay"] - 0.02) < 1e-9),
    ]
    return m


def _single_rate(result):
    m = {run.case.key: _closed_loop_metrics(run) for run in result.runs}
    d5, d20 = m["conventional_5ms_discrete"], m["conventional_20ms_discrete"]
    c5, c20 = m["conventional_5ms_continuous"], m["conventional_20ms_continuous"]
    m["claims"] = [
        claim("Fig. 8, 9", "damping deteriorates at 20 ms (discrete actuator): slower "
              "convergence", "qualitative",
              f"{_fmt(d5['convergence_time'])} s (5 ms) vs {_fmt(d20['convergence_time'])} s (20 ms)",
              d20["convergence_time"] > d5["convergence_time"]),
        claim("Fig. 8, 9", "... and larger residual vibration (RMSE of z, 2-4 s)", "qualitative",
              f"{d5['rmse']:.3g} m vs {d20['rmse']:.3g} m", d20["rmse"] > d5["rmse"]),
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
              "qualitative", f"{p['rmse']:.3g} m vs {c['rmse']:.3g} m", p["rmse"] < c["rmse"]),
        claim("Fig. 13", "... and faster convergence (|z| < 1e-4 m)", "qualitative",
              f"{_fmt(p['convergence_time'])} s vs {_fmt(c['convergence_time'])} s",
              p["convergence_time"] < c["convergence_time"]),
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
                  "best_run": int(np.argmin(rm)) + 1}
    p, c = m["proposed"], m["conventional"]
    m["claims"] = [
        claim("Tab. 1", "average RMSE of z (2-4 s), proposed vs conventional",
              f"{PAPER['rmse_proposed']:.3g} vs {PAPER['rmse_conventional']:.3g} m",
              f"{p['rmse_mean']:.3g} vs {c['rmse_mean']:.3g} m", p["rmse_mean"] < c["rmse_mean"]),
        claim("Tab. 2", "average convergence time of the runs that settle, proposed vs "
              "conventional", f"{PAPER['convergence_proposed']} vs "
              f"{PAPER['convergence_conventional']} s",
              f"{_fmt(p['convergence_mean'])} vs {_fmt(c['convergence_mean'])} s",
              None if math.isnan(c["convergence_mean"]) else
              p["convergence_mean"] < c["convergence_mean"]),
        claim("Tab. 2", "runs that never settle (\"none\"), of 10",
              f"{PAPER['none_proposed']} vs {PAPER['none_conventional']}",
              f"{p['none']} vs {c['none']}", p["none"] < c["none"]),
    ]
    return m


_EVALUATE = {"pulse": _pulse, "single-rate": _single_rate, "impulse": _impulse,
             "kalman": _kalman, "experiment": _experiment}


def evaluate(result):
    """Metrics and claims of a scenario's runs."""
    metrics = _EVALUATE[result.scenario.name](result)
    metrics["settings"] = {"convergence_band_m": CONVERGENCE_BAND, "rmse_window_s": RMSE_WINDOW}
    return metrics
