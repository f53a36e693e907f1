"""The report's "The lottery" section: both laws against the impulse's size, noise-free.

Renders every ``out/lottery/SCENARIO/lottery.json`` (``cosim lottery``): per
plant delay, the share of impulses where the proposed law has the smaller RMSE
and the bands of impulses where a law never settles; around the paper's
impulse, each run's valve quanta and its rest offset.
"""

from __future__ import annotations

import json
from pathlib import Path

from cosim.layout import LOTTERY, LOTTERY_CSV, LOTTERY_FIGURE, LOTTERY_JSON, lottery_folder

__all__ = ["section", "entry_at", "bands_text"]


def bands_text(bands):
    """Bands ``[(lo, hi)]`` of impulses [N s] as ``0.31-0.35, 0.52``; "none" if empty."""
    if not bands:
        return "none"
    return ", ".join(f"{lo:.2f}" if lo == hi else f"{lo:.2f}-{hi:.2f}" for lo, hi in bands)


def entry_at(out, scenario, L=0.020):
    """The lottery's entry for delay ``L`` of ``scenario``, or None if there is none."""
    path = lottery_folder(scenario, out) / LOTTERY_JSON
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return next((e for e in data["delays"] if abs(e["L"] - L) < 1e-12), None)
    except (ValueError, KeyError, TypeError):
        return None


def _lottery_lines(folder, data):
    """One scenario's lottery (``out/lottery/SCENARIO/lottery.json``) as Markdown."""
    rows = data["rows"]
    scenario = rows[0]["scenario"] if rows else folder
    js = sorted({r["impulse"] for r in rows})
    lat = data["lattice"]
    paper = data["paper_impulse"]
    check = ("" if lat["max_error"] is None else
             f" Rest offset predicted from the net air against z at the end, over the "
             f"{lat['runs']} of {lat['of']} runs whose valve is quiet for the last "
             f"{lat['quiet']:g} s: largest difference {lat['max_error'] * 1e6:.2g} um.")
    lines = [f"### `{scenario}` settings, noise-free", "",
             f"{len(js)} impulses J = {js[0]:g} ... {js[-1]:g} N s at {len(data['delays'])} plant "
             f"delays, both laws designed for L = 20 ms: {len(rows)} runs "
             f"([`{LOTTERY}/{folder}/{LOTTERY_CSV}`]({LOTTERY}/{folder}/{LOTTERY_CSV}): "
             f"every run's RMSE, G+ / G- quanta, predicted and measured rest).{check}", "",
             "| L [ms] | proposed RMSE smaller (share of J) | never settles, proposed: J [N s] | "
             "conventional | RMSE at the paper's J, proposed / conventional [um] | median RMSE "
             "over J, proposed / conventional [um] |", "|---|---|---|---|---|---|"]
    for e in data["delays"]:
        p, c = e["methods"]["proposed"], e["methods"]["conventional"]
        lines.append(f"| {e['L'] * 1e3:g} | {e['proposed_better']:.0%} | "
                     f"{bands_text(p['never_settles'])} | {bands_text(c['never_settles'])} | "
                     f"{p['rmse_at_paper'] * 1e6:.3g} / {c['rmse_at_paper'] * 1e6:.3g} | "
                     f"{p['rmse_median'] * 1e6:.3g} / {c['rmse_median'] * 1e6:.3g} |")
    near = [r for r in rows if abs(r["L"] - 0.020) < 1e-12 and abs(r["impulse"] - paper) <= 0.055]
    if near:
        lines += ["", "Around the paper's J at L = 20 ms: each run's G+ / G- quanta (5 ms "
                  "each) and its rest offset, predicted from them and measured:", "",
                  "| J [N s] | proposed: RMSE [um] | G+ / G- | rest predicted / measured [um] | "
                  "conventional: RMSE [um] | G+ / G- | rest predicted / measured [um] |",
                  "|---|---|---|---|---|---|---|"]
        by = {(r["impulse"], r["method"]): r for r in near}
        for j in sorted({r["impulse"] for r in near}):
            cells = [f"{j:.2f}"]
            for m in ("proposed", "conventional"):
                r = by[(j, m)]
                cells += [f"{r['rmse'] * 1e6:.1f}" + ("" if r["settles"] else " (never settles)"),
                          f"{r['n_plus']} / {r['n_minus']}",
                          f"{r['rest_predicted'] * 1e6:+.1f} / {r['rest_measured'] * 1e6:+.1f}"]
            lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"![lottery {scenario}]({LOTTERY}/{folder}/{LOTTERY_FIGURE})", ""]
    return lines


def section(out, metrics=None):
    """The report's "The lottery" section from every ``out/lottery/*/lottery.json``; None if none.

    ``metrics`` (the report's scenarios) is not read.
    """
    paths = sorted(Path(out).glob(f"{LOTTERY}/*/{LOTTERY_JSON}"))
    if not paths:
        return None
    parts = ["## The lottery: the outcome against the impulse", "",
             "Both laws end every run at rest on a lattice of positions set by the net air the "
             "valves delivered (one 5 ms G+ quantum moves the rest position by about +31.6 um, "
             "a G- quantum by -30.1 um), and each holds whatever lattice point its transient "
             "leaves inside its dead band. Which point that is depends on borderline valve "
             "decisions, so it jumps with the impulse J. `cosim lottery` runs both laws "
             "without noise over a fine grid of J (the bands where a law never settles, "
             "|z| >= 100 um for good, are shaded in the figures).", ""]
    for path in paths:
        try:
            parts += _lottery_lines(path.parent.name,
                                    json.loads(path.read_text(encoding="utf-8")))
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            parts += [f"`{LOTTERY}/{path.parent.name}/{LOTTERY_JSON}` cannot be read "
                      f"({type(exc).__name__}: {exc}); run `cosim lottery` again.", ""]
    return "\n".join(parts)


