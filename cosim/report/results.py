"""A folder's scenario results (``NAME/metrics.json``) and the settings that produced them.

Scenarios run with different settings are never combined silently: the
report compares what :func:`settings_of` gives of each before it puts two
scenarios' numbers side by side.
"""

from __future__ import annotations

import json
from pathlib import Path

from cosim.layout import METRICS
from cosim.paper.scenarios import SCENARIOS

__all__ = ["load", "settings_of", "compatible", "mixed_settings", "overrides_text",
           "describe_settings", "short_settings", "plant_model"]


def load(out):
    """``{scenario: metrics.json}`` of every scenario in ``out``, in the scenarios' order."""
    metrics = {}
    for name in SCENARIOS:
        path = Path(out) / name / METRICS
        if path.is_file():
            metrics[name] = json.loads(path.read_text(encoding="utf-8"))
    return metrics


def settings_of(m):
    """The settings of a scenario's results that must agree to combine them, or None if unknown.

    Parameters
    ----------
    m : dict
        A scenario's ``metrics.json``.

    Returns
    -------
    dict or None
        ``engine``, ``seed``, ``overrides`` (as given), ``fmus`` (``{role:
        GUID}`` or ``"inprocess"``) and ``plant_model``; None for results that
        record no provenance.
    """
    p = m.get("provenance")
    if not p:
        return None
    fmus = p["fmus"] if p["fmus"] == "inprocess" else {r: d["guid"] for r, d in p["fmus"].items()}
    return {"engine": p["engine"], "seed": p["seed"], "overrides": p["overrides"], "fmus": fmus,
            "plant_model": p.get("plant_model", "linear")}


def compatible(a, b):
    """Whether two :func:`settings_of` may be combined: the same engine, seed, overrides,
    plant model and FMUs (of the roles both use); never when either is unknown."""
    if a is None or b is None:
        return False
    if any(a[k] != b[k] for k in ("engine", "seed", "overrides", "plant_model")):
        return False
    if isinstance(a["fmus"], dict) and isinstance(b["fmus"], dict):
        # An open-loop scenario uses no controller: compare the roles both use.
        return all(a["fmus"][r] == b["fmus"][r] for r in a["fmus"].keys() & b["fmus"].keys())
    return a["fmus"] == b["fmus"]


def mixed_settings(metrics):
    """Whether the scenarios in ``metrics`` ({name: metrics.json}) differ in their settings."""
    settings = [settings_of(m) for m in metrics.values()]
    return any(not compatible(a, b) for i, a in enumerate(settings) for b in settings[i + 1:])


def overrides_text(overrides):
    """``{"plant": {...}, "controller": {...}}`` as ``plant.NAME=VALUE, ...``; "none" if empty."""
    items = [f"{role}.{name}={value}" for role in ("plant", "controller")
             for name, value in sorted((overrides or {}).get(role, {}).items())]
    return ", ".join(items) if items else "none"


def describe_settings(m):
    """One line: engine, base seed, overrides and FMU GUIDs of a scenario's results."""
    s = settings_of(m)
    if s is None:
        return "unknown (results without provenance, from an older version)"
    fmus = ("no FMUs (in-process cores)" if s["fmus"] == "inprocess" else
            ", ".join(f"{role} {guid}" for role, guid in s["fmus"].items()))
    return (f"engine {s['engine']}, base seed {s['seed']}, overrides: "
            f"{overrides_text(s['overrides'])}; FMUs: {fmus}")


def short_settings(m):
    """A scenario's settings in a few words (a claims table's last column)."""
    s = settings_of(m)
    if s is None:
        return "unknown"
    parts = [f"seed {s['seed']}"]
    if s["engine"] != "fmu":
        parts.append(s["engine"])
    if overrides_text(s["overrides"]) != "none":
        parts.append("set " + overrides_text(s["overrides"]))
    if isinstance(s["fmus"], dict):
        build = (m.get("provenance") or {}).get("build")
        parts.append(("native " if build == "native" else "") + "FMUs "
                     + "/".join(g.strip("{}")[:8] for g in s["fmus"].values()))
    return ", ".join(parts)


def plant_model(m):
    """The plant model (``"linear"``, ``"nonlinear"``) of a scenario's results, None if unknown."""
    s = settings_of(m)
    return None if s is None else s["plant_model"]

