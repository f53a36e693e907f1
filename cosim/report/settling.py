"""The report's "Beyond the paper: the settling mode" section.

The settling mode (the controller's ``settle = true``, docs/settling.md) is not
the paper's; it is judged against the same law without it, run for run, and
against the goals it was built for (:data:`GOALS`). Its inputs, each optional
(a missing one is a line saying how to make it):

- ``out/settling/NAME/metrics.json`` (``cosim run all --set settle=true``: the
  mode alone goes there) beside ``out/NAME/metrics.json``: every closed-loop case
  without and with the mode (RMSE 2-4 s, convergence time, valve switchings
  after 3 s); cases whose own settings exclude the mode (a continuous
  actuator) ran without it and say so;
- ``out/studies/disturbance`` and ``out/studies/disturbance_settling`` (their
  ``summary.json`` and ``runs.csv``): the experiment over 100 seeds, fixed and
  drawn impulse, each law without and with the mode seed for seed
  (:func:`cosim.studies.compare.compare_runs`);
- ``out/studies/robustness_reduced`` and ``out/studies/settling_reduced``: the
  robustness grid, the same comparison per (cell, method): where the mode is
  better or worse beyond the family-adjusted interval, where undecided;
- the noise-free impulse runs of both folders (``impulse/*.csv``): a figure of
  z over 2-4 s, written to ``out/settling_fig13.png``
  (:data:`cosim.layout.SETTLING_FIGURE`);
- the same studies' ``summary.json`` once more for Tab. 1, 2 with the mode: the
  proposed law against the conventional one, both with the mode on, over the same
  seeds (paired differences, Wilcoxon signed-rank, Holm across the study's cells,
  as the report's Tab. 1, 2 over the disturbance and its Robustness section judge
  the laws without it), beside the same verdicts without the mode.

Every number is computed from those files when the report is written.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cosim.layout import DEFAULT_OUT, REPORT, RUNS, SETTLING, SETTLING_FIGURE, SUMMARY, STUDIES
from cosim.paper.claims import claim
from cosim.studies.runs import read_runs

from .results import load
from .text import (CONCLUSION, HOLM, VERDICT, cell_labels, interval_text, mean_text, num, row,
                   share_text, tab12_counts, tab12_header, tab12_row)

# The figure (matplotlib) and the comparison (scipy.stats) are imported where they are
# made: the report of scenarios without the mode's results (cosim run) needs neither.

__all__ = ["section", "ROBUSTNESS_PAIR",
           "EXPERIMENT_PAIR", "GOALS", "mode_on"]

#: The studies compared (without the mode, with it), in ``out/studies/``.
ROBUSTNESS_PAIR = ("robustness_reduced", "settling_reduced")
EXPERIMENT_PAIR = ("disturbance", "disturbance_settling")
#: The goals the mode was built for (the issue's): the experiment over at least
#: ``experiment_seeds`` seeds, mean RMSE (2-4 s) [m] of each law, every run settles;
#: noise-free Fig. 13's RMSE [m]; better than the law without it in at least
#: ``better_share`` of the robustness (cell, law) pairs and never worse, beyond the
#: family-adjusted interval.
GOALS = {"experiment_seeds": 100, "rmse": {"proposed": 15e-6, "conventional": 40e-6},
         "impulse_rmse": 5e-6, "better_share": 0.9}
#: The closed-loop scenarios, in report order.
CLOSED_LOOP = ("single-rate", "impulse", "kalman", "experiment")
#: Fig. 13's laws, in the figure's order.
FIG13_LAWS = ("proposed", "conventional", "exact")
#: The laws the Fig. 13 goal is for: the MPCs (the conventional law is reported).
IMPULSE_GOAL_LAWS = ("proposed", "exact")
_UM = 1e6


def mode_on(m):
    """Whether a scenario's ``metrics.json`` was run with ``--set settle=true``."""
    overrides = (m.get("provenance") or {}).get("overrides") or {}
    return bool((overrides.get("controller") or {}).get("settle"))


# --- (a) the scenarios ---------------------------------------------------------------------

