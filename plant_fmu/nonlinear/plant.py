"""Nonlinear physical model of the table: air spring, buffer tank, ISO 6358 valves.

The physics and the derivation of every parameter from the identified
coefficients of :mod:`table_model.model` are in ``docs/nonlinear_model.md``.

State ``X = [z, dz, M_a, M_b, v_sup, v_exh]``:

=====  ======  ===================================================
z      m       table displacement from the equilibrium, positive up
dz     m/s     table velocity
M_a    kg      air mass in the spring
M_b    kg      air mass in the buffer tank
v_sup  -       supply valve opening in [0, 1]
v_exh  -       exhaust valve opening in [0, 1]
=====  ======  ===================================================

Pressures follow from the masses by the polytropic relation through the
equilibrium state, ``P = P0 (M / (rho0 V))^n`` with ``rho0 = P0 / (R T)``;
the linearization at the equilibrium is exactly the identified ``A_c``,
``B_c`` (``tests/test_nonlinear_plant.py`` checks it).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from fmu_support.rules import check_rules
from table_model.model import (BALL_DROP_IMPULSE, DEFAULT_COEFFICIENTS, TRANSPORT_DELAY,
                               VALVE_FLOW_MINUS, VALVE_FLOW_PLUS)

from ..simulator import MAX_STEP, TIME_TOLERANCE, DelayLine, step_events
from .exponential import OutsideDomain, StepSizeTooSmall, integrate
from .physical import PHYSICAL_RULES, check_physical

__all__ = [
    "NonlinearParameters", "derive_parameters", "DEFAULT_NONLINEAR_PARAMETERS",
    "orifice_flow", "valve_command", "pressures", "rhs", "jacobian", "equilibrium",
    "state_from_deviations", "NonlinearPlantSimulator", "DomainError",
    "RHO_ANR", "T_ANR",
]

#: ISO 6358 / ISO 8778 reference (ANR) density [kg/m^3] and temperature [K].
RHO_ANR = 1.185
T_ANR = 293.15


#: Integrator steps (accepted or not) one piece of a communication step may take before it
#: is refused: about 2 s of work; a regular 5 ms step takes 1 to 100 (tolerance 1e-4 to 1e-10).
MAX_TRIES = 20_000
#: The integrator's absolute tolerances per unit of its relative one, by state component
#: [m, m/s, kg, kg, -, -].
ATOL_SCALE = (1e-4, 1e-2, 1e-6, 1e-6, 1.0, 1.0)


class DomainError(ValueError):
    """A step would take the state out of the physical domain (refused, state kept)."""


@dataclass(frozen=True)
class NonlinearParameters:
    """Physical parameters of the table (derivation: ``docs/nonlinear_model.md``).

    Attributes
    ----------
    m : float
        Table mass [kg].
    k : float
        Mechanical stiffness [N/m].
    c : float
        Mechanical damping [N s/m].
    A_e : float
        Effective area of the air spring [m^2].
    V_a0 : float
        Spring volume at the equilibrium (z = 0) [m^3].
    V_b : float
        Buffer tank volume [m^3].
    n_poly : float
        Polytropic exponent [-], in [1, 1.67].
    T : float
        Air temperature [K].
    R : float
        Specific gas constant [J/(kg K)].
    P_atm : float
        Atmospheric pressure [Pa].
    g : float
        Gravitational acceleration [m/s^2].
    P_s : float
        Supply pressure, absolute [Pa]; must exceed the equilibrium pressure.
    C_sup, C_exh, C_ab : float
        ISO 6358 sonic conductances of the supply valve, the exhaust valve
        and the spring-tank orifice [m^3/(s Pa)].
    b : float
        Critical pressure ratio of all three orifices [-], in (0, 1).
    r_lam : float
        Pressure ratio above which an orifice is laminar (flow linear in the
        pressure difference) [-], in (b, 1).
    G_plus : float
        Command that opens the supply valve fully [kg/s] (> 0).
    G_minus : float
        Command that opens the exhaust valve fully [kg/s] (< 0).
    tau_v : float
        Valve opening/closing time constant [s]; 0 makes the valves follow
        the command instantly.
    """

    m: float
    k: float
    c: float
    A_e: float
    V_a0: float
    V_b: float
    n_poly: float
    T: float
    R: float
    P_atm: float
    g: float
    P_s: float
    C_sup: float
    C_exh: float
    C_ab: float
    b: float
    r_lam: float
    G_plus: float
    G_minus: float
    tau_v: float

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ValueError(f"nonlinear plant parameter {f.name} must be a number, "
                                 f"got {value!r}")
        # Each value alone: the ranges of the FMU's table (plant_fmu/nonlinear/physical.py), which
        # both builds apply when a value is set.
        check_physical(self.as_dict())
        # What relates several values: the joint rules of the same table, which the FMUs
        # judge when initialization mode is left.
        check_rules(PHYSICAL_RULES, self.as_dict())

    @property
    def P0(self):
        """Equilibrium absolute pressure of spring and tank, ``P_atm + m g / A_e`` [Pa]."""
        return self.P_atm + self.m * self.g / self.A_e

    @property
    def rho0(self):
        """Air density at the equilibrium, ``P0 / (R T)`` [kg/m^3]."""
        return self.P0 / (self.R * self.T)

    def as_dict(self):
        """The parameters as a ``{name: value}`` dict."""
        return asdict(self)


def _phi(r, b):
    """ISO 6358 flow function of the pressure ratio (1 when choked)."""
    s = min(max((r - b) / (1.0 - b), 0.0), 1.0)
    return math.sqrt(1.0 - s * s)


def laminar_conductance(C, b, r_lam, T):
    """Linear mass-flow conductance of an orifice in its laminar region [kg/(s Pa)].

    ``K = C rho_ANR sqrt(T_ANR / T) phi(r_lam) / (1 - r_lam)``: the ISO 6358
    flow at ``r = r_lam`` divided by the pressure difference there, which does
    not depend on the upstream pressure, so the flow is continuous at the
    boundary of the laminar region.
    """
    return C * RHO_ANR * math.sqrt(T_ANR / T) * _phi(r_lam, b) / (1.0 - r_lam)


class _Orifice:
    """One ISO 6358 orifice: its flow and the flow's partial derivatives."""

    __slots__ = ("k", "K", "b", "r_lam")

    def __init__(self, C, b, r_lam, T):
        self.k = C * RHO_ANR * math.sqrt(T_ANR / T)      # choked flow per upstream Pa
        self.K = laminar_conductance(C, b, r_lam, T)
        self.b, self.r_lam = b, r_lam

    def flow(self, p1, p2):
        """``(q, dq/dp1, dq/dp2)``: mass flow from side 1 to 2 [kg/s] and its slopes."""
        if p1 < p2:
            q, d_up, d_dn = self.flow(p2, p1)
            return -q, -d_dn, -d_up
        if p1 <= 0.0:
            return 0.0, 0.0, 0.0
        r = p2 / p1
        if r > self.r_lam:
            return self.K * (p1 - p2), self.K, -self.K
        if r <= self.b:
            return self.k * p1, self.k, 0.0
        one_b = 1.0 - self.b
        s = (r - self.b) / one_b
        ph = math.sqrt(1.0 - s * s)
        dph_dr = -s / (ph * one_b)
        # q = k p1 phi(p2 / p1)
        return self.k * p1 * ph, self.k * (ph - r * dph_dr), self.k * dph_dr


