"""The report's "Nonlinear plant" section: the paper's claims on the physical table.

When ``out/nonlinear/`` holds scenario results (``cosim run all --plant
nonlinear``), sets every closed-loop claim on the linear plant next to the
nonlinear one and names the conclusions that do not survive; adds the
large-signal comparison of the two plants
(``out/nonlinear/large_signals/departure.json``, ``scripts/compare_plants.py``)
and every study with nonlinear cells (``out/studies/nonlinear/summary.json``
first: a ``plant`` axis times sensor noise off/on) where present.
"""

from __future__ import annotations

import json
from pathlib import Path

from cosim.layout import (DEPARTURE, LARGE_SIGNALS, LARGE_SIGNALS_FIGURE, NONLINEAR, REPORT,
                          STUDIES, SUMMARY)
from cosim.paper.scenarios import SCENARIOS
from plant_fmu.parameters import PLANT_DEFAULTS

from .claims import rows
from .results import describe_settings, load, plant_model, settings_of
from .text import CONCLUSION, VERDICT, interval_text, params_short, row

# The studies' statistics (scipy.stats) are imported by the functions that judge a
# study: a report of scenarios alone (cosim run) needs none.

__all__ = ["section", "NONLINEAR_STUDY"]

#: Study (``out/studies/NAME/``) with a ``plant`` axis, linear and nonlinear.
NONLINEAR_STUDY = "nonlinear"


def _closed_loop(name):
    return any(case.controller is not None for case in SCENARIOS[name].cases)


def _closed_loop_claims(metrics):
    """``{(scenario, ref, claim text): claim}`` of the closed-loop scenarios, in report order."""
    return {(name, c["ref"], c["claim"]): c for name, c in rows(metrics) if _closed_loop(name)}


def _change(lin, nl):
    """What happens to one claim from the linear to the nonlinear plant (a table cell)."""
    if lin is None:
        return "not run on the linear plant"
    if nl is None:
        return "not run on the nonlinear plant"
    if lin["holds"] is True and nl["holds"] is False:
        return "**does not survive**"
    if lin["holds"] is False and nl["holds"] is True:
        return "holds on the nonlinear plant only"
    return "same verdict"


def _claims_comparison(linear, nonlinear):
    """The closed-loop claims on both plants: table lines and the claims that do not survive."""
    lin, nl = _closed_loop_claims(linear), _closed_loop_claims(nonlinear)
    keys = list(lin) + [k for k in nl if k not in lin]
    lines = ["| scenario | paper | claim | linear plant: measured | verdict | nonlinear plant: "
             "measured | verdict | linear -> nonlinear |", "|---|---|---|---|---|---|---|---|"]
    lost = []
    for key in keys:
        a, b = lin.get(key), nl.get(key)
        change = _change(a, b)
        if change == "**does not survive**":
            lost.append(f"{key[1]} ({key[0]}): {key[2]}: linear plant {a['measured']} (holds), "
                        f"nonlinear plant {b['measured']} (does not hold).")
        cells = [key[0], key[1], key[2]]
        for c in (a, b):
            cells += ["not run", ""] if c is None else [c["measured"], VERDICT[c["holds"]]]
        cells.append(change)
        lines.append(row(cells))
    return lines, lost


def _settings_notes(linear, nonlinear):
    """Lines warning where the two plants' runs do not share their settings."""
    notes = []
    for name, m in nonlinear.items():
        model = plant_model(m)
        if model != "nonlinear":
            notes.append(f"> `{NONLINEAR}/{name}` was not run on the nonlinear plant (its "
                         f"provenance records {'no plant model' if model is None else model}); "
                         f"run `cosim run {name} --plant nonlinear` again.")
    for name in nonlinear.keys() & linear.keys():
        a, b = settings_of(linear[name]), settings_of(nonlinear[name])
        if a is None or b is None or any(a[k] != b[k] for k in ("engine", "seed", "overrides")):
            notes.append(f"> `{name}` was run with other settings on the two plants: linear "
                         f"{describe_settings(linear[name])}; nonlinear "
                         f"{describe_settings(nonlinear[name])}.")
    return notes


def _pct(x, digits=2, sign=""):
    """``x`` [-] in percent (``sign="+"``: always signed), "n/a" for None."""
    return "n/a" if x is None else f"{x * 100:{sign}.{digits}g} %"


