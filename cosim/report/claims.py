"""The report's "Claims" section: every claim of the paper, its value, the measured one, a verdict.

The claims come from each scenario's ``metrics.json`` (:mod:`cosim.paper.claims`
evaluates them when the scenario runs), in the scenarios' order; one claim
combines two scenarios (impulse and single-rate) and is only evaluated when
both share their settings. When the scenarios were run with different
settings, a last column names each row's.
"""

from __future__ import annotations

from cosim.paper.claims import claim
from cosim.paper.scenarios import SCENARIOS

from .results import compatible, load, mixed_settings, settings_of, short_settings
from .text import VERDICT, row

__all__ = ["section", "claims_table", "rows"]


def _cross_claims(metrics):
    if "impulse" not in metrics or "single-rate" not in metrics:
        return []
    if not compatible(settings_of(metrics["impulse"]), settings_of(metrics["single-rate"])):
        return [claim("Sec. 5.2", "the proposed method (T_y 20 ms) responds like the "
                      "conventional law at 5 ms (Fig. 8)", "similar",
                      "not evaluated: impulse and single-rate were run with different settings",
                      None)]
    p = metrics["impulse"]["proposed"]
    c5 = metrics["single-rate"]["conventional_5ms_discrete"]
    ratio_t = p["convergence_time"] / c5["convergence_time"]
    ratio_r = p["rmse"] / c5["rmse"]
    return [claim("Sec. 5.2", "the proposed method (T_y 20 ms) responds like the conventional "
                  "law at 5 ms (Fig. 8): convergence time and RMSE within a factor 1.5",
                  "similar", f"{p['convergence_time']:.3g} vs {c5['convergence_time']:.3g} s, "
                  f"{p['rmse']:.3g} vs {c5['rmse']:.3g} m",
                  1 / 1.5 < ratio_t < 1.5 and 1 / 1.5 < ratio_r < 1.5)]


def rows(metrics):
    """``[(scenario, claim)]`` of ``{scenario: metrics.json}``, in the scenarios' order.

    The claim across two scenarios follows the impulse scenario's own.
    """
    out = []
    for name in SCENARIOS:
        if name in metrics:
            out += [(name, c) for c in metrics[name]["claims"]]
            if name == "impulse":
                out += [("impulse", c) for c in _cross_claims(metrics)]
    return out


def claims_table(out, metrics=None):
    """The claims of every scenario in ``out`` as a Markdown table.

    When the scenarios were run with different settings, a last column names
    each row's settings.
    """
    metrics = load(out) if metrics is None else metrics
    mixed = mixed_settings(metrics)
    lines = ["| paper | claim | paper's value | measured (simulation) | verdict |"
             + (" settings of the run |" if mixed else ""),
             "|---|---|---|---|---|" + ("---|" if mixed else "")]
    for name, c in rows(metrics):
        cells = [c["ref"], c["claim"], c["paper"], c["measured"], VERDICT[c["holds"]]]
        if mixed:
            cells.append(f"{name}: {short_settings(metrics[name])}")
        lines.append(row(cells))
    return "\n".join(lines)


def section(out, metrics=None):
    """The report's "Claims" section: :func:`claims_table` under its heading; always there.

    ``out`` and ``metrics`` as every section's (:mod:`cosim.report.document`).
    """
    return "\n".join(["## Claims", "", claims_table(out, metrics)])