def orifice_flow(p1, p2, C, b, r_lam, T):
    """Mass flow through an ISO 6358 orifice from side 1 to side 2 [kg/s].

    Choked (``r <= b``): ``C rho_ANR sqrt(T_ANR/T) P_up``; subsonic:
    times ``sqrt(1 - ((r - b) / (1 - b))^2)``; laminar (``r > r_lam``):
    linear in the pressure difference with :func:`laminar_conductance`,
    which removes ISO 6358's infinite slope at zero pressure difference.

    Parameters
    ----------
    p1, p2 : float or array_like
        Absolute pressures on both sides [Pa], >= 0.
    C : float
        Sonic conductance [m^3/(s Pa)].
    b : float
        Critical pressure ratio [-].
    r_lam : float
        Laminar pressure ratio [-], ``b < r_lam < 1``.
    T : float
        Upstream temperature [K].

    Returns
    -------
    float or ndarray
        Mass flow [kg/s], positive from 1 to 2.
    """
    orifice = _Orifice(C, b, r_lam, T)
    flow = np.vectorize(lambda a, c: orifice.flow(float(a), float(c))[0], otypes=[float])
    q = flow(p1, p2)
    return float(q) if q.ndim == 0 else q


def valve_command(u, params):
    """Valve openings commanded by the flow ``u`` [kg/s].

    ``u > 0`` opens the supply valve to ``u / G_plus``, ``u < 0`` the exhaust
    valve to ``u / G_minus``, each clipped to [0, 1]; so ``G_plus`` and
    ``G_minus`` open one valve fully, and give those flows at the equilibrium.

    Returns
    -------
    ndarray, shape (2,)
        ``[v_sup, v_exh]`` [-].
    """
    if u > 0:
        return np.array([min(u / params.G_plus, 1.0), 0.0])
    if u < 0:
        return np.array([0.0, min(u / params.G_minus, 1.0)])
    return np.zeros(2)


