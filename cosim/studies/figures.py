"""Figures of a study: metrics against a parameter with interval bands, and a verdict map.

Drawn from the per-cell statistics of :mod:`cosim.studies.cell_stats` (one
:func:`~cosim.studies.cell_stats.summarize_cell` dict per grid cell), in the style of
:mod:`cosim.paper.figures`: the same colours and line styles per method, units on
every axis, and a ``label`` on each axes (the metric's name, ``"difference
rmse"``, ``"verdict map"``) that the tests use to find them.

- :func:`line_figure`: for a one-parameter sub-grid, one panel per metric (the
  mean of each method, its confidence interval as a band) and a last panel
  with the paired RMSE difference proposed - conventional, its band and the
  zero line.
- :func:`verdict_map`: for a two-parameter grid, each cell coloured by where
  the proposed method is significantly better, worse or neither (from the
  paired RMSE interval), with the mean difference written in.

Parameters with non-numeric values (or a mix), such as the plant model axis
``plant`` (``"linear"``, ``"nonlinear"``) or a Boolean, are placed at equal
spacing and labelled with their values; there each method's means are points
with their interval as a vertical bar (a line between two plant models would
suggest values in between), the methods side by side around each category.
"""

from __future__ import annotations

import math
import numbers
import textwrap

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from controller_fmu.variables import VARIABLES as CONTROLLER_VARIABLES  # noqa: E402
from cosim.paper.figures import _COLORS, _STYLES, save_figure  # noqa: E402
from plant_fmu.variables import LINEAR_VARIABLES, NONLINEAR_VARIABLES  # noqa: E402

from .cell_stats import CONVENTIONAL_CASE, PROPOSED_CASE  # noqa: E402

__all__ = ["line_figure", "verdict_map", "save", "parameter_label", "METRIC_AXES",
           "VERDICT_CODES", "VERDICT_COLORS"]

#: Per metric: axis label (with its unit) and the factor from SI to that unit.
METRIC_AXES = {"rmse": ("RMSE of z, 2-4 s [um]", 1e6),
               "convergence_time": ("convergence time, runs that settle [s]", 1.0),
               "settles": ("share of runs that settle [-]", 1.0),
               "switches": ("valve switches per run [-]", 1.0),
               "tail_switches": ("valve switches after 3 s per run [-]", 1.0),
               "peak": ("peak |z| [mm]", 1e3)}
#: Value of each verdict in the map's image (NaN: no verdict).
VERDICT_CODES = {"better": 0, "neither": 1, "worse": 2, "deterministic": 3}
VERDICT_COLORS = ("tab:green", "0.85", "tab:red", "tab:purple")
#: Units of the derived study parameters (not FMU variables).
_DERIVED_UNITS = {"plant.noise_scale": "1"}
#: Axis labels of the study parameters that are not numbers with a unit.
_LABELS = {"plant": "plant model"}


def parameter_label(name):
    """Axis label of a study parameter with its unit, e.g. ``"plant.L [s]"``.

    Parameters
    ----------
    name : str
        ``"plant.NAME"`` or ``"controller.NAME"`` (an FMU parameter, of either
        plant model), a derived study parameter such as ``"plant.noise_scale"``,
        or ``"plant"`` (the plant model axis).

    Returns
    -------
    str
        The name with the unit from the FMU's variable table in brackets
        (``[-]`` for dimensionless, none if the unit is unknown);
        ``"plant model"`` for the plant axis.
    """
    if name in _LABELS:
        return _LABELS[name]
    unit = _DERIVED_UNITS.get(name)
    if unit is None:
        role, _, var = name.partition(".")
        unit = _fmu_units(role).get(var)
    if unit is None:
        return name
    return f"{name} [{'-' if unit == '1' else unit}]"


def _fmu_units(role):
    # Both plant models' variables (the shared ones are one definition).
    variables = {"plant": NONLINEAR_VARIABLES + LINEAR_VARIABLES,
                 "controller": CONTROLLER_VARIABLES}.get(role, ())
    return {v.name: v.unit for v in variables}


def _positions(values):
    """x positions of a parameter's values and, for categorical values, their tick labels."""
    numeric = all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in values)
    if numeric:
        return np.array(values, dtype=float), None
    return np.arange(len(values), dtype=float), [_tick(v) for v in values]


