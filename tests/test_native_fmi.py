"""The native FMUs' FMI behaviour: status policy, instantiation checks, saved states,
many instances, a C host with no Python in its process, valgrind.

What both builds share (state masks, refused types, flags, log categories,
Initialization Mode, reset) is tested once for both in tests/test_fmi_conformance.py."""

import ctypes
import json
import math
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackLoggerTYPE, fmi2FMUstate,
                       fmi2ModelExchange, fmi2CoSimulation)
from fmpy import calloc, free
from helpers import NATIVE_MODELS, NONLINEAR, PLANT, RATE, unzip_fmus
from warm_python import run_warm

OK, DISCARD, ERROR, FATAL = 0, 2, 3, 4


class Native:
    """One instance of a native FMU through fmpy, with its log captured."""

    def __init__(self, path, tmp, name="n", logging_on=True):
        self.dir = Path(tmp) / f"{Path(path).stem}-{name}"
        if not self.dir.exists():
            with zipfile.ZipFile(path) as z:
                z.extractall(self.dir)
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = []

        def logger(env, instance, status, category, message):
            self.log.append((status, category.decode(), message.decode()))

        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(self.dir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=logging_on)
        self.raw = self.fmu.dll

    def status(self, fn, *args):
        """Call a raw FMI function; return its status."""
        return getattr(self.raw, fn)(self.fmu.component, *args)

    def start(self, params=None, stop=None, start=0.0):
        self.fmu.setupExperiment(startTime=start, stopTime=stop)
        self.fmu.enterInitializationMode()
        for name, value in (params or {}).items():
            self.set(name, value)
        self.fmu.exitInitializationMode()

    def set(self, name, value):
        var = next(v for v in self.md.modelVariables if v.name == name)
        fn = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
              "Boolean": self.fmu.setBoolean}[var.type]
        fn([var.valueReference], [value])

    def set_status(self, name, value, type_name=None):
        var = next(v for v in self.md.modelVariables if v.name == name)
        type_name = type_name or var.type
        vr = (ctypes.c_uint * 1)(var.valueReference)
        buf = (ctypes.c_double * 1)(value) if type_name == "Real" else (ctypes.c_int * 1)(int(value))
        return self.status(f"fmi2Set{type_name}", vr, 1, buf)

    def sets_like_the_table(self, variables, real_values, integer_values):
        """Set probes of every settable variable of ``variables``; each is refused (status
        not OK) exactly when Variable.coerce, the pythonfmu build's check, refuses it.

        A Real's probes: its start, ``real_values``, its bound, minus its bound, 1.01 times
        it, NaN and inf; an Integer's ``integer_values``; a Boolean's 0 and 1. Returns the
        number of sets made.
        """
        checked = 0
        for var in variables:
            if not var.settable:
                continue
            bound = var.bound or 1e300
            probes = ([var.start, *real_values, bound, -bound, 1.01 * bound, math.nan, math.inf]
                      if var.type == "Real" else integer_values if var.type == "Integer"
                      else [0, 1])
            for x in probes:
                try:
                    var.coerce(x)
                    python_ok = True
                except ValueError:
                    python_ok = False
                status = self.set_status(var.name, x)
                assert (status == 0) == python_ok, (var.name, x, self.log[-1:])
                checked += 1
        return checked

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def free(self):
        self.raw.fmi2FreeInstance(self.fmu.component)
        self.fmu.freeLibrary()


def messages(inst):
    return " | ".join(m for _, _, m in inst.log)


@pytest.fixture
def plant(native_fmus, tmp_path):
    inst = Native(native_fmus[PLANT], tmp_path)
    yield inst
    inst.free()