class _Physics:
    """The right-hand side and its Jacobian on deviations from the equilibrium.

    The state ``y = X - equilibrium(params)``: small signals are computed
    without the round-off of the large absolute masses and pressures
    (``log1p``/``expm1`` on the polytrope).
    """

    def __init__(self, params):
        p = self.params = params
        self.M_a0, self.M_b0 = p.rho0 * p.V_a0, p.rho0 * p.V_b
        self.supply = _Orifice(p.C_sup, p.b, p.r_lam, p.T)
        self.exhaust = _Orifice(p.C_exh, p.b, p.r_lam, p.T)
        self.link = _Orifice(p.C_ab, p.b, p.r_lam, p.T)

    def pressure_deviations(self, y):
        """``(P_a - P0, P_b - P0, V_a)`` [Pa, Pa, m^3] of the deviation state ``y``.

        Raises
        ------
        OutsideDomain
            If an air mass or the spring volume is <= 0.
        """
        p = self.params
        ra, va, rb = y[2] / self.M_a0, p.A_e * y[0] / p.V_a0, y[3] / self.M_b0
        if not (ra > -1.0 and va > -1.0 and rb > -1.0):
            raise OutsideDomain(f"spring volume or an air mass <= 0 (state deviation {list(y)})")
        dP_a = p.P0 * math.expm1(p.n_poly * (math.log1p(ra) - math.log1p(va)))
        dP_b = p.P0 * math.expm1(p.n_poly * math.log1p(rb))
        return dP_a, dP_b, p.V_a0 * (1.0 + va)

    def evaluate(self, y, v_cmd, f_d, jacobian=False):
        """``dy/dt`` and, with ``jacobian``, ``d(dy/dt)/dy`` (6 x 6).

        Parameters
        ----------
        y : sequence of 6 floats
            Deviation state [m, m/s, kg, kg, -, -].
        v_cmd : sequence of 2 floats
            Commanded openings [-].
        f_d : float
            External force [N].

        Raises
        ------
        OutsideDomain
            If an air mass or the spring volume is <= 0.
        """
        p = self.params
        y = y.tolist() if isinstance(y, np.ndarray) else [float(v) for v in y]
        z, dz, dM_a, dM_b, v_sup, v_exh = y
        dP_a, dP_b, V_a = self.pressure_deviations(y)
        P_a, P_b = p.P0 + dP_a, p.P0 + dP_b
        v_sup = min(max(v_sup, 0.0), 1.0)
        v_exh = min(max(v_exh, 0.0), 1.0)
        q_s, _, dqs_dPa = self.supply.flow(p.P_s, P_a)
        q_e, dqe_dPa, _ = self.exhaust.flow(P_a, p.P_atm)
        q_l, dql_dPa, dql_dPb = self.link.flow(P_a, P_b)
        # A_e (P_a - P_atm) - m g = A_e (P_a - P0): the equilibrium balances gravity.
        ddz = (-p.k * z - p.c * dz + p.A_e * dP_a + f_d) / p.m
        if p.tau_v > 0:
            dv_sup, dv_exh = (v_cmd[0] - y[4]) / p.tau_v, (v_cmd[1] - y[5]) / p.tau_v
        else:
            dv_sup = dv_exh = 0.0
        F = np.array([dz, ddz, v_sup * q_s - v_exh * q_e - q_l, q_l, dv_sup, dv_exh])
        if not jacobian:
            return F
        n = p.n_poly
        dPa_dz, dPa_dM = -n * P_a * p.A_e / V_a, n * P_a / (self.M_a0 + dM_a)
        dPb_dM = n * P_b / (self.M_b0 + dM_b)
        dqa_dPa = v_sup * dqs_dPa - v_exh * dqe_dPa - dql_dPa
        J = np.zeros((6, 6))
        J[0, 1] = 1.0
        J[1, 0] = (-p.k + p.A_e * dPa_dz) / p.m
        J[1, 1] = -p.c / p.m
        J[1, 2] = p.A_e * dPa_dM / p.m
        J[2, 0], J[2, 2], J[2, 3] = dqa_dPa * dPa_dz, dqa_dPa * dPa_dM, -dql_dPb * dPb_dM
        J[3, 0], J[3, 2], J[3, 3] = dql_dPa * dPa_dz, dql_dPa * dPa_dM, dql_dPb * dPb_dM
        # The clip of the openings has slope 0 outside [0, 1].
        J[2, 4] = q_s if 0.0 <= y[4] <= 1.0 else 0.0
        J[2, 5] = -q_e if 0.0 <= y[5] <= 1.0 else 0.0
        if p.tau_v > 0:
            J[4, 4] = J[5, 5] = -1.0 / p.tau_v
        return F, J