def _lag_reading(settings):
    """How the nonlinear plant of a comparison counts its valve lag, in words."""
    if "tau_v_in_L" not in settings:
        return "the lag on top of L (a comparison from before tau_v_in_L)"
    return ("the lag counted inside L: the command waits L - tau_v" if settings["tau_v_in_L"]
            else "the lag on top of L")


def _large_signal_lines(folder, rel, command):
    """The two plants' large-signal comparison from ``departure.json``, or how to make it."""
    path = folder / DEPARTURE
    lines = ["### Large signals, open loop", ""]
    if not path.is_file():
        return lines + [f"No large-signal comparison of the two plants yet: `{command}` writes "
                        f"it (`{rel}/{DEPARTURE}`, `{rel}/{LARGE_SIGNALS_FIGURE}`).", ""]
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        s, cases = data["settings"], data["cases"]
        lines += [f"The same open-loop inputs on both plant FMUs (fmpy master, "
                  f"{s['stop_time']:g} s at T_plant = {s['T_plant'] * 1e3:g} ms; nonlinear "
                  f"plant: P0 = {s['P0']:.6g} Pa, valve time constant tau_v = "
                  f"{s['tau_v'] * 1e3:g} ms, {_lag_reading(s)}). Departure: max "
                  f"\\|z_nl - z_lin\\| over the linear plant's peak \\|z\\|; \"L + tau_v\": "
                  f"with the lag on top of L, against the linear plant with its delay "
                  f"lengthened by tau_v (a first-order valve lag acts like an extra delay "
                  f"tau_v), over that run's peak: what is left is the physics of the air.", "",
                  "| input | peak \\|z\\| linear / nonlinear [mm] | departure | against L + "
                  "tau_v | final z linear / nonlinear [mm] | final z, (nl - lin) / \\|lin\\| | "
                  "peak \\|p_a\\| / P0, linear / nonlinear | air added linear / nonlinear [mg] |",
                  "|---|---|---|---|---|---|---|---|"]
        for key, c in cases.items():
            lag = c.get("against_lagged")
            air = c.get("air")
            cells = [c.get("label", key),
                     f"{c['peak_linear'] * 1e3:.4g} / {c['peak_nonlinear'] * 1e3:.4g}",
                     _pct(c["departure"]),
                     _pct(lag["departure"]) if lag else
                     "(the same delay)" if c.get("air") else "(no valve)",
                     f"{c['final_linear'] * 1e3:.4g} / {c['final_nonlinear'] * 1e3:.4g}",
                     _pct(c["final_relative_difference"], sign="+")
                     if c["final_relative_difference"] is not None else "both back at rest",
                     f"{_pct(c['pressure_peak_linear'])} / "
                     f"{_pct(c['pressure_peak_nonlinear'])}",
                     f"{air['linear'] * 1e6:.4g} / {air['nonlinear'] * 1e6:.4g}" if air
                     else "none"]
            lines.append(row(cells))
        lines.append("")
    except (ValueError, KeyError, TypeError) as exc:
        return lines + [f"`{rel}/{DEPARTURE}` cannot be read ({type(exc).__name__}: {exc}); "
                        f"run `{command}` again.", ""]
    if (folder / LARGE_SIGNALS_FIGURE).is_file():
        lines += [f"![large signals]({rel}/{LARGE_SIGNALS_FIGURE})", ""]
    return lines


_BEATS = {"holds": "{beats} the conventional one (Tab. 1 holds)",
          "flips": "**loses to the conventional one (Tab. 1 flips)**",
          "not resolved": "does not beat the conventional one beyond chance (the interval "
                          "holds 0)",
          "no difference": "gives the conventional one's RMSE on every seed",
          "deterministic": "differs from the conventional one by the same amount on every "
                           "seed (one outcome, not judged)",
          "no interval": "has no interval (fewer than 2 seeds)",
          "no data": "has no data"}


def _noise_of(params):
    """``True``/``False`` (sensor noise on/off) of a study cell, None if it does not say."""
    for name in ("plant.sensor_noise", "sensor_noise"):
        if name in params:
            value = params[name]
            return value if isinstance(value, bool) else str(value).lower() in ("true", "1")
    if "plant.noise_scale" in params:
        return float(params["plant.noise_scale"]) > 0
    return None


def _study_base(summary):
    """``{parameter: base value}`` of a study: what the sub-grids that do not vary it fix."""
    base = {}
    for grid in summary.get("subgrids") or []:
        for name, value in (grid.get("fixed") or {}).items():
            base.setdefault(name, value)
    return base


