"""The plants' parameters by their FMU names, and the plants built from them.

The FMUs and the in-process co-simulation both build the plant here, so a
parameter dict means the same thing to both: each value is judged by the
plant's variable table (:mod:`plant_fmu.variables`), as the FMU judges a set. Two plant models share one
interface: ``"linear"`` (the identified model, Eq. 1) and ``"nonlinear"``
(the physical table of :mod:`plant_fmu.nonlinear`).
"""

from __future__ import annotations

from fmu_support.rules import check_rules
from fmu_support.variables import check_names
from table_model.model import PlantCoefficients

from .noise import NoiseGenerator
from .nonlinear.physical import VALVE_LAG_RULES
from .nonlinear.plant import NonlinearParameters, NonlinearPlantSimulator
from .sensors import NoisySensors
from .simulator import PlantSimulator
from .variables import (LINEAR_VARIABLES, NONLINEAR_RULES, NONLINEAR_VARIABLES, check_parameters,
                        parameters_of)

__all__ = ["DEFAULT_PARAMETERS", "NONLINEAR_DEFAULT_PARAMETERS", "PLANT_DEFAULTS",
           "PLANT_BUILDERS", "build_plant",
           "build_nonlinear_plant", "physical_parameters", "plant_defaults", "check_valve_lag",
           "command_delay", "plant_coefficients"]

#: Every parameter of the plant with its default (units in the FMU's README).
DEFAULT_PARAMETERS = parameters_of(LINEAR_VARIABLES)

#: Every parameter of the nonlinear plant with its default: the physical parameters derived
#: from the identified model, the integrator's tolerance, and the linear plant's interface.
NONLINEAR_DEFAULT_PARAMETERS = parameters_of(NONLINEAR_VARIABLES)



def plant_defaults(model="linear"):
    """``{name: default}`` of the parameters of a plant model (``"linear"``/``"nonlinear"``)."""
    if model not in PLANT_DEFAULTS:
        raise ValueError(f"plant model {model!r} is not one of {', '.join(PLANT_DEFAULTS)}")
    return dict(PLANT_DEFAULTS[model])


def _values(params, variables, defaults, what):
    """Every parameter's value: the defaults, then ``params``, judged as the FMU judges them."""
    params = dict(params or {})
    check_names(params, defaults, what)
    return {**defaults, **check_parameters(variables, params)}


def _sensors(v):
    return NoisySensors(std=[v["sigma_z"], v["sigma_dz"], v["sigma_p_a"], v["sigma_p_b"]],
                        rng=NoiseGenerator(int(v["seed"])), enabled=bool(v["sensor_noise"]))


def check_valve_lag(values, model="nonlinear"):
    """Refuse a valve lag longer than the transport delay that includes it.

    Parameters
    ----------
    values : dict
        Every parameter of the plant ``model`` by name (``L``, ``tau_v``,
        ``tau_v_in_L`` for the nonlinear plant) [s].
    model : {"linear", "nonlinear"}
        The linear plant has no valve lag: nothing to check.

    Raises
    ------
    ValueError
        ``tau_v > L`` with ``tau_v_in_L``, in one line naming both (the rule of
        :data:`plant_fmu.nonlinear.physical.VALVE_LAG_RULES`, one of the FMU's joint rules).
    """
    if model != "nonlinear":
        return
    # The parameters of an FMU built before tau_v_in_L have no such entry and the lag on
    # top of L: the rule's switch is off.
    check_rules(VALVE_LAG_RULES, {"tau_v_in_L": False, **values})


def command_delay(values):
    """The nonlinear plant's delay of the command before the valves' lag [s].

    ``L - tau_v`` when ``tau_v_in_L`` (the default: the identified L is the
    whole delay, and a first-order lag acts at the table's frequencies like a
    delay ``tau_v``), else ``L`` (also for the parameters of an FMU built
    before ``tau_v_in_L``, which had the lag on top of L).
    """
    L = float(values["L"])
    return L - float(values["tau_v"]) if values.get("tau_v_in_L", False) else L