def pressures(X, params):
    """Absolute spring and tank pressures and the spring volume of state ``X``.

    Parameters
    ----------
    X : array_like, shape (6,)
        Physical state ``[z, dz, M_a, M_b, v_sup, v_exh]``.

    Returns
    -------
    P_a, P_b : float
        Absolute pressures [Pa].
    V_a : float
        Spring volume [m^3].

    Raises
    ------
    DomainError
        If an air mass or the spring volume is <= 0.
    """
    physics = _Physics(params)
    try:
        dP_a, dP_b, V_a = physics.pressure_deviations(np.asarray(X, float) - equilibrium(params))
    except OutsideDomain as exc:
        raise DomainError(str(exc)) from None
    return params.P0 + dP_a, params.P0 + dP_b, V_a


def rhs(X, v_cmd, f_d, params):
    """Time derivative of the state.

    Parameters
    ----------
    X : array_like, shape (6,)
        State ``[z, dz, M_a, M_b, v_sup, v_exh]`` [m, m/s, kg, kg, -, -].
    v_cmd : array_like, shape (2,)
        Commanded openings ``[v_sup, v_exh]`` [-] (:func:`valve_command`).
    f_d : float
        External force on the table [N], positive up.
    params : NonlinearParameters

    Returns
    -------
    ndarray, shape (6,)
        ``dX/dt`` [m/s, m/s^2, kg/s, kg/s, 1/s, 1/s].

    Raises
    ------
    DomainError
        If an air mass or the spring volume is <= 0.
    """
    try:
        return _Physics(params).evaluate(np.asarray(X, float) - equilibrium(params), v_cmd, f_d)
    except OutsideDomain as exc:
        raise DomainError(str(exc)) from None


