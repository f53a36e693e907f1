"""The report's sections of the scenarios: one per scenario present, in the scenarios' order.

Each gives the scenario's figure of the paper and summary, its own table
(:data:`TABLES`: the experiment next to the paper's Tables 1 and 2, the
metrics of each closed-loop case, the Kalman filter's error variances, the
open-loop pulses), its figures and what produced it (:mod:`.provenance`).
"""

from __future__ import annotations

from pathlib import Path

from cosim.paper.claims import PAPER
from cosim.paper.scenarios import SCENARIOS

from .provenance import provenance_lines
from .results import load
from .text import num

__all__ = ["section", "TABLES"]


def _experiment_tables(m):
    paper_rmse = {"proposed": [9.57e-5, 8.99e-5, 3.97e-5, 3.97e-5, 4.30e-5, 6.65e-5, 2.38e-5,
                               4.08e-5, 1.67e-5, 2.56e-5],
                  "conventional": [2.29e-4, 1.02e-4, 5.88e-5, 9.89e-5, 8.91e-5, 5.10e-5, 9.03e-5,
                                   2.24e-4, 9.29e-5, 3.16e-5]}
    paper_conv = {"proposed": [None, None, 0.940, 0.920, 0.800, 1.10, 0.280, 1.10, 0.760, 0.380],
                  "conventional": [None, None, 1.28, None, 2.66, 0.880, 2.00, None, None, 0.920]}
    lines = ["| case | RMSE proposed: paper | sim. | RMSE conventional: paper | sim. | "
             "conv. time proposed: paper | sim. | conv. time conventional: paper | sim. |",
             "|---|---|---|---|---|---|---|---|---|"]
    p, c = m["proposed"], m["conventional"]
    for k in range(10):
        lines.append(f"| case{k + 1} | {paper_rmse['proposed'][k]:.3g} | {p['rmse'][k]:.3g} | "
                     f"{paper_rmse['conventional'][k]:.3g} | {c['rmse'][k]:.3g} | "
                     f"{num(paper_conv['proposed'][k])} | {num(p['convergence_time'][k])} | "
                     f"{num(paper_conv['conventional'][k])} | {num(c['convergence_time'][k])} |")
    lines.append(f"| average | {PAPER['rmse_proposed']:.3g} | {p['rmse_mean']:.3g} | "
                 f"{PAPER['rmse_conventional']:.3g} | {c['rmse_mean']:.3g} | "
                 f"{PAPER['convergence_proposed']} | {num(p['convergence_mean'])} | "
                 f"{PAPER['convergence_conventional']} | {num(c['convergence_mean'])} |")
    return "\n".join(lines)


def _experiment(m):
    return ["Per run, next to the paper's Tables 1 and 2 (the paper's runs and ours share only "
            "the settings, not the noise):", "", _experiment_tables(m)]


def _cases(m):
    lines = ["| case | RMSE 2-4 s [m] | convergence time [s] | peak \\|z\\| [m] | "
             "valve switches |", "|---|---|---|---|---|"]
    for key, v in m.items():
        if isinstance(v, dict) and "rmse" in v:
            lines.append(f"| {key} | {v['rmse']:.3g} | {num(v['convergence_time'])} | "
                         f"{v['peak']:.3g} | {v['switches']} |")
    return lines


def _kalman(m):
    lines = ["| state | error variance, estimate / measurement | lag [ms] |", "|---|---|---|"]
    for s in ("z", "dz", "p_a", "p_b"):
        lines.append(f"| {s} | {m['variance_ratio'][s]:.3f} | {m['lag'][s] * 1e3:.0f} |")
    return lines


def _pulse(m):
    lines = ["| case | peak z [m] | final z [m] | analytic steady state [m] |",
             "|---|---|---|---|"]
    for key in ("pulse_5ms", "pulse_20ms"):
        v = m[key]
        lines.append(f"| {key} | {v['peak']:.4g} | {v['final']:.6g} | "
                     f"{v['analytic_steady_state']:.6g} |")
    return lines


#: Each scenario's table: ``metrics.json -> lines`` (a scenario not named has none).
TABLES = {"experiment": _experiment, "single-rate": _cases, "impulse": _cases,
          "kalman": _kalman, "pulse": _pulse}


def _scenario(out, name, m):
    scenario = SCENARIOS[name]
    lines = [f"## {scenario.paper}: `{name}`", "", scenario.summary + ".", ""]
    if name in TABLES:
        lines += TABLES[name](m) + [""]
    for png in sorted((out / name).glob("fig*.png")):
        lines += [f"![{png.stem}]({name}/{png.name})", ""]
    return "\n".join((lines + provenance_lines(m))[:-1])


def section(out, metrics=None):
    """Every scenario's section, one after the other; None without any scenario.

    Parameters
    ----------
    out : path-like
        The report's folder (each scenario's figures are ``out/NAME/fig*.png``).
    metrics : dict, optional
        ``{scenario: metrics.json}`` of ``out``; read from ``out`` if omitted.
    """
    out = Path(out)
    metrics = load(out) if metrics is None else metrics
    parts = [_scenario(out, name, metrics[name]) for name in SCENARIOS if name in metrics]
    return "\n\n".join(parts) if parts else None
