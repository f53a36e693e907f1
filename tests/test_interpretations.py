"""The paper's open points as controller parameters, each against an independent computation.

- ``step4_range``: a hand-written Steps 1-4 (numpy, full cost evaluations,
  no incremental gradients) with either index range; states on which shifting
  ``u[k']`` is the only improving move.
- ``kalman_gain``: Eq. 24 solved by scipy on a ``T_u`` model from the matrix
  exponential.
- ``kalman_init``: the first estimate is the first measurement (or ``K y``
  from the zero prior), in the core and through the FMU.
"""

import json

import numpy as np
import pytest
from fmpy import read_model_description
from scipy.linalg import expm, solve_discrete_are

from controller_fmu.controller import ControllerSettings, MultirateController
from controller_fmu.interpretations import INTERPRETATIONS
from controller_fmu.parameters import DEFAULT_PARAMETERS, settings_from_parameters
from cosim.host.fmi import ExtractedFmu, FmuInstance
from cosim.host.inprocess import run_inprocess
from cosim.host.schedule import Schedule
from warm_python import run_warm
from table_model.model import continuous_matrices

G_PLUS, G_MINUS = 2.70e-4, -2.57e-4
LEVELS = np.array([G_MINUS, 0.0, G_PLUS])     # level index -1, 0, +1 -> LEVELS[i + 1]
STATE = ("z", "dz", "p_a", "p_b")
R_E = np.diag([3.86e-11, 1.91e-5, 5.43e4, 5.09e4])      # Eq. 25
R_V = np.diag([1e-13, 1e-7, 0.5, 1.0])                   # Eq. 26


# --- an independent Steps 1-4 -------------------------------------------------------------

def lifted_weights(D, n):
    """X and Y of Eq. 12, from B_m built column by column by stepping the augmented model."""
    cols, b = [], D.Bt[:, 0]
    for _ in range(n):
        cols.insert(0, b)                       # B_m = [A~^(n-1) B~, ..., A~ B~, B~]
        b = D.At @ b
    Bm = np.column_stack(cols)
    Am = np.linalg.matrix_power(D.At, n)
    return Bm.T @ D.P @ Bm, Am.T @ D.P @ Bm


def steps_1_to_3(X, lin):
    """Steps 1-3: U^0 = 0, every element one level against its gradient's sign, until the
    oscillation U^{l+1} = U^{l-1} (or a fixed point, or a longer cycle); the better candidate.

    Returns level indices in {-1, 0, 1}.
    """
    J = lambda idx: lin @ LEVELS[idx + 1] + LEVELS[idx + 1] @ X @ LEVELS[idx + 1]
    idx = np.zeros(len(lin), dtype=int)
    path = [idx]
    while True:
        g = lin + 2 * X @ LEVELS[idx + 1]                # Eq. 13
        nxt = np.clip(idx - np.sign(g).astype(int), -1, 1)
        if np.array_equal(nxt, idx):
            candidates = [idx]
            break
        if len(path) >= 2 and np.array_equal(nxt, path[-2]):
            candidates = [path[-1], nxt]
            break
        seen = [k for k, p in enumerate(path) if np.array_equal(p, nxt)]
        if seen:
            candidates = path[seen[0]:]
            break
        path.append(nxt)
        idx = nxt
    costs = [J(c) for c in candidates]
    return candidates[int(np.argmin(costs))]


def single_shifts(X, lin, idx, elements):
    """``{j: (shifted level indices, J)}`` for each element j in ``elements`` that can move one
    level in the direction where dJ/dU_j < 0."""
    g = lin + 2 * X @ LEVELS[idx + 1]
    out = {}
    for j in elements:
        target = idx[j] - int(np.sign(g[j]))
        if target != idx[j] and -1 <= target <= 1:
            shifted = idx.copy()
            shifted[j] = target
            U = LEVELS[shifted + 1]
            out[j] = (shifted, lin @ U + U @ X @ U)
    return out


def step_4(X, lin, idx, elements):
    """Step 4 by brute force: the best single shift among ``elements``, while J decreases."""
    J = lambda i: lin @ LEVELS[i + 1] + LEVELS[i + 1] @ X @ LEVELS[i + 1]
    while True:
        shifts = single_shifts(X, lin, idx, elements)
        if not shifts:
            return idx
        best, J_best = min(shifts.values(), key=lambda s: s[1])
        if not J_best < J(idx):
            return idx
        idx = best


