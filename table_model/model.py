"""Continuous-time model of the pneumatic isolation table (the paper's Eq. 1).

This module is the single source of truth for the model coefficients: the plant
FMU uses them as parameter defaults and the controller uses them as its default
design model.

State ``x = [z, dz, p_a, p_b]``:

====  ======  ===============================================
z     m       table displacement, positive up
dz    m/s     table velocity
p_a   Pa      air-spring pressure deviation from equilibrium
p_b   Pa      buffer-tank pressure deviation from equilibrium
====  ======  ===============================================

Equations, with the flow ``u`` [kg/s] acting after the transport delay ``L``
and an external force ``f`` [N] on the table::

    dz/dt   = dz
    ddz/dt  = -k_m z - c_m dz + Ae_m p_a + f / m
    dp_a/dt = -k_pz dz - g_a (p_a - p_b) + b_u u(t - L)
    dp_b/dt =  g_b (p_a - p_b)

The paper gives the LQ gains but not the model; the coefficients were fitted so
that ``dlqr`` on the discretized, delay-augmented model reproduces both
published gains: ``docs/model.md`` has the derivation and
``scripts/fit_model.py`` reproduces the fit.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

__all__ = [
    "rest_position",
    "PlantCoefficients",
    "DEFAULT_COEFFICIENTS",
    "STATE_NAMES",
    "STATE_UNITS",
    "TRANSPORT_DELAY",
    "VALVE_FLOW_PLUS",
    "VALVE_FLOW_MINUS",
    "SENSOR_NOISE_VARIANCE",
    "SENSOR_NOISE_STD",
    "BALL_DROP_IMPULSE",
    "ball_drop_impulse",
    "continuous_matrices",
    "conserved_air_weights",
    "steady_state_per_air_mass",
    "infer_mass",
]

STATE_NAMES = ("z", "dz", "p_a", "p_b")
STATE_UNITS = ("m", "m/s", "Pa", "Pa")

#: Transport delay of the air flow, including computation time [s] (paper Sec. 2).
TRANSPORT_DELAY = 0.020

#: Valve flow levels of the three-valued actuator [kg/s] (paper Eq. 6).
VALVE_FLOW_PLUS = 2.70e-4
VALVE_FLOW_MINUS = -2.57e-4

#: Sensor noise variances measured on the device, units of x squared (Eq. 25).
SENSOR_NOISE_VARIANCE = (3.86e-11, 1.91e-5, 5.43e4, 5.09e4)
#: Sensor noise standard deviations [m, m/s, Pa, Pa].
SENSOR_NOISE_STD = tuple(math.sqrt(v) for v in SENSOR_NOISE_VARIANCE)


def ball_drop_impulse(mass=0.138, height=0.6, restitution=0.6, g=9.80665):
    """Impulse of a ball dropped onto the table.

    Parameters
    ----------
    mass : float
        Ball mass [kg]; the paper's rubber baseball is 0.138 kg.
    height : float
        Drop height [m]; 0.6 m in the paper.
    restitution : float
        Coefficient of restitution [-]; 0.6 is assumed (the paper gives none).
    g : float
        Gravitational acceleration [m/s^2].

    Returns
    -------
    float
        Impulse on the table [N s], ``mass * sqrt(2 g h) * (1 + e)``, pointing
        down (the caller applies it with a negative sign if z is up).
    """
    if mass < 0 or height < 0 or not 0 <= restitution <= 1:
        raise ValueError(
            f"ball_drop_impulse needs mass >= 0, height >= 0 and 0 <= restitution <= 1, "
            f"got mass={mass}, height={height}, restitution={restitution}")
    return mass * math.sqrt(2.0 * g * height) * (1.0 + restitution)


#: The paper's disturbance: a 0.138 kg ball dropped from 600 mm [N s], about 0.757.
BALL_DROP_IMPULSE = ball_drop_impulse()


@dataclass(frozen=True)
class PlantCoefficients:
    """Coefficients of Eq. 1 (derivation and physical meaning: ``docs/model.md``).

    Attributes
    ----------
    k_m : float
        Stiffness over mass [1/s^2].
    c_m : float
        Damping over mass [1/s].
    Ae_m : float
        Effective spring area over mass [m^2/kg].
    k_pz : float
        Spring pressure change per displacement [Pa/m].
    g_a : float
        Spring-to-tank flow conductance, spring side [1/s].
    g_b : float
        Spring-to-tank flow conductance, tank side [1/s].
    b_u : float
        Spring pressure rise per kilogram of air [Pa/kg].
    m : float
        Equivalent table mass [kg]; only converts force and impulse to
        acceleration.
    """

    k_m: float = 1064.07
    c_m: float = 3.14927
    Ae_m: float = 2.64121e-4
    k_pz: float = 8.35712e6
    g_a: float = 787.838
    g_b: float = 30.617
    b_u: float = 2.71795e9
    m: float = 7.07

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"plant coefficient {f.name} must be a finite number, got {value!r}")
            if value < 0:
                raise ValueError(f"plant coefficient {f.name} must be >= 0, got {value!r}")
        if self.m <= 0:
            raise ValueError(f"plant coefficient m (table mass) must be > 0 kg, got {self.m!r}")

    def as_dict(self):
        """Return the coefficients as a ``{name: value}`` dict."""
        return asdict(self)


DEFAULT_COEFFICIENTS = PlantCoefficients()


def continuous_matrices(coeffs=DEFAULT_COEFFICIENTS):
    """State-space matrices of Eq. 1.

    Parameters
    ----------
    coeffs : PlantCoefficients
        Model coefficients.

    Returns
    -------
    A_c : ndarray, shape (4, 4)
        System matrix [1/s, in the units of x].
    B_c : ndarray, shape (4, 1)
        Input matrix of the (delayed) air mass flow u [kg/s].
    E_c : ndarray, shape (4, 1)
        Input matrix of the external force f [N] on the table.
    """
    c = coeffs
    A_c = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-c.k_m, -c.c_m, c.Ae_m, 0.0],
        [0.0, -c.k_pz, -c.g_a, c.g_a],
        [0.0, 0.0, c.g_b, -c.g_b],
    ])
    B_c = np.array([[0.0], [0.0], [c.b_u], [0.0]])
    E_c = np.array([[0.0], [1.0 / c.m], [0.0], [0.0]])
    return A_c, B_c, E_c


def conserved_air_weights(coeffs=DEFAULT_COEFFICIENTS):
    """Left null vector w of A_c: ``w @ x`` changes only through the air flow.

    ``w @ x(t) = w @ x(0) + b_u * (air mass added) `` with
    ``w = [k_pz, 0, 1, g_a / g_b]``. This is the integrator mode (eigenvalue 0)
    behind the paper's "integral property" (Sec. 6.3).

    Returns
    -------
    ndarray, shape (4,)
        Weights [Pa/m, -, 1, 1].
    """
    c = coeffs
    return np.array([c.k_pz, 0.0, 1.0, c.g_a / c.g_b])


def steady_state_per_air_mass(coeffs=DEFAULT_COEFFICIENTS):
    """Equilibrium state reached after adding 1 kg of air, force free.

    At rest ``dz = 0``, ``p_a = p_b = p`` and ``k_m z = Ae_m p``; the conserved
    quantity of :func:`conserved_air_weights` fixes ``p``.

    Returns
    -------
    ndarray, shape (4,)
        ``[z, dz, p_a, p_b]`` per kilogram [m/kg, m/s/kg, Pa/kg, Pa/kg].
    """
    c = coeffs
    # Written without dividing by k_m: with no mechanical stiffness (k_m = 0) the air
    # spring alone holds the table (p = 0, z = b_u / k_pz per kg).
    den = c.k_pz * c.Ae_m + c.k_m * (1.0 + c.g_a / c.g_b)
    p = c.k_m * c.b_u / den
    return np.array([c.Ae_m * c.b_u / den, 0.0, p, p])


def rest_position(x, air=0.0, coeffs=DEFAULT_COEFFICIENTS):
    """Where the table comes to rest from state ``x`` with the valves closed [m].

    The integrator mode in closed form: the conserved quantity ``w @ x``
    (:func:`conserved_air_weights`) is the state's air content measured from
    the equilibrium, so the rest position is the steady state of that much air
    (:func:`steady_state_per_air_mass`), plus ``air`` still to come (commands
    waiting in the transport delay, or net air counted over a run).

    Parameters
    ----------
    x : array_like, shape (4,)
        ``[z, dz, p_a, p_b]`` [m, m/s, Pa, Pa].
    air : float
        Net air mass the spring still receives [kg] (G+ positive).
    coeffs : PlantCoefficients

    Returns
    -------
    float
        The rest displacement [m]: exact for Eq. 1, whose other modes decay.
    """
    content = float(conserved_air_weights(coeffs) @ np.asarray(x, dtype=float)) / coeffs.b_u
    return float(steady_state_per_air_mass(coeffs)[0]) * (content + float(air))


def infer_mass(Ae_m, k_pz, b_u, theta=293.0, p_atm=101325.0, g=9.80665, R_air=287.05):
    """Table mass implied by the coefficients.

    Assumes the spring carries the table weight at equilibrium,
    ``(p0 - p_atm) A_e = m g``, and an isothermal air spring,
    ``b_u / k_pz = R theta / (p0 A_e)``, with ``A_e = Ae_m m``.

    Parameters
    ----------
    Ae_m : float
        Effective area over mass [m^2/kg].
    k_pz, b_u : float
        Pressure coefficients [Pa/m], [Pa/kg].
    theta : float
        Air temperature [K].
    p_atm : float
        Atmospheric pressure [Pa].
    g : float
        Gravitational acceleration [m/s^2].
    R_air : float
        Specific gas constant of air [J/(kg K)].

    Returns
    -------
    float
        Equivalent mass m [kg].
    """
    p0 = g / Ae_m + p_atm                # absolute spring pressure [Pa]
    p0_Ae = R_air * theta * k_pz / b_u   # p0 * A_e [N]
    return p0_Ae / (p0 * Ae_m)
