"""Write the FMUs' reference results (``<Model>_ref.csv``, ``<Model>_in.csv``) from the cores.

Usage: python scripts/reference_results.py

For every run of :data:`fmu_build.references.REFERENCES` it computes, on the
plain-Python cores (the reference implementation; no FMU is built or loaded),
what that FMU alone gives under ``fmpy simulate`` with the run's input file,
and writes both files beside the FMU's readme:

- the impulse scenario (``cosim/paper/scenarios.py``, case ``proposed``: every
  FMU's defaults) is run as a closed loop by the in-process engine
  (``cosim/host/inprocess.py``), with the linear plant and, for the nonlinear
  plant's reference, with the nonlinear one;
- a plant gets the flow ``u`` the loop gave it as its input and is run again
  alone (open loop, on its core); the pulse scenario's cases are open loop anyway;
- the controller gets the measurements the loop gave it (every ``T_y``) and its
  core decides again on them; its outputs at ``t_i`` are those after its step
  from ``t_(i-1)`` (``t = 0``: before any step), as a communication point shows them;
- the rate transition gets the loop's ``U[1..4]``; its ``u`` after the step from
  ``t_k`` is ``U[j]`` of the period's decision for ``j`` =
  ``Schedule.output_index(k)``, the loop's own rule;
- the closed loop's outputs at ``t_k`` are the loop's at ``t_k``, with the
  decision taken at the last measurement (``t_k`` included), as the FMU shows them.

Every replay is checked against the loop it comes from (the same samples,
bit for bit) before anything is written. Input files are in fmpy's format,
every sample time twice (the value before and after it), so that fmpy holds
each value over its step and sets it exactly at every communication point.

The files are committed; the tests read them and never write them. Run this
script again only when a model changes on purpose, and say why in the commit.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from closed_loop_fmu.variables import VARIABLES as LOOP_VARIABLES
from controller_fmu.controller import MultirateController, on_output_grid
from controller_fmu.parameters import settings_from_parameters
from controller_fmu.variables import DEFAULT_PARAMETERS as CONTROLLER_DEFAULTS
from controller_fmu.variables import N_BUILT
from controller_fmu.variables import VARIABLES as CONTROLLER_VARIABLES
from cosim.host.inprocess import run_inprocess
from cosim.host.interface import PLANT_OUTPUTS
from cosim.host.schedule import Schedule
from cosim.paper.scenarios import SCENARIOS
from fmu_build.catalogue import CATALOGUE, REPO
from fmu_build.references import REFERENCES

__all__ = ["compute", "write_reference_csv", "main"]

_CONTROLLER_OUTPUTS = tuple(v.name for v in CONTROLLER_VARIABLES if v.causality == "output")
_LOOP_OUTPUTS = tuple(v.name for v in LOOP_VARIABLES if v.causality == "output")


def _case(reference):
    return next(c for c in SCENARIOS[reference.scenario].cases
                if c.key == reference.scenario_case)


def _plant_model(model):
    return CATALOGUE[model].plant_model or "linear"


def _closed_loop(case, plant_model):
    """The in-process loop over the case and one more controller period, and its schedule.

    The extra period gives the decision at the stop time (a closed-loop FMU's last
    communication point shows it; the loop records it only when it runs on).
    """
    s = case.schedule
    longer = Schedule(s.T_plant, s.T_y, s.stop_time + s.T_y, s.start_time)
    data = run_inprocess(longer, case.plant, case.controller, n_outputs=N_BUILT,
                         plant_model=plant_model)
    return data, s


def _same(a, b, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or not np.array_equal(a, b):
        raise AssertionError(f"{what}: the replay differs from the loop it comes from")


def _published(controller):
    """The controller FMU's outputs now, by name (controller_fmu/slave.py, _publish, every T_y)."""
    c, d = controller, controller.last
    U = on_output_grid(c.output, N_BUILT)
    values = (U + [U[0], d.J, d.V, d.dV, float(d.branch), float(d.iterations),
                   float(c.measurement_ok)] + c.estimate.tolist()
              + [float(c.settler is not None and c.settler.acting), c.rest])
    return dict(zip(_CONTROLLER_OUTPUTS, values, strict=True))


def _controller_replay(case, loop, schedule, decisions):
    """The controller core fed the loop's measurements: its outputs before and after each decision.

    Returns a list of ``decisions + 1`` dicts: before the first decision, then after each.
    """
    settings = settings_from_parameters({"T_y": schedule.T_y, **case.controller}, N_BUILT)
    controller = MultirateController(settings)
    rows = [_published(controller)]
    for i in range(decisions):
        k = i * schedule.ratio
        controller.decide(np.array([loop[f"{n}_meas"][k] for n in ("z", "dz", "p_a", "p_b")]))
        rows.append(_published(controller))
        for j in range(1, N_BUILT + 1):
            _same(rows[-1][f"U[{j}]"], loop[f"U[{j}]"][k],
                  f"controller U[{j}] at t = {loop['time'][k]}")
    return rows