def test_bad_values_unknown_references_wrong_types_and_states_are_errors_naming_them(plant):
    plant.fmu.setupExperiment(startTime=0.0, stopTime=2.0)
    assert plant.set_status("L", -0.01) == ERROR and "L = -0.01" in messages(plant)
    assert "must be finite and >= 0" in messages(plant)
    assert plant.set_status("u", math.nan) == ERROR and "u = nan is not finite" in messages(plant)
    assert plant.set_status("u", 2.0) == ERROR and "beyond its physical bound |u| <= 1" in messages(plant)
    assert plant.set_status("m", 1e-4) == ERROR and "m = 0.0001 kg must be >= 0.001 kg" in messages(plant)
    assert plant.set_status("seed", -3) == ERROR and "seed = -3 must be in 0 ... 2147483647" in messages(plant)
    assert plant.set_status("z", 1.0) == ERROR and "z is an output and cannot be set" in messages(plant)
    vr = (ctypes.c_uint * 1)(10 ** 6)
    assert plant.status("fmi2SetReal", vr, 1, (ctypes.c_double * 1)(0.0)) == ERROR
    assert "no variable with valueReference 1000000" in messages(plant)
    out = (ctypes.c_double * 1)()
    # NULL pointers are refused, not dereferenced
    assert plant.status("fmi2SetReal", None, 1, out) == ERROR
    assert plant.status("fmi2GetFMUstate", None) == ERROR
    plant.fmu.enterInitializationMode()
    plant.fmu.exitInitializationMode()
    assert plant.set_status("L", 0.01) == ERROR and "L is a fixed parameter" in messages(plant)
    assert plant.set_status("sigma_z", 1e-5) == OK           # tunable
    assert all(s != FATAL for s, _, _ in plant.log)
    assert all(c == "logStatusError" for s, c, _ in plant.log if s == ERROR)


def test_refused_steps_discard_or_error_and_leave_the_state_unchanged(plant):
    plant.start(stop=1.0)
    assert plant.status("fmi2DoStep", 0.0, 0.005, 1) == OK
    z = plant.get("z", "u_act")
    assert plant.status("fmi2DoStep", 0.0, 0.005, 1) == DISCARD          # not the expected point
    assert "expected 0.005" in messages(plant)
    assert plant.status("fmi2DoStep", 0.005, 0.0, 1) == DISCARD
    assert plant.status("fmi2DoStep", 0.005, -1.0, 1) == DISCARD
    assert plant.status("fmi2DoStep", 0.005, 2.0, 1) == ERROR            # past the stop time
    assert "goes past stopTime = 1" in messages(plant)
    assert plant.get("z", "u_act") == z
    assert plant.status("fmi2DoStep", 0.005, 0.005, 1) == OK             # still usable
    assert any(c == "logStatusDiscard" for _, c, _ in plant.log)


def test_instantiate_refuses_wrong_guid_type_and_missing_callbacks(native_fmus, tmp_path):
    inst = Native(native_fmus[PLANT], tmp_path)
    try:
        f = inst.raw.fmi2Instantiate
        f.restype = ctypes.c_void_p
        guid = inst.md.guid.encode()
        cb = ctypes.byref(inst.callbacks)
        before = len(inst.log)
        assert f(b"x", fmi2CoSimulation, b"{not-the-guid}", None, cb, 0, 0) is None
        assert "GUID mismatch" in inst.log[-1][2] and "{not-the-guid}" in inst.log[-1][2]
        assert f(b"x", fmi2ModelExchange, guid, None, cb, 0, 0) is None
        assert "co-simulation FMU only" in inst.log[-1][2]
        assert f(b"x", fmi2CoSimulation, None, None, cb, 0, 0) is None
        assert f(b"x", fmi2CoSimulation, guid, None, None, 0, 0) is None
        no_logger = fmi2CallbackFunctions()
        no_logger.allocateMemory = inst.callbacks.allocateMemory
        no_logger.freeMemory = inst.callbacks.freeMemory
        assert f(b"x", fmi2CoSimulation, guid, None, ctypes.byref(no_logger), 0, 0) is None
        assert len(inst.log) == before + 3          # each refusal that could be logged was
        resources = inst.dir / "resources"
        c = f(b"x", fmi2CoSimulation, guid, resources.as_uri().encode(), cb, 0, 0)
        assert c is not None                        # its own resources folder: accepted
        inst.raw.fmi2FreeInstance(ctypes.c_void_p(c))
    finally:
        inst.free()


