"""The controller and the closed loop on an emulated Cortex-M (processor-in-the-loop).

``scripts/build_target.py`` and ``tests/test_target.py`` use this module;
docs/embedded.md says what it shows. It

- runs the host's native FMUs (linux64, through fmpy) on the paper's scenarios
  and a random sweep of measurements, and writes what they did as C data: the
  controller's parameters, its measurements and its decisions (the controller
  FMU's), and the closed loop's 5 ms samples (the closed-loop FMU's);
- stages the FMUs' C sources (:func:`fmu_build.native_build.stage_model_sources`)
  with the FMI-free layer (``fmu_support/native/fmu_embedded.c``) and the
  controller library (``controller_fmu/native/mpc_embedded.c``);
- compiles the harness programs of ``target/harness/`` with arm-none-eabi-gcc for
  a Cortex-M7 (double-precision FPU) or a Cortex-M4F (single-precision FPU, double
  in software) with the startup code and linker script of ``target/cortex_m/``,
  or with the host's C compiler (the same programs, for the host's side of each
  comparison);
- runs an ELF under ``qemu-system-arm`` with semihosting.

Every ELF compares on the target what it computes with the host's data, bit
for bit, and exits 0 through semihosting only if all of it is equal (and no
fault handler ran: they exit 3).
"""

from __future__ import annotations

import math
import os
import random
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from fmu_build.catalogue import CATALOGUE, REPO, build_folder

__all__ = ["CPUS", "Cpu", "CONTROLLER_CASES", "LOOP_CASES", "TARGET_FLAGS", "HOST_FLAGS",
           "DEFAULT_OUTPUT", "LIBM_FUNCTIONS", "controller_case_data", "loop_case_data",
           "c_data", "stage", "compile_target", "compile_host", "run_qemu", "toolchain",
           "LOOP_STEP", "STOP_TIME", "SWEEP_DECISIONS", "build", "write_data", "libm_data", "host_fmus"]

DEFAULT_OUTPUT = build_folder("python").parent / "target"
HARNESS = REPO / "target" / "harness"
CORTEX_M = REPO / "target" / "cortex_m"
CONTROLLER = "MultirateMPCController"
CLOSED_LOOP = "PneumaticIsolationTableMPC"

#: The closed loop's step [s] (T_plant: every sample compared) and the horizon [s].
LOOP_STEP = 0.005
STOP_TIME = 5.0
#: Decisions of the random sweep of each controller case.
SWEEP_DECISIONS = 500

#: Both sides compile with the same contraction: none (an ISO C99 build's default in
#: gcc, written out). The host (x86-64 without -mfma) has no fused multiply-add
#: instruction at all; the Cortex-M7's FPU has vfma.f64, which -ffp-contract=fast
#: would use (scripts/bench_target.py measures what that changes).
COMMON_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off")
HOST_FLAGS = COMMON_FLAGS
TARGET_FLAGS = COMMON_FLAGS + ("-mthumb", "-ffunction-sections", "-fdata-sections",
                               "-fstack-usage", "-fcallgraph-info=su")
#: newlib's allocation entry points, counted by target/cortex_m/startup.c.
WRAPPED = ("malloc", "calloc", "realloc", "_malloc_r", "_calloc_r", "_realloc_r")
TARGET_LINK = ("-nostartfiles", "-Wl,--gc-sections", "-Wl,--wrap=" + ",--wrap=".join(WRAPPED))

#: The functions of libm the C code calls whose results are not exactly defined by
#: IEEE 754 (sqrt, ceil, fmin, fmax, nearbyint are, on both libraries).
LIBM_FUNCTIONS = ("exp", "log", "log2", "pow", "hypot")


@dataclass(frozen=True)
class Cpu:
    """A target processor: its gcc flags and the QEMU board that emulates it."""

    name: str
    flags: tuple
    machine: str


CPUS = {
    "m7": Cpu("cortex-m7", ("-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard"),
              "mps2-an500"),
    "m4": Cpu("cortex-m4", ("-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"),
              "mps2-an386"),
}


def toolchain():
    """``(arm-none-eabi-gcc, qemu-system-arm)`` paths, or None for a missing one."""
    return shutil.which("arm-none-eabi-gcc"), shutil.which("qemu-system-arm")


# -- the cases ------------------------------------------------------------------------------

