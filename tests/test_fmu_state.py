"""Saved FMU states (get, set, serialize) and fmi2Reset, for both FMUs in closed loop."""

import json

import numpy as np
import pytest

from cosim.host.fmi import ExtractedFmu, FmuCallError, FmuInstance
from cosim.host.interface import MEASUREMENTS, PLANT_OUTPUTS
from helpers import CONTROLLER, PLANT
from warm_python import run_warm
from table_model.model import VALVE_FLOW_PLUS

CONTROLLER_OUTPUTS = ("U[1]", "U[2]", "U[3]", "U[4]", "u", "J", "V", "dV", "z_hat", "dz_hat",
                      "p_a_hat", "p_b_hat", "branch", "iterations", "measurement_ok")
PLANT_PARAMS = {"sensor_noise": True, "seed": 5, "impulse_time": 1.0}
CONTROLLER_PARAMS = {"kalman": True, "method": 2, "dV_threshold": -1.5e5}


class Loop:
    """Plant and controller FMUs stepped controller-first, by hand, so that states can be saved."""

    def __init__(self, fmus, plant_params=PLANT_PARAMS, controller_params=CONTROLLER_PARAMS):
        self.files = (ExtractedFmu(fmus[PLANT]),
                      ExtractedFmu(fmus[CONTROLLER]))
        self.plant = FmuInstance(self.files[0], "plant")
        self.controller = FmuInstance(self.files[1], "controller")
        self.plant_params, self.controller_params = plant_params, controller_params
        self.plant.instantiate(parameters=plant_params)
        self.controller.instantiate(parameters=controller_params)
        self.k = 0

    def run(self, ticks):
        rows = []
        for _ in range(ticks):
            t = self.k * 0.005
            if self.k % 4 == 0:
                self.controller.set(dict(zip(MEASUREMENTS, self.plant.get(MEASUREMENTS))))
                self.controller.do_step(t, 0.02)
                self.U = self.controller.get(CONTROLLER_OUTPUTS)
            self.plant.set({"u": self.U[self.k % 4]})
            self.plant.do_step(t, 0.005)
            rows.append(self.plant.get(PLANT_OUTPUTS) + self.U)
            self.k += 1
        return np.array(rows)

    def close(self):
        self.controller.free()
        self.plant.free()
        for f in self.files:
            f.cleanup()


@pytest.fixture
def loop(fmus):
    lp = Loop(fmus)
    yield lp
    lp.close()


def test_restore_gives_bit_identical_runs(loop, fmus):
    loop.run(400)                                      # to 2 s (impulse at 1 s has happened)
    saved = (loop.plant.get_state(), loop.controller.get_state(), loop.k, loop.U)
    first = loop.run(400)                              # 2 s -> 4 s
    assert np.abs(first[:, 0]).max() > 1e-5            # the loop is doing something
    # 1. Restore in the same instances.
    loop.plant.set_state(saved[0])
    loop.controller.set_state(saved[1])
    loop.k, loop.U = saved[2], saved[3]
    second = loop.run(400)
    assert np.array_equal(first, second)
    # 2. Serialize, and restore in fresh instances made with other parameters.
    blobs = (loop.plant.serialize_state(saved[0]), loop.controller.serialize_state(saved[1]))
    fresh = Loop(fmus, plant_params={"seed": 99}, controller_params={"method": 3})
    try:
        fresh.plant.set_state(fresh.plant.deserialize_state(blobs[0]))
        fresh.controller.set_state(fresh.controller.deserialize_state(blobs[1]))
        fresh.k, fresh.U = saved[2], saved[3]
        third = fresh.run(400)
    finally:
        fresh.close()
    assert np.array_equal(first, third)
    for plant_or_controller, state in zip((loop.plant, loop.controller), saved[:2]):
        plant_or_controller.free_state(state)


def test_the_state_holds_every_piece_of_internal_state(loop):
    loop.run(200)
    state = json.loads(loop.controller.serialize_state(loop.controller.get_state()))
    core = state["core"]
    assert {"commands", "estimate", "filter", "decision", "substep"} <= set(core)
    assert len(core["commands"]) == 4 + 4              # d delay states + n acting inputs
    plant = json.loads(loop.plant.serialize_state(loop.plant.get_state()))
    assert {"t", "x", "delay_times", "delay_values", "rng", "impulse_applied"} <= set(plant["core"])
    assert plant["time"] == pytest.approx(1.0) and plant["fmi_state"] == "step mode"


def test_reset_repeats_the_run_bit_identically(loop):
    first = loop.run(300)
    for inst, params in ((loop.plant, loop.plant_params), (loop.controller, loop.controller_params)):
        inst.reset()
        inst.setup(parameters=params)
    loop.k = 0
    second = loop.run(300)
    assert np.array_equal(first, second)