def _case_values(m, name):
    """``{case: (rmse [m], convergence text, tail switches text)}`` of a scenario's metrics."""
    if name == "experiment":
        out = {}
        for law in ("proposed", "conventional"):
            v = m[law]
            times = [t for t in v["convergence_time"] if t is not None]
            tail = v.get("tail_switches")
            out[law] = (v["rmse_mean"],
                        f"{num(v['convergence_mean'])} ({len(times)} of "
                        f"{len(v['convergence_time'])} settle)",
                        "-" if tail is None else f"{np.mean(tail):.2g} (mean of {len(tail)})")
        return out
    cases = {name: m} if name == "kalman" else {k: v for k, v in m.items()
                                                 if isinstance(v, dict) and "rmse" in v}
    return {k: (v["rmse"], num(v["convergence_time"]),
                "-" if v.get("tail_switches") is None else str(v["tail_switches"]))
            for k, v in cases.items()}


def _scenario_lines(metrics, settled):
    lines = ["### The closed-loop scenarios without and with the mode", "",
             f"Every closed-loop scenario of `cosim run all`, the same settings and seeds, "
             f"with `--set settle=true` ([`{SETTLING}/{REPORT}`]"
             f"({SETTLING}/{REPORT})). Convergence: from the impulse until |z| < "
             f"1e-4 m for good; switches after 3 s: valve switchings once the table should "
             f"be at rest (0: the valve is quiet). The experiment's values are over its 10 "
             f"runs per law.", "",
             "| scenario | case | RMSE 2-4 s without / with [um] | convergence time without / "
             "with [s] | switches after 3 s without / with | |", "|---|---|---|---|---|---|"]
    skipped_any = []
    for name in CLOSED_LOOP:
        if name not in settled:
            continue
        on = _case_values(settled[name], name)
        off = _case_values(metrics[name], name) if name in metrics else {}
        cases = (settled[name].get("provenance") or {}).get("cases") or {}
        for key, (rmse_on, conv_on, tail_on) in on.items():
            rmse_off, conv_off, tail_off = off.get(key, (None, "-", "-"))
            note = ""
            if (cases.get(key) or {}).get("not_applicable"):
                note = "continuous actuator: runs without the mode"
                skipped_any.append(f"{name}/{key}")
            lines.append(row([name, key, f"{num(None if rmse_off is None else rmse_off * _UM)}"
                               f" / {rmse_on * _UM:.3g}", f"{conv_off} / {conv_on}",
                               f"{tail_off} / {tail_on}", note]))
    lines.append("")
    if skipped_any:
        lines += [f"The mode fires pulses of the three-valued valve: with a continuous actuator "
                  f"it has no meaning (the controller refuses the pair), so `cosim run` runs "
                  f"those cases ({', '.join(skipped_any)}) without it and records that in "
                  f"their `metrics.json`: their two columns are the same runs.", ""]
    missing = [n for n in CLOSED_LOOP if n not in settled]
    if missing:
        lines += [f"Not run with the mode: {', '.join(missing)} (`cosim run all --set "
                  f"settle=true --out {DEFAULT_OUT}/{SETTLING}`).", ""]
    return lines


# --- (b, c) the studies --------------------------------------------------------------------

def _study(out, name):
    """``(summary.json, runs.csv rows)`` of a study in ``out/studies/NAME``."""
    folder = Path(out) / STUDIES / name
    return (json.loads((folder / SUMMARY).read_text(encoding="utf-8")),
            read_runs(folder))