def test_instantiate_refuses_a_missing_or_wrong_resource_location(native_fmus, tmp_path):
    inst = Native(native_fmus[PLANT], tmp_path)
    try:
        f = inst.raw.fmi2Instantiate
        f.restype = ctypes.c_void_p
        guid = inst.md.guid.encode()
        cb = ctypes.byref(inst.callbacks)
        other = tmp_path / "other_resources"
        other.mkdir()
        (other / "model_guid.txt").write_text("{another-build}\n")
        cases = [(None, "fmuResourceLocation is NULL"),
                 (b"", "fmuResourceLocation is empty"),
                 (b"http://example.invalid/resources", "is not a file: URI"),
                 ((tmp_path / "missing").as_uri().encode(), "is not this FMU's resources folder"),
                 (other.as_uri().encode(), "holds the resources of GUID {another-build}")]
        for location, words in cases:
            before = len(inst.log)
            assert f(b"x", fmi2CoSimulation, guid, location, cb, 0, 0) is None, location
            assert len(inst.log) == before + 1 and words in inst.log[-1][2], inst.log[-1]
            assert inst.log[-1][1] == "logStatusError"
        # Percent-encoded and file://localhost/ URIs of the right folder are accepted.
        spaced = tmp_path / "with space" / "resources"
        spaced.mkdir(parents=True)
        (spaced / "model_guid.txt").write_text(inst.md.guid + "\n")
        for uri in (spaced.as_uri(), "file://localhost" + str(spaced)):
            assert "%20" in uri or "localhost" in uri
            c = f(b"x", fmi2CoSimulation, guid, uri.encode(), cb, 0, 0)
            assert c is not None, (uri, inst.log[-1])
            inst.raw.fmi2FreeInstance(ctypes.c_void_p(c))
    finally:
        inst.free()


def test_saved_states_reuse_free_and_serialization_sizes(plant):
    plant.start({"sensor_noise": True, "seed": 5}, stop=5.0)
    s = fmi2FMUstate()
    assert plant.status("fmi2GetFMUstate", ctypes.byref(s)) == OK
    first = s.value
    for k in range(10):
        plant.fmu.doStep(k * 0.005, 0.005)
    assert plant.status("fmi2GetFMUstate", ctypes.byref(s)) == OK
    assert s.value == first                                  # the given state was reused
    size = ctypes.c_size_t()
    assert plant.status("fmi2SerializedFMUstateSize", s, ctypes.byref(size)) == OK
    buf = ctypes.create_string_buffer(size.value)
    assert plant.status("fmi2SerializeFMUstate", s, buf, size.value - 1) == ERROR
    assert "too small" in messages(plant)
    assert plant.status("fmi2SerializeFMUstate", s, buf, size.value) == OK
    s2 = fmi2FMUstate()
    assert plant.status("fmi2DeSerializeFMUstate", buf, size.value + 1, ctypes.byref(s2)) == ERROR
    assert plant.status("fmi2DeSerializeFMUstate", buf, size.value, ctypes.byref(s2)) == OK
    assert plant.status("fmi2FreeFMUstate", ctypes.byref(s)) == OK and not s
    assert plant.status("fmi2FreeFMUstate", ctypes.byref(s)) == OK      # NULL: nothing to do
    assert plant.status("fmi2SetFMUstate", s2) == OK
    assert plant.status("fmi2FreeFMUstate", ctypes.byref(s2)) == OK and not s2


def _run_plant(inst, steps, u_of_t):
    t, out = 0.0, []
    for h in steps:
        inst.fmu.setReal([inst.vr["u"]], [u_of_t(t)])
        inst.fmu.doStep(t, h)
        t += h
        out.append(inst.get("z", "dz", "p_a", "z_meas", "u_act"))
    return np.array(out)


def test_many_instances_in_one_process_are_independent(native_fmus, tmp_path):
    pulse = lambda t: 2.7e-4 if 0.1 <= t < 0.105 - 1e-12 else 0.0  # noqa: E731
    insts = [Native(native_fmus[PLANT], tmp_path, name=f"i{k}")
             for k in range(12)]
    try:
        for k, inst in enumerate(insts):
            inst.start({"sensor_noise": True, "seed": k % 3})
        steps = [0.005] * 100
        # Interleaved: one step of each instance in turn.
        results = [[] for _ in insts]
        t = 0.0
        for h in steps:
            for k, inst in enumerate(insts):
                inst.fmu.setReal([inst.vr["u"]], [pulse(t)])
                inst.fmu.doStep(t, h)
                results[k].append(inst.get("z_meas", "p_a_meas"))
            t += h
        alone = Native(native_fmus[PLANT], tmp_path, name="alone")
        alone.start({"sensor_noise": True, "seed": 1})
        ref = _run_plant(alone, steps, pulse)[:, [3]]
        alone.free()
        for k in range(len(insts)):
            assert np.array_equal(np.array(results[k])[:, :1], ref) == (k % 3 == 1)
    finally:
        for inst in insts:
            inst.free()


# -- the C host: no Python in the process ---------------------------------------------------

@pytest.fixture(scope="module")
def c_host(tmp_path_factory, native_fmus, c_hosts):
    folder = tmp_path_factory.mktemp("c_host")
    return c_hosts(), unzip_fmus(native_fmus, folder)