def paper_search(X, lin, step4_range):
    """Steps 1-4; Step 4 shifts every element (range 1) or u[k'+1] .. u[k'+n-1] (range 2)."""
    n = len(lin)
    elements = range(n) if step4_range == 1 else range(1, n)
    return LEVELS[step_4(X, lin, steps_1_to_3(X, lin), elements) + 1]


def random_states(rng, count, n_delay=4):
    physical = rng.normal(0, [3e-4, 2e-2, 300, 100], (count, 4))
    return np.column_stack([physical, rng.choice(LEVELS, (count, n_delay))])


@pytest.fixture(scope="module")
def controllers():
    return {r: MultirateController(ControllerSettings(method=2, step4_range=r)) for r in (1, 2)}


# --- step4_range ----------------------------------------------------------------------------

def test_step4_range_matches_a_hand_written_search(controllers):
    D = controllers[1].design
    X, Y = lifted_weights(D, 4)
    rng = np.random.default_rng(11)
    differ = 0
    for x in random_states(rng, 1500):
        lin = 2 * Y.T @ x
        results = {}
        for r, c in controllers.items():
            U = c._law(x).U_opt                           # the core's Steps 1-4
            assert np.array_equal(U, paper_search(X, lin, r)), (r, x)
            results[r] = U
        differ += not np.array_equal(results[1], results[2])
    assert differ > 10          # the two readings really are different searches


def test_range_2_never_shifts_the_first_command(controllers):
    """States where shifting u[k'] is the only improving move: range 2 must stop at U_near."""
    D = controllers[1].design
    X, Y = lifted_weights(D, 4)
    rng = np.random.default_rng(12)
    found = 0
    for x in random_states(rng, 6000):
        lin = 2 * Y.T @ x
        near = steps_1_to_3(X, lin)
        U_near = LEVELS[near + 1]
        J_near = lin @ U_near + U_near @ X @ U_near
        improving = {j for j, (_, J) in single_shifts(X, lin, near, range(4)).items()
                     if J < J_near}
        if improving != {0}:
            continue
        found += 1
        U2 = controllers[2]._law(x).U_opt
        U1 = controllers[1]._law(x).U_opt
        assert np.array_equal(U2, U_near)                 # nothing else improves: stop
        assert U1[0] != U_near[0]                         # the default reading does shift it
        assert lin @ U1 + U1 @ X @ U1 < J_near
    assert found >= 5, f"only {found} states where u[k'] is the only improving shift"


def test_range_2_through_the_fmu(controller_fmu_path, controllers):
    """A measurement sequence on which the two readings decide differently, through the FMU."""
    D = controllers[1].design
    X, Y = lifted_weights(D, 4)
    rng = np.random.default_rng(13)

    def decide(x, r):                                      # Steps 1-5 by hand, threshold 0
        lin = 2 * Y.T @ x
        U = paper_search(X, lin, r)
        x_next = x.copy()
        for u in U:                                        # one T_u step at a time
            x_next = D.At @ x_next + D.Bt[:, 0] * u
        act = lin @ U + U @ X @ U <= 0 and x_next @ D.P @ x_next - x @ D.P @ x < 0
        return U if act else np.zeros(4)

    # Choose the measurements so that every one of them tells the readings apart.
    history, ys = np.zeros(4), []
    while len(ys) < 6:
        y = rng.normal(0, [3e-4, 2e-2, 300, 100])
        x = np.concatenate([y, history])
        if not np.array_equal(decide(x, 1), decide(x, 2)):
            ys.append(y)
            history = decide(x, 2)                         # d = n = 4: the last decision
    for r in (1, 2):
        fmu = ExtractedFmu(controller_fmu_path)
        inst = FmuInstance(fmu, f"step4_{r}")
        try:
            inst.instantiate(parameters={"step4_range": r})
            history = np.zeros(4)
            for k, y in enumerate(ys):
                inst.set(dict(zip(("z_meas", "dz_meas", "p_a_meas", "p_b_meas"), y)))
                inst.do_step(k * 0.02, 0.02)
                expected = decide(np.concatenate([y, history]), r)
                assert inst.get([f"U[{j}]" for j in range(1, 5)]) == list(expected), (r, k)
                history = expected
        finally:
            inst.free()
            fmu.cleanup()


# --- kalman_gain ----------------------------------------------------------------------------

def zoh(T):
    """Exact ZOH model at T from one matrix exponential of [[A, B], [0, 0]]."""
    A, B, _ = continuous_matrices()
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4:] = A, B
    E = expm(M * T)
    return E[:4, :4], E[:4, 4:]


