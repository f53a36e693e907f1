"""The report's "Interpretations the paper leaves open" section.

Where the paper's text allows more than one reading, the controller has a
parameter for each (:mod:`controller_fmu.interpretations`); the section gives
the value each run used, read from the runs' recorded parameters.
"""

from __future__ import annotations

from .results import load
from .text import row

__all__ = ["section", "interpretations_table"]


def _interpretations():
    try:
        from controller_fmu.interpretations import INTERPRETATIONS
    except ImportError:
        return {}
    return INTERPRETATIONS


def _as_choice(value):
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def interpretations_table(metrics):
    """The points the paper leaves open, with the value the runs used and its meaning.

    Parameters
    ----------
    metrics : dict
        ``{scenario: metrics.json}``; the values come from each closed-loop
        case's recorded controller parameters (the FMU's default where a run
        did not set one).

    Returns
    -------
    str
        A Markdown table, or "" if the controller has no such parameters.
    """
    table = _interpretations()
    if not table:
        return ""
    try:
        from controller_fmu.parameters import DEFAULT_PARAMETERS
    except ImportError:
        DEFAULT_PARAMETERS = {}
    lines = ["| parameter | the open question | value used | its meaning | alternatives |",
             "|---|---|---|---|---|"]
    for name, (question, meanings) in table.items():
        used = {}                     # value -> scenarios (cases) that used it
        for scenario, m in metrics.items():
            cases = (m.get("provenance") or {}).get("cases", {})
            for key, case in cases.items():
                params = case.get("controller")
                if params is None:
                    continue
                value = _as_choice(params.get(name, DEFAULT_PARAMETERS.get(name)))
                used.setdefault(value, []).append(f"{scenario}/{key}")
        if not used:                  # no closed-loop run recorded: the default
            used = {_as_choice(DEFAULT_PARAMETERS.get(name)): ["default"]}
        for value, where in used.items():
            where_text = "" if len(used) == 1 else f" ({', '.join(where)})"
            others = "; ".join(f"{v}: {text}" for v, text in meanings.items() if v != value)
            lines.append(row((f"`{name}`", question, f"{value}{where_text}",
                              meanings.get(value, "(not a documented value)"), others)))
    return "\n".join(lines)


def section(out, metrics=None):
    """The section: :func:`interpretations_table` with what it means; None without such parameters.

    ``out`` and ``metrics`` as every section's (:mod:`cosim.report.document`).
    """
    table = interpretations_table(load(out) if metrics is None else metrics)
    if not table:
        return None
    return "\n".join([
        "## Interpretations the paper leaves open", "",
        "Where the paper's text allows more than one reading, the controller has a "
        "parameter for each; the value the runs above used, and what it means:", "",
        table, "",
        "They move the results by 10-30 %: `docs/interpretations.md` in the "
        "repository gives the paper's text, both readings and their measured effect "
        "(30 seeds each), and the Robustness section below varies them."])