def _fmpy_open_loop(path, tmp):
    inst = Native(path, tmp, name="ref", logging_on=False)
    try:
        inst.start({"sensor_noise": True, "seed": 3}, stop=5.0)
        names = ("z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas", "p_b_meas", "u_act")
        rows = [inst.get(*names)]
        for k in range(1000):
            t = k * 0.005
            inst.fmu.setReal([inst.vr["u"]], [2.7e-4 if 0.1 - 1e-12 <= t < 0.105 - 1e-12 else 0.0])
            inst.fmu.doStep(t, 0.005)
            rows.append(inst.get(*names))
        return np.array(rows)
    finally:
        inst.free()


def test_c_host_runs_the_plant_without_python_and_matches_fmpy(c_host, native_fmus, tmp_path):
    exe, dirs = c_host
    proc = subprocess.run(["env", "-i", str(exe), "run", str(dirs[PLANT])],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr              # 3 would mean libpython is mapped
    data = np.genfromtxt(proc.stdout.splitlines(), delimiter=",", names=True)
    ref = _fmpy_open_loop(native_fmus[PLANT], tmp_path)
    got = np.column_stack([data[n] for n in data.dtype.names[2:]])
    assert got.shape == ref.shape == (1001, 9)
    assert np.array_equal(got, ref)                       # the same binary: the same bits
    # and the physics: a 5 ms pulse of 2.7e-4 kg/s leaves 31.6 um
    assert data["z"][-1] == pytest.approx(3.162e-5, rel=1e-3)


def test_c_host_100_runs_never_crash(c_host):
    exe, dirs = c_host
    outputs = set()
    for _ in range(100):
        proc = subprocess.run(["env", "-i", str(exe), "run", str(dirs[PLANT])],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, proc.stderr
        outputs.add(proc.stdout)
    assert len(outputs) == 1                              # and give the same result every time


@pytest.mark.valgrind
@pytest.mark.parametrize("model", [PLANT, NONLINEAR, RATE])
def test_legal_and_illegal_calls_under_valgrind_no_invalid_access_no_leak(c_host, model):
    exe, dirs = c_host
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (apt-get install -y valgrind)")
    proc = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                           "--errors-for-leak-kinds=definite,indirect", str(exe), "abuse",
                           str(dirs[model])], capture_output=True, text=True, timeout=600,
                          env={"PATH": os.environ.get("PATH", "/usr/bin:/bin")})
    # 9: valgrind found an invalid access or a leak; 2: a wrong status; 4: the host's
    # allocation count did not return to zero after every instance was freed.
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "OK" in proc.stderr


# -- saved states the instance did not hand out, or freed -----------------------------------