def test_kalman_gain_2_is_eq_24_with_the_T_u_model():
    A2, _ = zoh(0.005)
    P = solve_discrete_are(A2.T, np.eye(4), R_V, R_E)     # Eq. 24 (the filter's dual DARE)
    K = P @ np.linalg.inv(P + R_E)                         # Eq. 23 with C = I
    # Eq. 24 holds for scipy's P, entry by entry relative to its diagonal.
    res = A2 @ (P - P @ np.linalg.inv(P + R_E) @ P) @ A2.T + R_V - P
    s = np.sqrt(np.diag(P))
    assert np.abs(res / np.outer(s, s)).max() < 1e-6
    c2 = MultirateController(ControllerSettings(kalman=True, kalman_gain=2))
    c1 = MultirateController(ControllerSettings(kalman=True, kalman_gain=1))
    scale = np.abs(K).max(axis=1, keepdims=True)           # per row (units differ by row)
    assert np.all(np.abs(c2.kalman_gain - K) <= 1e-6 * scale)
    # ... and it is not the lifted gain the default uses.
    assert np.abs(c1.kalman_gain - K).max(axis=1).max() > 0.1 * scale.min()
    assert np.abs(np.diag(c1.kalman_gain) - np.diag(K)).max() > 0.05


def test_kalman_gain_readings_coincide_for_a_single_rate_filter():
    # n = 1 (conventional law at 20 ms): Eq. 24 with A_1 is the measurement-period equation.
    base = dict(method=1, T_y=0.02, T_u=0.02, kalman=True)
    K1 = MultirateController(ControllerSettings(**base, kalman_gain=1)).kalman_gain
    K2 = MultirateController(ControllerSettings(**base, kalman_gain=2)).kalman_gain
    assert np.array_equal(K1, K2)


# --- kalman_init ----------------------------------------------------------------------------

Y0 = np.array([2e-4, -3e-3, 180.0, -90.0])
Y1 = np.array([1e-4, 4e-3, -60.0, 40.0])


def test_kalman_init_in_the_core():
    c1 = MultirateController(ControllerSettings(kalman=True, kalman_init=1))
    c2 = MultirateController(ControllerSettings(kalman=True, kalman_init=2))
    c1.decide(Y0)
    c2.decide(Y0)
    K, A = c1.kalman_gain, c1.design.A
    assert np.allclose(c1.estimate, K @ Y0, rtol=1e-14, atol=0)   # prior 0, corrected once
    assert np.array_equal(c2.estimate, Y0)                         # the measurement itself
    # The next period: no command acts yet (d = n = 4), so the prior is A^4 y0.
    c2.decide(Y1)
    prior = np.linalg.matrix_power(A, 4) @ Y0
    expected = prior + K @ (Y1 - prior)
    assert np.allclose(c2.estimate, expected, rtol=1e-12, atol=0)


def test_kalman_init_2_waits_for_a_finite_measurement():
    c = MultirateController(ControllerSettings(kalman=True, kalman_init=2))
    d = c.decide(np.array([np.nan, 0.0, 0.0, 0.0]))
    assert not c.measurement_ok and np.all(d.U == 0)
    assert np.array_equal(c.estimate, np.zeros(4))            # published: still the rest state
    c.decide(Y0)
    assert np.array_equal(c.estimate, Y0)                     # the first finite one


def run_fmu_estimates(path, params, ys, name="kf"):
    fmu = ExtractedFmu(path)
    inst = FmuInstance(fmu, name)
    try:
        inst.instantiate(parameters=params)
        out = []
        for k, y in enumerate(ys):
            inst.set(dict(zip(("z_meas", "dz_meas", "p_a_meas", "p_b_meas"), y)))
            inst.do_step(k * 0.02, 0.02)
            out.append(inst.get([f"{s}_hat" for s in STATE]))
        return np.array(out)
    finally:
        inst.free()
        fmu.cleanup()


def test_kalman_init_and_gain_through_the_fmu(controller_fmu_path):
    A2, _ = zoh(0.005)
    P = solve_discrete_are(A2.T, np.eye(4), R_V, R_E)
    K = P @ np.linalg.inv(P + R_E)
    est = run_fmu_estimates(controller_fmu_path,
                            {"kalman": True, "kalman_init": 2, "kalman_gain": 2}, [Y0, Y1])
    assert list(est[0]) == list(Y0)
    prior = np.linalg.matrix_power(A2, 4) @ Y0
    expected = prior + K @ (Y1 - prior)
    assert np.all(np.abs(est[1] - expected) <= 1e-6 * np.abs(expected))
    est = run_fmu_estimates(controller_fmu_path, {"kalman": True}, [Y0])   # defaults
    c = MultirateController(ControllerSettings(kalman=True))
    assert np.allclose(est[0], c.kalman_gain @ Y0, rtol=1e-14, atol=0)


