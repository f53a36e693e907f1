"""The controller's parameters by their FMU names, and the settings built from them.

The FMU and the in-process co-simulation both go through
:func:`settings_from_parameters`, so a parameter dict means the same to both;
the values are judged by the FMU's variable table and joint rules
(:mod:`controller_fmu.variables`) once, when the settings are validated.
"""

from __future__ import annotations

from fmu_support.variables import check_names
from table_model.model import DEFAULT_COEFFICIENTS, PlantCoefficients

from .controller import ControllerSettings
from .interpretations import INTERPRETATIONS
from .variables import COEFFICIENT_NAMES, DEFAULT_PARAMETERS, N_Q

__all__ = ["DEFAULT_PARAMETERS", "N_Q", "COEFFICIENT_NAMES", "settings_from_parameters"]


def _integer(value):
    """An integral value as int; anything else (2.5, True, "x") is left for validation to name."""
    try:
        return int(value) if float(value).is_integer() and not isinstance(value, bool) else value
    except (TypeError, ValueError, OverflowError):
        return value


def _real(value):
    """A number as float; anything else ("x", None) is left for validation to name."""
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        return value


def settings_from_parameters(params=None, n_max=None):
    """:class:`ControllerSettings` from FMU-style parameters.

    Parameters
    ----------
    params : dict, optional
        Any subset of :data:`DEFAULT_PARAMETERS`.
    n_max : int, optional
        Largest ``T_y / T_u`` the caller supports (the FMU's built n).

    Returns
    -------
    ControllerSettings
        Not yet validated: :class:`~controller_fmu.controller.MultirateController`
        validates (:meth:`~controller_fmu.controller.ControllerSettings.validate`:
        each value by its check, then the joint rules), once.

    Raises
    ------
    KeyError
        A name that is not a parameter of the controller.
    """
    params = dict(params or {})
    check_names(params, DEFAULT_PARAMETERS, "the controller")
    v = {**DEFAULT_PARAMETERS, **params}
    coeffs = PlantCoefficients(**{name: _real(v[name]) for name in COEFFICIENT_NAMES},
                               m=DEFAULT_COEFFICIENTS.m)
    return ControllerSettings(
        method=_integer(v["method"]), T_y=_real(v["T_y"]), T_u=_real(v["T_u"]),
        L=_real(v["L"]), extra_delay=_real(v["extra_delay"]),
        q=tuple(_real(v[f"q[{j}]"]) for j in range(1, N_Q + 1)), R=_real(v["R"]),
        G_plus=_real(v["G_plus"]), G_minus=_real(v["G_minus"]),
        dV_threshold=_real(v["dV_threshold"]), kalman=bool(v["kalman"]),
        continuous_actuator=bool(v["continuous_actuator"]), coeffs=coeffs,
        R_e=tuple(_real(v[f"R_e[{j}]"]) for j in range(1, 5)),
        R_v=tuple(_real(v[f"R_v[{j}]"]) for j in range(1, 5)), n_max=n_max,
        settle=bool(v["settle"]), settle_wait=_real(v["settle_wait"]),
        settle_price=_real(v["settle_price"]), settle_pulses=_integer(v["settle_pulses"]),
        settle_pulse=_real(v["settle_pulse"]),
        **{name: _integer(v[name]) for name in INTERPRETATIONS})