def jacobian(X, v_cmd, f_d, params):
    """Jacobian ``d(dX/dt)/dX`` of :func:`rhs`, analytic (the integrators use it).

    Parameters and errors as :func:`rhs`.

    Returns
    -------
    ndarray, shape (6, 6)
        In the units of :func:`rhs` per unit of ``X``.
    """
    try:
        return _Physics(params).evaluate(np.asarray(X, float) - equilibrium(params), v_cmd, f_d,
                                         jacobian=True)[1]
    except OutsideDomain as exc:
        raise DomainError(str(exc)) from None


def equilibrium(params):
    """The equilibrium state: table at z = 0, both chambers at P0, valves closed.

    Returns
    -------
    ndarray, shape (6,)
        ``[0, 0, rho0 V_a0, rho0 V_b, 0, 0]`` [m, m/s, kg, kg, -, -].
    """
    return np.array([0.0, 0.0, params.rho0 * params.V_a0, params.rho0 * params.V_b, 0.0, 0.0])


def state_from_deviations(x, params, valves=(0.0, 0.0)):
    """Physical state from the linear model's state ``[z, dz, p_a, p_b]``.

    ``M = rho0 V ((P0 + p) / P0)^(1/n)``, the inverse of :func:`pressures`.

    Raises
    ------
    DomainError
        If a pressure ``P0 + p`` or the spring volume is <= 0.
    """
    p = params
    z, dz, p_a, p_b = (float(v) for v in x)
    V_a = p.V_a0 + p.A_e * z
    for name, value, given in (
            ("spring pressure P0 + p_a", f"{p.P0 + p_a!r} Pa", f"p_a = {p_a!r} Pa"),
            ("tank pressure P0 + p_b", f"{p.P0 + p_b!r} Pa", f"p_b = {p_b!r} Pa"),
            ("spring volume V_a = V_a0 + A_e z", f"{V_a!r} m^3", f"z = {z!r} m")):
        if not float(value.split()[0]) > 0:
            raise DomainError(f"{name} must be > 0, got {value} from {given} "
                              f"(initial state z0, dz0, p_a0, p_b0 = {[z, dz, p_a, p_b]})")
    M_a = p.rho0 * V_a * ((p.P0 + p_a) / p.P0) ** (1.0 / p.n_poly)
    M_b = p.rho0 * p.V_b * ((p.P0 + p_b) / p.P0) ** (1.0 / p.n_poly)
    return np.array([z, dz, M_a, M_b, float(valves[0]), float(valves[1])])