#: The child's FMU driver: instances with their own counting allocation callbacks, raw
#: fmpy calls, and every call that takes a saved state tried with a pointer that is not a
#: live state of the instance. Each refusal is followed by one step of the instance and of
#: a reference instance that never saw a bad call.
STATE_MISUSE = r'''
import ctypes, json, math, sys, zipfile
from pathlib import Path
from fmpy import read_model_description, calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2FMUstate, fmi2True, fmi2False)

#: Input amplitudes by name (before any "["): the loop moves, the values stay legal.
AMPLITUDE = {"u": 2.7e-4, "U": 2.7e-4, "f_d": 5.0, "z_meas": 1e-4, "dz_meas": 1e-3,
             "p_a_meas": 200.0, "p_b_meas": 150.0}


def unzipped(path, folder):
    out = Path(folder) / Path(path).stem
    if not out.exists():
        with zipfile.ZipFile(path) as z:
            z.extractall(out)
    return str(out), read_model_description(path)


class Inst:
    """One instance with its log and the allocations it holds through its callbacks."""

    def __init__(self, where, name):
        folder, self.md = where
        self.log, self.live, self.unknown_frees = [], {}, 0

        def logger(env, instance, status, category, message):
            self.log.append((status, category.decode(), message.decode()))

        def allocate(n, size):
            p = calloc(n, size)
            if p:
                self.live[p] = n * size
            return p

        def release(p):
            if p is not None and self.live.pop(p, None) is None:
                self.unknown_frees += 1
            free(ctypes.c_void_p(p))

        self.cb = fmi2CallbackFunctions()
        self.cb.logger = fmi2CallbackLoggerTYPE(logger)
        self.cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(allocate)
        self.cb.freeMemory = fmi2CallbackFreeMemoryTYPE(release)
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=folder, instanceName=name,
                               modelIdentifier=self.md.coSimulation.modelIdentifier)
        self.slave.instantiate(loggingOn=True, callbacks=self.cb)
        self.f, self.c = self.slave._functions, self.slave.component
        real = [v for v in self.md.modelVariables if v.type == "Real"]
        self.inputs = [v for v in real if v.causality == "input"]
        self.outputs = [v for v in real if v.causality == "output"]
        self.h, self.k = float(self.md.defaultExperiment.stepSize), 0
        assert self.call("fmi2SetupExperiment", fmi2False, 0.0, 0.0, fmi2False, 0.0) == 0
        assert self.call("fmi2EnterInitializationMode") == 0
        assert self.call("fmi2ExitInitializationMode") == 0, self.log[-3:]

    def call(self, name, *args):
        return self.f[name](self.c, *args)

    def step(self):
        """Inputs of step k, one step; the Real outputs after it."""
        n, k = len(self.inputs), self.k
        vr = (ctypes.c_uint * n)(*[v.valueReference for v in self.inputs])
        x = (ctypes.c_double * n)(*[AMPLITUDE[v.name.split("[")[0]] * math.sin(0.9 * k + i)
                                    for i, v in enumerate(self.inputs)])
        assert self.call("fmi2SetReal", vr, n, x) == 0, self.log[-3:]
        assert self.call("fmi2DoStep", k * self.h, self.h, fmi2True) == 0, self.log[-3:]
        self.k += 1
        m = len(self.outputs)
        out = (ctypes.c_double * m)()
        vr = (ctypes.c_uint * m)(*[v.valueReference for v in self.outputs])
        assert self.call("fmi2GetReal", vr, m, out) == 0
        return list(out)

    def new_state(self):
        s = fmi2FMUstate()
        assert self.call("fmi2GetFMUstate", ctypes.byref(s)) == 0, self.log[-3:]
        return s

    def serialized(self, s):
        size = ctypes.c_size_t()
        assert self.call("fmi2SerializedFMUstateSize", s, ctypes.byref(size)) == 0
        buf = ctypes.create_string_buffer(size.value)
        assert self.call("fmi2SerializeFMUstate", s, buf, size.value) == 0
        return buf.raw

    def free(self):
        self.slave.freeInstance()


def misuse(a, ref, p, good_bytes):
    """Every call that takes a saved state, on ``a`` with the address ``p``; after each, a
    step of ``a`` and of ``ref``. Returns one record per call."""
    records = []
    for name in ("fmi2SetFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
                 "fmi2GetFMUstate", "fmi2DeSerializeFMUstate", "fmi2FreeFMUstate"):
        before, given = len(a.log), fmi2FMUstate(p)
        if name == "fmi2SetFMUstate":
            status, kept = a.call(name, given), True
        elif name == "fmi2SerializedFMUstateSize":
            size = ctypes.c_size_t(12345)
            status = a.call(name, given, ctypes.byref(size))
            kept = size.value == 12345
        elif name == "fmi2SerializeFMUstate":
            buf = ctypes.create_string_buffer(b"\x5a" * len(good_bytes), len(good_bytes))
            status = a.call(name, given, buf, len(good_bytes))
            kept = buf.raw == b"\x5a" * len(good_bytes)
        elif name == "fmi2DeSerializeFMUstate":
            buf = ctypes.create_string_buffer(good_bytes, len(good_bytes))
            status = a.call(name, buf, len(good_bytes), ctypes.byref(given))
            kept = given.value == p
        else:                                  # the host's pointer is left as it was
            status = a.call(name, ctypes.byref(given))
            kept = given.value == p
        records.append({"call": name, "status": status, "kept": kept,
                        "log": [m for _, _, m in a.log[before:]],
                        "same_step": a.step() == ref.step()})
    return records


def main(path, other_path, folder):
    where, elsewhere = unzipped(path, folder), unzipped(other_path, folder)
    a, b, ref = Inst(where, "a"), Inst(where, "b"), Inst(where, "ref")
    other = Inst(elsewhere, "other")
    for _ in range(3):
        assert a.step() == ref.step()
        b.step()
        other.step()
    kept_a = a.new_state()                      # live through all of it
    good = a.serialized(kept_a)
    of_b, of_other = b.new_state(), other.new_state()
    dead = a.new_state()                        # last: no later state takes its address
    freed_at = dead.value
    assert a.call("fmi2FreeFMUstate", ctypes.byref(dead)) == 0 and not dead
    not_a_state = ctypes.create_string_buffer(b"\xff" * 4096)
    cases = {"freed before": misuse(a, ref, freed_at, good),
             "of another instance": misuse(a, ref, of_b.value, good),
             "of another FMU": misuse(a, ref, of_other.value, good),
             "never a state": misuse(a, ref, ctypes.addressof(not_a_state), good)}
    # The owners still have their states; a still has its own.
    owners_ok = [b.call("fmi2SetFMUstate", of_b), other.call("fmi2SetFMUstate", of_other),
                 a.call("fmi2SetFMUstate", kept_a)]
    assert b.call("fmi2FreeFMUstate", ctypes.byref(of_b)) == 0
    # States left live when the instances are freed (other's too): the instance frees them.
    extra = [a.new_state(), a.new_state()]
    restored = fmi2FMUstate()
    buf = ctypes.create_string_buffer(good, len(good))
    assert a.call("fmi2DeSerializeFMUstate", buf, len(good), ctypes.byref(restored)) == 0
    held = {name: len(i.live) for name, i in (("a", a), ("b", b), ("ref", ref),
                                             ("other", other))}
    for inst in (a, b, ref, other):
        inst.free()
    print("RESULT " + json.dumps({
        "cases": cases, "owners_ok": owners_ok, "held": held,
        "left": {name: len(i.live) for name, i in (("a", a), ("b", b), ("ref", ref),
                                                  ("other", other))},
        "unknown_frees": a.unknown_frees + b.unknown_frees + ref.unknown_frees
                         + other.unknown_frees}))
'''


