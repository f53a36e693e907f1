"""Large signals: the linear and the nonlinear plant FMU under the same open-loop inputs.

The identified model (Eq. 1, ``PneumaticIsolationTable.fmu``) and the physical
table (``PneumaticIsolationTableNonlinear.fmu``, ``docs/nonlinear_model.md``)
share their linearization at the equilibrium, so they agree for small inputs
and part for large ones. :func:`compare_plants` runs both FMUs through the
fmpy master (:func:`cosim.host.fmus.run_cosim`, open loop) on the inputs of
:data:`CASES`:

- ``pulse_5ms``: the paper's 5 ms G+ pulse (Fig. 6), a small signal;
- ``pulse_200ms_plus``: a 200 ms G+ pulse (the spring pressure rises several
  kPa);
- ``pulse_200ms_minus``: a 200 ms G- pulse (the exhaust flow falls with the
  spring pressure);
- ``ball_impulse``: the paper's ball impulse with the valves closed.

The nonlinear plant's valve lag ``tau_v`` is counted inside its transport
delay by default (``tau_v_in_L``: the command waits ``L - tau_v``, then the
valves open with time constant ``tau_v``; a first-order lag acts at the
table's frequencies like a delay ``tau_v``), so both plants have the same
total delay and the departure is the physics of the air. With the other
reading (``tau_v_in_L = false``: the lag on top of ``L``) each pulse case is
also run on the linear plant with the equivalent delay ``L + tau_v``
(``against_lagged``), which separates the valves' opening time from the
physics of the air again.

:func:`departure` turns the arrays into the departure numbers (no plotting
there); :func:`draw` makes the figure; :func:`write_outputs` writes
``large_signals.png`` and ``departure.json``. Units: SI (m, Pa, kg, s)
everywhere in the numbers; the figure shows um or mm and kPa.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.host.fmi import ExtractedFmu
from cosim.host.fmus import run_cosim
from cosim.host.interface import parameter_starts
from cosim.host.schedule import Schedule
from cosim.layout import DEPARTURE, LARGE_SIGNALS_FIGURE
from fmu_build.catalogue import plant_fmu
from plant_fmu.nonlinear.plant import NonlinearParameters, state_from_deviations
from plant_fmu.parameters import command_delay, physical_parameters, plant_coefficients
from table_model.model import VALVE_FLOW_MINUS, PlantCoefficients, conserved_air_weights

from .scenarios import Pulse

__all__ = ["ComparisonCase", "CASES", "LINEAR_MODEL", "NONLINEAR_MODEL", "compare_plants",
           "departure", "air_added_linear", "air_added_nonlinear",
           "fmu_parameters", "figure", "draw", "write_outputs", "summary_lines", "FIGURE",
           "NUMBERS", "PlantComparisonError"]

LINEAR_MODEL = plant_fmu("linear").model
NONLINEAR_MODEL = plant_fmu("nonlinear").model
#: File names written by :func:`write_outputs` (the report reads them).
FIGURE, NUMBERS = LARGE_SIGNALS_FIGURE, DEPARTURE
_STATE = ("z", "dz", "p_a", "p_b")


class PlantComparisonError(ValueError):
    """The FMUs given cannot be compared (the text names the file and what is wrong)."""


@dataclass(frozen=True)
class ComparisonCase:
    """One open-loop input applied to both plants.

    Attributes
    ----------
    key : str
        Name of the case in ``departure.json``.
    label : str
        One line for the figure and the report.
    pulse : Pulse or None
        The valve command; None for no command (u = 0).
    impulse_time : float or None
        Time of the ball's impulse [s] (the plants' default impulse); None
        for no impulse.
    """

    key: str
    label: str
    pulse: Pulse | None = None
    impulse_time: float | None = None

    def __call__(self, t):
        """The command ``u(t)`` [kg/s]."""
        return 0.0 if self.pulse is None else self.pulse(t)

    @property
    def air_commanded(self):
        """Air the command asks for, ``level * duration`` [kg] (0 without a pulse)."""
        return 0.0 if self.pulse is None else self.pulse.level * self.pulse.duration

    def plant_parameters(self):
        """The parameters both plant FMUs get for this case."""
        if self.impulse_time is None:
            return {"impulse": 0.0}
        return {"impulse_time": self.impulse_time}


#: The four inputs, in figure order.
CASES = (
    ComparisonCase("pulse_5ms", "G+ for 5 ms (small signal)", Pulse(0.1, 0.005)),
    ComparisonCase("pulse_200ms_plus", "G+ for 200 ms", Pulse(0.1, 0.200)),
    ComparisonCase("pulse_200ms_minus", "G- for 200 ms", Pulse(0.1, 0.200, VALVE_FLOW_MINUS)),
    ComparisonCase("ball_impulse", "ball impulse at 0.5 s, u = 0", None, 0.5),
)


def fmu_parameters(fmu, overrides=None):
    """``{name: value}`` of an FMU's parameters: its start values, then ``overrides``.

    Raises
    ------
    KeyError
        An override names no parameter of the FMU.
    """
    values = parameter_starts(fmu.model_description)
    for name in overrides or {}:
        if name not in values:
            raise KeyError(f"{fmu.path.name} has no parameter {name!r}")
    return {**values, **(overrides or {})}



def air_added_linear(x, x0, coeffs):
    """Air added to the linear plant between states ``x0`` and ``x`` [kg].

    The conserved quantity ``w @ x`` (:func:`table_model.model.conserved_air_weights`)
    changes by ``b_u`` per kilogram of air.
    """
    w = conserved_air_weights(coeffs)
    return float(w @ (np.asarray(x, float) - np.asarray(x0, float))) / coeffs.b_u


def air_added_nonlinear(x, x0, params):
    """Air added to spring plus tank of the nonlinear plant between ``x0`` and ``x`` [kg].

    From the reported ``[z, dz, p_a, p_b]`` by the polytrope
    (:func:`plant_fmu.nonlinear.plant.state_from_deviations`).
    """
    def mass(state):
        X = state_from_deviations(state, params)
        return X[2] + X[3]
    return float(mass(x) - mass(x0))


def _relative(a, b):
    """``(a - b) / |b|``, None where ``b`` is 0."""
    return None if b == 0 else float((a - b) / abs(b))


def departure(z_lin, z_nl, p_a_lin, p_a_nl, P0):
    """How far the nonlinear plant's response departs from the linear one's.

    Parameters
    ----------
    z_lin, z_nl : array_like
        Displacement of the linear and the nonlinear plant at the same
        instants [m].
    p_a_lin, p_a_nl : array_like
        Spring pressure deviation of each [Pa].
    P0 : float
        Equilibrium pressure of the nonlinear plant [Pa].

    Returns
    -------
    dict
        ``peak_linear``, ``peak_nonlinear``: max |z| [m]; ``max_difference``:
        max |z_nl - z_lin| [m]; ``departure``: that over ``peak_linear`` [-];
        ``final_linear``, ``final_nonlinear``: z at the last instant [m];
        ``final_relative_difference``: ``(final_nonlinear - final_linear) /
        |final_linear|`` [-], None if the linear plant returns to rest within
        1e-3 of its peak (no permanent displacement to compare);
        ``pressure_peak_linear``, ``pressure_peak_nonlinear``: max |p_a| / P0 [-].
    """
    z_lin, z_nl = np.asarray(z_lin, float), np.asarray(z_nl, float)
    if z_lin.shape != z_nl.shape or z_lin.size == 0:
        raise ValueError(f"z_lin and z_nl must be the same non-empty shape, got {z_lin.shape} "
                         f"and {z_nl.shape}")
    if not P0 > 0:
        raise ValueError(f"P0 = {P0!r} Pa must be > 0")
    peak_lin, peak_nl = float(np.abs(z_lin).max()), float(np.abs(z_nl).max())
    diff = float(np.abs(z_nl - z_lin).max())
    final_lin, final_nl = float(z_lin[-1]), float(z_nl[-1])
    at_rest = abs(final_lin) <= 1e-3 * peak_lin
    return {"peak_linear": peak_lin, "peak_nonlinear": peak_nl, "max_difference": diff,
            "departure": diff / peak_lin if peak_lin > 0 else None,
            "final_linear": final_lin, "final_nonlinear": final_nl,
            "final_relative_difference": None if at_rest else _relative(final_nl, final_lin),
            "pressure_peak_linear": float(np.abs(p_a_lin).max()) / P0,
            "pressure_peak_nonlinear": float(np.abs(p_a_nl).max()) / P0}


def _check_model(fmu, model):
    name = fmu.model_description.modelName
    if name != model:
        raise PlantComparisonError(f"{fmu.path} is the FMU of model {name}, not {model}")


def _state(data, k):
    return [float(data[n][k]) for n in _STATE]


@dataclass(frozen=True)
class _Context:
    """What every case's numbers need from the two FMUs' parameters."""

    P0: float                       # equilibrium pressure of the nonlinear plant [Pa]
    coeffs: PlantCoefficients       # the linear plant's
    physical: NonlinearParameters   # the nonlinear plant's
    L_lagged: float                 # the nonlinear plant's delay as one: command's + tau_v [s]
    L_linear: float                 # the linear plant's L [s]
    impulse: float                  # the ball's impulse [N s]


def _case_numbers(case, runs, ctx):
    lin, nl = runs["linear"], runs["nonlinear"]
    numbers = {"label": case.label,
               **departure(lin["z"], nl["z"], lin["p_a"], nl["p_a"], ctx.P0)}
    if case.pulse is None:
        numbers["impulse"] = {"time": case.impulse_time, "size": ctx.impulse}
        return numbers
    numbers["input"] = {"start": case.pulse.start, "duration": case.pulse.duration,
                        "level": case.pulse.level}
    added_lin = air_added_linear(_state(lin, -1), _state(lin, 0), ctx.coeffs)
    added_nl = air_added_nonlinear(_state(nl, -1), _state(nl, 0), ctx.physical)
    numbers["air"] = {"commanded": case.air_commanded, "linear": added_lin,
                      "nonlinear": added_nl,
                      "relative_difference": _relative(added_nl, added_lin)}
    lag = runs.get("linear_lagged")
    if lag is None:
        return numbers                  # the same total delay: the departure above is it
    d = departure(lag["z"], nl["z"], lag["p_a"], nl["p_a"], ctx.P0)
    # Relative to the lagged linear run's own peak: the delay moves the peak too.
    numbers["against_lagged"] = {
        "L": ctx.L_lagged, "peak_linear": d["peak_linear"],
        "max_difference": d["max_difference"], "departure": d["departure"],
        "final_relative_difference": d["final_relative_difference"]}
    return numbers


def compare_plants(linear_fmu, nonlinear_fmu, cases=CASES, stop_time=3.0, T_plant=0.005,
                   nonlinear_overrides=None):
    """Run every case on both plant FMUs and compute the departure numbers.

    Parameters
    ----------
    linear_fmu, nonlinear_fmu : path-like
        ``PneumaticIsolationTable.fmu`` and ``PneumaticIsolationTableNonlinear.fmu``.
    cases : sequence of ComparisonCase
    stop_time : float
        Length of every run [s].
    T_plant : float
        Communication step [s].
    nonlinear_overrides : dict, optional
        Parameters of the nonlinear FMU (e.g. ``{"tau_v": 0.0}``), every case.

    Returns
    -------
    dict
        ``"settings"``: steps, P0 [Pa], tau_v [s], ``tau_v_in_L``, both L and
        the nonlinear plant's delay as one (``L_equivalent``, its command's
        delay + tau_v) [s], the FMUs (path, GUID) and the overrides;
        ``"cases"``: ``{key: numbers}`` (:func:`departure` plus ``air`` [kg]
        for the pulses, and ``against_lagged`` where ``L_equivalent`` is not
        the linear plant's L; ``impulse`` [s, N s] for the ball); ``"runs"``:
        ``{key: {"linear", "nonlinear"[, "linear_lagged"]: data}}`` with the
        master's arrays (not written to ``departure.json``).

    Raises
    ------
    PlantComparisonError
        An FMU is not of the expected model.
    """
    schedule = Schedule(T_plant=T_plant, T_y=T_plant, stop_time=stop_time)
    overrides = dict(nonlinear_overrides or {})
    fmus = {}
    try:
        for role, path, model in (("linear", linear_fmu, LINEAR_MODEL),
                                  ("nonlinear", nonlinear_fmu, NONLINEAR_MODEL)):
            fmus[role] = ExtractedFmu(path)
            _check_model(fmus[role], model)
        lin_values = fmu_parameters(fmus["linear"])
        nl_values = fmu_parameters(fmus["nonlinear"], overrides)
        physical = physical_parameters(nl_values)
        ctx = _Context(P0=physical.P0, coeffs=plant_coefficients(lin_values), physical=physical,
                       # The command's delay plus the valve lag as a delay.
                       L_lagged=command_delay(nl_values) + float(nl_values["tau_v"]),
                       L_linear=float(lin_values["L"]), impulse=float(nl_values["impulse"]))
        numbers, runs = {}, {}
        for case in cases:
            params = case.plant_parameters()
            r = {"linear": run_cosim(schedule, fmus["linear"], plant_params=params,
                                     open_loop_u=case),
                 "nonlinear": run_cosim(schedule, fmus["nonlinear"],
                                        plant_params={**overrides, **params}, open_loop_u=case)}
            if case.pulse is not None and not math.isclose(ctx.L_lagged, ctx.L_linear,
                                                           rel_tol=0, abs_tol=1e-12):
                r["linear_lagged"] = run_cosim(schedule, fmus["linear"],
                                               plant_params={**params, "L": ctx.L_lagged},
                                               open_loop_u=case)
            runs[case.key] = r
            numbers[case.key] = _case_numbers(case, r, ctx)
        settings = {"T_plant": T_plant, "stop_time": stop_time, "P0": ctx.P0,
                    "tau_v": float(nl_values["tau_v"]), "tau_v_in_L": bool(nl_values["tau_v_in_L"]),
                    "L_linear": float(lin_values["L"]), "L_nonlinear": float(nl_values["L"]),
                    "L_equivalent": ctx.L_lagged, "nonlinear_overrides": overrides,
                    "fmus": {role: {"path": str(Path(f.path)), "guid": f.model_description.guid}
                             for role, f in fmus.items()}}
    finally:
        for f in fmus.values():
            f.cleanup()
    return {"settings": settings, "cases": numbers, "runs": runs}


# --- text -------------------------------------------------------------------------------

def _pct(x, digits=2, sign=""):
    """``x`` [-] in percent (``sign="+"``: always signed), "n/a" for None."""
    return "n/a" if x is None else f"{x * 100:{sign}.{digits}g} %"


def summary_lines(numbers):
    """One line per case: the departure numbers of ``departure.json``'s ``cases``."""
    lines = []
    for key, c in numbers.items():
        text = (f"{key}: peak |z| {c['peak_linear'] * 1e6:.4g} / {c['peak_nonlinear'] * 1e6:.4g}"
                f" um (linear / nonlinear), max |z_nl - z_lin| {_pct(c['departure'])} of the "
                f"linear peak")
        if c.get("against_lagged"):
            a = c["against_lagged"]
            text += (f" ({_pct(a['departure'])} against L = {a['L'] * 1e3:.4g} ms, of that "
                     f"run's peak)")
        if c["final_relative_difference"] is not None:
            text += f", final z {_pct(c['final_relative_difference'], sign='+')} off"
        text += (f", peak |p_a| {_pct(c['pressure_peak_linear'])} / "
                 f"{_pct(c['pressure_peak_nonlinear'])} of P0")
        if c.get("air"):
            air = c["air"]
            text += (f", air added {air['linear'] * 1e6:+.4g} / {air['nonlinear'] * 1e6:+.4g} mg "
                     f"({_pct(air['relative_difference'], sign='+')})")
        lines.append(text)
    return lines


# --- figure -----------------------------------------------------------------------------

def _z_scale(peak):
    return (1e6, "um") if peak < 1e-3 else (1e3, "mm")


def _title(case, c, scale, unit):
    lines = [case.label,
             f"max|z_nl - z_lin| = {_pct(c['departure'])} of the linear peak "
             f"{c['peak_linear'] * scale:.3g} {unit}"]
    if c.get("against_lagged"):
        lines.append(f"{_pct(c['against_lagged']['departure'])} against L + tau_v = "
                     f"{c['against_lagged']['L'] * 1e3:.3g} ms (of its peak)")
    if c["final_relative_difference"] is not None:
        lines.append(f"final z lin / nl {c['final_linear'] * scale:.4g} / "
                     f"{c['final_nonlinear'] * scale:.4g} {unit} "
                     f"({_pct(c['final_relative_difference'], sign='+')})")
    else:
        lines.append("final z: both back at rest")
    lines.append(f"peak |p_a| lin / nl {_pct(c['pressure_peak_linear'])} / "
                 f"{_pct(c['pressure_peak_nonlinear'])} of P0")
    if c.get("air"):
        air = c["air"]
        lines.append(f"air lin / nl {air['linear'] * 1e6:+.4g} / {air['nonlinear'] * 1e6:+.4g} mg"
                     f" ({_pct(air['relative_difference'], sign='+')})")
    return "\n".join(lines)


def figure(result, cases=CASES):
    """The figure: one column per case; rows z of both plants, their difference, p_a.

    Parameters
    ----------
    result : dict
        :func:`compare_plants`'s result (its ``runs``, ``cases``, ``settings``).
    cases : sequence of ComparisonCase
        Column order; cases without runs in ``result`` are left out.

    Returns
    -------
    matplotlib.figure.Figure
        Every axis has a label ``"z <key>"``, ``"difference <key>"`` or
        ``"p_a <key>"``; the z axes' titles carry the departure numbers.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = [c for c in cases if c.key in result["runs"]]
    fig, axes = plt.subplots(3, len(cases), figsize=(4.2 * len(cases), 9.0), squeeze=False,
                             sharex="col", gridspec_kw={"height_ratios": [3, 2, 2]})
    for col, case in enumerate(cases):
        runs, c = result["runs"][case.key], result["cases"][case.key]
        t = runs["linear"]["time"]
        scale, unit = _z_scale(max(c["peak_linear"], c["peak_nonlinear"]))
        ax = axes[0, col]
        ax.plot(t, runs["linear"]["z"] * scale, color="tab:blue", label="linear (Eq. 1)")
        ax.plot(t, runs["nonlinear"]["z"] * scale, color="tab:red", ls="--", label="nonlinear")
        if "linear_lagged" in runs:
            ax.plot(t, runs["linear_lagged"]["z"] * scale, color="tab:green", ls=":", lw=2,
                    label=f"linear, L + tau_v = {c['against_lagged']['L'] * 1e3:.3g} ms")
        ax.set_title(_title(case, c, scale, unit), fontsize=8)
        ax.set_label(f"z {case.key}")
        ax.set_ylabel(f"z [{unit}]")
        ax.legend(fontsize=7, loc="best")
        axd = axes[1, col]
        axd.plot(t, (runs["nonlinear"]["z"] - runs["linear"]["z"]) * 1e6, color="tab:red",
                 label="nonlinear - linear")
        if "linear_lagged" in runs:
            axd.plot(t, (runs["nonlinear"]["z"] - runs["linear_lagged"]["z"]) * 1e6,
                     color="tab:green", ls=":", lw=2, label="nonlinear - linear (L + tau_v)")
        axd.set_label(f"difference {case.key}")
        axd.set_ylabel("z difference [um]")
        axd.legend(fontsize=7, loc="best")
        axp = axes[2, col]
        axp.plot(t, runs["linear"]["p_a"] * 1e-3, color="tab:blue", label="linear")
        axp.plot(t, runs["nonlinear"]["p_a"] * 1e-3, color="tab:red", ls="--", label="nonlinear")
        axp.set_label(f"p_a {case.key}")
        axp.set_ylabel("p_a (spring, from P0) [kPa]")
        axp.set_xlabel("time t [s]")
        axp.legend(fontsize=7, loc="best")
        for a in (ax, axd, axp):
            a.grid(True, alpha=0.3)
            a.set_xlim(t[0], t[-1])
    fig.suptitle(f"Linear vs nonlinear plant FMU, open loop (P0 = "
                 f"{result['settings']['P0'] * 1e-3:.5g} kPa, tau_v = "
                 f"{result['settings']['tau_v'] * 1e3:.3g} ms)", fontsize=11)
    fig.tight_layout()
    return fig


def draw(result, path, cases=CASES):
    """Write :func:`figure` as a PNG to ``path`` (a ``.part.png`` file, renamed); return it."""
    from .figures import save_figure
    path = Path(path)
    return save_figure(figure(result, cases), path.parent, path.name)


def _json_ready(x):
    if isinstance(x, dict):
        return {k: _json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_ready(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_outputs(result, folder):
    """Write ``large_signals.png`` and ``departure.json`` into ``folder``; return both paths.

    ``departure.json``: ``{"format": 1, "settings": ..., "cases": {key: numbers}}``
    (:func:`compare_plants`), SI units. Each file is written to a ``.part`` file
    and renamed, so a reader never sees half a file.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    png = draw(result, folder / FIGURE)
    data = {"format": 1, "settings": result["settings"], "cases": result["cases"]}
    path = folder / NUMBERS
    part = path.with_name(path.name + ".part")
    part.write_text(json.dumps(_json_ready(data), indent=1) + "\n", encoding="utf-8")
    os.replace(part, path)
    return png, path
