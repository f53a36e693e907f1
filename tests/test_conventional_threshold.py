"""The conventional law's threshold path (Eq. 19-20 with Delta V_c < -1.5e5, Sec. 6.3).

The experiment tables run the conventional law with the threshold -1.5e5 and
the weights of Eq. 27. Its decisions and its J, V and dV outputs are checked
against the equations written out here, on measurement sequences chosen so
that every kind of decision occurs, including states whose Delta V_c lies
between the threshold and 0 (where the threshold alone keeps the valves
closed), in the core and through the FMU.
"""

import numpy as np
import pytest

from controller_fmu.controller import MultirateController
from controller_fmu.parameters import settings_from_parameters
from cosim.host.fmi import ExtractedFmu, FmuInstance
from cosim.paper.scenarios import weights

G_PLUS, G_MINUS = 2.70e-4, -2.57e-4
THRESHOLD = -1.5e5                                         # Sec. 6.3
PARAMS = {"method": 1, "T_y": 0.02, "T_u": 0.02, **weights(27), "dV_threshold": THRESHOLD}
KINDS = ("act", "blocked by the threshold", "dV >= 0", "phi = 0")


@pytest.fixture(scope="module")
def design():
    """A~_1, B~_1, F, P of the Eq. 27 design (checked against the paper elsewhere)."""
    return MultirateController(settings_from_parameters(PARAMS)).design


def by_hand(D, x):
    """Eq. 19-20 written out: u = phi(-F x~) if Delta V_c < threshold, else 0.

    Returns the command, J of Eq. 12 for n = 1 (2 x~' A' P B u + B' P B u^2), V, Delta V_c,
    and the kind of decision.
    """
    A, B, P = D.At, D.Bt[:, 0], D.P
    sigma = -float(D.F[0] @ x)
    u = G_PLUS if sigma >= G_PLUS / 2 else (G_MINUS if sigma <= G_MINUS / 2 else 0.0)  # Eq. 6
    x_next = A @ x + B * u
    V, V_next = x @ P @ x, x_next @ P @ x_next
    dV = V_next - V
    J = 2 * (x @ A.T @ P @ B) * u + (B @ P @ B) * u * u
    kind = ("phi = 0" if u == 0 else "act" if dV < THRESHOLD else
            "blocked by the threshold" if dV < 0 else "dV >= 0")
    return (u if dV < THRESHOLD else 0.0), J, V, dV, kind, abs(V) + abs(V_next)


def measurement_sequence(D, length=24, seed=31):
    """Measurements, each drawn (given the previous command, the delay state) until the next
    kind of decision in the cycle comes out; the expected outputs with them."""
    rng = np.random.default_rng(seed)
    u_prev, ys, expected = 0.0, [], []
    for step in range(length):
        want = KINDS[step // 2 % len(KINDS)] if step % 2 == 0 else "blocked by the threshold"
        for _ in range(100_000):
            y = rng.normal(0, [3e-4, 2e-2, 300, 100]) * rng.uniform(0, 1)
            result = by_hand(D, np.append(y, u_prev))
            if result[4] == want:
                break
        else:
            raise AssertionError(f"no state of kind {want!r} found")
        ys.append(y)
        expected.append(result)
        u_prev = result[0]
    return ys, expected


def check(outputs, expected):
    """outputs: (U, J, V, dV, branch) per step."""
    kinds = [e[4] for e in expected]
    assert kinds.count("blocked by the threshold") >= 10 and set(kinds) == set(KINDS)
    for k, ((U, J, V, dV, branch), (u, J_h, V_h, dV_h, kind, scale)) in enumerate(
            zip(outputs, expected)):
        where = f"step {k} ({kind})"
        assert U == u, where
        assert branch == (dV_h < THRESHOLD), where      # U = U_opt (possibly 0)
        assert V == pytest.approx(V_h, rel=1e-12), where
        assert abs(dV - dV_h) <= 1e-12 * scale, where
        assert abs(J - J_h) <= 1e-12 * scale, where
        if kind != "phi = 0":
            assert J != 0 and np.sign(J) == np.sign(J_h), where


def test_threshold_decisions_in_the_core(design):
    ys, expected = measurement_sequence(design)
    c = MultirateController(settings_from_parameters(PARAMS))
    outputs = []
    for y in ys:
        d = c.decide(y)
        outputs.append((float(d.U[0]), d.J, d.V, d.dV, d.branch))
    check(outputs, expected)


def test_threshold_decisions_through_the_fmu(controller_fmu_path, design):
    ys, expected = measurement_sequence(design, seed=32)
    fmu = ExtractedFmu(controller_fmu_path)
    inst = FmuInstance(fmu, "conventional")
    try:
        inst.instantiate(parameters=PARAMS)
        outputs = []
        for k, y in enumerate(ys):
            inst.set(dict(zip(("z_meas", "dz_meas", "p_a_meas", "p_b_meas"), y)))
            inst.do_step(k * 0.02, 0.02)
            U1, U2, U3, U4, u, J, V, dV, branch = inst.get(
                ["U[1]", "U[2]", "U[3]", "U[4]", "u", "J", "V", "dV", "branch"])
            assert U1 == U2 == U3 == U4 == u                 # one command per 20 ms period
            outputs.append((U1, J, V, dV, bool(branch)))
    finally:
        inst.free()
        fmu.cleanup()
    check(outputs, expected)


def test_threshold_zero_acts_where_the_experiment_threshold_does_not(design):
    # The paper's simulation threshold 0 on the same measurements: the blocked states act.
    ys, _ = measurement_sequence(design, seed=33)
    c = MultirateController(settings_from_parameters({**PARAMS, "dV_threshold": 0.0}))
    u_prev, acted_in_the_band = 0.0, 0
    for y in ys:
        d = c.decide(np.array(y))
        u, J, V, dV, kind, scale = by_hand(design, np.append(y, u_prev))
        phi = d.U_opt[0]
        assert d.U[0] == (phi if dV < 0 else 0.0)
        assert abs(d.dV - dV) <= 1e-12 * scale
        acted_in_the_band += kind == "blocked by the threshold" and d.U[0] != 0
        u_prev = float(d.U[0])
    assert acted_in_the_band >= 5
