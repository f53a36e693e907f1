"""The report's "Robustness" section: every study of ``cosim sweep``, cell by cell.

Renders each ``out/studies/NAME/summary.json``: per grid cell, whether the
paper's conclusions of Tab. 1 and 2 hold or flip, with the paired intervals.
"""

from __future__ import annotations

import json
from pathlib import Path

from cosim.layout import STUDIES, SUMMARY, SUMMARY_MD

from .text import CONCLUSION, HOLM, cell_labels, interval_text, row, share_text, tab12_counts

# The studies' statistics (scipy.stats) are imported by the functions that judge a
# study: a report of scenarios alone (cosim run) needs none.

__all__ = ["section"]


def _study_lines(folder, summary):
    """One study's part of the Robustness section, from its ``summary.json``."""
    from cosim.studies.cell_stats import conclusions, survival
    from cosim.studies.summary import disturbance_text
    s = summary["study"]
    cells = summary["cells"]
    pct = f"{s['confidence']:.0%}"
    seeds = s["seeds"]["count"]
    build = f", {s['build']} build" if s.get("build") else ""
    lines = [f"### Study `{s['name']}`", "",
             f"Base scenario `{s['scenario']}`; {len(cells)} grid cells over "
             f"{', '.join(f'`{p}`' for p in s['parameters']) or 'no parameter'}; {seeds} seeds "
             f"per cell and method; {disturbance_text(s)}; engine {s['engine']}{build}; "
             f"{summary['runs']['total']} runs, "
             f"{summary['runs']['failed']} failed. Every cell's intervals: "
             f"[`{STUDIES}/{folder}/{SUMMARY_MD}`]({STUDIES}/{folder}/{SUMMARY_MD}).", ""]
    if not cells or cells[0].get("difference") is None:
        return lines + ["No comparison: the study does not run both the proposed and the "
                        "conventional method.", ""]
    verdicts = [conclusions(c) for c in cells]
    label = cell_labels(summary)
    counted = tab12_counts(summary, label)
    if survival(cells) is not None:
        counted[-1] = counted[-1][:-1] + ' (column "Tab. 1, Holm").'
    lines += counted
    lines += ["", f"| cell | parameters | RMSE proposed - conventional [um], {pct} | Tab. 1 | "
              f"Tab. 1, Holm | settle share proposed / conventional, {pct} | difference | "
              "Tab. 2 | failed |",
              "|---|---|---|---|---|---|---|---|---|"]
    for c, v in zip(cells, verdicts):
        d = c["difference"]
        share = " / ".join(share_text(c["methods"][m]["metrics"].get("settles"))
                           for m in ("proposed", "conventional"))
        adj = c.get("adjusted")
        holm_text = (f"{HOLM[adj['verdict']]} (p = {adj['p_adjusted']:.2g})"
                     if adj and adj.get("p_adjusted") is not None
                     else HOLM[adj["verdict"]] if adj else "-")
        lines.append(row([str(c["cell"]), label(c), interval_text(d["rmse"], 1e6),
                          CONCLUSION[v["rmse"]], holm_text, share,
                          interval_text(d["settles"], 1.0, 2), CONCLUSION[v["settles"]],
                          str(c["failed"])]))
    return lines + [""]


def section(out, metrics=None):
    """The report's "Robustness" section from every ``out/studies/*/summary.json``.

    Parameters
    ----------
    out : path-like
        The report's folder; studies are read from ``out/studies/NAME/summary.json``.
    metrics : dict, optional
        Not read (every section takes the report's scenarios; this one reads studies).

    Returns
    -------
    str or None
        Markdown: per study, where the paper's conclusions (Tab. 1: the proposed
        method has the smaller RMSE; Tab. 2: fewer of its runs never settle)
        hold and where they flip, per grid cell with the paired intervals; None
        if there is no study.
    """
    paths = sorted(Path(out).glob(f"{STUDIES}/*/{SUMMARY}"))
    if not paths:
        return None
    parts = ["## Robustness", "",
             "The studies of `cosim sweep` run both methods over grids of plant, controller "
             "and interpretation parameters, with the same noise seeds for both. Per grid "
             "cell, each of the paper's conclusions is judged on the paired confidence "
             "interval of proposed - conventional over the same seeds (RMSE: Student t on "
             "the per-seed differences; settle share: Newcombe's score interval for paired "
             "shares): it **holds** where the interval excludes 0 on the paper's side, it "
             "**flips** where it excludes 0 on the other side, and it is not resolved where "
             "the interval holds 0. Each settle share carries its Wilson interval. Unless a "
             "study says otherwise, every seed draws its own impulse (J within +-20 % of the "
             "paper's 0.757 N s, its time uniform over one 20 ms controller period), the same "
             "for both methods and every cell: the seeds sample the disturbance, not only the "
             "noise.", ""]
    for path in paths:
        folder = path.parent.name
        try:
            summary = json.loads(path.read_text(encoding="utf-8"))
            parts += _study_lines(folder, summary)
        except (ValueError, KeyError, TypeError) as exc:
            parts += [f"### Study `{folder}`", "",
                      f"`{STUDIES}/{folder}/{SUMMARY}` cannot be read ({type(exc).__name__}: "
                      f"{exc}); run the study again.", ""]
    return "\n".join(parts)