def _paper_cases():
    from ..paper.scenarios import SCENARIOS
    cases = {}
    for scenario, key in (("impulse", "proposed"), ("impulse", "conventional"),
                          ("impulse", "exact"), ("kalman", "proposed_kalman"),
                          ("experiment", "proposed"), ("experiment", "conventional")):
        case = next(c for c in SCENARIOS[scenario].cases if c.key == key)
        plant = dict(case.plant)
        if plant.get("sensor_noise"):
            plant["seed"] = 11          # one run of the scenario's seeds
        name = key if scenario in ("impulse", "kalman") else f"{scenario}_{key}"
        cases[name] = (plant, dict(case.controller))
    return cases


def _loop_cases():
    cases = _paper_cases()
    plant, controller = cases["experiment_proposed"]
    cases["experiment_settling"] = (plant, {**controller, "settle": True})
    return cases


def _controller_cases():
    """Per method: its controller parameters, measured on the impulse and the experiment."""
    paper = _paper_cases()
    gradient = paper["proposed"][1]
    kalman = {"kalman": True, "dV_threshold": paper["experiment_proposed"][1]["dV_threshold"]}
    conventional = paper["conventional"][1]
    exact = paper["exact"][1]
    return {
        "conventional": conventional,
        "conventional_kalman": {**conventional, **kalman},
        "gradient": gradient,
        "gradient_kalman": {**gradient, **kalman},
        "exact": exact,
        "exact_kalman": {**exact, **kalman},
        "gradient_kalman_settling": {**gradient, **kalman, "settle": True},
    }


#: ``{name: (plant parameters, controller parameters)}``: the closed loop on the target.
LOOP_CASES = _loop_cases()
#: ``{name: controller parameters}``: the controller alone, fed the measurements of
#: the closed loop (host) on the impulse and the experiment scenario, then a sweep.
CONTROLLER_CASES = _controller_cases()


# -- the host's runs --------------------------------------------------------------------------

def host_fmus(folder):
    """``{name: path}`` of the two native FMUs the host's runs need (built if missing)."""
    names = (CONTROLLER, CLOSED_LOOP)
    paths = {name: Path(folder) / f"{name}.fmu" for name in names}
    missing = [name for name, path in paths.items() if not path.is_file()]
    if missing:
        from fmu_build.native_build import build_native_all
        build_native_all(folder, names=missing, platforms=("linux64",))
    return paths


def _instance(path, name):
    from ..host.fmi import ExtractedFmu, FmuInstance
    fmu = ExtractedFmu(path)
    return fmu, FmuInstance(fmu, name)


def _loop_names(plant, controller):
    from closed_loop_fmu.variables import parameters_in_loop
    return parameters_in_loop(plant, controller)


def _loop_outputs():
    from closed_loop_fmu.variables import VARIABLES
    return [v.name for v in VARIABLES if v.causality == "output"]


def run_host_loop(loop_fmu, plant, controller):
    """The closed-loop FMU's outputs at every 5 ms over :data:`STOP_TIME`: (names, rows)."""
    names = _loop_outputs()
    fmu, inst = _instance(loop_fmu, "loop")
    try:
        inst.instantiate(parameters=_loop_names(plant, controller))
        rows = [inst.get(names)]
        steps = round(STOP_TIME / LOOP_STEP)
        for k in range(steps):
            inst.do_step(k * LOOP_STEP, LOOP_STEP)
            rows.append(inst.get(names))
    finally:
        inst.free()
        fmu.cleanup()
    return names, rows


def run_host_controller(controller_fmu, parameters, measurements):
    """The controller FMU's decisions U[1..N] for each measurement (a fresh instance)."""
    from ..host.interface import MEASUREMENTS
    fmu, inst = _instance(controller_fmu, "controller")
    try:
        inst.instantiate(parameters=parameters)
        n = sum(1 for name in fmu.variables if name.startswith("U["))
        T_y = parameters.get("T_y", 0.02)
        out = []
        for k, y in enumerate(measurements):
            inst.set(dict(zip(MEASUREMENTS, y)))
            inst.do_step(k * T_y, T_y)
            out.append(inst.get([f"U[{j}]" for j in range(1, n + 1)]))
    finally:
        inst.free()
        fmu.cleanup()
    return out


def _decision_measurements(names, rows, T_y):
    from ..host.interface import MEASUREMENTS
    every = round(T_y / LOOP_STEP)
    idx = [names.index(m) for m in MEASUREMENTS]
    # the decision at the last sample (t = STOP_TIME) is the host's too
    return [[row[i] for i in idx] for k, row in enumerate(rows) if k % every == 0]


def _sweep(segments, count, seed):
    """Measurements drawn uniformly within twice the largest the scenarios measured."""
    rng = random.Random(seed)
    scale = [2.0 * max(abs(y[i]) for seg in segments for y in seg) for i in range(4)]
    return [[rng.uniform(-s, s) for s in scale] for _ in range(count)]


