"""The report's texts of numbers, intervals and study cells, shared by its sections."""

from __future__ import annotations

import math

__all__ = ["VERDICT", "num", "interval_text", "share_text", "mean_text", "cell_labels",
           "params_short"]

#: A claim's verdict (its ``holds``) in the claims table's words.
VERDICT = {True: "holds", False: "does not hold", None: "(reported)"}


def num(x, digits=3):
    """``x`` with ``digits`` significant digits; "none" for None or NaN."""
    return "none" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def interval_text(d, scale=1.0, digits=3):
    """A paired difference as ``+mean [low, high]`` times ``scale`` (e.g. 1e6: m to um).

    Says so when there is no interval (fewer than 2 seeds) or when every seed gives the
    same difference (deterministic).
    """
    if d is None or d.get("mean") is None:
        return "no data"
    mean = f"{d['mean'] * scale:+.{digits}g}"
    if d.get("deterministic"):
        return f"{mean} (every one of {d['n']} seeds)"
    if d.get("ci_low") is None:
        return f"{mean} (n = {d['n']}, no interval)"
    return f"{mean} [{d['ci_low'] * scale:.{digits}g}, {d['ci_high'] * scale:.{digits}g}]"


def share_text(s):
    """A share [0, 1] with its interval, ``0.85 [0.64, 0.95]``; "no runs" without any."""
    if s is None or not s.get("n"):
        return "no runs"
    return f"{s['mean']:.2f} [{s['ci_low']:.2f}, {s['ci_high']:.2f}]"


def cell_labels(summary):
    """``label(cell) -> str``: only where a cell departs from the base settings.

    The base value of a parameter is the one the sub-grids that do not vary it
    fix it at; a cell at the base values of every parameter is "the base settings".
    """
    base = {}
    for grid in summary.get("subgrids") or []:
        for name, value in (grid.get("fixed") or {}).items():
            base.setdefault(name, value)

    def label(cell):
        if not base:
            return params_short(cell["params"])
        moved = {k: v for k, v in cell["params"].items() if k not in base or base[k] != v}
        return params_short(moved) if moved else "the base settings"
    return label


def params_short(params):
    """``{name: value}`` as ``name = value, ...``; "(base scenario)" when empty."""
    return ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                     for k, v in params.items()) or "(base scenario)"


def mean_text(d, scale=1.0, digits=3):
    """A mean with its interval, ``mean [low, high]`` times ``scale``; "-" without data."""
    if not d or d.get("mean") is None:
        return "-"
    if d.get("ci_low") is None:
        return f"{d['mean'] * scale:.{digits}g}"
    return (f"{d['mean'] * scale:.{digits}g} [{d['ci_low'] * scale:.{digits}g}, "
            f"{d['ci_high'] * scale:.{digits}g}]")
