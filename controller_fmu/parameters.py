"""The controller's parameters by their FMU names, and the settings built from them.

The FMU and the in-process co-simulation both go through
:func:`settings_from_parameters`, so a parameter dict means the same to both.
"""

from __future__ import annotations

from plant_fmu.model import DEFAULT_COEFFICIENTS, PlantCoefficients
from plant_fmu.parameters import check_names

from .controller import ControllerSettings
from .interpretations import INTERPRETATIONS

__all__ = ["DEFAULT_PARAMETERS", "N_Q", "COEFFICIENT_NAMES", "settings_from_parameters"]

#: Entries of q: 4 physical states and up to 16 delay states.
N_Q = 20

#: The design-model coefficients the controller has as parameters (m is not needed).
COEFFICIENT_NAMES = ("k_m", "c_m", "Ae_m", "k_pz", "g_a", "g_b", "b_u")

_S = ControllerSettings()

#: Every parameter of the controller with its default (units in the FMU's README).
DEFAULT_PARAMETERS = {
    "method": _S.method,
    "T_y": _S.T_y,
    "T_u": _S.T_u,
    "L": _S.L,
    "extra_delay": _S.extra_delay,
    **{f"q[{j}]": _S.q[j - 1] for j in range(1, N_Q + 1)},
    "R": _S.R,
    "G_plus": _S.G_plus,
    "G_minus": _S.G_minus,
    "dV_threshold": _S.dV_threshold,
    "kalman": _S.kalman,
    "T_step": 0.0,
    "continuous_actuator": _S.continuous_actuator,
    **{name: getattr(DEFAULT_COEFFICIENTS, name) for name in COEFFICIENT_NAMES},
    **{f"R_e[{j}]": _S.R_e[j - 1] for j in range(1, 5)},
    **{f"R_v[{j}]": _S.R_v[j - 1] for j in range(1, 5)},
    **{name: getattr(_S, name) for name in INTERPRETATIONS},   # step4_range, kalman_gain, ...
}


def _integer(value):
    """An integral value as int; anything else (2.5, True, "x") is left for validation to name."""
    try:
        return int(value) if float(value).is_integer() and not isinstance(value, bool) else value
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
        Not yet validated (``MultirateController`` validates).
    """
    params = dict(params or {})
    check_names(params, DEFAULT_PARAMETERS, "the controller")
    v = {**DEFAULT_PARAMETERS, **params}
    coeffs = PlantCoefficients(**{name: float(v[name]) for name in COEFFICIENT_NAMES},
                               m=DEFAULT_COEFFICIENTS.m)
    return ControllerSettings(
        method=int(v["method"]), T_y=float(v["T_y"]), T_u=float(v["T_u"]), L=float(v["L"]),
        extra_delay=float(v["extra_delay"]),
        q=tuple(float(v[f"q[{j}]"]) for j in range(1, N_Q + 1)), R=float(v["R"]),
        G_plus=float(v["G_plus"]), G_minus=float(v["G_minus"]),
        dV_threshold=float(v["dV_threshold"]), kalman=bool(v["kalman"]),
        continuous_actuator=bool(v["continuous_actuator"]), coeffs=coeffs,
        R_e=tuple(float(v[f"R_e[{j}]"]) for j in range(1, 5)),
        R_v=tuple(float(v[f"R_v[{j}]"]) for j in range(1, 5)), n_max=n_max,
        **{name: _integer(v[name]) for name in INTERPRETATIONS})