def _compared(out, pair):
    """``(summary without, summary with, comparison)``, or a line saying why there is none."""
    from cosim.studies.compare import CompareError, check_studies, compare_runs
    from cosim.studies.stats import StudyStatsError
    paths = [Path(out) / STUDIES / n for n in pair]
    absent = [n for n, p in zip(pair, paths) if not (p / SUMMARY).is_file()]
    if absent:
        return None, (f"Not compared: no study `{'`, `'.join(absent)}` yet (`cosim sweep "
                      + " and ".join(f"studies/{n}.toml" for n in absent) + " --fmus native`).")
    try:
        (off, rows_off), (on, rows_on) = (_study(out, n) for n in pair)
        check_studies(off, on, names=pair)
        result = compare_runs(rows_off, rows_on, off["study"]["confidence"],
                              params={c["cell"]: c["params"] for c in off["cells"]},
                              names=pair, methods=off["study"]["methods"])
    except FileNotFoundError as exc:
        return None, (f"Not compared: `{Path(exc.filename).parent.name}/{RUNS}` is "
                      f"missing (a summary from before it was written): run the study again.")
    except (CompareError, StudyStatsError) as exc:
        return None, f"Not compared: `{pair[0]}` and `{pair[1]}` are not twins: {exc}."
    except (ValueError, KeyError, TypeError) as exc:
        return None, (f"Not compared: the studies' files cannot be read "
                      f"({type(exc).__name__}: {exc}); run them again.")
    return (off, on, result), None


def _family_text(result):
    pct = f"{result['confidence']:.0%}"
    return (f"with - without over the same seeds; family-adjusted interval: Bonferroni over "
            f"the {result['family']} (cell, law) pairs, each at {result['level']:.2%}, "
            f"{pct} for all together")


def _experiment_lines(out):
    lines = ["### The experiment over 100 seeds", ""]
    got, why = _compared(out, EXPERIMENT_PAIR)
    if got is None:
        return lines + [why, ""], None
    off, on, result = got
    n = off["study"]["seeds"]["count"]
    lines += [f"Tab. 1, 2 (`studies/{EXPERIMENT_PAIR[0]}.toml` and "
              f"`studies/{EXPERIMENT_PAIR[1]}.toml`): {n} seeds per cell and law, the paper's "
              f"fixed impulse and the impulse drawn per seed, each run with its twin without "
              f"the mode (the same noise and impulse). RMSE means with "
              f"{result['confidence']:.0%} intervals; the difference "
              f"{_family_text(result)}.", "",
              "| impulse | law | RMSE without [um] | RMSE with [um] | with - without [um] | "
              "mode | settle share without / with | switches after 3 s without / with |",
              "|---|---|---|---|---|---|---|---|"]
    for p in result["pairs"]:
        lines.append(row([p["params"].get("disturbance", p["cell"]), p["method"],
                           mean_text(p["without"], _UM), mean_text(p["with"], _UM),
                           interval_text(p["adjusted"], _UM), p["outcome"],
                           f"{share_text(p['settles']['without'])} / "
                           f"{share_text(p['settles']['with'])}",
                           f"{num(p['tail_switches']['without']['mean'], 2)} / "
                           f"{num(p['tail_switches']['with']['mean'], 2)}"]))
    return lines + [""], on


def _robustness_lines(out):
    lines = ["### The robustness grid", ""]
    got, why = _compared(out, ROBUSTNESS_PAIR)
    if got is None:
        return lines + [why, ""], None
    off, _, result = got
    s = off["study"]
    c, m = result["counts"], result["family"]
    holm = result["holm_counts"]
    label = cell_labels(off)
    lines += [f"`studies/{ROBUSTNESS_PAIR[0]}.toml` and `studies/{ROBUSTNESS_PAIR[1]}.toml`: "
              f"{len(off['cells'])} cells x {len(s['methods'])} laws, {s['seeds']['count']} "
              f"seeds each; per (cell, law) the paired RMSE difference "
              f"{_family_text(result)}.", "",
              f"- the mode is **better** beyond the interval in {c['better']} of {m} "
              f"(cell, law) pairs ({result['shares']['better']:.1%}), **worse** in "
              f"{c['worse']}, undecided in {c['undecided']};",
              f"- judged by Holm over the pairs' Wilcoxon signed-rank p values (no "
              f"assumption on the differences' distribution): better in {holm['better']}, "
              f"worse in {holm['worse']}, neither in {holm['neither']};",
              f"- valve switchings after 3 s, mean over every run: "
              f"{num(result['tail_switches']['without']['mean'], 2)} without, "
              f"{num(result['tail_switches']['with']['mean'], 2)} with the mode; runs that "
              f"settle: {share_text(result['settles']['without'])} without, "
              f"{share_text(result['settles']['with'])} with.", ""]
    cells = {cell["cell"]: cell for cell in off["cells"]}
    rest = [p for p in result["pairs"] if p["outcome"] != "better"]
    if rest:
        lines += ["Where it is worse or undecided (with - without [um], family-adjusted "
                  "interval; RMSE without -> with):", ""]
        for p in sorted(rest, key=lambda p: (p["outcome"] != "worse", p["cell"])):
            lines.append(f"- cell {p['cell']} ({label(cells[p['cell']])}), {p['method']}: "
                         f"**{p['outcome']}**, {interval_text(p['adjusted'], _UM)} um; "
                         f"{num(p['without']['mean'] * _UM)} -> "
                         f"{num(p['with']['mean'] * _UM)} um; Holm: {p['holm']['verdict']}.")
        lines.append("")
    return lines, result