def derive_parameters(coeffs=DEFAULT_COEFFICIENTS, n_poly=1.4, P_s=6.0e5, b=0.5, r_lam=0.99,
                      tau_v=0.002, G_plus=VALVE_FLOW_PLUS, G_minus=VALVE_FLOW_MINUS,
                      P_atm=101325.0, g=9.80665, R=287.05):
    """Physical parameters whose linearization is the identified model.

    Parameters
    ----------
    coeffs : PlantCoefficients
        Identified coefficients (``m`` is the table mass).
    n_poly : float
        Polytropic exponent [-].
    P_s : float
        Supply pressure, absolute [Pa].
    b, r_lam : float
        Critical and laminar pressure ratios of the orifices [-].
    tau_v : float
        Valve time constant [s].
    G_plus, G_minus : float
        Valve flows at the equilibrium [kg/s].
    P_atm, g, R : float
        Atmospheric pressure [Pa], gravity [m/s^2], gas constant [J/(kg K)].

    Returns
    -------
    NonlinearParameters
        With ``A_e = Ae_m m``, ``P0 = P_atm + m g / A_e``,
        ``V_a0 = n P0 A_e / k_pz``, ``T = b_u V_a0 / (n R)``,
        ``V_b = V_a0 g_a / g_b``, the spring-tank laminar conductance
        ``K = g_a / b_u`` and valve conductances that give ``G_plus`` and
        ``|G_minus|`` at ``P0`` (``docs/nonlinear_model.md``).
    """
    c = coeffs
    if c.k_pz <= 0 or c.b_u <= 0 or c.g_a <= 0 or c.g_b <= 0 or c.Ae_m <= 0:
        raise ValueError(f"the coefficients k_pz, b_u, g_a, g_b, Ae_m must be > 0 for a physical "
                         f"reading, got {c.k_pz!r}, {c.b_u!r}, {c.g_a!r}, {c.g_b!r}, {c.Ae_m!r}")
    check_physical({"n_poly": n_poly, "b": b, "r_lam": r_lam})
    if not b < r_lam:
        raise ValueError(f"need 0 < b < r_lam < 1, got b = {b!r}, r_lam = {r_lam!r}")
    m = c.m
    A_e = c.Ae_m * m
    P0 = P_atm + m * g / A_e
    V_a0 = n_poly * P0 * A_e / c.k_pz
    T = c.b_u * V_a0 / (n_poly * R)
    V_b = V_a0 * c.g_a / c.g_b
    K = c.g_a / c.b_u
    kr = RHO_ANR * math.sqrt(T_ANR / T)
    C_ab = K * (1.0 - r_lam) / (kr * float(_phi(r_lam, b)))
    C_sup = G_plus / (kr * P_s * float(_phi(P0 / P_s, b))) if P_s > P0 else 1.0
    C_exh = -G_minus / (kr * P0 * float(_phi(P_atm / P0, b)))
    return NonlinearParameters(m=m, k=c.k_m * m, c=c.c_m * m, A_e=A_e, V_a0=V_a0, V_b=V_b,
                               n_poly=n_poly, T=T, R=R, P_atm=P_atm, g=g, P_s=P_s, C_sup=C_sup,
                               C_exh=C_exh, C_ab=C_ab, b=b, r_lam=r_lam, G_plus=G_plus,
                               G_minus=G_minus, tau_v=tau_v)


DEFAULT_NONLINEAR_PARAMETERS = derive_parameters()