@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_a_state_freed_before_or_of_another_instance_or_fmu_is_refused_never_read(
        native_fmus, tmp_path, model):
    # Before, a native FMU knew a state by what was inside it: the closed loop's (317 KB)
    # freed twice read unmapped memory and killed the host, a state of another instance
    # of the same FMU was taken. The child runs in a process of its own: a crash fails
    # this test only.
    other = RATE if model != RATE else PLANT
    proc = run_warm(STATE_MISUSE + f"\nmain({str(native_fmus[model])!r}, "
                    f"{str(native_fmus[other])!r}, {str(tmp_path)!r})\n", timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]             # no crash
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert line, proc.stdout[-2000:] + proc.stderr[-2000:]
    r = json.loads(line[-1][len("RESULT "):])
    never = "only the states its fmi2GetFMUstate or fmi2DeSerializeFMUstate returned"
    why = {"freed before": "it was already freed (fmi2FreeFMUstate)",
           "of another instance": never, "of another FMU": never, "never a state": never}
    for case, records in r["cases"].items():
        assert [x["call"] for x in records] == [
            "fmi2SetFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
            "fmi2GetFMUstate", "fmi2DeSerializeFMUstate", "fmi2FreeFMUstate"]
        for x in records:
            assert x["status"] == ERROR, (case, x)
            assert len(x["log"]) == 1, (case, x)           # one message: the call and why
            assert x["log"][0].startswith(x["call"] + ": the FMU state 0x"), (case, x)
            assert f"is not a state of this instance ('a' of {model})" in x["log"][0]
            assert why[case] in x["log"][0], (case, x)
            assert x["kept"], (case, x)                     # nothing written for the host
            assert x["same_step"], (case, x)                # the instance went on unchanged
    assert r["owners_ok"] == [OK, OK, OK]
    # Three states of a, one of other were live at fmi2FreeInstance; nothing is left.
    assert r["held"]["a"] >= r["held"]["ref"] + 3 and r["held"]["other"] >= 1
    assert r["left"] == {"a": 0, "b": 0, "ref": 0, "other": 0}
    assert r["unknown_frees"] == 0


@pytest.mark.valgrind
@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_states_not_of_the_instance_under_valgrind_are_never_read_and_none_leaks(c_host, model):
    # tests/c_host/host.c "states": the calls of the test above from C (a double free
    # among them), then states left live at fmi2FreeInstance. A state read after its free
    # is an invalid read for valgrind; one the instance did not free, a definite leak.
    exe, dirs = c_host
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (apt-get install -y valgrind)")
    other = RATE if model != RATE else PLANT
    proc = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                           "--errors-for-leak-kinds=definite,indirect", str(exe), "states",
                           str(dirs[model]), str(dirs[other])], capture_output=True, text=True,
                          timeout=600, env={"PATH": os.environ.get("PATH", "/usr/bin:/bin")})
    # 9: valgrind found an invalid access or a leak; 2: a wrong status, message or step;
    # 4: the host's allocation count did not return to zero.
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "OK, " in proc.stderr and "==" not in proc.stderr     # no valgrind report at all