# --- (d) Tab. 1, 2 with the mode: the two laws against each other ----------------------------

def _summary(out, name):
    """A study's ``summary.json``, or None when it is absent or cannot be read."""
    path = Path(out) / STUDIES / name / SUMMARY
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _mean_um(cell, law):
    return cell["methods"][law]["metrics"]["rmse"]["mean"] * _UM


def _tab12_words(off, on):
    """One item per impulse: which law has the smaller RMSE without and with the mode."""
    from cosim.studies.cell_stats import conclusions
    before = {c["params"].get("disturbance"): c for c in off["cells"]} if off else {}
    words = []
    for c in on["cells"]:
        impulse = c["params"].get("disturbance", f"cell {c['cell']}")
        d = c["difference"]["rmse"]
        if d.get("mean") is None:
            continue
        winner, loser = ("proposed", "conventional") if d["mean"] < 0 else (
            "conventional", "proposed")
        verdict = conclusions(c)
        text = (f"- **{impulse} impulse**: with the mode on both, the {winner} law's mean "
                f"RMSE is {_mean_um(c, winner):.3g} um against the {loser} law's "
                f"{_mean_um(c, loser):.3g} um (proposed - conventional "
                f"{interval_text(d, _UM)} um): Tab. 1 {CONCLUSION[verdict['rmse']]} (Holm: "
                f"{HOLM.get((c.get('adjusted') or {}).get('verdict'), 'not judged')}), Tab. 2 "
                f"{CONCLUSION[verdict['settles']]}")
        was = before.get(c["params"].get("disturbance"))
        if was is not None and was["difference"]["rmse"].get("mean") is not None:
            text += (f"; without the mode the proposed law had {_mean_um(was, 'proposed'):.3g} "
                     f"um against {_mean_um(was, 'conventional'):.3g} um (Tab. 1 "
                     f"{CONCLUSION[conclusions(was)['rmse']]})")
        words.append(text + ".")
    return words