def _held_input(times, columns, stop_time):
    """fmpy's input table of values held over steps: every sample time twice, before and after.

    ``columns[name][i]`` is held over ``[times[i], times[i + 1])``, the last to ``stop_time``.
    """
    n = len(times)
    rows = []
    for i in range(n):
        if i > 0:
            rows.append([times[i]] + [columns[name][i - 1] for name in columns])
        rows.append([times[i]] + [columns[name][i] for name in columns])
    rows.append([stop_time] + [columns[name][n - 1] for name in columns])
    table = np.array(rows, dtype=float)
    return {"time": table[:, 0], **{name: table[:, 1 + j] for j, name in enumerate(columns)}}


def _plant(reference, case):
    s = case.schedule
    n = s.n_ticks
    if case.open_loop is None:
        loop, _ = _closed_loop(case, _plant_model(reference.model))
        u = np.asarray(loop["u"][:n], float)
    else:
        loop = None
        u = np.array([float(case.open_loop(s.time(k))) for k in range(n)])

    def u_of_t(t):
        return u[round((t - s.start_time) / s.T_plant)]

    alone = run_inprocess(s, case.plant, open_loop_u=u_of_t,
                          plant_model=_plant_model(reference.model))
    _same(alone["u"][:n], u, "plant input")
    if loop is not None:
        for name in PLANT_OUTPUTS:
            _same(alone[name], loop[name][:n + 1], f"plant {name}")
    result = {"time": alone["time"], **{name: alone[name] for name in PLANT_OUTPUTS}}
    inputs = _held_input(alone["time"][:n], {"u": u, "f_d": np.zeros(n)}, s.stop_time)
    return result, inputs


def _controller(reference, case):
    loop, s = _closed_loop(case, "linear")
    periods = round((s.stop_time - s.start_time) / s.T_y)
    rows = _controller_replay(case, loop, s, periods)
    times = np.array([s.start_time + i * s.T_y for i in range(periods + 1)])
    result = {"time": times, **{name: np.array([r[name] for r in rows]) for name in rows[0]}}
    k = [i * s.ratio for i in range(periods)]
    _same(times[:-1], loop["time"][k], "controller times")
    inputs = _held_input(times[:-1], {n: np.asarray(loop[n][k]) for n in reference.inputs},
                         s.stop_time)
    return result, inputs


def _rate_transition(reference, case):
    loop, s = _closed_loop(case, "linear")
    n, r = s.n_ticks, s.ratio
    latched = [[loop[f"U[{j}]"][(k // r) * r] for j in range(1, N_BUILT + 1)] for k in range(n)]
    u = np.array([latched[k][s.output_index(k, N_BUILT)] for k in range(n)])
    _same(u, loop["u"][:n], "rate transition u")
    times = loop["time"][:n + 1]
    result = {"time": times, "u": np.concatenate([[0.0], u])}
    k = list(range(0, n, r))
    inputs = _held_input(loop["time"][k], {name: np.asarray(loop[name][k])
                                           for name in reference.inputs}, s.stop_time)
    return result, inputs


def _closed_loop_fmu(reference, case):
    loop, s = _closed_loop(case, "linear")
    n, r = s.n_ticks, s.ratio
    rows = _controller_replay(case, loop, s, n // r + 1)
    result = {"time": loop["time"][:n + 1]}
    for name in _LOOP_OUTPUTS:
        if name == "u" or name in PLANT_OUTPUTS:
            result[name] = np.asarray(loop[name][:n + 1], float)
        else:                       # the decision at the last measurement, t_k included
            result[name] = np.array([rows[k // r + 1][name] for k in range(n + 1)])
            if name in loop:
                _same(result[name], loop[name][:n + 1], f"closed loop {name}")
    return result, None


_BY_ROLE = {"plant": _plant, "controller": _controller, "rate_transition": _rate_transition,
            "closed_loop": _closed_loop_fmu}


def compute(reference):
    """``(result, inputs)`` of one reference run: ``{name: samples}``, ``time`` first.

    ``inputs`` is None for an FMU without inputs.
    """
    case = _case(reference)
    # The run's parameters beside the defaults are what a user gives fmpy: the case's.
    changed = {**case.plant, **{k: v for k, v in (case.controller or {}).items()
                                if CONTROLLER_DEFAULTS[k] != v}}
    if changed != dict(reference.start_values):
        raise ValueError(f"{reference.stem}: the start values {dict(reference.start_values)} "
                         f"are not the case's parameters beside the defaults, {changed}")
    return _BY_ROLE[CATALOGUE[reference.model].role](reference, case)


def _number(x):
    """Shortest text that reads back as the same double; whole numbers without a point."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"a reference value {x!r} is not finite")
    if x == int(x) and abs(x) < 2**53:
        return str(int(x))
    return repr(x)


def write_reference_csv(path, data):
    """Write ``{name: samples}`` as fmpy writes a result: quoted names, one row per time."""
    names = list(data)
    columns = [np.asarray(data[n], float) for n in names]
    lines = [",".join(f'"{n}"' for n in names)]
    lines += [",".join(_number(c[i]) for c in columns) for i in range(len(columns[0]))]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def main(argv=None):
    for reference in REFERENCES:
        result, inputs = compute(reference)
        write_reference_csv(REPO / reference.result_file, result)
        written = [reference.result_file]
        if inputs is not None:
            write_reference_csv(REPO / reference.input_file, inputs)
            written.append(reference.input_file)
        print(f"{reference.stem}: {len(result['time'])} points, {len(result) - 1} outputs -> "
              f"{', '.join(written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
