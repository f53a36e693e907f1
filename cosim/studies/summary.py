"""A study's summary: ``summary.md``, ``summary.json`` and its figures, from the result rows.

:func:`write_summary` writes into the study's folder (``out/studies/NAME/``):

- ``summary.md``: a short text saying where the proposed method wins and where
  it loses, how the intervals are computed, and one table per sub-grid: each
  cell's parameter values, per method the mean [confidence interval] of each
  metric, the paired difference proposed - conventional [interval], the
  verdict, the settle share [Wilson interval] and the failed runs;
- ``summary.json`` (below);
- ``runs.csv``: the rows the summary is made from, one per run
  (:mod:`cosim.studies.runs`), for comparisons of two studies seed for seed;
- a PNG per one-parameter sub-grid (metrics against the parameter, with
  bands; see :func:`cosim.studies.figures.line_figure`) and per two-parameter
  full grid (the verdict map, :func:`cosim.studies.figures.verdict_map`), named
  ``subgridNN_PARAMETERS.png`` after the sub-grid's number and parameters.

Every file is written to a ``.part`` file first and renamed (``os.replace``),
so a reader never sees half a file; ``summary.md`` is written last.

Sub-grids: those the study declares (``study.subgrids``: each with its
``parameters`` and ``cells``), else inferred: the cells are grouped by the set
of parameters they name; a group
whose cells form a full product over the parameters that vary in it is one
sub-grid; otherwise (one-at-a-time lines through a baseline, all cells naming
every parameter) the baseline is each parameter's most common value and each
sub-grid is a largest set of parameters that move off it together, with the
cells that stay on the baseline for every other parameter (the baseline cell
belongs to every line).

``summary.json`` (SI units: m, s; shares in [0, 1]; None as ``null``)::

    {"format": 1,
     "study": {"name", "scenario", "methods": [...], "parameters": [...],
               "metrics": [...],          # summarised: the study's, plus rmse and settles
               "seeds": {"count", "first", "last"}, "engine", "build", "confidence",
               "plant",                   # the study-level plant model (or null)
               "plant_models": [...]},    # the plant models of the cells
     "intervals": {"mean", "share", "convergence_time", "paired", "tests", "deterministic",
                   "verdict", "adjusted"},                               # in words
     "runs": {"total", "ok", "failed"},
     "cells": [                           # one per grid cell, by index
        {"cell": int, "params": {name: value},
         "failed": int,                   # failed runs of the cell, every method
         "methods": {method: {"runs", "ok", "failed",
                              "failure_messages": {message: count},
                              "metrics": {metric: STAT}}},
         "difference": {metric: PAIRED} or null,   # proposed - conventional
         "verdict": V | null, "verdict_note": str,
         "adjusted": {"verdict": V, "p_value", "p_adjusted", "family", "note"} or null,
         "conclusions": {"rmse": C, "settles": C}}],
     "subgrids": [{"parameters": [...], "fixed": {name: value}, "cells": [int, ...],
                   "product": bool, "figure": "file.png" or null}],
     "figures": ["file.png", ...]}

    STAT   = {"n", "mean", "ci_low", "ci_high", "sd", "interval", "note"}
             (settles adds "count", the runs that settle; convergence_time adds
             "of", the runs it was taken from: only runs that settle count in n)
    PAIRED = STAT + {"p_value", "unpaired", "deterministic", "below", "above", "ties",
             "sign_p", "wilcoxon_p", "rank_sum_below", "rank_sum_above"} (settles adds
             "discordant": seeds where only the proposed / only the conventional method
             settles)
    V      = "better" | "worse" | "neither" | "deterministic"
    C      = "holds" | "flips" | "not resolved" | "no difference" | "deterministic"
             | "no interval" | "no data"

The statistics are those of :mod:`cosim.studies.cell_stats` (see there for the
methods); ``conclusions`` is :func:`cosim.studies.cell_stats.conclusions`.

A categorical parameter, such as the plant model axis ``plant`` (``"linear"``,
``"nonlinear"``) or a Boolean, is a column of the tables like any other; its
cells keep the grid's order, and the figures place its values at equal
spacing.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import re
from collections import Counter
from pathlib import Path

from cosim.layout import SUMMARY, SUMMARY_MD
from plant_fmu.parameters import PLANT_DEFAULTS

from .runs import write_runs
from .metrics import METRICS
from .cell_stats import CONVENTIONAL_CASE, PROPOSED_CASE, conclusions, summarize, survival

__all__ = ["write_summary", "summary_data", "subgrids", "markdown", "disturbance_text", "INTERVALS"]

#: How each interval is computed, in words (copied into summary.json and summary.md).
INTERVALS = {
    "mean": "Student t interval on the per-seed values (rmse, peak, switches, tail_switches)",
    "share": "Wilson score interval (the share of runs that settle)",
    "convergence_time": "over the runs that settle only (a run that never settles has no "
                        "convergence time); Student t; read it with the settle share",
    "paired": "proposed - conventional over the seeds both have: Student t interval on the "
              "per-seed differences, paired t test p (for convergence_time the seeds where "
              "both settle); for settles the difference of the paired shares: Newcombe's "
              "hybrid score interval, McNemar's exact p",
    "tests": "beside the t test, per paired comparison: Wilcoxon's signed-rank test and the "
             "sign test (exact binomial), two-sided; they assume nothing about the shape of "
             "the per-seed differences, which are often bimodal (a run settles or stays one "
             "air pulse off)",
    "deterministic": "a comparison whose per-seed differences all coincide (the noise does "
                     "not move the outcome) is reported with its value and no interval: one "
                     "outcome, not a sampled spread",
    "verdict": "from the paired RMSE interval: better (entirely below 0), worse (entirely "
               "above 0), neither (holds 0, or fewer than 2 pairs), deterministic (the same "
               "nonzero difference on every seed)",
    "adjusted": "across the study's cells: Holm's step-down adjustment of the cells' "
                "Wilcoxon p values at 1 - confidence (family-wise error under any dependence "
                "between cells, which share their seeds; chosen over Benjamini-Hochberg "
                "because each cell's verdict is read as a claim of its own); deterministic "
                "cells are not tested",
}
_COLUMNS = {"rmse": ("RMSE [um]", 1e6), "convergence_time": ("convergence time [s]", 1.0),
            "settles": ("settle share", 1.0), "switches": ("valve switches", 1.0),
            "tail_switches": ("switches after 3 s", 1.0),
            "peak": ("peak \\|z\\| [mm]", 1e3)}


def _key(value):
    return json.dumps(value, sort_keys=True, default=str)


def _ordered_names(cells, parameters):
    names = list(parameters)
    for c in cells:
        names += [k for k in c if k not in names]
    return names


def _sort_cells(cells, idx, varying):
    def numeric(k):
        return all(isinstance(cells[i][k], numbers.Real) and not isinstance(cells[i][k], bool)
                   for i in idx)
    keys = [k for k in varying if numeric(k)]
    return sorted(idx, key=lambda i: tuple(cells[i][k] for k in keys))


def _grid(cells, keys, varying, idx):
    distinct = [len({_key(cells[i][k]) for i in idx}) for k in varying]
    combos = {tuple(_key(cells[i][k]) for k in varying) for i in idx}
    product = len(combos) == len(idx) == math.prod(distinct)
    fixed = {k: cells[idx[0]][k] for k in keys if k not in varying}
    return {"parameters": list(varying), "fixed": fixed,
            "cells": _sort_cells(cells, idx, varying), "product": product}


def subgrids(cells, parameters=()):
    """Split a study's grid into sub-grids (see the module docstring).

    Parameters
    ----------
    cells : sequence of dict
        The grid points, ``{parameter: value}``; index = cell.
    parameters : sequence of str
        The varied parameters in grid order (orders each sub-grid's parameters).

    Returns
    -------
    list of dict
        ``{"parameters": [varied names], "fixed": {name: value}, "cells":
        [cell indexes, by value], "product": bool}``, in the order of the cells.
    """
    names = _ordered_names(cells, parameters)
    groups = {}
    for i, c in enumerate(cells):
        groups.setdefault(tuple(k for k in names if k in c), []).append(i)
    out = []
    for keys, idx in groups.items():
        varying = [k for k in keys if len({_key(cells[i][k]) for i in idx}) > 1]
        whole = _grid(cells, keys, varying, idx)
        if whole["product"] or len(varying) <= 1:
            out.append(whole)
            continue
        base = {k: Counter(_key(cells[i][k]) for i in idx).most_common(1)[0][0]
                for k in varying}
        off = {i: frozenset(k for k in varying if _key(cells[i][k]) != base[k]) for i in idx}
        sets = list(dict.fromkeys(s for s in off.values() if s))
        for s in (s for s in sets if not any(s < t for t in sets)):
            members = [i for i in idx if off[i] <= s]
            sub = [k for k in varying if k in s]
            out.append(_grid(cells, keys, sub, members))
    return out


def _declared(params, grid):
    """A sub-grid the study declares (``parameters``, ``cells``), as :func:`subgrids` gives it."""
    varied = list(grid.parameters)
    idx = list(grid.cells)
    bad = [i for i in idx if not 0 <= i < len(params)]
    if bad:
        raise ValueError(f"sub-grid over {varied} names cell(s) {bad[:5]}; the grid has "
                         f"{len(params)} cells")
    keys = list(params[idx[0]]) if idx else []
    return _grid(params, keys, varied, idx) if idx else {
        "parameters": varied, "fixed": {}, "cells": [], "product": False}


def _attr(study, name, default):
    value = getattr(study, name, None)
    return default if value is None else value


def _plant_models(study, cells):
    """The plant models of the cells: their ``plant`` values, else the study's plant (or [])."""
    plant = _attr(study, "plant", None)
    models = [c["params"].get("plant", plant) for c in cells]
    return list(dict.fromkeys(m for m in models if m is not None))


def _seeds(study, rows):
    seeds = list(_attr(study, "seeds", ())) or sorted({r["seed"] for r in rows})
    return {"count": len(seeds), "first": seeds[0] if seeds else None,
            "last": seeds[-1] if seeds else None}


def summary_data(study, rows):
    """The content of ``summary.json`` (without figure names) for a study's rows.

    Parameters
    ----------
    study : cosim.studies.study.Study or alike
        Read: ``name``, ``scenario``, ``methods``, ``parameters``, ``cells``,
        ``seeds``, ``metrics``, ``engine``, ``build``, ``confidence`` (missing
        ones fall back to what the rows show, or 0.95).
    rows : iterable of dict
        The study's result rows.

    Returns
    -------
    dict
        See the module docstring; ``figure`` of each sub-grid is None here.
    """
    rows = list(rows)
    methods = list(_attr(study, "methods", ())) or list(dict.fromkeys(r["method"] for r in rows))
    metrics = list(_attr(study, "metrics", METRICS))
    confidence = float(_attr(study, "confidence", 0.95))
    grid = _attr(study, "cells", None)
    cells = summarize(rows, methods, metrics, confidence,
                      cells=None if grid is None else [dict(c) for c in grid])
    for c in cells:
        c["conclusions"] = conclusions(c)
    summarised = [m for m in METRICS if m in set(metrics) | {"rmse", "settles"}]
    params = [dict(c["params"]) for c in cells]
    declared = _attr(study, "subgrids", ()) if grid is not None else ()
    if declared:
        subs = [_declared(params, g) for g in declared]
    else:
        subs = subgrids(params, tuple(_attr(study, "parameters", ())))
    for s in subs:
        s["cells"] = [cells[k]["cell"] for k in s["cells"]]
        s["figure"] = None
    failed = sum(r["status"] == "failed" for r in rows)
    return {"format": 1,
            "study": {"name": str(_attr(study, "name", "study")),
                      "scenario": _attr(study, "scenario", None), "methods": methods,
                      "parameters": list(_attr(study, "parameters", ())),
                      "metrics": summarised, "seeds": _seeds(study, rows),
                      "engine": _attr(study, "engine", None), "build": _attr(study, "build", None),
                      "confidence": confidence, "plant": _attr(study, "plant", None),
                      "plant_models": _plant_models(study, cells),
                      "disturbance": _disturbance(study)},
            "intervals": dict(INTERVALS),
            "runs": {"total": len(rows), "ok": len(rows) - failed, "failed": failed},
            "cells": cells, "subgrids": subs, "figures": []}


# --- Markdown ------------------------------------------------------------------------------

def _num(x, digits=3):
    if x is None:
        return "-"
    if x == 0:
        return "0"
    return f"{x:.{digits}g}"


def _stat_text(s, scale=1.0, signed=False):
    """``mean [low, high]`` in the column's unit; says so when there is no interval."""
    if s is None or s.get("mean") is None:
        return "no data"
    mean = s["mean"] * scale
    text = f"{mean:+.3g}" if signed else _num(mean)
    if s.get("deterministic"):
        return f"{text} (every seed)"
    if s.get("ci_low") is None:
        return f"{text} (no interval)"
    return f"{text} [{_num(s['ci_low'] * scale)}, {_num(s['ci_high'] * scale)}]"


def _p_text(d):
    """``t / Wilcoxon / sign`` p values of a paired RMSE difference (``-``: none)."""
    return " / ".join(_num(d.get(k), 2) for k in ("p_value", "wilcoxon_p", "sign_p"))


def _value_text(v):
    if v is None:                   # the methods' base values differ: each keeps its own
        return "(per method)"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _owners(name):
    """The plant models that have the parameter ``name`` (all of them for other names)."""
    role, _, bare = name.partition(".")
    owners = [m for m, names in PLANT_DEFAULTS.items() if bare in names]
    return owners if role == "plant" and owners else list(PLANT_DEFAULTS)


def _fixed_text(data, sub):
    """A sub-grid's fixed values; one a plant model of its cells lacks says whose it is.

    Such a value is the cell's base value, which the runs of that plant model
    do not get (:meth:`cosim.studies.study.Study.run_parameters` drops it).
    """
    by_cell = {c["cell"]: c for c in data["cells"]}
    plant = data["study"].get("plant")
    models = {by_cell[i]["params"].get("plant", plant) for i in sub["cells"]} - {None}
    parts = []
    for k, v in sub["fixed"].items():
        owners = _owners(k)
        only = (f" ({' and '.join(owners)} plant only)"
                if models and not models <= set(owners) else "")
        parts.append(f"{k} = {_value_text(v)}{only}")
    return ", ".join(parts) or "(base scenario)"


def _method_cell(metric, stat):
    label, scale = _COLUMNS[metric]
    text = _stat_text(stat, scale)
    if metric == "settles" and stat and stat["n"]:
        text += f" ({stat['count']}/{stat['n']})"
    if metric == "convergence_time" and stat is not None:
        text += f" ({stat['n']} of {stat['of']} settle)"
    return text


def _table(data, sub):
    metrics = data["study"]["metrics"]
    varied = sub["parameters"]
    head = ["cell", *(f"`{p}`" for p in varied), "method", "runs (ok)",
            *(_COLUMNS[m][0] for m in metrics), "verdict", "p (RMSE): t / Wilcoxon / sign",
            "Holm-adjusted", "failed"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by_cell = {c["cell"]: c for c in data["cells"]}
    for idx in sub["cells"]:
        c = by_cell[idx]
        values = [_value_text(c["params"].get(p)) for p in varied]
        for m, ms in c["methods"].items():
            cells = [str(idx), *values, m, str(ms["ok"]),
                     *(_method_cell(k, ms["metrics"].get(k)) for k in metrics), "", "", "",
                     str(ms["failed"])]
            lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
        if c["difference"] is not None:
            pairs = c["difference"]["rmse"]["n"]
            diffs = []
            for k in metrics:
                d = c["difference"][k]
                text = _stat_text(d, _COLUMNS[k][1], signed=True)
                if d["n"] != pairs:     # convergence time: only seeds where both settle
                    text += f" ({d['n']} pairs)"
                diffs.append(text)
            adjusted = c.get("adjusted") or {}
            cells = [str(idx), *values, "proposed - conventional (paired)", str(pairs), *diffs,
                     f"**{c['verdict']}**", _p_text(c["difference"]["rmse"]),
                     (f"**{adjusted['verdict']}** (p = {_num(adjusted['p_adjusted'], 2)})"
                      if adjusted.get("p_adjusted") is not None
                      else str(adjusted.get("verdict", "-"))),
                     str(c["failed"])]
            lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
    return "\n".join(lines)


def _where(data, sub, key, value):
    """The cells of a sub-grid whose conclusion ``key`` is ``value``, as parameter text."""
    by_cell = {c["cell"]: c for c in data["cells"]}
    hits = [by_cell[i] for i in sub["cells"] if by_cell[i]["conclusions"][key] == value]
    if len(sub["parameters"]) == 1:
        p = sub["parameters"][0]
        return [_value_text(c["params"].get(p)) for c in hits]
    return ["(" + ", ".join(f"{p} = {_value_text(c['params'].get(p))}"
                            for p in sub["parameters"]) + ")" for c in hits]


def _survival_text(cells, confidence):
    """How many RMSE verdicts survive Holm's adjustment, and which cells gain or lose one."""
    k = survival(cells)
    if k is None:
        return "No cell was judged together with the others (no adjusted verdicts)."
    return (f"Judged together (Holm over the Wilcoxon p values of the {k['family']} tested "
            f"cells, family-wise {1 - confidence:.0%}): {k['kept']} of the {k['judged']} "
            f"RMSE verdicts of the t intervals survive"
            + (f" (lost: cell {', '.join(map(str, k['lost']))})" if k["lost"] else "")
            + (f"; {len(k['gained'])} cell(s) gain a verdict the t interval missed "
               f"(cell {', '.join(map(str, k['gained']))})" if k["gained"] else "")
            + (f"; {k['deterministic']} cell(s) are deterministic (the same difference on "
               "every seed: one outcome, not judged)" if k["deterministic"] else "") + ".")


def _in_words(data):
    cells = data["cells"]
    if not cells or cells[0]["difference"] is None:
        return [f"No comparison: the study lacks the {PROPOSED_CASE!r} or "
                f"{CONVENTIONAL_CASE!r} method."]
    pct = f"{data['study']['confidence']:.0%}"
    count = Counter(c["conclusions"]["rmse"] for c in cells)
    settle = Counter(c["conclusions"]["settles"] for c in cells)
    lines = [f"Over {len(cells)} cells the proposed method has a smaller RMSE (2-4 s) than the "
             f"conventional one, beyond the {pct} paired interval, in {count['holds']}; a "
             f"larger one in {count['flips']}; the interval holds 0 in "
             f"{count['not resolved']}"
             + (f"; it is the same on every seed in {count['no difference']}"
                if count["no difference"] else "")
             + (f"; {count['deterministic']} are deterministic (the same nonzero difference "
                "on every seed)" if count["deterministic"] else "")
             + (f"; {count['no interval'] + count['no data']} have too few runs for an interval"
                if count['no interval'] + count['no data'] else "") + ". "
             f"Fewer of its runs never settle (a larger settle share, paired) in "
             f"{settle['holds']} cells, more in {settle['flips']}, not resolved in "
             f"{settle['not resolved']}"
             + (f", the same on every seed in {settle['no difference']}"
                if settle["no difference"] else "") + ".", ""]
    lines += [_survival_text(cells, data["study"]["confidence"]), ""]
    for sub in data["subgrids"]:
        if not sub["parameters"]:
            continue
        parts = []
        for value, word in (("holds", "smaller RMSE"), ("flips", "larger RMSE"),
                            ("not resolved", "no significant difference")):
            where = _where(data, sub, "rmse", value)
            if where:
                parts.append(f"{word} at {', '.join(where)}")
        flips = _where(data, sub, "settles", "flips")
        if flips:
            parts.append(f"more runs that never settle at {', '.join(flips)}")
        fixed = f" (fixed: {_fixed_text(data, sub)})" if sub["fixed"] else ""
        lines.append(f"- along {', '.join(f'`{p}`' for p in sub['parameters'])}{fixed}: "
                     + ("; ".join(parts) if parts else "no cell with a verdict") + ".")
    return lines


def _disturbance(study):
    """The study's disturbance as recorded, or None for a study object without one."""
    d = _attr(study, "disturbance", None)
    return d.as_dict() if hasattr(d, "as_dict") else d


def disturbance_text(study):
    """How a study chose its impulse, in words (summary.md and the report).

    Parameters
    ----------
    study : dict
        The ``"study"`` entry of a ``summary.json``.

    Returns
    -------
    str
        E.g. "impulse drawn per seed: J uniform within +-20% of the scenario's,
        its time uniform over one controller period".
    """
    d = study.get("disturbance")
    if not d:
        return "the scenario's fixed impulse (a study from before the distribution)"
    axis = (" (and the `disturbance` axis)" if "disturbance" in study.get("parameters", ())
            else "")
    if d["distribution"] == "fixed":
        return f"the scenario's fixed impulse{axis}"
    window = ("one controller period" if d.get("impulse_window") is None
              else f"{d['impulse_window']:g} s")
    return (f"impulse drawn per seed{axis}: J uniform within +-{d['impulse_spread']:.0%} of "
            f"the scenario's, its time uniform over {window}")


def _plants_text(s):
    """``"linear plant; "``, ``"plant models linear, nonlinear (the plant axis); "`` or ""."""
    models = s.get("plant_models") or []
    if "plant" in s.get("parameters", ()):
        return f"plant models {', '.join(models)} (the `plant` axis); "
    return f"{models[0]} plant; " if len(models) == 1 else ""


def markdown(data, figures=True):
    """``summary.md`` from :func:`summary_data`'s result (with its figure names); with
    ``figures=False``, one line saying they were not drawn instead of each figure."""
    s = data["study"]
    seeds = s["seeds"]
    seed_text = (f"{seeds['count']} seeds ({seeds['first']} .. {seeds['last']})"
                 if seeds["count"] else "no seeds")
    build = f", {s['build']} build" if s.get("build") else ""
    lines = [f"# Study `{s['name']}`", "",
             f"Base scenario `{s['scenario']}`; methods {', '.join(s['methods'])}; "
             f"{_plants_text(s)}{disturbance_text(s)}; "
             f"{len(data['cells'])} grid cells in {len(data['subgrids'])} sub-grid(s); "
             f"{seed_text} per cell and method; engine {s['engine']}{build}; "
             f"{data['runs']['total']} runs, {data['runs']['failed']} failed (excluded from "
             f"every statistic, counted per cell).", "", "## Where the proposed method wins "
             "and where it loses", ""]
    lines += _in_words(data)
    if not figures:
        lines += ["", "(No figures: written without them, `cosim sweep --no-figures`.)"]
    lines += ["", f"## Intervals ({s['confidence']:.0%})", ""]
    lines += [f"- {name}: {text}" for name, text in data["intervals"].items()]
    lines += ["- no interval with fewer than 2 values (the table says so); n counts the "
              "values each statistic is taken from; RMSE in um, peak in mm, times in s", ""]
    for k, sub in enumerate(data["subgrids"], start=1):
        varied = ", ".join(f"`{p}`" for p in sub["parameters"]) or "nothing (one cell)"
        lines += [f"## Sub-grid {k}: {varied}", ""]
        if sub["fixed"]:
            lines += [f"Fixed: {_fixed_text(data, sub)}.", ""]
        lines += [_table(data, sub), ""]
        if sub["figure"]:
            lines += [f"![sub-grid {k}]({sub['figure']})", ""]
        elif figures and len(sub["parameters"]) > 1:
            lines += ["(No figure: the figures cover one-parameter sub-grids and two-parameter "
                      "full grids.)", ""]
    return "\n".join(lines)


# --- Files ---------------------------------------------------------------------------------

def _slug(text):
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


#: From this many figures on, a summary draws them in forked processes, one per core
#: (robustness.toml's 12 take 6-7 s one after the other on this project's 2-core machine).
PARALLEL_FIGURES = 4


def _draw(job):
    """Draw and save one figure: ``(kind, args, kwargs, folder, name)``; its file's name."""
    from . import figures as study_figures
    kind, args, kwargs, folder, name = job
    fig = getattr(study_figures, kind)(*args, **kwargs)
    study_figures.save(fig, folder, name)
    return name


def _draw_all(jobs):
    """Every job's figure, in processes forked from this one where that pays (Linux)."""
    if not jobs:
        return []
    import multiprocessing

    # matplotlib (0.5 s) is loaded here, when there is a figure to draw, not with the
    # module: the sweep's client and the report import this module for its tables.
    # Loaded before the fork, so that every child has it already.
    from . import figures  # noqa: F401
    workers = min(len(jobs), os.cpu_count() or 1)
    if len(jobs) < PARALLEL_FIGURES or workers < 2 \
            or "fork" not in multiprocessing.get_all_start_methods():
        return [_draw(job) for job in jobs]
    from concurrent.futures import ProcessPoolExecutor
    # fork: the children have matplotlib and the data already; a figure is a pure
    # function of its arguments, so its file is the one this process would write.
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
        return list(pool.map(_draw, jobs))


def _figures(data, folder):
    by_cell = {c["cell"]: c for c in data["cells"]}
    s = data["study"]
    names, jobs = [], []
    for k, sub in enumerate(data["subgrids"], start=1):
        cells = [by_cell[i] for i in sub["cells"]]
        # An axis with one value (plant = ["nonlinear"]) is drawn as fixed, not as an axis.
        varying = [p for p in sub["parameters"]
                   if len({_key(c["params"].get(p)) for c in cells}) > 1]
        fixed = {**sub["fixed"], **{p: cells[0]["params"].get(p) for p in sub["parameters"]
                                    if p not in varying}}
        if len(varying) == 1 and len(cells) > 1:
            job = ("line_figure", (cells, varying[0], s["methods"], s["metrics"],
                                   s["confidence"]),
                   {"title": f"study {s['name']}: metrics against {varying[0]}",
                    "fixed": fixed})
        elif (len(varying) == 2 and len(varying) == len(sub["parameters"]) and sub["product"]
              and cells[0]["difference"]):
            job = ("verdict_map", (cells, varying, s["confidence"]),
                   {"title": f"study {s['name']}: proposed vs conventional", "fixed": fixed})
        else:
            continue
        name = f"subgrid{k:02d}_{_slug('_'.join(sub['parameters']))}.png"
        jobs.append((*job, folder, name))
        sub["figure"] = name
        names.append(name)
    _draw_all(jobs)
    data["figures"] = names


def _plain(value):
    # numpy scalars (e.g. parameter values read from a store) as Python numbers
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"{type(value).__name__} {value!r} cannot be written to summary.json")


def _write(path, text):
    part = path.with_name(path.name + ".part")
    part.write_text(text, encoding="utf-8")
    os.replace(part, path)


def write_summary(study, rows, folder, figures=True):
    """Write ``summary.md``, ``summary.json`` and the figures of a study into ``folder``.

    Parameters
    ----------
    study : cosim.studies.study.Study or alike
        The study definition (see :func:`summary_data`).
    rows : iterable of dict
        Its result rows, one per run (as the results store gives them).
    folder : path-like
        The study's output folder (created if missing), e.g. ``out/studies/NAME``.
    figures : bool, optional
        Draw the figures (the default). False (``cosim sweep --no-figures``): the
        same tables and numbers without the PNG files, which ``summary.md`` then
        neither shows nor names, and without loading matplotlib.

    Returns
    -------
    pathlib.Path
        ``folder/summary.md``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rows = list(rows)
    data = summary_data(study, rows)
    if figures:
        _figures(data, folder)
    _write(folder / SUMMARY,
           json.dumps(data, indent=1, allow_nan=False, default=_plain) + "\n")
    write_runs(folder, rows)
    path = folder / SUMMARY_MD
    _write(path, markdown(data, figures))
    return path