def controller_case_data(native_fmus, name):
    """The data of a controller case: parameters, segments of measurements, decisions."""
    parameters = CONTROLLER_CASES[name]
    T_y = parameters.get("T_y", 0.02)
    segments = {}
    for scenario, plant in (("impulse", LOOP_CASES["proposed"][0]),
                            ("experiment", LOOP_CASES["experiment_proposed"][0])):
        names, rows = run_host_loop(native_fmus[CLOSED_LOOP], plant, parameters)
        segments[scenario] = _decision_measurements(names, rows, T_y)
    segments["sweep"] = _sweep(list(segments.values()), SWEEP_DECISIONS,
                               seed=sum(map(ord, name)))
    decisions = {seg: run_host_controller(native_fmus[CONTROLLER], parameters, ys)
                 for seg, ys in segments.items()}
    return {"name": name, "parameters": parameters, "segments": segments,
            "decisions": decisions}


def loop_case_data(native_fmus, name):
    """The data of a closed-loop case: parameters by the loop's names, outputs, samples."""
    plant, controller = LOOP_CASES[name]
    names, rows = run_host_loop(native_fmus[CLOSED_LOOP], plant, controller)
    return {"name": name, "parameters": _loop_names(plant, controller), "outputs": names,
            "samples": rows}


# -- C data -------------------------------------------------------------------------------

def _c_double(x):
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return x.hex()            # a C99 hexadecimal literal: the exact double


def _c_string(s):
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _rows(values, per_line=4):
    out = []
    for i in range(0, len(values), per_line):
        out.append("    " + ", ".join(values[i:i + per_line]) + ",")
    return "\n".join(out)


def c_data(data):
    """The C file (``case_data.h``'s definitions) of a case's data."""
    lines = ['/* generated by cosim/export/target.py (scripts/build_target.py): do not edit */',
             "#include <math.h>", '#include "case_data.h"', "",
             f"const char CASE_NAME[] = {_c_string(data['name'])};"]
    params = data["parameters"]
    lines.append(f"const int CASE_N_PARAMETERS = {len(params)};")
    lines.append("const CaseValue CASE_PARAMETERS[] = {")
    lines += [f"    {{{_c_string(k)}, {_c_double(float(v))}}}," for k, v in params.items()]
    lines.append("};")
    if "segments" in data:
        segs = data["segments"]
        n = len(next(iter(data["decisions"].values()))[0])
        lines.append(f"const int CASE_N_COMMANDS = {n};")
        lines.append(f"const int CASE_N_SEGMENTS = {len(segs)};")
        lines.append("const CaseSegment CASE_SEGMENTS[] = {")
        start = 0
        for seg, ys in segs.items():
            lines.append(f"    {{{_c_string(seg)}, {start}, {len(ys)}}},")
            start += len(ys)
        lines.append("};")
        lines.append(f"const int CASE_N_DECISIONS = {start};")
        lines.append("const double CASE_Y[] = {")
        lines.append(_rows([_c_double(x) for ys in segs.values() for y in ys for x in y]))
        lines.append("};")
        lines.append("const double CASE_U[] = {")
        lines.append(_rows([_c_double(x) for us in data["decisions"].values() for u in us
                            for x in u]))
        lines.append("};")
    else:
        outs, rows = data["outputs"], data["samples"]
        lines.append(f"const int CASE_N_OUTPUTS = {len(outs)};")
        lines.append("const char *const CASE_OUTPUTS[] = {"
                     + ", ".join(_c_string(o) for o in outs) + "};")
        lines.append(f"const int CASE_N_SAMPLES = {len(rows)};")
        lines.append(f"const double CASE_STEP = {_c_double(LOOP_STEP)};")
        lines.append("const double CASE_SAMPLES[] = {")
        lines.append(_rows([_c_double(x) for row in rows for x in row]))
        lines.append("};")
    return "\n".join(lines) + "\n"