def _stat_arrays(stats_list, scale):
    """mean, low, high [scaled] of a list of statistics; None becomes NaN."""
    def get(key):
        return np.array([np.nan if s is None or s.get(key) is None else s[key] * scale
                         for s in stats_list], dtype=float)
    return get("mean"), get("ci_low"), get("ci_high")


def _band(ax, x, mean, low, high, label, style):
    color = style.get("color", "black")
    ax.plot(x, mean, marker="o", ms=4, label=label, **style)
    ok = ~np.isnan(low)
    if ok.any():
        ax.fill_between(x, np.where(ok, low, np.nan), np.where(ok, high, np.nan), color=color,
                        alpha=0.2, lw=0)


#: Horizontal offset between the methods' points at a categorical value [category widths].
_DODGE = 0.12


def _points(ax, x, mean, low, high, label, style):
    """Means as points and intervals as vertical bars: the band of a categorical axis."""
    color = style.get("color", "black")
    ax.plot(x, mean, marker="o", ms=5, linestyle="none", label=label, color=color)
    ok = ~np.isnan(low)
    if ok.any():
        ax.vlines(x[ok], low[ok], high[ok], color=color, lw=2, alpha=0.6,
                  label=f"_{label} interval")


def _tick(value):
    return f"{value:g}" if isinstance(value, float) else str(value)


def _fixed_text(fixed, width=110):
    """The fixed parameters, wrapped to lines that fit a figure's title."""
    return textwrap.fill(", ".join(f"{k} = {_tick(v)}" for k, v in fixed.items()), width)


def line_figure(cells, parameter, methods, metrics, confidence=0.95, title=None, fixed=None):
    """Each metric against one parameter, with interval bands per method.

    Parameters
    ----------
    cells : sequence of dict
        :func:`cosim.studies.cell_stats.summarize_cell` results of a one-parameter
        sub-grid, in the order to draw (by the parameter's value).
    parameter : str
        The varied parameter (a key of each cell's ``params``).
    methods : sequence of str
        Methods to draw.
    metrics : sequence of str
        Metrics to draw, one panel each (of :data:`METRIC_AXES`).
    confidence : float
        Coverage of the intervals, for the labels.
    title : str, optional
    fixed : dict, optional
        Parameters held fixed in this sub-grid, named in the title.

    Returns
    -------
    matplotlib.figure.Figure
        Panels labelled by metric name, and ``"difference rmse"`` (the paired
        RMSE difference proposed - conventional [um], band and zero line) when
        both methods are present.
    """
    values = [c["params"][parameter] for c in cells]
    x, ticks = _positions(values)
    draw = _band if ticks is None else _points
    with_diff = PROPOSED_CASE in methods and CONVENTIONAL_CASE in methods
    panels = list(metrics) + (["difference rmse"] if with_diff else [])
    ncols = 2 if len(panels) > 1 else 1
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.2 * ncols, 3.4 * nrows + 0.8),
                             squeeze=False)
    pct = f"{confidence:.0%}"
    for ax, panel in zip(axes.flat, panels):
        ax.set_label(panel)
        ax.grid(True, alpha=0.3)
        if panel == "difference rmse":
            mean, low, high = _stat_arrays([(c["difference"] or {}).get("rmse") for c in cells],
                                           1e6)
            ax.axhline(0, color="black", lw=0.8, label="no difference")
            draw(ax, x, mean, low, high, f"proposed - conventional, {pct} paired interval",
                 {"color": "tab:purple"})
            ax.set_ylabel("RMSE difference, proposed - conventional [um]", fontsize=8)
            ax.set_title("below 0: the proposed method has the smaller RMSE", fontsize=9)
        else:
            label, scale = METRIC_AXES[panel]
            for j, m in enumerate(methods):
                stats_list = [c["methods"][m]["metrics"].get(panel) for c in cells]
                mean, low, high = _stat_arrays(stats_list, scale)
                # Side by side at a category, so that equal intervals do not hide each other.
                at = x if ticks is None else x + _DODGE * (j - (len(methods) - 1) / 2)
                draw(ax, at, mean, low, high, m, _STYLES.get(m, {"color": _COLORS.get(m)}))
            ax.set_ylabel(label, fontsize=8)
            kind = "Wilson" if panel == "settles" else "Student t"
            ax.set_title(f"mean and {pct} interval ({kind})", fontsize=9)
        ax.set_xlabel(parameter_label(parameter))
        if ticks is not None:
            ax.set_xticks(x, ticks)
            ax.set_xlim(x[0] - 0.5, x[-1] + 0.5)
        elif all(isinstance(v, numbers.Integral) for v in values):
            # Integer parameters are choices (an interpretation, a horizon): tick each one.
            ax.set_xticks(x, [str(v) for v in values])
        ax.legend(fontsize=7, loc="best")
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
        ax.set_label("unused")
    heading = title or f"metrics against {parameter}"
    if fixed:
        heading += f"\n(fixed: {_fixed_text(fixed)})"
    fig.suptitle(heading, fontsize=10)
    fig.tight_layout()
    return fig


