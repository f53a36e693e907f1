"""The paper's figures, one PNG each, named after the figure.

Every figure puts the claim it supports in view: the zoomed window the
metric is computed over (RMSE 2-4 s, the |z| < 1e-4 m band), the valve
levels as steps, one lane per method or run, and the metric's value in the
legend. Axes carry units and a ``label`` (``"z"``, ``"zoom"``,
``"valve <key>"``, ...) that the tests use to find them. PNGs are written
without a timestamp or version tag, so the same results give the same files.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from table_model.model import VALVE_FLOW_MINUS, VALVE_FLOW_PLUS  # noqa: E402

from .metrics import (CONVERGENCE_BAND, RMSE_WINDOW, convergence_time, last_switch,  # noqa: E402
                      rmse)

__all__ = ["draw", "build", "save_figure", "settling_window", "impulse_response", "VALVE_LEVELS", "LANE_HEIGHT"]

_MM = 1e3          # m -> mm
_UM = 1e6          # m -> um
_FLOW = 1e4        # kg/s -> 1e-4 kg/s
#: The valve's three flows [kg/s]: G1-, closed, G1+.
VALVE_LEVELS = (VALVE_FLOW_MINUS, 0.0, VALVE_FLOW_PLUS)
#: Half height of a valve lane in a many-run lane plot, in lane units (lanes are 1 apart).
LANE_HEIGHT = 0.4
_LEVEL_NAMES = ("G1-", "0", "G1+")
_BAND_COLOR = "0.85"
_BAND = f"{CONVERGENCE_BAND:.0e}".replace("e-0", "e-")   # "1e-4"
_COLORS = {"proposed": "tab:blue", "conventional": "tab:red", "exact": "tab:green"}
_STYLES = {"proposed": {"color": "tab:blue"},
           "conventional": {"color": "tab:red", "linestyle": "--"},
           "exact": {"color": "tab:green", "linestyle": ":", "linewidth": 2.2}}


def save_figure(fig, folder, name):
    """Write ``fig`` as ``folder/name`` (PNG, through a ``.part.png`` file), close it; the path."""
    path = Path(folder) / name
    part = path.with_name(path.name + ".part.png")
    fig.savefig(part, dpi=110, metadata={"Software": None})
    plt.close(fig)
    os.replace(part, path)
    return path


def settling_window(without, with_, window=RMSE_WINDOW):
    """z over the RMSE window of each law, without and with the settling mode, side by side.

    Parameters
    ----------
    without, with_ : dict
        ``{law: (time [s], z [m])}`` of the runs without and with the mode (e.g.
        Fig. 13's proposed, conventional and exact laws); a law missing on one
        side is drawn on the other only.
    window : (float, float)
        The time range drawn [s] (the paper's RMSE window, 2-4 s).

    Returns
    -------
    matplotlib.figure.Figure
        Two panels on one z axis [um], labelled ``"without"`` and ``"with"``;
        each law's line is labelled with its RMSE over the window [um].
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, runs, title in zip(axes, (without, with_), ("without", "with")):
        ax.set_label(title)
        ax.axhline(0.0, color="black", lw=0.6)
        for law, (time, z) in runs.items():
            time, z = np.asarray(time, dtype=float), np.asarray(z, dtype=float)
            shown = (time >= window[0] - 1e-9) & (time <= window[1] + 1e-9)
            ax.plot(time[shown], z[shown] * _UM, label=f"{law}: RMSE "
                    f"{rmse(time, z, window) * _UM:.3g} um", **_STYLES.get(law, {}))
        ax.set_title(f"{title} the settling mode", fontsize=10)
        ax.set_xlabel("time [s]")
        ax.set_xlim(*window)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[0].set_ylabel("z [um]")
    fig.suptitle(f"Fig. 13 (impulse, noise-free): z over {window[0]:g}-{window[1]:g} s",
                 fontsize=11)
    fig.tight_layout()
    return fig


def _impulse_time(run):
    # The run's own (an override or the disturbance's draw), else the case's.
    return float(run.plant.get("impulse_time", run.case.plant.get("impulse_time", 1.0)))


def _grid(ax, label, ylabel, xlabel="time t [s]"):
    ax.set_label(label)
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.grid(True, alpha=0.3)


def _command(data):
    """The valve command without its last sample (the master leaves it undefined)."""
    return data["time"][:-1], np.nan_to_num(np.asarray(data["u"][:-1], dtype=float))


def _runs_last_switch(runs):
    ends = [s for s in (last_switch(*_command(r.data)) for r in runs) if s is not None]
    return max(ends) if ends else None


def _activity_window(runs, start):
    """From just before ``start`` to past the last valve switch of any run [s]."""
    end = _runs_last_switch(runs)
    end = start + 0.5 if end is None else end
    return start - 0.05, math.ceil((end + 0.1) * 10) / 10


def _no_switching_after(runs):
    end = _runs_last_switch(runs)
    return "no valve switching" if end is None else f"no switching after {end:.3g} s"


def _valve_lane(ax, run, text, color):
    """The valve command of one run as steps between its levels G1-, 0, G1+."""
    t, u = _command(run.data)
    ax.step(t, u * _FLOW, where="post", color=color, lw=1.1)
    ax.set_yticks([v * _FLOW for v in VALVE_LEVELS], _LEVEL_NAMES)
    ax.set_ylim(VALVE_FLOW_MINUS * _FLOW * 1.45, VALVE_FLOW_PLUS * _FLOW * 1.45)
    ax.text(0.99, 0.92, text, transform=ax.transAxes, ha="right", va="top", fontsize=8,
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1})
    ax.grid(True, axis="x", alpha=0.3)
    for v in VALVE_LEVELS:
        ax.axhline(v * _FLOW, color="0.8", lw=0.6, zorder=0)


def _valve_lanes(fig, spec, runs, texts, colors, keys):
    """One small step panel per run, sharing the time axis; returns the axes."""
    axes = []
    for i, (run, text, color, key) in enumerate(zip(runs, texts, colors, keys)):
        ax = fig.add_subplot(spec[i], sharex=axes[0] if axes else None)
        _valve_lane(ax, run, text, color)
        ax.set_label(f"valve {key}")
        if i < len(runs) - 1:
            ax.tick_params(labelbottom=False)
        axes.append(ax)
    axes[-1].set_xlabel("time t [s]")
    window = _activity_window(runs, _impulse_time(runs[0]))
    axes[0].set_title(f"valve command u, levels G1- = {VALVE_FLOW_MINUS * _FLOW:.2f}e-4, "
                      f"G1+ = {VALVE_FLOW_PLUS * _FLOW:.2f}e-4 kg/s\n"
                      f"({_no_switching_after(runs)})", fontsize=9)
    axes[0].set_xlim(*window)
    return axes


def _stacked_valve_lanes(ax, runs, color):
    """Many runs' valve commands in one axes: run k on a lane centred at y = k."""
    for k, run in enumerate(runs, start=1):
        t, u = _command(run.data)
        ax.step(t, k + LANE_HEIGHT * u / VALVE_FLOW_PLUS, where="post", color=color, lw=0.9)
        ax.axhline(k, color="0.85", lw=0.5, zorder=0)
    ax.set_yticks(range(1, len(runs) + 1), [f"run {r.run}" for r in runs], fontsize=8)
    ax.set_ylim(len(runs) + 0.7, 0.3)          # run 1 on top, as a table reads
    ax.set_xlim(*_activity_window(runs, _impulse_time(runs[0])))
    _grid(ax, "valve lanes", "")
    ax.set_title("valve command u per run: up G1+, down G1-, flat closed\n"
                 f"({_no_switching_after(runs)} in any run)", fontsize=9)


def _band(ax, scale):
    """Shade the convergence band |z| < 1e-4 m."""
    ax.axhspan(-CONVERGENCE_BAND * scale, CONVERGENCE_BAND * scale, color=_BAND_COLOR,
               zorder=0, label=f"|z| < {_BAND} m")


def _zoom_limits(runs, window, pad=0.15):
    """y-limits [um] that hold every run's z over ``window`` and zero."""
    lo, hi = 0.0, 0.0
    for r in runs:
        m = (r.data["time"] >= window[0]) & (r.data["time"] <= window[1])
        lo, hi = min(lo, r.data["z"][m].min() * _UM), max(hi, r.data["z"][m].max() * _UM)
    span = max(hi - lo, 1e-3)
    return lo - pad * span, hi + pad * span


def _rmse_zoom(ax, runs, styles, ylim=None):
    """z over the RMSE window in um, each run's RMSE in the legend."""
    for run in runs:
        d = run.data
        m = (d["time"] >= RMSE_WINDOW[0] - 0.05) & (d["time"] <= RMSE_WINDOW[1] + 0.05)
        w = (d["time"] >= RMSE_WINDOW[0]) & (d["time"] <= RMSE_WINDOW[1])
        # RMSE^2 = mean^2 + std^2: says whether the error is an offset or a vibration.
        ax.plot(d["time"][m], d["z"][m] * _UM, **styles.get(run.case.key, {}),
                label=f"{run.case.label}: RMSE {rmse(d['time'], d['z']) * _UM:.1f} um "
                      f"(mean {d['z'][w].mean() * _UM:.1f}, std {d['z'][w].std() * _UM:.1f})")
    ax.axhline(0, color="black", lw=0.6)
    ax.set_xlim(*RMSE_WINDOW)
    lo, hi = ylim or _zoom_limits(runs, RMSE_WINDOW)
    ax.set_ylim(lo, hi + 0.5 * (hi - lo))           # room for the legend above the curves
    _grid(ax, "zoom", "z [um]")
    ax.set_title(f"zoom: {RMSE_WINDOW[0]:g}-{RMSE_WINDOW[1]:g} s, the RMSE window [um]",
                 fontsize=9)
    ax.legend(fontsize=7.5, loc="upper right")


def _z_full(ax, runs, styles, xlim=(0.8, 5.0), zoom=RMSE_WINDOW):
    for run in runs:
        ax.plot(run.data["time"], run.data["z"] * _MM, label=run.case.label,
                **styles.get(run.case.key, {}))
    ax.axvspan(*zoom, color="0.93", zorder=0)
    ax.set_xlim(*xlim)
    _grid(ax, "z", "z [mm]", xlabel="")
    ax.legend(fontsize=8, loc="lower right")


# --- Fig. 6, 7 ---------------------------------------------------------------------------

def _pulse(result):
    figs = []
    runs = result.runs
    top = max(np.abs(r.data["z"]).max() for r in runs) * 1.1
    for run, fig_no in zip(runs, (6, 7)):
        d, pulse = run.data, run.case.open_loop
        acts = np.nonzero(d["u_act"])[0]
        lag = float(d["time"][acts[0]] - pulse.start) if len(acts) else math.nan
        window = (pulse.start - 0.05, pulse.start + 0.15)
        fig = plt.figure(figsize=(8, 8.2))
        spec = fig.add_gridspec(3, 1, height_ratios=[3, 2.2, 1.8], hspace=0.45, top=0.94,
                                bottom=0.07)
        ax = fig.add_subplot(spec[0])
        ax.plot(d["time"], d["z"] * _MM, color="tab:blue")
        ax.axvspan(*window, color="0.9", zorder=0)
        ax.set_ylim(-0.15 * top * _MM, top * _MM)     # same scale in Fig. 6 and 7
        ax.set_xlim(0, d["time"][-1])
        _grid(ax, "z", "z [mm]")
        ax.set_title(f"Fig. {fig_no}: one G1+ pulse of {pulse.duration * 1e3:g} ms at "
                     f"t = {pulse.start:g} s; shaded: zoomed below", fontsize=10)
        ax.text(0.98, 0.08, f"peak {np.abs(d['z']).max() * _UM:.1f} um, steady state "
                f"{d['z'][-1] * _UM:.1f} um (integrator)", transform=ax.transAxes, ha="right",
                fontsize=9)

        axz = fig.add_subplot(spec[1])
        m = (d["time"] >= window[0]) & (d["time"] <= window[1])
        axz.plot(d["time"][m], d["z"][m] * _UM, color="tab:blue", label="z")
        axz.set_ylim(-0.1 * top * _UM, top * _UM)
        axz.set_xlim(*window)
        _grid(axz, "zoom z", "z [um]", xlabel="")
        axz.axvline(pulse.start + lag, color="tab:orange", ls="--", lw=1)
        axz.text(pulse.start + lag + 0.003, 0.8 * top * _UM,
                 f"z starts moving at t = {pulse.start + lag:.3f} s", fontsize=8)
        axz.set_title(f"zoom: {window[0]:g}-{window[1]:g} s", fontsize=9)

        axu = fig.add_subplot(spec[2], sharex=axz)
        axu.step(d["time"], np.nan_to_num(d["u"]) * _FLOW, where="post", color="tab:blue",
                 label="u, valve command")
        axu.step(d["time"], d["u_act"] * _FLOW, where="post", color="tab:orange", ls="--",
                 label="u_act, flow into the table")
        axu.set_ylim(-0.3, VALVE_FLOW_PLUS * _FLOW * 1.9)
        _grid(axu, "zoom u", "u [1e-4 kg/s]")
        y = VALVE_FLOW_PLUS * _FLOW * 1.3
        axu.annotate("", xy=(pulse.start + lag, y), xytext=(pulse.start, y),
                     arrowprops={"arrowstyle": "<->", "color": "black"})
        axu.text(pulse.start + lag / 2, y * 1.08, f"L = {lag * 1e3:.0f} ms", ha="center",
                 fontsize=8)
        axu.text(pulse.start + pulse.duration + lag + 0.004, VALVE_FLOW_PLUS * _FLOW * 0.5,
                 f"pulse {pulse.duration * 1e3:g} ms = {pulse.level * pulse.duration:.3g} kg",
                 fontsize=8)
        axu.legend(fontsize=7, loc="upper right")
        fig.align_ylabels([ax, axz, axu])
        key = run.case.key.replace("pulse_", "")
        figs.append((f"fig{fig_no:02d}_pulse_{key}.png", fig))
    return figs


# --- Fig. 8, 9 ---------------------------------------------------------------------------

def _single_rate(result):
    figs = []
    # Same scales in Fig. 8 and 9, so the two periods compare at a glance.
    residual = _zoom_limits(result.runs, RMSE_WINDOW)
    discrete = [r for r in result.runs if "discrete" in r.case.key]
    window = _activity_window(discrete, _impulse_time(discrete[0]))
    for fig_no, period in ((8, "5ms"), (9, "20ms")):
        runs = {("continuous" if "continuous" in r.case.key else "discrete"): r
                for r in result.runs if f"_{period}_" in r.case.key}
        disc, cont = runs["discrete"], runs["continuous"]
        styles = {disc.case.key: {"color": "tab:blue"},
                  cont.case.key: {"color": "tab:orange", "linestyle": "--"}}
        fig = plt.figure(figsize=(13, 7.5))
        spec = fig.add_gridspec(2, 2, hspace=0.35, wspace=0.22, top=0.9, bottom=0.08)
        _z_full(fig.add_subplot(spec[0, 0]), [disc, cont], styles)
        _rmse_zoom(fig.add_subplot(spec[0, 1]), [disc, cont], styles, residual)
        axd = fig.add_subplot(spec[1, 0])
        _valve_lane(axd, disc, disc.case.label, "tab:blue")
        axd.set_label(f"valve {disc.case.key}")
        axd.set_xlim(*window)
        axd.set_xlabel("time t [s]")
        axd.set_title(f"discrete actuator: valve command u (G1-, 0, G1+), "
                      f"{_no_switching_after([disc])}", fontsize=9)
        axc = fig.add_subplot(spec[1, 1], sharex=axd)
        t, u = _command(cont.data)
        axc.step(t, u * _FLOW, where="post", color="tab:orange", ls="--")
        for v, name in zip(VALVE_LEVELS[::2], _LEVEL_NAMES[::2]):
            axc.axhline(v * _FLOW, color="tab:blue", lw=0.8, ls=":")
            axc.text(window[1], v * _FLOW, f" {name}", color="tab:blue", va="center",
                     fontsize=8)
        _grid(axc, f"u {cont.case.key}", "u [1e-4 kg/s]")
        axc.set_title(f"continuous actuator: u = sigma (peak {np.abs(u).max() * _FLOW:.0f}e-4 "
                      "kg/s, beyond the valve's levels)", fontsize=9)
        fig.suptitle(f"Fig. {fig_no}: conventional law, T_u = T_y = {period[:-2]} ms, impulse "
                     f"at {_impulse_time(disc):g} s")
        figs.append((f"fig{fig_no:02d}_single_rate_{period}.png", fig))
    return figs


# --- Fig. 13 -----------------------------------------------------------------------------

def _impulse(result):
    return [("fig13_impulse.png", impulse_response(result.runs))]


def impulse_response(runs):
    """Fig. 13: z after the impulse, its 2-4 s zoom and each run's valve command.

    Parameters
    ----------
    runs : list of RunRecord
        One run per law of the impulse scenario (its CSV columns ``time``,
        ``z``, ``u`` in ``data``), in the order drawn.

    Returns
    -------
    matplotlib.figure.Figure
        Not yet saved (:func:`save_figure`).
    """
    fig = plt.figure(figsize=(13, 8))
    spec = fig.add_gridspec(1, 2, width_ratios=[1.25, 1], wspace=0.2, top=0.88, bottom=0.07)
    left = spec[0].subgridspec(2, 1, hspace=0.3)
    _z_full(fig.add_subplot(left[0]), runs, _STYLES)
    _rmse_zoom(fig.add_subplot(left[1]), runs, _STYLES)
    right = spec[1].subgridspec(len(runs), 1, hspace=0.12)
    _valve_lanes(fig, right, runs, [r.case.label for r in runs],
                 [_COLORS.get(r.case.key, "black") for r in runs], [r.case.key for r in runs])
    fig.suptitle(f"Fig. 13: impulse disturbance at {_impulse_time(runs[0]):g} s; shaded: "
                 "the 2-4 s zoom")
    return fig


# --- Fig. 16 -----------------------------------------------------------------------------

def _kalman(result):
    d = result.runs[0].data
    ratio = result.runs[0].case.schedule.ratio
    at = np.arange(len(d["time"])) % ratio == 0
    units = {"z": ("z [mm]", _MM), "dz": ("dz [mm/s]", _MM), "p_a": ("p_a [Pa]", 1.0),
             "p_b": ("p_b [Pa]", 1.0)}
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for ax, (name, (label, k)) in zip(axes.flat, units.items()):
        t = d["time"][at]
        ax.plot(t, d[f"{name}_meas"][at] * k, color="tab:blue", lw=0.8,
                label="measured (every T_y)")
        ax.plot(t, d[f"{name}_hat"][at] * k, color="tab:red", ls="--", label="estimated (Kalman)")
        ax.plot(d["time"], d[name] * k, color="black", lw=0.8, alpha=0.7, label="true")
        _grid(ax, name, label, xlabel="")
        ax.set_xlim(0.5, 2.5)
    for ax in axes[1]:
        ax.set_xlabel("time t [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Fig. 16: measured, estimated and true states (noise on, impulse at 1 s)")
    fig.tight_layout()
    return [("fig16_kalman.png", fig)]


# --- Fig. 17, 18, 19 ---------------------------------------------------------------------

def _settled_window(runs):
    """After the transient (0.4 s after the impulse) to the end of the run [s]."""
    return _impulse_time(runs[0]) + 0.4, float(runs[0].data["time"][-1])


def _settled_limits(runs, window):
    """y-limits [um] holding every run over ``window`` and the whole band, room for a legend."""
    lo, hi = _zoom_limits(runs, window, pad=0.05)
    band = CONVERGENCE_BAND * _UM
    lo, hi = min(lo, -1.3 * band), max(hi, 1.3 * band)
    return lo, hi + 0.45 * (hi - lo)


def _spread(ax, runs, color, scale, window=None):
    """Each run thin, their min-max envelope shaded, the median bold."""
    t = runs[0].data["time"]
    z = np.array([r.data["z"] for r in runs]) * scale
    m = slice(None) if window is None else (t >= window[0] - 0.05) & (t <= window[1] + 0.05)
    ax.fill_between(t[m], z[:, m].min(axis=0), z[:, m].max(axis=0), color=color, alpha=0.2,
                    lw=0, label=f"min-max of {len(runs)} runs")
    for zi in z:
        ax.plot(t[m], zi[m], color=color, lw=0.5, alpha=0.6)
    ax.plot(t[m], np.median(z[:, m], axis=0), color=color, lw=1.6, label="median")


def _settling(ax, runs, color):
    """Mark where each run enters |z| < band for good; return the convergence times [s]."""
    times = [convergence_time(r.data["time"], r.data["z"], _impulse_time(r)) for r in runs]
    settled = [_impulse_time(r) + c for r, c in zip(runs, times) if not math.isnan(c)]
    if settled:
        ax.plot(settled, [CONVERGENCE_BAND * _UM] * len(settled), ls="none", marker="v",
                color="black", mfc=color, ms=8, zorder=5,
                label=f"enters the band for good ({len(settled)} of {len(runs)})")
    return times


def _band_and_window(ax):
    _band(ax, _UM)
    for edge in RMSE_WINDOW:
        ax.axvline(edge, color="0.4", lw=0.8, ls=":")
    ax.text(np.mean(RMSE_WINDOW), 0.02, "RMSE window", transform=ax.get_xaxis_transform(),
            ha="center", fontsize=8, color="0.3")


def _experiment_zoom(ax, runs, color, ylim):
    window = _settled_window(runs)
    _band_and_window(ax)
    _spread(ax, runs, color, _UM, window)
    times = _settling(ax, runs, color)
    never = sum(math.isnan(c) for c in times)
    ax.set_xlim(*window)
    ax.set_ylim(*ylim)
    _grid(ax, "zoom", "z [um]")
    ax.set_title(f"zoom after the transient: never settle in {never} of {len(runs)} runs "
                 f"(grey: |z| < {_BAND} m)", fontsize=9)
    ax.legend(fontsize=8, loc="upper right", ncol=2)


def _experiment(result):
    figs = []
    keys = ("proposed", "conventional")
    all_runs = [r for k in keys for r in result.of_case(k)]
    ylim = _settled_limits(all_runs, _settled_window(all_runs))   # same in Fig. 17, 18, 19
    for fig_no, key in ((17, "proposed"), (18, "conventional")):
        runs, color = result.of_case(key), _COLORS[key]
        m = result.metrics[key]
        fig = plt.figure(figsize=(13, 8))
        spec = fig.add_gridspec(2, 2, width_ratios=[1.25, 1], hspace=0.3, wspace=0.2, top=0.9,
                                bottom=0.07)
        ax = fig.add_subplot(spec[0, 0])
        _spread(ax, runs, color, _MM)
        ax.axvspan(*_settled_window(runs), color="0.95", zorder=0)
        ax.set_xlim(0.8, 5.0)
        _grid(ax, "z", "z [mm]", xlabel="")
        ax.legend(fontsize=8, loc="lower right")
        ax.set_title("z of every run; shaded: zoomed below", fontsize=9)
        _experiment_zoom(fig.add_subplot(spec[1, 0]), runs, color, ylim)
        _stacked_valve_lanes(fig.add_subplot(spec[:, 1]), runs, color)
        fig.suptitle(f"Fig. {fig_no}: {runs[0].case.label}, {len(runs)} noisy runs (Kalman on): "
                     f"mean RMSE {m['rmse_mean'] * _UM:.1f} um, never settle {m['none']}")
        figs.append((f"fig{fig_no}_experiment_{key}.png", fig))

    best = [result.of_case(k)[result.metrics[k]["best_run"] - 1] for k in keys]
    fig = plt.figure(figsize=(13, 8))
    spec = fig.add_gridspec(1, 2, width_ratios=[1.25, 1], wspace=0.2, top=0.9, bottom=0.07)
    left = spec[0].subgridspec(2, 1, hspace=0.3)
    window = _settled_window(best)
    _z_full(fig.add_subplot(left[0]), best, _STYLES, zoom=window)
    axz = fig.add_subplot(left[1])
    _band_and_window(axz)
    for run in best:
        d = run.data
        c = convergence_time(d["time"], d["z"], _impulse_time(run))
        conv = "never settles" if math.isnan(c) else f"settles after {c:.3g} s"
        axz.plot(d["time"], d["z"] * _UM, **_STYLES[run.case.key],
                 label=f"{run.case.key} run {run.run}: RMSE {rmse(d['time'], d['z']) * _UM:.1f}"
                       f" um, {conv}")
    _settling(axz, best, "white")
    axz.set_xlim(*window)
    axz.set_ylim(*ylim)
    _grid(axz, "zoom", "z [um]")
    axz.set_title(f"zoom after the transient (grey: |z| < {_BAND} m)", fontsize=9)
    axz.legend(fontsize=8, loc="upper right")
    _valve_lanes(fig, spec[1].subgridspec(2, 1, hspace=0.12), best,
                 [f"{r.case.label}, run {r.run}" for r in best],
                 [_COLORS[r.case.key] for r in best], [r.case.key for r in best])
    fig.suptitle("Fig. 19: best run of each method (smallest RMSE over 2-4 s of its "
                 f"{len(result.of_case(keys[0]))} runs)")
    figs.append(("fig19_experiment_best.png", fig))
    return figs


_BUILD = {"pulse": _pulse, "single-rate": _single_rate, "impulse": _impulse, "kalman": _kalman,
          "experiment": _experiment}


def build(result):
    """The figures of a scenario, not yet saved.

    Parameters
    ----------
    result : ScenarioResult
        Runs of one scenario with their metrics (as :func:`cosim.paper.claims.evaluate` gives).

    Returns
    -------
    list of (str, matplotlib.figure.Figure)
        File name and figure, in the paper's order; close them (or use :func:`draw`).
    """
    name = result.scenario.name
    if name not in _BUILD:
        raise ValueError(f"scenario {name!r} has no figures; known: {', '.join(_BUILD)}")
    return _BUILD[name](result)


def draw(result, folder):
    """Draw the figures of a scenario into ``folder`` as PNGs.

    Parameters
    ----------
    result : ScenarioResult
    folder : path-like
        Existing folder the PNGs are written into.

    Returns
    -------
    list of pathlib.Path
        The PNGs written.
    """
    return [save_figure(fig, folder, name) for name, fig in build(result)]