def libm_data(count=2000, seed=7):
    """C data of the libm check: inputs over the ranges the code uses, glibc's results.

    The results are the host's libm's, called through ctypes (Python's own
    ``math.hypot`` is not libm's).
    """
    import ctypes
    import ctypes.util
    libm = ctypes.CDLL(ctypes.util.find_library("m"))
    fns = {}
    for f in LIBM_FUNCTIONS:
        fn = getattr(libm, f)
        fn.restype = ctypes.c_double
        fn.argtypes = [ctypes.c_double] * (2 if f in ("pow", "hypot") else 1)
        fns[f] = fn
    rng = random.Random(seed)
    ranges = {"exp": lambda: rng.uniform(-50.0, 50.0),
              "log": lambda: math.exp(rng.uniform(-40.0, 40.0)),
              "log2": lambda: math.exp(rng.uniform(-40.0, 40.0)),
              "pow": lambda: (math.exp(rng.uniform(-10.0, 10.0)), rng.uniform(-4.0, 4.0)),
              "hypot": lambda: (rng.uniform(-1e3, 1e3), rng.uniform(-1e3, 1e3))}
    ops = {f: (lambda a, fn=fns[f]: fn(*a) if isinstance(a, tuple) else fn(a))
           for f in LIBM_FUNCTIONS}
    lines = ['/* generated by cosim/export/target.py: inputs and glibc results */',
             '#include "libm_data.h"', f"const int LIBM_COUNT = {count};"]
    for f in LIBM_FUNCTIONS:
        xs = [ranges[f]() for _ in range(count)]
        args = [x if isinstance(x, tuple) else (x, 0.0) for x in xs]
        ys = [ops[f](x) for x in xs]
        lines.append(f"const double LIBM_{f.upper()}_IN[] = {{")
        lines.append(_rows([_c_double(v) for a in args for v in a]))
        lines.append("};")
        lines.append(f"const double LIBM_{f.upper()}_OUT[] = {{")
        lines.append(_rows([_c_double(y) for y in ys]))
        lines.append("};")
    return "\n".join(lines) + "\n"


# -- sources and compilation ------------------------------------------------------------------

def stage(folder):
    """Stage the controller's and the closed loop's sources into ``folder``/{controller,loop}.

    Returns ``{"controller": (folder, units), "loop": (folder, units)}`` with the
    compilation units of each program's model (the FMI layer's replaced by
    fmu_embedded.c).
    """
    from fmu_build.native_build import NATIVE_DIR, stage_model_sources
    folder = Path(folder)
    out = {}
    for key, model in (("controller", CONTROLLER), ("loop", CLOSED_LOOP)):
        dest = folder / key
        if dest.exists():
            shutil.rmtree(dest)
        units = stage_model_sources(CATALOGUE[model], dest)
        for name in ("fmu_embedded.c", "fmu_embedded.h"):
            shutil.copyfile(NATIVE_DIR / name, dest / name)
        units = [u for u in units if u not in ("fmi2Functions.c", "cosimulation.c")]
        units.append("fmu_embedded.c")
        if key == "controller":
            for name in ("mpc_embedded.c", "mpc_embedded.h"):
                shutil.copyfile(REPO / "controller_fmu" / "native" / name, dest / name)
            units.append("mpc_embedded.c")
        out[key] = (dest, units)
    return out


def _run(cmd, what):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{what} failed ({' '.join(map(str, cmd))}):\n{proc.stderr[-4000:]}")
    return proc


def _objects(compiler, sources, units, programs, objects_dir):
    """Compile the model's ``units`` (in ``sources``), platform_print.c and ``programs``
    with ``compiler`` (the command and its flags) into ``objects_dir``, each object once
    (a folder per compiler and flags): the objects' paths."""
    objects_dir = Path(objects_dir)
    objects_dir.mkdir(parents=True, exist_ok=True)
    objects = []
    for src in [Path(sources) / u for u in units] + [HARNESS / "platform_print.c", *programs]:
        obj = objects_dir / (src.stem + ".o")
        if not obj.exists():
            _run([*compiler, "-I", sources, "-I", HARNESS, "-c", src, "-o", obj],
                 f"compiling {src.name}")
        objects.append(obj)
    return objects