@pytest.mark.slow
def test_bad_states_are_refused_and_the_instance_goes_on(fmus):
    proc = run_warm(f"""
        from cosim.host.fmi import ExtractedFmu, FmuInstance, FmuCallError
        p = FmuInstance(ExtractedFmu({str(fmus[PLANT])!r}), "p")
        c = FmuInstance(ExtractedFmu({str(fmus[CONTROLLER])!r}), "c")
        p.instantiate(); c.instantiate()
        out = []
        for what, fn in [("garbage", lambda: p.set_state(p.deserialize_state(b"not json"))),
                         ("other model", lambda: c.set_state(c.deserialize_state(
                             p.serialize_state(p.get_state()))))]:
            try:
                fn(); out.append(what + ": accepted")
            except FmuCallError as e:
                out.append(what + ": " + str(e.status) + " " + e.log[-1])
        p.do_step(0.0, 0.005); c.do_step(0.0, 0.02)
        print(chr(10).join(out)); print("still working", p.time, c.time)
        p.free(); c.free()
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "garbage: 4" in proc.stdout and "not a serialized state" in proc.stdout
    assert "other model: 4" in proc.stdout and "a state of 'PneumaticIsolationTable'" in proc.stdout
    assert "still working 0.005 0.02" in proc.stdout


@pytest.mark.parametrize("key, index, value, words", [
    ("commands", 5, 5.0, "core.commands: 5.0 kg/s is beyond the valve flows"),
    ("estimate", 2, 1e300, "core.estimate: p_a = 1e+300 Pa is beyond its bound"),
    ("estimate", 0, -2.0, "core.estimate: z = -2.0 m is beyond its bound"),
])
def test_controller_states_beyond_the_physics_are_refused(loop, key, index, value, words):
    # Finite but absurd: accepted, they made the next decision's cost overflow to -inf.
    loop.run(100)
    p, c = loop.plant, loop.controller
    good = (p.get_state(), c.get_state(), loop.k, loop.U)
    before = loop.run(40)
    state = json.loads(c.serialize_state(good[1]))
    state["core"][key][index] = value
    with pytest.raises(FmuCallError) as err:
        c.set_state(c.deserialize_state(json.dumps(state).encode()))
    assert words in err.value.log[-1]
    p.set_state(good[0])                               # the instance goes on from a good state
    c.set_state(good[1])
    loop.k, loop.U = good[2], good[3]
    np.testing.assert_array_equal(loop.run(40), before)


def test_tunable_parameters_change_mid_run(fmus):
    lp = Loop(fmus, plant_params={"seed": 1}, controller_params={"method": 2})
    try:
        lp.run(40)
        quiet = lp.plant.get(["z_meas", "z"])
        assert quiet[0] == quiet[1]                     # noise off so far
        lp.plant.set({"sensor_noise": True, "sigma_z": 1e-3})
        lp.controller.set({"dV_threshold": -1e30})      # no Delta V can pass: never act
        rows = lp.run(400)
        assert not np.any(rows[:, len(PLANT_OUTPUTS):len(PLANT_OUTPUTS) + 4])
        noisy = rows[:, PLANT_OUTPUTS.index("z_meas")] - rows[:, PLANT_OUTPUTS.index("z")]
        assert 0.8e-3 < noisy.std() < 1.2e-3
        with pytest.raises(Exception, match="fixed parameter"):
            lp.controller.set({"method": 3})
    finally:
        lp.close()


CONTINUOUS = [{"continuous_actuator": True, "method": 2},
              {"continuous_actuator": True, "method": 1, "T_y": 0.02, "T_u": 0.02}]


@pytest.mark.parametrize("build", ["python", pytest.param("native", marks=pytest.mark.native)])
@pytest.mark.parametrize("params", CONTINUOUS, ids=["mpc", "conventional"])
def test_a_continuous_actuator_restores_its_own_states(request, build, params):
    # Its commands are the unquantized optimum, beyond G_minus ... G_plus; its states
    # were refused as beyond the valve flows.
    fmus = request.getfixturevalue("fmus" if build == "python" else "native_fmus")
    plant_params = {"impulse_time": 0.5}
    plain = Loop(fmus, plant_params, params)
    try:
        ref = plain.run(400)
    finally:
        plain.close()
    lp = Loop(fmus, plant_params, params)
    rows = []
    try:
        for _ in range(100):            # save, serialize and restore at every controller step
            rows.append(lp.run(4))
            c = lp.controller
            state = c.get_state()
            restored = c.deserialize_state(c.serialize_state(state))
            c.set_state(restored)
            c.free_state(state)
            c.free_state(restored)
        if build == "python":           # and a flow beyond the physical bound is still refused
            good = c.get_state()
            state = json.loads(c.serialize_state(good))
            c.free_state(good)
            state["core"]["commands"][-1] = 2.0
            with pytest.raises(FmuCallError) as err:
                c.set_state(c.deserialize_state(json.dumps(state).encode()))
            assert "core.commands: 2.0 kg/s is beyond the flow bound |u| <= 1 kg/s" \
                in err.value.log[-1]
    finally:
        lp.close()
    U = ref[:, len(PLANT_OUTPUTS):len(PLANT_OUTPUTS) + 4]
    assert np.abs(U).max() > 2 * VALVE_FLOW_PLUS         # commands beyond the valve levels
    np.testing.assert_array_equal(np.vstack(rows), ref)