def test_kalman_init_2_state_without_prior_survives_save_and_restore(controller_fmu_path):
    fmu = ExtractedFmu(controller_fmu_path)
    a, b = FmuInstance(fmu, "a"), FmuInstance(fmu, "b")
    params = {"kalman": True, "kalman_init": 2}
    names = ("z_meas", "dz_meas", "p_a_meas", "p_b_meas")
    try:
        a.instantiate(parameters=params)
        a.set(dict(zip(names, (np.nan, 0.0, 0.0, 0.0))))
        a.do_step(0.0, 0.02)                              # no finite measurement yet
        blob = a.serialize_state(a.get_state())
        b.instantiate(parameters=params)
        b.set_state(b.deserialize_state(blob))
        for inst in (a, b):
            inst.set(dict(zip(names, Y0)))
            inst.do_step(0.02, 0.02)
        assert a.get([f"{s}_hat" for s in STATE]) == list(Y0)
        assert b.get([f"{s}_hat" for s in STATE]) == list(Y0)
    finally:
        a.free()
        b.free()
        fmu.cleanup()


def test_the_in_process_loop_honours_kalman_init():
    schedule = Schedule(stop_time=0.1)
    plant = {"sensor_noise": True, "seed": 3}
    runs = {r: run_inprocess(schedule, plant, {"method": 2, "kalman": True, "kalman_init": r})
            for r in (1, 2)}
    first = {r: np.array([run[f"{s}_hat"][0] for s in STATE]) for r, run in runs.items()}
    y0 = np.array([runs[2][f"{s}_meas"][0] for s in STATE])
    assert np.array_equal(first[2], y0)
    K = MultirateController(ControllerSettings(kalman=True)).kalman_gain
    assert np.allclose(first[1], K @ y0, rtol=1e-14, atol=0)


# --- the parameters themselves --------------------------------------------------------------

def test_interpretations_table_has_the_agreed_shape():
    assert set(INTERPRETATIONS) == {"step4_range", "kalman_gain", "kalman_init"}
    for name, (question, readings) in INTERPRETATIONS.items():
        assert isinstance(question, str) and question
        assert set(readings) == {1, 2} and all(isinstance(v, str) and v for v in readings.values())
        assert DEFAULT_PARAMETERS[name] == 1
        assert getattr(ControllerSettings(), name) == 1


@pytest.mark.parametrize("name", sorted(INTERPRETATIONS))
@pytest.mark.parametrize("value", [0, 3, 1.5, True])
def test_bad_values_are_refused_by_name(name, value):
    with pytest.raises(ValueError, match=rf"{name} = {value!r} must be 1 \(.*\) or 2 \("):
        MultirateController(settings_from_parameters({name: value}))


def test_fmu_declares_them_as_fixed_integer_parameters(controller_fmu_path):
    md = read_model_description(str(controller_fmu_path))
    by_name = {v.name: v for v in md.modelVariables}
    for name, (question, readings) in INTERPRETATIONS.items():
        v = by_name[name]
        assert (v.type, v.causality, v.variability, int(v.start)) == \
            ("Integer", "parameter", "fixed", 1)
        assert question in v.description and all(text in v.description
                                                  for text in readings.values())


@pytest.mark.slow
def test_fmu_refuses_a_bad_value_by_name(controller_fmu_path):
    proc = run_warm(f"""
        import json
        from cosim.host.fmi import ExtractedFmu, FmuInstance, FmuCallError
        fmu = ExtractedFmu({str(controller_fmu_path)!r})
        out = []
        for name in ("step4_range", "kalman_gain", "kalman_init"):
            inst = FmuInstance(fmu, "c")
            try:
                inst.instantiate(parameters={{name: 3}})
                out.append([0, ""])
            except FmuCallError as e:
                out.append([e.status, " ".join(e.log)])
            inst.free()
        print(json.dumps(out))
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name, (status, log) in zip(("step4_range", "kalman_gain", "kalman_init"),
                                   json.loads(proc.stdout.strip().splitlines()[-1])):
        assert status >= 3 and name in log and "must be 1 (" in log, (name, log)