def verdict_map(cells, parameters, confidence=0.95, title=None, fixed=None):
    """Where the proposed method is significantly better, worse or neither, over two parameters.

    Parameters
    ----------
    cells : sequence of dict
        :func:`cosim.studies.cell_stats.summarize_cell` results of a two-parameter grid.
    parameters : (str, str)
        The parameters on the x and y axes.
    confidence : float
        Coverage of the paired interval, for the labels.
    title : str, optional
    fixed : dict, optional
        Parameters held fixed, named in the title.

    Returns
    -------
    matplotlib.figure.Figure
        One axes labelled ``"verdict map"``: an image whose pixel ``[j, i]`` is
        :data:`VERDICT_CODES` of the cell with the i-th x value and the j-th y
        value (NaN: no such cell or no verdict), the mean paired RMSE difference
        [um] written in each cell.
    """
    px, py = parameters
    xs = list(dict.fromkeys(c["params"][px] for c in cells))
    ys = list(dict.fromkeys(c["params"][py] for c in cells))
    xs, ys = _sorted(xs), _sorted(ys)
    image = np.full((len(ys), len(xs)), np.nan)
    fig, ax = plt.subplots(figsize=(1.3 * len(xs) + 3.5, 0.9 * len(ys) + 2.6))
    ax.set_label("verdict map")
    for c in cells:
        i, j = xs.index(c["params"][px]), ys.index(c["params"][py])
        if c.get("verdict") in VERDICT_CODES:
            image[j, i] = VERDICT_CODES[c["verdict"]]
        d = (c.get("difference") or {}).get("rmse")
        text = "n/a" if d is None or d["mean"] is None else f"{d['mean'] * 1e6:+.2g}"
        ax.text(i, j, text, ha="center", va="center", fontsize=8)
    ax.imshow(image, cmap=ListedColormap(VERDICT_COLORS), vmin=-0.5,
              vmax=len(VERDICT_COLORS) - 0.5, origin="lower", aspect="auto")
    ax.set_xticks(range(len(xs)), [_tick(v) for v in xs])
    ax.set_yticks(range(len(ys)), [_tick(v) for v in ys])
    ax.set_xlabel(parameter_label(px))
    ax.set_ylabel(parameter_label(py))
    pct = f"{confidence:.0%}"
    ax.legend(handles=[Patch(color=col, label=name) for name, col in
                       zip(VERDICT_CODES, VERDICT_COLORS)], fontsize=8,
              loc="upper left", bbox_to_anchor=(1.01, 1.0), title="proposed is")
    heading = title or f"proposed vs conventional over {px} and {py}"
    heading += (f"\nRMSE: {pct} paired interval of proposed - conventional; numbers: its mean "
                "[um]; deterministic: the same difference on every seed")
    if fixed:
        heading += f"\n(fixed: {_fixed_text(fixed, 80)})"
    ax.set_title(heading, fontsize=8)
    fig.tight_layout()
    return fig


def _sorted(values):
    numeric = all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in values)
    return sorted(values) if numeric else values


def save(fig, folder, name):
    """Write ``fig`` as ``folder/name`` (PNG, atomically, no timestamp) and close it.

    Returns
    -------
    pathlib.Path
    """
    return save_figure(fig, folder, name)