def _tab12_lines(out):
    lines = ["### Tab. 1, 2 with the mode: the proposed law against the conventional one", "",
             "The paper's two conclusions (Tab. 1: the proposed law has the smaller RMSE; "
             "Tab. 2: fewer of its runs never settle) asked again with the mode on for both "
             "laws, over the same seeds (each seed the same noise and impulse for both): "
             "proposed - conventional per seed, its paired t interval and Wilcoxon "
             "signed-rank p, the verdicts adjusted by Holm across the study's cells, exactly "
             "as the report's Tab. 1, 2 over the disturbance and its Robustness section judge "
             "the laws without the mode (repeated here as \"off\").", ""]
    off, on = (_summary(out, n) for n in EXPERIMENT_PAIR)
    if on is None:
        lines += [f"Not judged for the experiment: no study `{EXPERIMENT_PAIR[1]}` yet (`cosim "
                  f"sweep studies/{EXPERIMENT_PAIR[1]}.toml --fmus native`).", ""]
    else:
        try:
            pct = f"{on['study']['confidence']:.0%}"
            rows = [tab12_row(c, f"{c['params'].get('disturbance', c['cell'])}, {mode}")
                    for mode, summary in (("off", off), ("on", on)) if summary is not None
                    for c in summary["cells"]]
            lines += [f"The experiment (`studies/{EXPERIMENT_PAIR[0]}.toml`, "
                      f"`studies/{EXPERIMENT_PAIR[1]}.toml`), {on['study']['seeds']['count']} "
                      f"seeds per cell; means and differences with {pct} intervals:", "",
                      *tab12_header("impulse, settling mode"), *rows, "",
                      *_tab12_words(off, on), ""]
        except (KeyError, TypeError) as exc:
            lines += [f"`{STUDIES}/{EXPERIMENT_PAIR[1]}/{SUMMARY}` cannot be read "
                      f"({type(exc).__name__}: {exc}); run the study again.", ""]
    grid = [(mode, name, _summary(out, name)) for mode, name in
            (("without", ROBUSTNESS_PAIR[0]), ("with", ROBUSTNESS_PAIR[1]))]
    if grid[1][2] is None:
        return lines + [f"Not judged for the robustness grid: no study `{ROBUSTNESS_PAIR[1]}` "
                        f"yet (`cosim sweep studies/{ROBUSTNESS_PAIR[1]}.toml --fmus native`).",
                        ""]
    try:
        s = grid[1][2]["study"]
        lines += [f"The robustness grid, {len(grid[1][2]['cells'])} cells x "
                  f"{s['seeds']['count']} seeds (every cell's table: the Robustness section, "
                  f"studies `{ROBUSTNESS_PAIR[0]}` and `{ROBUSTNESS_PAIR[1]}`):", ""]
        for mode, name, summary in grid:
            if summary is None:
                lines.append(f"- {mode} the mode: no study `{name}` yet.")
                continue
            lines.append(f"- {mode} the mode (`{name}`):")
            lines += ["  " + line for line in tab12_counts(summary)]
    except (KeyError, TypeError) as exc:
        lines.append(f"The grid's summaries cannot be read ({type(exc).__name__}: {exc}); run "
                     f"the studies again.")
    return lines + [""]


# --- (e) the figure ------------------------------------------------------------------------

def _signal(path):
    from cosim.paper.runner import read_csv
    data = read_csv(path)
    return data["time"], data["z"]


def _figure_lines(out):
    from cosim.paper.figures import save_figure, settling_window
    out = Path(out)
    folders = (out / "impulse", out / SETTLING / "impulse")
    runs = [{law: _signal(f / f"{law}.csv") for law in FIG13_LAWS if (f / f"{law}.csv").is_file()}
            for f in folders]
    if not runs[0] or not runs[1]:
        return ["No figure: it needs the impulse scenario's runs without and with the mode "
                f"(`impulse/*.csv`, `{SETTLING}/impulse/*.csv`).", ""]
    save_figure(settling_window(*runs), out, SETTLING_FIGURE)
    return ["Fig. 13's window (noise-free impulse), the three laws without and with the mode:",
            "", f"![settling mode, Fig. 13]({SETTLING_FIGURE})", ""]


# --- the goals -----------------------------------------------------------------------------

def _experiment_goals(on):
    """Verdict rows of the experiment's goals, from ``disturbance_settling``'s summary."""
    rows, need = [], GOALS["experiment_seeds"]
    for cell in on["cells"]:
        impulse = cell["params"].get("disturbance", f"cell {cell['cell']}")
        settled = []
        for law, limit in GOALS["rmse"].items():
            if law not in cell["methods"]:
                continue
            stats = cell["methods"][law]["metrics"]
            r, share = stats["rmse"], stats["settles"]
            enough = r["n"] >= need
            rows.append(claim("beyond the paper", f"the experiment with the mode, {impulse} "
                              f"impulse: mean RMSE of z (2-4 s) of the {law} law over >= "
                              f"{need} seeds", f"<= {limit * _UM:g} um",
                              f"{mean_text(r, _UM)} um over {r['n']} seeds",
                              enough and r["mean"] <= limit))
            settled.append((law, share, enough))
        if settled:
            rows.append(claim("beyond the paper", f"... and every run settles ({impulse} "
                              f"impulse, |z| < 1e-4 m for good)", "every run",
                              ", ".join(f"{law} {s['count']} of {s['n']}"
                                        for law, s, _ in settled),
                              all(ok and s["count"] == s["n"] for _, s, ok in settled)))
    return rows