def compile_target(cpu, sources, units, programs, output, objects_dir, extra_flags=()):
    """Compile and link one ELF for ``cpu`` (a key of :data:`CPUS`).

    ``units``: the model's compilation units in ``sources``; ``programs``: the harness's
    files (paths) of this program. Objects are written (and kept, with their .su and .ci
    files) in ``objects_dir``. Returns the ELF's path.
    """
    gcc = toolchain()[0]
    if gcc is None:
        raise RuntimeError("arm-none-eabi-gcc is not installed (apt-get install "
                           "gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    spec = CPUS[cpu]
    objects = _objects([gcc, *TARGET_FLAGS, *spec.flags, *extra_flags], sources, units,
                       [CORTEX_M / "startup.c", *map(Path, programs)], objects_dir)
    _run([gcc, *spec.flags, "-mthumb", *TARGET_LINK, "-T", CORTEX_M / "mps2.ld",
          f"-Wl,-Map={output}.map", "-o", output, *objects, "-lm"], f"linking {output}")
    return Path(output)


def compile_host(sources, units, programs, output, objects_dir, extra_flags=()):
    """The same program for the host: the system C compiler, :data:`HOST_FLAGS`.

    Objects are kept in ``objects_dir`` (one folder per set of flags) and reused.
    """
    cc = os.environ.get("CC", "cc")
    objects = _objects([cc, *HOST_FLAGS, *extra_flags], sources, units,
                       [HARNESS / "platform_host.c", *map(Path, programs)], objects_dir)
    _run([cc, *extra_flags, "-o", output, *objects, "-lm"], f"linking {output}")
    return Path(output)


def run_qemu(elf, cpu="m7", timeout=600, icount=True):
    """Run an ELF under qemu-system-arm with semihosting: the CompletedProcess.

    ``icount``: ``-icount shift=0`` (one instruction per nanosecond of virtual time,
    which the harness's SysTick counts; deterministic).
    """
    qemu = toolchain()[1]
    if qemu is None:
        raise RuntimeError("qemu-system-arm is not installed (apt-get install qemu-system-arm)")
    # the semihosting console on a chardev of its own (stdout), no serial port, no
    # monitor: without chardev=, qemu 7.2 writes the console to stderr then
    cmd = [qemu, "-M", CPUS[cpu].machine, "-display", "none", "-monitor", "none",
           "-serial", "none", "-chardev", "stdio,id=console",
           "-semihosting-config", "enable=on,target=native,chardev=console",
           *(("-icount", "shift=0") if icount else ()), "-kernel", str(elf)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def write_data(data, fmus, controller_cases, loop_cases, log=print):
    """Run the host's FMUs and write every case's C data into the folder ``data``."""
    data = Path(data)
    data.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for name in controller_cases:
        (data / f"controller_{name}.c").write_text(
            c_data(controller_case_data(fmus, name)), encoding="utf-8")
    for name in loop_cases:
        (data / f"loop_{name}.c").write_text(
            c_data(loop_case_data(fmus, name)), encoding="utf-8")
    (data / "libm_data.c").write_text(libm_data(), encoding="utf-8")
    log(f"host runs written as C data in {time.perf_counter() - t0:.1f} s ({data})")


def build(out, fmus, cpus=("m7",), controller_cases=None, loop_cases=None, host=True,
          host_flags=(), data=None, target_flags=(), log=print):
    """Build everything into ``out``; return ``{(cpu or "host", program name): path}``.

    ``host``: also the host's programs (without fault_check), compiled with
    ``host_flags`` more (sanitizers, ``-DPLAT_COUNT_ALLOCATIONS``). ``data``: a folder
    :func:`write_data` has filled for these cases (default: written into ``out``/data).
    ``target_flags``: more flags of the target's compilations (``-ffp-contract=fast``).
    """
    out = Path(out)
    controller_cases = list(CONTROLLER_CASES if controller_cases is None
                            else controller_cases)
    loop_cases = list(LOOP_CASES if loop_cases is None else loop_cases)
    staged = stage(out / "src")
    if data is None:
        data = out / "data"
        write_data(data, fmus, controller_cases, loop_cases, log)
    data = Path(data)
    programs = {}
    for name in controller_cases:
        programs[f"controller_{name}"] = ("controller", [HARNESS / "run_controller.c",
                                                         data / f"controller_{name}.c"])
    for name in loop_cases:
        programs[f"loop_{name}"] = ("loop", [HARNESS / "run_loop.c", data / f"loop_{name}.c"])
    programs["bad_input"] = ("controller", [HARNESS / "bad_input.c"])
    programs["libm_check"] = ("controller", [HARNESS / "libm_check.c", data / "libm_data.c"])
    programs["fault_check"] = ("controller", [HARNESS / "fault_check.c"])
    programs["overflow_check"] = ("controller", [HARNESS / "overflow_check.c"])
    programs["footprint"] = ("controller", [HARNESS / "footprint.c"])
    built = {}
    for cpu in cpus:
        folder = out / cpu
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        t0 = time.perf_counter()
        for program, (model, files) in programs.items():
            sources, units = staged[model]
            built[(cpu, program)] = compile_target(
                cpu, sources, units, files, folder / f"{program}.elf", folder / "obj" / model,
                target_flags)
        log(f"{cpu}: {len(programs)} ELF files in {time.perf_counter() - t0:.1f} s ({folder})")
    if host:
        folder = out / "host"
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        for program, (model, files) in programs.items():
            if program in ("fault_check", "overflow_check", "footprint"):
                continue
            sources, units = staged[model]
            built[("host", program)] = compile_host(
                sources, units, files, folder / program, folder / "obj" / model, host_flags)
    return built