def plant_coefficients(params=None):
    """The identified coefficients of Eq. 1 among FMU-style parameters of the linear plant.

    Parameters
    ----------
    params : dict, optional
        Any subset of :data:`DEFAULT_PARAMETERS`; the others keep their
        defaults.

    Returns
    -------
    PlantCoefficients

    Raises
    ------
    KeyError
        An unknown parameter.
    ValueError
        A value the FMU would refuse, in its words.
    """
    return _coefficients_of(_values(params, LINEAR_VARIABLES, DEFAULT_PARAMETERS, "the plant"))


def _coefficients_of(values):
    return PlantCoefficients(**{name: values[name]
                                for name in PlantCoefficients.__dataclass_fields__})


def build_plant(params=None, t0=0.0):
    """Simulator and sensors from FMU-style parameters.

    Parameters
    ----------
    params : dict, optional
        Any subset of :data:`DEFAULT_PARAMETERS`.
    t0 : float
        Start time [s].

    Returns
    -------
    simulator : PlantSimulator
    sensors : NoisySensors
        With a generator seeded by ``seed``.

    Raises
    ------
    KeyError
        An unknown parameter.
    ValueError
        A value the FMU would refuse, in its words.
    """
    v = _values(params, LINEAR_VARIABLES, DEFAULT_PARAMETERS, "the plant")
    simulator = PlantSimulator(_coefficients_of(v), L=v["L"], impulse_time=v["impulse_time"],
                               impulse=v["impulse"], x0=[v["z0"], v["dz0"], v["p_a0"], v["p_b0"]],
                               t0=t0)
    return simulator, _sensors(v)


def physical_parameters(values):
    """The :class:`NonlinearParameters` among FMU-style parameters ``{name: value}``.

    Raises
    ------
    ValueError
        A non-physical parameter (named, with its bound).
    """
    return NonlinearParameters(**{name: float(values[name])
                                  for name in NonlinearParameters.__dataclass_fields__})


def build_nonlinear_plant(params=None, t0=0.0):
    """Nonlinear simulator and sensors from FMU-style parameters.

    Parameters
    ----------
    params : dict, optional
        Any subset of :data:`NONLINEAR_DEFAULT_PARAMETERS`.
    t0 : float
        Start time [s].

    Returns
    -------
    simulator : NonlinearPlantSimulator
    sensors : NoisySensors
        With a generator seeded by ``seed`` (the linear plant's noise).

    Raises
    ------
    ValueError
        A non-physical parameter (named, with its bound), or a broken joint
        rule (:data:`plant_fmu.variables.NONLINEAR_RULES`: ``r_lam`` above ``b``,
        ``P_s`` above ``P0``, a valve lag within the delay that includes it).

    Notes
    -----
    The simulator's own ``L`` is the command's delay before the valves
    (:func:`command_delay`): the FMU's ``L`` minus ``tau_v`` by default.
    """
    v = _values(params, NONLINEAR_VARIABLES, NONLINEAR_DEFAULT_PARAMETERS, "the nonlinear plant")
    # Each value was judged alone; now the joint rules, in the FMUs' order and words.
    check_rules(NONLINEAR_RULES, v)
    physical = physical_parameters(v)
    simulator = NonlinearPlantSimulator(
        physical, L=command_delay(v), impulse_time=v["impulse_time"], impulse=v["impulse"],
        x0=[v["z0"], v["dz0"], v["p_a0"], v["p_b0"]], t0=t0, tolerance=v["tolerance"])
    return simulator, _sensors(v)


# The plant models, once: name, the defaults of its parameters, the function that builds its
# core from FMU-style parameters. The catalogue's plant FMUs name the same models, in this
# order (fmu_build.catalogue.PLANT_MODELS; tests/test_plant_fmu.py keeps the two equal).
_MODELS = (("linear", DEFAULT_PARAMETERS, build_plant),
           ("nonlinear", NONLINEAR_DEFAULT_PARAMETERS, build_nonlinear_plant))
#: ``{plant model: {parameter: default}}``.
PLANT_DEFAULTS = {model: defaults for model, defaults, _ in _MODELS}
#: ``{plant model: builder}``: ``builder(params, t0) -> (simulator, sensors)``.
PLANT_BUILDERS = {model: build for model, _, build in _MODELS}