class NonlinearPlantSimulator:
    """The nonlinear table, integrated adaptively from communication point to point.

    The interface is :class:`plant_fmu.simulator.PlantSimulator`'s: the state
    reported in :attr:`x` is ``[z, dz, p_a, p_b]`` with the pressures as
    deviations from the equilibrium pressure P0.

    Parameters
    ----------
    params : NonlinearParameters
    L : float
        Transport delay of the command [s], ``L >= 0``.
    impulse_time : float
        Time [s] of the impulse.
    impulse : float
        Downward impulse on the table [N s]; 0 disables it.
    x0 : array_like, shape (4,)
        Initial ``[z, dz, p_a, p_b]`` [m, m/s, Pa, Pa], valves closed.
    t0 : float
        Start time [s].
    tolerance : float
        Relative tolerance of the integrator; the absolute tolerances are
        ``tolerance`` times 1e-4 m, 1e-2 m/s, 1e-6 kg, 1e-6 kg, 1, 1.
    method : str
        ``"exprb32"`` (default: :mod:`plant_fmu.nonlinear.exponential`, exact on the
        linear part, so small signals cost one step per piece), or
        ``"Radau"``/``"LSODA"`` of :func:`scipy.integrate.solve_ivp` with the
        same analytic Jacobian (a second, independent integrator).

    Notes
    -----
    Every step is split at the delayed command's edges (the valves' command
    steps there; the valve openings stay continuous through ``tau_v``) and at
    the impulse, and each piece is integrated adaptively on its own, so the
    result does not depend on the master's step size beyond the tolerance.
    """

    METHODS = ("exprb32", "Radau", "LSODA")

    def __init__(self, params=DEFAULT_NONLINEAR_PARAMETERS, L=TRANSPORT_DELAY, impulse_time=1.0,
                 impulse=BALL_DROP_IMPULSE, x0=(0.0, 0.0, 0.0, 0.0), t0=0.0, tolerance=1e-6,
                 method="exprb32"):
        x0 = np.array(x0, dtype=float).reshape(-1)
        if x0.shape != (4,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be 4 finite numbers [m, m/s, Pa, Pa], got {x0!r}")
        for name, value in (("impulse_time", impulse_time), ("impulse", impulse), ("t0", t0)):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        if not (math.isfinite(tolerance) and 0 < tolerance <= 1e-2):
            raise ValueError(f"tolerance must be in (0, 1e-2], got {tolerance!r}")
        if method not in self.METHODS:
            raise ValueError(f"method must be one of {', '.join(self.METHODS)}, got {method!r}")
        self.params = params
        self.tolerance = float(tolerance)
        self.method = method
        self.delay_line = DelayLine(L)
        self.impulse_time = float(impulse_time)
        self.impulse = float(impulse)
        self.t = float(t0)
        self._X_eq = equilibrium(params)
        self._physics = _Physics(params)
        # Deviations from the equilibrium are integrated: the tolerances then
        # act on the small changes, not on the large absolute masses.
        self._y = state_from_deviations(x0, params) - self._X_eq
        self._atol = self.tolerance * np.array(ATOL_SCALE)
        self._h = MAX_STEP                       # the step the integrator proposes next
        #: Accepted integrator steps so far (a cost measure).
        self.steps = 0
        self.impulse_applied = self.impulse == 0.0 or self.impulse_time < t0 - TIME_TOLERANCE
        if not self.impulse_applied and abs(self.impulse_time - t0) <= TIME_TOLERANCE:
            self._y = self._kicked(self._y)
            self.impulse_applied = True
        self.x = self._deviations(self._y)

    @property
    def L(self):
        """Transport delay [s]."""
        return self.delay_line.delay

    @property
    def u_act(self):
        """Command acting on the valves now, ``u(t - L)`` [kg/s]."""
        return self.delay_line.delayed_value(self.t)

    @property
    def X(self):
        """Physical state ``[z, dz, M_a, M_b, v_sup, v_exh]``."""
        return self._X_eq + self._y

    @property
    def air_mass(self):
        """Air mass in spring plus tank [kg]."""
        X = self.X
        return X[2] + X[3]

    def _deviations(self, y):
        dP_a, dP_b, _ = self._physics.pressure_deviations(y)
        return np.array([y[0], y[1], dP_a, dP_b])

    def _kicked(self, y):
        y = y.copy()
        y[1] -= self.impulse / self.params.m
        return y

    def _integrate(self, y, t_a, t_b, u, f_d):
        v_cmd = valve_command(u, self.params)
        if self.params.tau_v == 0:
            y = y.copy()
            y[4:] = v_cmd
        physics = self._physics

        def f(yy):
            return physics.evaluate(yy, v_cmd, f_d)

        def f_and_jacobian(yy):
            return physics.evaluate(yy, v_cmd, f_d, jacobian=True)

        try:
            # Overflow in a trial step is expected near the domain's edge: the step
            # control rejects it, and a failure is reported below, not as a warning.
            with np.errstate(all="ignore"):
                if self.method == "exprb32":
                    y_end, self._h, steps = integrate(f, f_and_jacobian, y, (t_a, t_b),
                                                      self.tolerance, self._atol, self._h,
                                                      max_steps=MAX_TRIES)
                    self.steps += steps
                    return y_end
                return self._solve_ivp(f, f_and_jacobian, y, t_a, t_b)
        except (OutsideDomain, StepSizeTooSmall) as exc:
            t_fail = getattr(exc, "t", t_a)
            reason = getattr(exc, "reason", "domain")
            if reason == "tolerance" and self._near_domain_edge(getattr(exc, "y", None)):
                reason = "domain"          # the stiffness of a vanishing volume or mass
            why = {"domain": "the state would leave the physical domain (spring volume or an "
                             "air mass <= 0)",
                   "non-finite": "the integration met non-finite numbers (parameters or "
                                 "inputs beyond what the physics can take)",
                   "tolerance": "the integrator cannot meet the tolerance"}[reason]
            raise DomainError(f"the step to t = {t_b!r} s is refused: {why} near "
                              f"t = {t_fail!r} s ({exc}); the state at t = {self.t!r} s is "
                              f"kept") from None

    def _near_domain_edge(self, y):
        """Whether the spring volume or an air mass is below 0.1 % of its equilibrium value."""
        if y is None:
            return False
        p, physics = self.params, self._physics
        return min(1.0 + p.A_e * y[0] / p.V_a0, 1.0 + y[2] / physics.M_a0,
                   1.0 + y[3] / physics.M_b0) < 1e-3

    def _solve_ivp(self, f, f_and_jacobian, y, t_a, t_b):
        # Imported here: the FMUs' default integrator does not need it, and it is slow to load.
        from scipy.integrate import solve_ivp

        def fun(t, yy):
            try:
                return f(yy)
            except OutsideDomain:
                return np.full(6, np.nan)

        def jac(t, yy):
            try:
                return f_and_jacobian(yy)[1]
            except OutsideDomain:
                return np.full((6, 6), np.nan)

        sol = solve_ivp(fun, (t_a, t_b), y, method=self.method, rtol=self.tolerance,
                        atol=self._atol, jac=jac)
        if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
            raise StepSizeTooSmall(f"solve_ivp: {sol.message}", float(sol.t[-1]))
        y_end = sol.y[:, -1]
        self._physics.pressure_deviations(y_end)          # raises outside the domain
        self.steps += sol.t.size - 1
        return y_end

    def advance(self, t_end, u=0.0, f_d=0.0):
        """Integrate from the current time to ``t_end``.

        Parameters
        ----------
        t_end : float
            End of the step [s], ``t_end > t``.
        u : float
            Command over ``[t, t_end)`` [kg/s]; it reaches the valves ``L``
            later (:func:`valve_command`).
        f_d : float
            External force on the table over ``[t, t_end)`` [N], undelayed.

        Returns
        -------
        ndarray, shape (4,)
            ``[z, dz, p_a, p_b]`` at ``t_end`` [m, m/s, Pa, Pa].

        Raises
        ------
        DomainError
            If the state would leave the physical domain; the plant keeps
            its time, state and command history.
        """
        if not (math.isfinite(u) and math.isfinite(f_d)):
            raise ValueError(f"inputs must be finite, got u = {u!r} kg/s, f_d = {f_d!r} N")
        if not (math.isfinite(t_end) and t_end > self.t):
            raise ValueError(f"t_end = {t_end!r} s must be after the current time {self.t!r} s")
        if t_end - self.t > MAX_STEP:
            raise ValueError(f"a step of {t_end - self.t!r} s is longer than {MAX_STEP:g} s")
        t_start = self.t
        line = self.delay_line
        saved_line = line.state()
        points, impulse_here = step_events(self, t_end, u)

        y, h = self._y, self._h
        applied = self.impulse_applied
        seg_start = t_start
        try:
            for seg_end in points:
                if seg_end - seg_start > 0.0:
                    y = self._integrate(y, seg_start, seg_end, line.delayed_value(seg_start), f_d)
                seg_start = seg_end
                if impulse_here and not applied and seg_end >= self.impulse_time - TIME_TOLERANCE:
                    y = self._kicked(y)
                    applied = True
        except DomainError:
            line.set_state(*saved_line)
            self._h = h                 # the next step size too: a refused step left no trace
            raise
        self._y, self.impulse_applied = y, applied
        self.t = float(t_end)
        self.x = self._deviations(y)
        line.forget_before(self.t)
        return self.x
