"""The report's "Tab. 1, 2 over the disturbance" section: the experiment over many seeds.

From the study ``out/studies/disturbance/summary.json`` (``studies/disturbance.toml``):
both laws with the paper's fixed impulse and with the impulse drawn per seed,
and what holds over the disturbance in words (with the lottery's numbers of
the experiment's settings, when ``cosim lottery`` has run).
"""

from __future__ import annotations

import json

from cosim.layout import STUDIES, SUMMARY, SUMMARY_MD, study_folder

from .lottery import bands_text, entry_at
from .text import CONCLUSION, HOLM, interval_text, tab12_header, tab12_row

__all__ = ["section", "DISTURBANCE_STUDY"]

#: The study whose cells are the experiment with the fixed and with the drawn impulse.
DISTURBANCE_STUDY = "disturbance"


def section(out, metrics=None):
    """Tab. 1, 2 over the disturbance, from ``out/studies/disturbance/summary.json``; None if none.

    One row per cell of the study's ``disturbance`` axis (the paper's fixed
    impulse, the impulse drawn per seed): both methods' mean RMSE and
    convergence time with their intervals, the paired RMSE difference with
    its Wilcoxon p and the Holm-adjusted verdict, and the settle shares.
    ``metrics`` (the report's scenarios) is not read.
    """
    path = study_folder(DISTURBANCE_STUDY, out) / SUMMARY
    if not path.is_file():
        return None
    title = ["## Tab. 1, 2 over the disturbance", ""]
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
        s, cells = summary["study"], summary["cells"]
        pct = f"{s['confidence']:.0%}"
        lines = title + [
            f"The experiment (Kalman filter, Eq. 27/28, threshold -1.5e5, sensor noise) over "
            f"{s['seeds']['count']} seeds per cell, the same seeds in both cells: with the "
            f"paper's fixed impulse (J = 0.757 N s at 1 s), and with the impulse drawn per seed "
            f"(J uniform within +-20 %, its time uniform over one 20 ms controller period). "
            f"Means with {pct} intervals; convergence time over the runs that settle "
            f"([`{STUDIES}/{DISTURBANCE_STUDY}/{SUMMARY_MD}`]({STUDIES}/{DISTURBANCE_STUDY}/"
            f"{SUMMARY_MD})).", "",
            *tab12_header()]
        for c in cells:
            lines.append(tab12_row(c, str(c["params"].get("disturbance", "?"))))
        lines += [""] + _disturbance_conclusions(cells, entry_at(out, "experiment"))
        return "\n".join(lines + [""])
    except (ValueError, KeyError, TypeError) as exc:
        return "\n".join(title + [f"`{STUDIES}/{DISTURBANCE_STUDY}/{SUMMARY}` cannot be read "
                                   f"({type(exc).__name__}: {exc}); run the study again.", ""])


def _disturbance_conclusions(cells, lottery=None):
    """What holds over the disturbance, in words, from the two cells' numbers."""
    by = {c["params"].get("disturbance"): c for c in cells}
    fixed, drawn = by.get("fixed"), by.get("uniform")
    if fixed is None or drawn is None:
        return []

    def rmse(cell, m):
        return cell["methods"][m]["metrics"]["rmse"]["mean"] * 1e6

    def share(cell, m):
        return cell["methods"][m]["metrics"]["settles"]["mean"]

    d_fixed, d_drawn = fixed["difference"]["rmse"], drawn["difference"]["rmse"]
    holm = HOLM.get((drawn.get("adjusted") or {}).get("verdict"), "not judged")
    out = [f"- **Tab. 1 (RMSE)**: with the paper's impulse the proposed law's RMSE is smaller "
           f"by {-d_fixed['mean'] * 1e6:.3g} um ({CONCLUSION[fixed['conclusions']['rmse']]}); "
           f"with the impulse drawn per seed the difference is {interval_text(d_drawn, 1e6)} "
           f"um ({CONCLUSION[drawn['conclusions']['rmse']]}; Holm: {holm}). The proposed "
           f"law barely moves ({rmse(fixed, 'proposed'):.3g} -> {rmse(drawn, 'proposed'):.3g} "
           f"um: it comes to rest inside its dead band of about 45 um whatever the impulse); "
           f"the conventional law goes from {rmse(fixed, 'conventional'):.3g} to "
           f"{rmse(drawn, 'conventional'):.3g} um, and its settle share from "
           f"{share(fixed, 'conventional'):.2f} to {share(drawn, 'conventional'):.2f}."]
    if share(fixed, "conventional") < 0.5 <= share(drawn, "conventional"):
        out[-1] += (" The fixed impulse's margin is the conventional law's draw, not the "
                    "method's: at J = 0.757 N s its transient takes a borderline branch "
                    "decision that leaves it one 20 ms pulse (about 120 um) short of zero, "
                    "which its quantizer's dead band (about +-0.68 mm at rest) then holds for "
                    "good.")
    ct = drawn["difference"].get("convergence_time") or {}
    if ct.get("mean") is not None:
        side = ("sooner" if ct.get("ci_high") is not None and ct["ci_high"] < 0 else
                "later" if ct.get("ci_low") is not None and ct["ci_low"] > 0 else
                "no differently, beyond the interval,")
        out.append(f"- **Tab. 2 (convergence)**: over the drawn impulse the proposed law "
                   f"settles {side} than the conventional one: {interval_text(ct, 1.0)} s "
                   f"over the {ct['n']} seeds where both settle (Wilcoxon p = "
                   f"{ct['wilcoxon_p']:.2g}); its runs settle {share(drawn, 'proposed'):.2f} "
                   f"of the time against {share(drawn, 'conventional'):.2f}.")
    if lottery is not None:
        conv = lottery["methods"]["conventional"]
        paper = lottery.get("paper_grid_impulse")
        among = any(lo <= paper <= hi for lo, hi in conv["never_settles"]) if paper else False
        out.append(f"- **The lottery** (the same settings without noise, L = 20 ms, J on a "
                   f"0.01 N s grid): the proposed law has the smaller RMSE for "
                   f"{lottery['proposed_better']:.0%} of J; the conventional law never settles "
                   f"for J in {bands_text(conv['never_settles'])} N s"
                   + (" (the paper's J among them)" if among else "") + ".")
    return out