def _impulse_goals(settled):
    m = settled.get("impulse")
    if m is None:
        return []
    limit = GOALS["impulse_rmse"]
    # The goal is the MPCs' (14.3 um without the mode); the conventional law, 42.9 um
    # without it, is reported beside them, not judged.
    return [claim("beyond the paper", f"noise-free Fig. 13 (impulse) with the mode: RMSE of z "
                  f"(2-4 s), {law} law", f"<= {limit * _UM:g} um" if law in IMPULSE_GOAL_LAWS
                  else "-", f"{m[law]['rmse'] * _UM:.3g} um",
                  m[law]["rmse"] <= limit if law in IMPULSE_GOAL_LAWS else None)
            for law in FIG13_LAWS if law in m]


def _robustness_goals(result):
    share, c, m = result["shares"]["better"], result["counts"], result["family"]
    return [claim("beyond the paper", "the robustness grid: better than the same law without "
                  "the mode beyond the family-adjusted interval, in a share of the (cell, law) "
                  "pairs", f">= {GOALS['better_share']:.0%}",
                  f"{share:.1%} ({c['better']} of {m})", share >= GOALS["better_share"]),
            claim("beyond the paper", "... and never worse beyond its interval", "0 pairs",
                  f"{c['worse']} of {m}", c["worse"] == 0)]


def _goal_table(rows):
    lines = ["| | goal | target | measured (simulation) | verdict |", "|---|---|---|---|---|"]
    lines += [row([r["ref"], r["claim"], r["paper"], r["measured"], VERDICT[r["holds"]]])
              for r in rows]
    return lines + [""]


def section(out, metrics=None, settled=None):
    """The report's "Beyond the paper: the settling mode" section, or None without its inputs.

    Parameters
    ----------
    out : path-like
        The report's folder (the studies are read from ``out/studies/``; the
        figure is written there).
    metrics, settled : dict, optional
        ``{scenario: metrics.json}`` of ``out`` (the laws without the mode) and
        of ``out/settling`` (with it); each read from its folder if omitted.

    Returns
    -------
    str or None
        Markdown: the goals as verdict rows, the scenarios side by side, the
        experiment and the robustness grid compared seed for seed, the figure,
        then Tab. 1, 2 with the mode (the two laws against each other);
        each missing piece replaced by a line saying how to make it. None when
        there is neither a scenario run with the mode nor a study of it, or
        when ``out``'s own scenarios ran with the mode (the report of
        ``out/settling`` itself).
    """
    out = Path(out)
    metrics = load(out) if metrics is None else metrics
    settled = load(out / SETTLING) if settled is None else settled
    if any(mode_on(m) for m in metrics.values()):
        return None
    studies = [out / STUDIES / n / SUMMARY for n in
               (EXPERIMENT_PAIR[1], ROBUSTNESS_PAIR[1])]
    if not settled and not any(p.is_file() for p in studies):
        return None
    experiment, on = _experiment_lines(out)
    robustness, result = _robustness_lines(out)
    goals = (_experiment_goals(on) if on is not None else []) + _impulse_goals(settled) \
        + (_robustness_goals(result) if result is not None else [])
    parts = ["## Beyond the paper: the settling mode", "",
             "Not the paper's method: the controller's `settle = true` (default off; "
             "`docs/settling.md`) predicts the table's rest position from the air it holds and, "
             "once the law has been quiet for `settle_wait`, fires the short G+/G- pulse "
             "combination that brings it closest to zero; the law keeps priority. Each law is "
             "compared with itself without the mode, run for run.", "",
             "### The goals", ""]
    parts += _goal_table(goals) if goals else ["No measurement of the goals yet (the runs "
                                               "below are missing).", ""]
    parts += _scenario_lines(metrics, settled) if settled else [
        "### The closed-loop scenarios without and with the mode", "",
        f"Not run: `cosim run all --set settle=true --out {DEFAULT_OUT}/{SETTLING}`.", ""]
    parts += _figure_lines(out)
    parts += experiment + robustness
    if any(_summary(out, n) is not None for n in (EXPERIMENT_PAIR[1], ROBUSTNESS_PAIR[1])):
        parts += _tab12_lines(out)
    return "\n".join(parts)
