"""The report's texts of numbers, intervals, table rows and study cells, shared by its sections."""

from __future__ import annotations

import math

__all__ = ["VERDICT", "CONCLUSION", "HOLM", "row", "num", "interval_text", "share_text",
           "mean_text", "cell_labels", "params_short", "tab12_header", "tab12_row", "tab12_counts"]

#: A claim's verdict (its ``holds``) in the claims table's words.
VERDICT = {True: "holds", False: "does not hold", None: "(reported)"}
#: A study cell's conclusion (cosim.studies.cell_stats.conclusions) in the tables' words.
CONCLUSION = {"holds": "holds", "flips": "**flips**", "not resolved": "not resolved",
              "no difference": "no difference",
              "deterministic": "deterministic (every seed)",
              "no interval": "no interval (n < 2)", "no data": "no data"}
#: The Holm-adjusted verdict (of the proposed method's RMSE) in the Tab. 1 column's words.
HOLM = {verdict: CONCLUSION[word] for verdict, word in (
    ("better", "holds"), ("worse", "flips"), ("neither", "not resolved"),
    ("deterministic", "deterministic"))}


def row(cells):
    """A Markdown table row of ``cells`` (each as ``str``), their ``|`` escaped."""
    return "| " + " | ".join(str(x).replace("|", "\\|") for x in cells) + " |"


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


def tab12_header(first="impulse"):
    """The header of a Tab. 1, 2 table of study cells (:func:`tab12_row`), two lines."""
    return [f"| {first} | RMSE proposed [um] | RMSE conventional [um] | proposed - conventional "
            "[um] (Wilcoxon p) | Tab. 1, Holm | conv. time proposed [s] | conventional [s] | "
            "settle share proposed / conventional |", "|---|---|---|---|---|---|---|---|"]


def tab12_row(cell, first):
    """One study cell as a row of Tab. 1, 2: proposed against conventional over its seeds.

    Parameters
    ----------
    cell : dict
        A cell of a study's ``summary.json`` (both methods' metrics, their paired
        ``difference`` and the Holm-``adjusted`` verdict across the study's cells).
    first : str
        The row's first column (what the cell is).
    """
    p, k = (cell["methods"][m]["metrics"] for m in ("proposed", "conventional"))
    d = cell["difference"]["rmse"]
    adj = cell.get("adjusted") or {}
    wil = f" (p = {d['wilcoxon_p']:.2g})" if d.get("wilcoxon_p") is not None else ""
    cells = [first, mean_text(p["rmse"], 1e6), mean_text(k["rmse"], 1e6),
             interval_text(d, 1e6) + wil, HOLM.get(adj.get("verdict"), "-"),
             mean_text(p["convergence_time"]), mean_text(k["convergence_time"]),
             f"{share_text(p['settles'])} / {share_text(k['settles'])}"]
    return row(cells)


def tab12_counts(summary, label=None):
    """Where a study's cells keep the paper's Tab. 1 and Tab. 2, in words (list items).

    Per conclusion the cells where it holds, flips (named by ``label(cell)``) and is
    not resolved on the paired t interval; then how many Tab. 1 verdicts survive Holm's
    adjustment over the cells' Wilcoxon signed-rank p values.
    """
    from cosim.studies.cell_stats import conclusions, survival
    cells = summary["cells"]
    label = label or cell_labels(summary)
    verdicts = [conclusions(c) for c in cells]
    lines = []
    for key, what in (("rmse", "Tab. 1 (the proposed method has the smaller RMSE)"),
                      ("settles", "Tab. 2 (fewer of its runs never settle)")):
        counts = {v: sum(c[key] == v for c in verdicts) for v in CONCLUSION}
        flips = [c for c, v in zip(cells, verdicts) if v[key] == "flips"]
        where = "; ".join(label(c) for c in flips)
        lines.append(f"- {what}: holds in {counts['holds']} of {len(cells)} cells, flips in "
                     f"{counts['flips']}" + (f" ({where})" if where else "")
                     + f", not resolved in {counts['not resolved']}"
                     + "".join(f", {name} in {counts[name]}" for name in
                               ("no difference", "deterministic", "no interval", "no data")
                               if counts[name])
                     + ".")
    kept = survival(cells)
    if kept is not None:
        lines.append(f"- Judged together (Holm over the cells' Wilcoxon signed-rank p values, "
                     f"{kept['family']} cells tested, family-wise "
                     f"{1 - summary['study']['confidence']:.0%}): {kept['kept']} of the "
                     f"{kept['judged']} Tab. 1 verdicts of the t intervals survive.")
    return lines