def _plant_study_cells(summary):
    """``[(plant, noise, others, cell)]`` of a study with a ``plant`` axis, linear first.

    ``others`` holds the cell's remaining parameters that depart from the
    study's base values and that its plant model has (a cell carries every
    varied parameter, e.g. the nonlinear plant's tau_v in a linear cell,
    where it does nothing).
    """
    base_plant = summary["study"].get("plant", "linear")
    base = _study_base(summary)
    out = []
    for cell in summary["cells"]:
        params = dict(cell["params"])
        plant = params.pop("plant", base_plant)
        noise = _noise_of(params)
        for name in ("plant.sensor_noise", "sensor_noise", "plant.noise_scale"):
            params.pop(name, None)
        own = PLANT_DEFAULTS.get(plant, {})
        params = {k: v for k, v in params.items()
                  if (not k.startswith("plant.") or k.split(".", 1)[1] in own)
                  and (k not in base or base[k] != v)}
        out.append((plant, noise, params, cell))
    order = {"linear": 0, "nonlinear": 1}
    return sorted(out, key=lambda x: (order.get(x[0], 2), str(x[0]), bool(x[1]), x[3]["cell"]))


def _shared(params):
    """The parameters both plant models have (what a linear and a nonlinear cell can share)."""
    return {k: v for k, v in params.items() if not k.startswith("plant.")
            or all(k.split(".", 1)[1] in d for d in PLANT_DEFAULTS.values())}


_NOISE_TEXT = {True: "sensor noise on", False: "sensor noise off",
               None: "sensor noise as in the base scenario"}


def _study_sentences(summary, name=NONLINEAR_STUDY):
    """One sentence per nonlinear cell and its linear counterpart; the conclusions lost.

    A linear cell is the counterpart of a nonlinear one when it has the same
    noise and the same settings of the parameters both plants have; linear
    cells without a nonlinear counterpart (another sub-grid's) are left out.
    """
    from cosim.studies.cell_stats import conclusions
    pct = f"{summary['study']['confidence']:.0%}"
    scenario = summary["study"].get("scenario")
    where = f"`{name}`" + (f" ({scenario})" if scenario else "")
    cells = _plant_study_cells(summary)

    def counterpart(noise, others):
        return next((c[3] for c in cells if c[0] == "linear" and c[1] == noise
                     and _shared(c[2]) == _shared(others)), None)

    base_of = {id(cell): counterpart(noise, others)
               for plant, noise, others, cell in cells if plant != "linear"}
    shown = {id(b) for b in base_of.values() if b is not None}
    lines, lost = [], []
    for plant, noise, others, cell in cells:
        if plant == "linear" and id(cell) not in shown:
            continue
        v = conclusions(cell)
        extra = f" ({params_short(others)})" if others else ""
        d = (cell.get("difference") or {}).get("rmse")
        n = d.get("n") if d else 0
        beats = _BEATS[v["rmse"]].format(beats="beats" if plant == "linear" else "still beats")
        lines.append(f"- {str(plant).capitalize()} plant, {_NOISE_TEXT[noise]}{extra}: the "
                     f"proposed method {beats}; RMSE proposed - conventional "
                     f"{interval_text(d, 1e6)} um ({pct} interval, {n} paired seeds); Tab. 2 "
                     f"(settle share): {CONCLUSION[v['settles']]}.")
        base = base_of.get(id(cell))
        if base is None:
            continue
        bv = conclusions(base)
        for key, what in (("rmse", "Tab. 1 (smaller RMSE)"),
                          ("settles", "Tab. 2 (settles more often)")):
            if bv[key] == "holds" and v[key] != "holds":
                setting = f", {params_short(others)}" if others else ""
                lost.append(f"{what} in the study {where}, {_NOISE_TEXT[noise]}{setting}: "
                            f"holds on the linear plant, {CONCLUSION[v[key]]} on the {plant} "
                            f"plant.")
    return lines, lost


def _has_nonlinear_cells(summary):
    base_plant = summary["study"].get("plant", "linear")
    return any(c["params"].get("plant", base_plant) != "linear" for c in summary["cells"])


