"""The paper's figures, one PNG each, named after the figure.

Axes carry units, legends say which method; the ten-run figures overlay the
runs as the paper does. PNGs are written without a timestamp or version tag,
so the same results give the same files.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["draw"]

_MM = 1e3          # m -> mm
_FLOW = 1e4        # kg/s -> 1e-4 kg/s


def _save(fig, folder, name):
    path = Path(folder) / name
    part = path.with_name(path.name + ".part.png")
    fig.savefig(part, dpi=110, metadata={"Software": None})
    plt.close(fig)
    os.replace(part, path)
    return path


def _z_axes(ax):
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("displacement z [mm]")
    ax.grid(True, alpha=0.3)


def _u_axes(ax):
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("flow command u [1e-4 kg/s]")
    ax.grid(True, alpha=0.3)


def _pulse(result, folder):
    paths = []
    top = max(np.abs(r.data["z"]).max() for r in result.runs) * _MM * 1.1
    for run, fig_no in zip(result.runs, ("06", "07")):
        d = run.data
        fig, (ax, axu) = plt.subplots(2, 1, figsize=(7, 5), sharex=True,
                                      gridspec_kw={"height_ratios": [3, 1]})
        ax.plot(d["time"], d["z"] * _MM, label=f"z, {run.case.label}")
        ax.set_ylim(-0.15 * top, top)          # same scale in Fig. 6 and 7, for comparison
        ax.set_title(f"Fig. {int(fig_no)}: response to one G1+ pulse ({run.case.label})")
        _z_axes(ax)
        ax.set_xlabel("")
        ax.legend(loc="upper right")
        axu.step(d["time"], np.nan_to_num(d["u"]) * _FLOW, where="post", label="u (command)")
        axu.step(d["time"], d["u_act"] * _FLOW, where="post", label="u_act (after L)")
        _u_axes(axu)
        axu.legend(loc="upper right", fontsize=8)
        ax.set_xlim(0, d["time"][-1])
        axu.set_xlim(0, d["time"][-1])
        fig.tight_layout()
        key = run.case.key.replace("pulse_", "")
        paths.append(_save(fig, folder, f"fig{fig_no}_pulse_{key}.png"))
    return paths


def _response_figure(title, runs, styles=None, xlim=(0.8, 5.0)):
    fig, (ax, axu) = plt.subplots(1, 2, figsize=(12, 4.5))
    for i, run in enumerate(runs):
        d = run.data
        style = (styles or {}).get(run.case.key, {})
        ax.plot(d["time"], d["z"] * _MM, label=run.case.label, **style)
        axu.step(d["time"][:-1], d["u"][:-1] * _FLOW, where="post", label=run.case.label,
                 alpha=0.8, **style)
    for a in (ax, axu):
        a.set_xlim(*xlim)
    _z_axes(ax)
    _u_axes(axu)
    ax.legend(fontsize=8)
    axu.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _single_rate(result, folder):
    paths = []
    for fig_no, period in (("08", "5ms"), ("09", "20ms")):
        runs = [r for r in result.runs if f"_{period}_" in r.case.key]
        fig = _response_figure(
            f"Fig. {int(fig_no)}: conventional law, T_u = T_y = {period[:-2]} ms",
            runs, {runs[1].case.key: {"linestyle": "--"}})
        paths.append(_save(fig, folder, f"fig{fig_no}_single_rate_{period}.png"))
    return paths


def _impulse(result, folder):
    styles = {"proposed": {"color": "tab:blue"},
              "conventional": {"color": "tab:red", "linestyle": "--"},
              "exact": {"color": "tab:green", "linestyle": ":"}}
    fig = _response_figure("Fig. 13: impulse disturbance at 1 s", result.runs, styles)
    return [_save(fig, folder, "fig13_impulse.png")]


def _kalman(result, folder):
    d = result.runs[0].data
    ratio = result.runs[0].case.schedule.ratio
    at = np.arange(len(d["time"])) % ratio == 0
    units = {"z": ("z [mm]", _MM), "dz": ("dz [mm/s]", _MM), "p_a": ("p_a [Pa]", 1.0),
             "p_b": ("p_b [Pa]", 1.0)}
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for ax, (name, (label, k)) in zip(axes.flat, units.items()):
        t = d["time"][at]
        ax.plot(t, d[f"{name}_meas"][at] * k, color="tab:blue", lw=0.8, label="measured")
        ax.plot(t, d[f"{name}_hat"][at] * k, color="tab:red", ls="--", label="estimated (Kalman)")
        ax.plot(d["time"], d[name] * k, color="black", lw=0.8, alpha=0.7, label="true")
        ax.set_ylabel(label)
        ax.set_xlim(0.5, 2.5)
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time t [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Fig. 16: measured, estimated and true states (noise on, impulse at 1 s)")
    fig.tight_layout()
    return [_save(fig, folder, "fig16_kalman.png")]


def _experiment(result, folder):
    paths = []
    for fig_no, key, color in (("17", "proposed", "tab:blue"), ("18", "conventional", "tab:red")):
        runs = result.of_case(key)
        fig, (ax, axu) = plt.subplots(1, 2, figsize=(12, 4.5))
        for r in runs:
            ax.plot(r.data["time"], r.data["z"] * _MM, color=color, alpha=0.35, lw=0.8)
            axu.step(r.data["time"][:-1], r.data["u"][:-1] * _FLOW, where="post", color=color,
                     alpha=0.25, lw=0.8)
        ax.plot([], [], color=color, label=f"{runs[0].case.label}, {len(runs)} runs")
        for band in (-0.1, 0.1):
            ax.axhline(band, color="gray", lw=0.6, ls=":")
        ax.set_xlim(0.8, 5.0)
        axu.set_xlim(0.8, 5.0)
        _z_axes(ax)
        _u_axes(axu)
        ax.legend(fontsize=8)
        fig.suptitle(f"Fig. {fig_no}: {key} method, 10 noisy runs (Kalman on); dotted: "
                     "|z| = 1e-4 m")
        fig.tight_layout()
        paths.append(_save(fig, folder, f"fig{fig_no}_experiment_{key}.png"))
    best = [result.of_case(k)[result.metrics[k]["best_run"] - 1] for k in ("proposed", "conventional")]
    fig = _response_figure("Fig. 19: best run of each method (smallest RMSE)", best,
                           {"conventional": {"color": "tab:red", "linestyle": "--"},
                            "proposed": {"color": "tab:blue"}})
    paths.append(_save(fig, folder, "fig19_experiment_best.png"))
    return paths


_DRAW = {"pulse": _pulse, "single-rate": _single_rate, "impulse": _impulse, "kalman": _kalman,
         "experiment": _experiment}


def draw(result, folder):
    """Draw the figures of a scenario into ``folder``; return their paths."""
    return _DRAW[result.scenario.name](result, folder)
