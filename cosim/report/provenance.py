"""What produced a scenario's results, as the list that ends its section of the report.

Read from the ``provenance`` of its ``metrics.json`` (:func:`cosim.paper.runner.provenance`):
the command, engine and seeds, the overrides and where they did not apply, the
FMUs (path, model, build, GUID, SHA-256), the package versions and the git commit.
"""

from __future__ import annotations

from .results import overrides_text

__all__ = ["provenance_lines"]


def provenance_lines(m):
    """The provenance of a scenario's ``metrics.json`` as Markdown lines, the last one empty."""
    p = m.get("provenance")
    if not p:
        return ["Provenance: not recorded (results from an older version; run the scenario "
                "again).", ""]
    lines = ["Provenance:", ""]
    if p.get("command"):
        lines.append(f"- command: `{p['command']}`")
    seeds = p["run_seeds"]
    seed_text = (f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]} .. {seeds[-1]}")
    lines.append(f"- engine: {p['engine']}; base seed {p['seed']} (plant noise seeds of the "
                 f"runs: {seed_text})")
    lines.append(f"- overrides (`--set`, every case): {overrides_text(p['overrides'])}")
    if p.get("not_applicable"):
        lines.append(f"- not applicable to this scenario (open loop, no controller): "
                     f"{', '.join(p['not_applicable'])}")
    skipped = {k: c["not_applicable"] for k, c in (p.get("cases") or {}).items()
               if c.get("not_applicable")}
    for item in sorted({i for items in skipped.values() for i in items}):
        lines.append(f"- not applicable to the case(s) "
                     f"{', '.join(k for k, items in skipped.items() if item in items)} "
                     f"(their own settings exclude it): {item}; they ran without it")
    if p["fmus"] == "inprocess":
        lines.append("- FMUs: none, the in-process Python cores")
    else:
        for role, d in p["fmus"].items():
            build = {"native": ", native C build", "python": ", pythonfmu build"}.get(
                d.get("build"), "")
            if d.get("fmi_version"):            # absent from results of before it was recorded
                build = f", FMI {d['fmi_version']}{build}"
            if d.get("interface") == "ScheduledExecution":
                build += ", by Scheduled Execution"
            lines.append(f"- {role} FMU: `{d['path']}`, model {d['model_name']}{build}, GUID "
                         f"`{d['guid']}`, SHA-256 `{d['sha256'][:16]}...`")
    versions = ", ".join(f"{k} {v}" for k, v in p["versions"].items() if v is not None)
    lines.append(f"- versions: {versions}")
    git = p.get("git")
    lines.append("- git commit: " + ("unknown" if not git else
                                     f"`{git['commit'][:12]}`" + (" with uncommitted changes"
                                                                  if git["dirty"] else "")))
    lines.append("- parameters of every case: `metrics.json` (`provenance.cases`)")
    return lines + [""]