def _nonlinear_study_lines(out):
    """Per study with nonlinear cells: its sentences; the lost conclusions; whether any."""
    lines, lost = [], []
    paths = sorted(Path(out).glob(f"{STUDIES}/*/{SUMMARY}"),
                   key=lambda p: (p.parent.name != NONLINEAR_STUDY, p.parent.name))
    found = False
    for path in paths:
        name = path.parent.name
        try:
            summary = json.loads(path.read_text(encoding="utf-8"))
            if not _has_nonlinear_cells(summary):
                continue
            s = summary["study"]
            sentences, study_lost = _study_sentences(summary, name)
        except (ValueError, KeyError, TypeError) as exc:
            lines += [f"### Study `{name}`", "",
                      f"`{STUDIES}/{name}/{SUMMARY}` cannot be read ({type(exc).__name__}: "
                      f"{exc}); run the study again.", ""]
            continue
        found = True
        lost += study_lost
        lines += [f"### Study `{name}`: the nonlinear plant against the linear one", "",
                  f"Base scenario `{s['scenario']}`, {s['seeds']['count']} seeds per cell and "
                  f"method, the same noise for both methods; the paired interval of proposed "
                  f"- conventional decides (Robustness section). Each nonlinear cell, and the "
                  f"linear cell of the same settings:", ""] + sentences + [""]
    if not found:
        lines += [f"### Study `{NONLINEAR_STUDY}`", "",
                  f"No study of both plants yet: `cosim sweep studies/{NONLINEAR_STUDY}.toml` "
                  f"(a `plant` axis, \"linear\" and \"nonlinear\", with the sensor noise off "
                  f"and on) writes `{STUDIES}/{NONLINEAR_STUDY}/{SUMMARY}` (see "
                  f"`docs/studies.md`).", ""]
    return lines, lost, found


def section(out, metrics=None):
    """The report's "Nonlinear plant" section, or None without nonlinear results.

    Parameters
    ----------
    out : path-like
        The report's folder. The nonlinear plant's scenarios are read from
        ``out/nonlinear/NAME/metrics.json`` (``cosim run all --plant
        nonlinear``), the large-signal comparison from
        ``out/nonlinear/large_signals/departure.json``
        (``scripts/compare_plants.py``) and the study of both plants from
        ``out/studies/nonlinear/summary.json``.
    metrics : dict, optional
        ``{scenario: metrics.json}`` of ``out`` itself (the linear plant's);
        read from ``out`` if omitted.

    Returns
    -------
    str or None
        Markdown: where the paper's conclusions do not survive the nonlinear
        plant, every closed-loop claim on both plants, the large-signal
        numbers and figure, the study's sentence per (plant, noise) cell;
        each missing piece replaced by a line saying how to produce it. None
        if ``out/nonlinear/`` has no scenario results, or if ``out``'s own
        results are the nonlinear plant's (the report of ``out/nonlinear``
        itself).
    """
    out = Path(out)
    metrics = load(out) if metrics is None else metrics
    if any(plant_model(m) == "nonlinear" for m in metrics.values()):
        return None
    folder = out / NONLINEAR
    nonlinear = load(folder)
    if not nonlinear:
        return None
    table, lost = _claims_comparison(metrics, nonlinear)
    rel = f"{NONLINEAR}/{LARGE_SIGNALS}"
    command = f"python scripts/compare_plants.py --out {folder / LARGE_SIGNALS}"
    large = _large_signal_lines(folder / LARGE_SIGNALS, rel, command)
    study, study_lost, with_study = _nonlinear_study_lines(out)
    lost += study_lost
    parts = ["## Nonlinear plant", "",
             "The controllers were designed on the identified linear model (Eq. 1); here the "
             "same scenarios run on the physical table of `docs/nonlinear_model.md` (air on a "
             "polytrope, spring volume changing with z, ISO 6358 valves with a first-order "
             "opening lag tau_v, 2 ms by default), whose linearization at the equilibrium is "
             "that model. Its scenarios: "
             f"[`{NONLINEAR}/{REPORT}`]({NONLINEAR}/{REPORT}).", ""]
    parts += _settings_notes(metrics, nonlinear)
    if parts[-1] != "":
        parts.append("")
    if lost:
        parts += ["**Where the paper's conclusions do not survive the nonlinear plant:**", ""]
        parts += [f"- {line}" for line in lost]
    else:
        parts += ["Every closed-loop claim that holds on the linear plant also holds on the "
                  "nonlinear plant" + (", and so do the study's conclusions." if with_study
                                       else ".")]
    parts += ["", "### Closed-loop claims on both plants", ""]
    if not metrics:
        parts += ["No linear-plant results in this folder: `cosim run all` writes them.", ""]
    parts += table + [""]
    parts += large
    parts += study + [""]
    return "\n".join(parts)


