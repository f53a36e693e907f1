"""The facts both builds share reach the native build only through generation.

Each native FMU's config.h carries every Check of its Python variable table and
every constant of its slave class's NATIVE_CONSTANTS (read back from a compiled
program, not from the header's text); the layer refuses every checked value in the
Python build's exact words; fmu_whole_multiple is the rule of
table_model.timegrid.whole_multiple, borderline ratios included; and no check
text, constant text or constant definition of the Python tables is written into a
C file by hand.
"""

import ctypes
import importlib
import math
import re
import struct
import subprocess
import zipfile
from pathlib import Path

import pytest

from fmu_build.catalogue import CATALOGUE, REPO, native_models
from fmu_build.native_build import LAYER_SOURCES, NATIVE_DIR, SOURCE_FILES, source_files
from fmu_support.fmi_states import EMPTY_STEP_NOTE, LAYER_CONSTANTS, empty_step, time_tolerance
from table_model.timegrid import TIME_RTOL, whole_multiple
from test_native_fmi import Native
from helpers import CLOSED_LOOP, CONTROLLER, NONLINEAR, PLANT, RATE

#: Every native model of the catalogue, the nonlinear plant and the closed loop included.
MODELS = native_models()
KINDS = {0: None, 1: "finite", 2: "range", 3: "one_of"}
TYPES = {0: "Real", 1: "Integer", 2: "Boolean"}
CAUSALITIES = {0: "parameter", 1: "input", 2: "output", 3: "local"}
VARIABILITIES = {0: "fixed", 1: "tunable", 2: "continuous", 3: "discrete", 4: "constant"}


def slave_class(model):
    return getattr(importlib.import_module(CATALOGUE[model].module), model)


def constants_of(model):
    """What config.h must define: the layer's constants for every model, then NATIVE_CONSTANTS."""
    return {**LAYER_CONSTANTS, **getattr(slave_class(model), "NATIVE_CONSTANTS", {})}


@pytest.fixture(scope="module")
def sources(native_fmus, tmp_path_factory):
    """``{model: the sources/ folder of its native FMU}``."""
    root = tmp_path_factory.mktemp("generated")
    out = {}
    for model in MODELS:
        with zipfile.ZipFile(native_fmus[model]) as z:
            z.extractall(root / model)
        out[model] = root / model / "sources"
    return out


def compile_and_run(folder, name, code, extra_units=(), stdin=""):
    """Compile ``code`` against an FMU's sources (its config.h) and run it; its stdout."""
    src = folder.parent / f"{name}.c"
    src.write_text(code, encoding="utf-8")
    exe = folder.parent / name
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I", str(folder),
                    "-o", str(exe), str(src), *(str(folder / u) for u in extra_units), "-lm"],
                   check=True)
    return subprocess.run([str(exe)], input=stdin, capture_output=True, text=True,
                          check=True).stdout


# -- config.h carries the table's checks and the class's constants -------------------------

DUMP_TABLE = r"""
#include <stdio.h>
#include "fmu_model.h"

static const FmuVariable TABLE[N_VARIABLES] = { FMU_VARIABLE_TABLE };

static void text(const char *s) { printf("%s", s ? s : "(none)"); }

int main(void) {
    for (int i = 0; i < N_VARIABLES; i++) {
        const FmuVariable *v = &TABLE[i];
        const FmuCheck *k = &v->check;
        text(v->name); printf("\t"); text(v->unit);
        printf("\t%d\t%d\t%d\t%a\t%a\t%d\t%d\t%a\t%a\t%d\t%d\t%d\t", (int)v->type,
               (int)v->causality, (int)v->variability, v->start, v->bound, v->allow_nonfinite,
               (int)k->kind, k->lo, k->hi, k->lo_open, k->hi_open, k->n_values);
        for (int j = 0; j < k->n_values; j++) printf("%s%a", j ? "," : "", k->values[j]);
        printf("\t"); text(k->text); printf("\n");
    }
    CONSTANTS
    return 0;
}
"""


def _dump_constants(constants):
    lines = []
    for name, value in constants.items():
        if isinstance(value, list):
            lines.append(f'printf("{name}\\t%d\\n", FMU_CONST_{name}_LENGTH);')
            lines.append(f'for (int j = 0; j < FMU_CONST_{name}_LENGTH; j++) '
                         f'printf("{name}[]\\t%s\\n", FMU_CONST_{name}[j]);')
        elif type(value) is int:
            lines.append(f'printf("{name}\\t%lld\\n", (long long)FMU_CONST_{name});')
        else:
            lines.append(f'printf("{name}\\t%a\\n", (double)FMU_CONST_{name});')
    return "\n    ".join(lines)


@pytest.mark.parametrize("model", MODELS)
def test_config_h_carries_every_check_and_constant_of_the_python_table(sources, model):
    cls = slave_class(model)
    constants = constants_of(model)
    out = compile_and_run(sources[model], "dump_" + model,
                          DUMP_TABLE.replace("CONSTANTS", _dump_constants(constants)))
    lines = out.splitlines()
    rows, rest = lines[:len(cls.VARIABLES)], lines[len(cls.VARIABLES):]
    checked = 0
    for var, row in zip(cls.VARIABLES, rows, strict=True):
        f = row.split("\t")
        assert f[0] == var.name and f[1] == (var.unit if var.unit is not None else "(none)")
        assert (TYPES[int(f[2])], CAUSALITIES[int(f[3])], VARIABILITIES[int(f[4])]) == (
            var.type, var.causality, var.variability)
        assert float.fromhex(f[5]) == (float(var.start) if var.start is not None else 0.0)
        assert float.fromhex(f[6]) == (var.bound or 0.0)
        assert bool(int(f[7])) == var.allow_nonfinite
        kind, c = KINDS[int(f[8])], var.check
        if c is None:
            assert kind is None and f[15] == "(none)"
            continue
        checked += 1
        values = [float.fromhex(x) for x in f[14].split(",")] if f[14] else []
        assert (kind, float.fromhex(f[9]), float.fromhex(f[10]), bool(int(f[11])),
                bool(int(f[12])), int(f[13]), values, f[15]) == (
            c.kind, c.lo, c.hi, c.lo_open, c.hi_open, len(c.values),
            [float(x) for x in c.values], c.text), var.name
    assert checked == sum(v.check is not None for v in cls.VARIABLES) > 0
    # the constants, value by value, in the order of the class
    expected = []
    for name, value in constants.items():
        if isinstance(value, list):
            expected += [f"{name}\t{len(value)}"] + [f"{name}[]\t{t}" for t in value]
        elif type(value) is int:
            expected.append(f"{name}\t{value}")
        else:
            expected.append(f"{name}\t{float(value).hex()}")
    got = [line if not re.match(r"\w+\t-?0x", line) else
           f"{line.split(chr(9))[0]}\t{float.fromhex(line.split(chr(9))[1]).hex()}"
           for line in rest]
    assert got == expected


def test_each_model_generates_the_constants_its_c_code_shares():
    # The facts each model's C code takes from the Python build (the test above then
    # checks that config.h has each with its value).
    from controller_fmu.accuracy import NEWTON_STEPS, PBH_RTOL, RESIDUAL_ULPS, UNIT_CIRCLE_TOL
    from controller_fmu.settling import GAIN_TOLERANCE, Z_CONFIDENCE
    from controller_fmu.variables import METHODS, N_Q
    from plant_fmu.simulator import MAX_PIECE, MAX_STEP, TIME_TOLERANCE
    layer = {"TIME_RTOL": TIME_RTOL, "EMPTY_STEP_NOTE": [EMPTY_STEP_NOTE]}
    assert LAYER_CONSTANTS == layer
    assert constants_of(CONTROLLER) == {
        **layer, "N_Q": N_Q, "RESIDUAL_ULPS": RESIDUAL_ULPS,
        "NEWTON_STEPS": NEWTON_STEPS, "PBH_RTOL": PBH_RTOL, "UNIT_CIRCLE_TOL": UNIT_CIRCLE_TOL,
        "METHOD_TEXT": ["", *METHODS.values()], "SETTLE_Z": Z_CONFIDENCE,
        "SETTLE_GAIN_TOLERANCE": GAIN_TOLERANCE}
    assert constants_of(PLANT) == {
        **layer, "TIME_TOLERANCE": TIME_TOLERANCE, "MAX_PIECE": MAX_PIECE,
        "MAX_STEP": MAX_STEP}
    assert constants_of(RATE) == layer
    # The nonlinear plant's integrator and orifices: the values its C code would otherwise
    # hard-code (the test above reads each back from the compiled config.h).
    from plant_fmu.nonlinear.exponential import STEP_CONTROL
    from plant_fmu.nonlinear.plant import ATOL_SCALE, MAX_TRIES, RHO_ANR, T_ANR
    from plant_fmu.nonlinear.slave import _OPENING_SLACK
    assert constants_of(NONLINEAR) == {
        **layer, "TIME_TOLERANCE": TIME_TOLERANCE, "MAX_STEP": MAX_STEP, "MAX_TRIES": MAX_TRIES,
        "RHO_ANR": RHO_ANR, "T_ANR": T_ANR,
        **{f"ATOL_{i}": a for i, a in enumerate(ATOL_SCALE)}, **STEP_CONTROL,
        "OPENING_SLACK": _OPENING_SLACK}
    assert (RHO_ANR, T_ANR, len(ATOL_SCALE)) == (1.185, 293.15, 6)
    assert {"H_MIN_REL", "LAST_REL", "FAIL_SHRINK", "GROW_MAX", "SHRINK_MIN", "SAFETY",
            "REJECT_MAX"} <= set(STEP_CONTROL)
    # The closed loop's wiring: per value reference the part's own name of the variable.
    from closed_loop_fmu.variables import COMMANDS, MEASUREMENTS, PLANT_INPUT, SOURCE
    assert constants_of(CLOSED_LOOP) == {
        **layer, "PLANT_NAME": [n if part == "plant" else "" for part, n in SOURCE],
        "CONTROLLER_NAME": [n if part == "controller" else "" for part, n in SOURCE],
        "PLANT_INPUT": [PLANT_INPUT], "MEASUREMENTS": list(MEASUREMENTS),
        "COMMANDS": list(COMMANDS)}


# -- every refusal in the Python build's words ------------------------------------------

def _probes(var):
    if var.type == "Integer":
        return [0, 1, 2, 3, 4, -1, -5, 7, 2 ** 31 - 1, -2 ** 31]
    if var.type == "Boolean":
        return [0, 1]
    bound = var.bound or 1e300
    # values whose repr() needs care: shortest digits, exponents, signed zero, subnormals
    return [var.start, 0.0, -0.0, -1.0, 0.1, 1e-4, 5e-4, 1e-3, 2e-3, 1e-5, 0.30000000000000004,
            1e16, 123456789.125, 3e-300, 5e-324, -2.5e-7, bound, -bound, 1.01 * bound,
            math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("model", MODELS)
def test_every_refusal_of_a_set_value_has_the_python_text(native_fmus, tmp_path, model):
    # The oracle: Variable.coerce, the check of the pythonfmu build (and of the in-process
    # cores); the native layer must refuse the same values with the same message.
    inst = Native(native_fmus[model], tmp_path)
    refused = accepted = 0
    try:
        for var in slave_class(model).VARIABLES:
            if not var.settable:
                continue
            for x in _probes(var):
                try:
                    var.coerce(x)
                    expected = None
                except ValueError as exc:
                    expected = f"fmi2Set{var.type}: {exc}"
                inst.log.clear()
                status = inst.set_status(var.name, x)
                if expected is None:
                    assert status == 0, (var.name, x, inst.log)
                    accepted += 1
                else:
                    assert status != 0, (var.name, x)
                    # the layer doubles '%' for the host's printf-style logger
                    assert inst.log[-1][2].replace("%%", "%") == expected
                    refused += 1
    finally:
        inst.free()
    assert refused > 10 and accepted > 10


def _fnv1a(data):
    h = 14695981039346656037
    for byte in data:
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def test_a_saved_state_with_a_refused_value_is_refused_by_the_generated_check(native_fmus,
                                                                             tmp_path):
    # The controller's setup no longer re-checks single values: fmi2SetFMUstate checks
    # every saved value with the same generated check as a set, in the same words.
    from fmpy.fmi2 import fmi2FMUstate
    inst = Native(native_fmus[CONTROLLER], tmp_path)
    try:
        inst.start()
        state = fmi2FMUstate()
        assert inst.status("fmi2GetFMUstate", ctypes.byref(state)) == 0
        size = ctypes.c_size_t()
        assert inst.status("fmi2SerializedFMUstateSize", state, ctypes.byref(size)) == 0
        buf = (ctypes.c_char * size.value)()
        assert inst.status("fmi2SerializeFMUstate", state, buf, size) == 0
        blob = bytearray(buf.raw)
        # header (144 bytes, checksum last), then the layer's plain part: four ints and
        # three times, then v by value reference
        v0 = 144 + 16 + 24
        at = lambda vr: v0 + 8 * vr                                   # noqa: E731
        assert struct.unpack_from("<d", blob, at(inst.vr["T_y"]))[0] == 0.02
        assert struct.unpack_from("<d", blob, at(inst.vr["method"]))[0] == 2.0
        for name, bad in (("method", 4.0), ("kalman_init", 3.0), ("G_minus", 0.5),
                          ("R_e[2]", 0.0)):
            patched = bytearray(blob)
            struct.pack_into("<d", patched, at(inst.vr[name]), bad)
            struct.pack_into("<Q", patched, 136, _fnv1a(patched[:136] + patched[144:]))
            restored = fmi2FMUstate()
            raw = (ctypes.c_char * len(patched)).from_buffer(patched)
            assert inst.status("fmi2DeSerializeFMUstate", raw, ctypes.c_size_t(len(patched)),
                               ctypes.byref(restored)) == 0
            inst.log.clear()
            assert inst.status("fmi2SetFMUstate", restored) == 3
            var = next(v for v in slave_class(CONTROLLER).VARIABLES
                       if v.name == name)
            with pytest.raises(ValueError) as exc:
                var.coerce(int(bad) if var.type == "Integer" else bad)
            assert inst.log[-1][2] == f"fmi2SetFMUstate: {exc.value}"
            assert inst.status("fmi2FreeFMUstate", ctypes.byref(restored)) == 0
        assert inst.status("fmi2FreeFMUstate", ctypes.byref(state)) == 0
    finally:
        inst.free()


# -- fmu_whole_multiple is whole_multiple ---------------------------------------------------

WHOLE_MULTIPLE = r"""
#include <stdio.h>
#include <stdlib.h>
#include "fmu_model.h"

int main(void) {
    char a[64], b[64];
    while (scanf("%63s %63s", a, b) == 2) {
        long long k = -1;
        int ok = fmu_whole_multiple(strtod(a, NULL), strtod(b, NULL), &k);
        printf("%d %lld\n", ok, ok ? k : -1LL);
    }
    return 0;
}
"""


def _cases():
    cases = []
    for b in (0.005, 0.001, 0.02, 1.0, 3.3e-7, 7.0, 1e-300):
        for k in (0, 1, 2, 3, 4, 7, 10, 1000, 10 ** 6, 2 ** 40):
            exact = k * b
            cases.append((exact, b))
            for f in (0.5, 0.999, 0.999999, 1.0, 1.000001, 1.001, 2.0, 1e3):
                for sign in (1, -1):
                    # |a/b - k| around rtol * max(1, k): both sides of the border
                    cases.append((exact + sign * f * TIME_RTOL * max(1.0, k) * b, b))
            cases.append((math.nextafter(exact, math.inf), b))
            cases.append((math.nextafter(exact, -math.inf), b))
    for b in (0.005, 1.0):          # ratios below 1, halves (round half to even), beyond
        for r in (1e-10, 1e-9, 1.0000001e-9, 0.3, 0.5, 1.5, 2.5, 3.5, 1e15 + 0.5, 2.0 ** 53,
                  1e18, 9.1e18):
            cases.append((r * b, b))
    cases += [(0.02, 0.005), (0.0213, 0.005), (0.015, 0.005), (0.03, 0.01), (0.3, 0.1),
              (1.0, 0.1), (0.7, 0.1), (-0.0, 1.0), (0.0, 1.0), (-1e-12, 1.0), (1.0, 0.0),
              (1.0, -0.005), (math.inf, 1.0), (1.0, math.inf), (math.nan, 1.0), (1.0, math.nan),
              (-0.005, 0.005)]
    return cases


def test_fmu_whole_multiple_is_the_python_whole_multiple(sources):
    cases = [(a, b) for a, b in _cases()
             if not (math.isfinite(a) and b > 0 and math.isfinite(b) and a / b >= 9.2e18)]
    lines = compile_and_run(sources[RATE], "whole_multiple", WHOLE_MULTIPLE,
                            extra_units=("fmu_util.c",),
                            stdin="".join(f"{a!r} {b!r}\n" for a, b in cases)).splitlines()
    assert len(lines) == len(cases)
    outcomes = set()
    for (a, b), line in zip(cases, lines):
        ok, k = map(int, line.split())
        expected = whole_multiple(a, b)
        assert (bool(ok), k if ok else None) == (expected is not None, expected), (a, b)
        if math.isfinite(a) and math.isfinite(b) and b > 0 and a >= 0:
            r = a / b
            off = abs(r - round(r)) / (TIME_RTOL * max(1.0, r))
            outcomes.add((expected is not None,
                          "exact" if off == 0 else "border" if off <= 2 else "far"))
    # exact ratios, ratios on either side of the tolerance, ratios far from a whole number
    assert outcomes == {(True, "exact"), (True, "border"), (False, "border"), (False, "far")}


def test_fmu_whole_multiple_beyond_a_long_long(sources):
    # Python answers with a big integer, C saturates k (every caller bounds it); an
    # infinite ratio is no whole multiple in both.
    cases = [(1e20, 1.0), (10.0, 1e-300), (1e300, 1e-300)]
    lines = compile_and_run(sources[RATE], "whole_multiple_big", WHOLE_MULTIPLE,
                            extra_units=("fmu_util.c",),
                            stdin="".join(f"{a!r} {b!r}\n" for a, b in cases)).splitlines()
    assert lines == [f"1 {2 ** 63 - 1}", f"1 {2 ** 63 - 1}", "0 -1"]
    assert whole_multiple(1e20, 1.0) == 10 ** 20
    assert whole_multiple(1e300, 1e-300) is None


# -- the empty step: one rule, one text --------------------------------------------------

EMPTY_STEP = r"""
#include <stdio.h>
#include <stdlib.h>
#include "fmu_model.h"

int main(void) {
    char a[64], b[64];
    while (scanf("%63s %63s", a, b) == 2)
        printf("%d\n", fmu_empty_step(strtod(a, NULL), strtod(b, NULL)));
    return 0;
}
"""


def test_fmu_empty_step_is_the_python_empty_step(sources):
    # The layer's rule for a step too short to be one, on both sides of its border.
    cases = []
    for now in (0.0, 0.3, 1.0, 4.999999999999916, 5.0, -2.0, 1e6):
        tol = time_tolerance(now)
        for f in (0.0, 1e-6, 0.5, 0.999999, 1.0, 1.000001, 2.0, 1e3):
            for sign in (1, -1):
                cases.append((now, now + sign * f * tol))
        cases += [(now, math.nextafter(now + tol, math.inf)), (now, now + tol)]
    cases += [(4.999999999999981, 5.0), (4.999999999999916, 5.0), (4.995, 5.0)]
    lines = compile_and_run(sources[RATE], "empty_step", EMPTY_STEP, extra_units=("fmu_util.c",),
                            stdin="".join(f"{a!r} {b!r}\n" for a, b in cases)).splitlines()
    assert [bool(int(x)) for x in lines] == [empty_step(a, b) for a, b in cases]
    assert {empty_step(a, b) for a, b in cases} == {True, False}
    assert empty_step(4.999999999999981, 5.0) and not empty_step(4.995, 5.0)


def test_the_empty_steps_note_is_a_format_both_builds_fill_alike():
    # cosimulation.c passes the generated text to snprintf with four strings: it must
    # have four %s and no other conversion (Python's % operator reads it the same).
    assert re.findall(r"%.", EMPTY_STEP_NOTE) == ["%s"] * 4


# -- nothing of the Python tables is copied into C by hand ---------------------------------

def _c_files(model):
    native = CATALOGUE[model].native
    files = [REPO / native.c_dir / f for f in native.c_sources]
    files += [REPO / f for f in native.shared_sources]
    # (a model's parts' model.c, shipped renamed, are checked with their own model)
    files += [NATIVE_DIR / f for f in LAYER_SOURCES + ("fmu_model.h", "cosimulation.h")]
    return [f for f in files if f.suffix in (".c", ".h")]


def _strip_comments(code):
    return re.sub(r"/\*.*?\*/|//[^\n]*", " ", code, flags=re.S)


def _literals(code):
    """The string literals of C code, adjacent ones joined (escapes kept as written)."""
    code = _strip_comments(code)
    out = []
    for group in re.finditer(r'(?:"(?:[^"\\\n]|\\.)*"\s*)+', code):
        parts = re.findall(r'"((?:[^"\\\n]|\\.)*)"', group.group(0))
        out.append("".join(parts).replace('\\"', '"').replace("\\\\", "\\"))
    return out


def _copies(model, files):
    # A model's facts and its parts' (the closed loop compiles the plant's and the
    # controller's model.c, each with its own generated config.h).
    models = [model] + [part for part, _ in CATALOGUE[model].native.parts]
    variables = [v for m in models for v in slave_class(m).VARIABLES]
    texts = {v.check.text for v in variables if v.check is not None}
    constants = {name: value for m in models for name, value in constants_of(m).items()}
    strings = {t for v in constants.values() if isinstance(v, list) for t in v if t}
    units = {v.unit for v in variables if v.unit not in (None, "1")}
    found = []
    for path in files:
        code = Path(path).read_text(encoding="utf-8")
        for lit in _literals(code):
            # a check text as it is, or a range's text within a refusal ("NAME = %s ...
            # text", "n_poly must be in [1, 1.67], got %s"; a bare "must be finite" is
            # any message's)
            found += [(Path(path).name, "check text", t) for t in texts
                      if lit == t or (re.search(r"\d", t) and re.search(
                          rf"(^|\s){re.escape(t)}($|[\s,;.])", lit))]
            # a text as it is or within a message; a name (no space) as a literal of its own
            found += [(Path(path).name, "constant text", t) for t in strings
                      if (t in lit if " " in t else lit == t)]
            if lit in units and Path(path).parent != NATIVE_DIR:
                found.append((Path(path).name, "unit", lit))
        for name in constants:
            for m in re.finditer(rf"#define\s+(\w*_)?{name}\s+([^\n]*)", _strip_comments(code)):
                if "FMU_CONST_" not in m.group(2):
                    found.append((Path(path).name, "constant", m.group(0).strip()))
    return found


#: Copies found and left for their owners (none: the design's own re-check of q, a
#: single-value check of the table, was removed).
KNOWN_COPIES = set()


@pytest.mark.parametrize("model", MODELS)
def test_no_check_or_constant_of_the_python_table_is_copied_into_c(model):
    assert set(_copies(model, _c_files(model))) - KNOWN_COPIES == set()


def test_the_copy_detector_finds_the_copies_of_old(tmp_path):
    # The detector itself: the hand copies the native build had before the checks and
    # constants were generated are found (sample lines of the old model files).
    old = tmp_path / "model.c"
    old.write_text('#define N_Q 20\n#define CTL_RESIDUAL_ULPS 64\n'
                   'static const char *const METHOD_TEXT[4] = {\n    "", '
                   '"conventional switching law (Eq. 19-20)",\n};\n'
                   'static const char *const MEAS_UNIT[4] = {"m", "m/s", "Pa", "Pa"};\n'
                   'f("G_minus = %s kg/s must be < 0");\n'
                   'g("R_e[%d] = %s must be finite and "\n  "> 0");\n', encoding="utf-8")
    kinds = sorted({(kind, what) for _, kind, what in _copies(CONTROLLER, [old])})
    assert kinds == [("check text", "must be < 0"), ("check text", "must be finite and > 0"),
                     ("constant", "#define CTL_RESIDUAL_ULPS 64"),
                     ("constant", "#define N_Q 20"),
                     ("constant text", "conventional switching law (Eq. 19-20)"),
                     ("unit", "Pa"), ("unit", "m"), ("unit", "m/s")]
    plant = tmp_path / "plant.c"
    plant.write_text('#define TIME_TOLERANCE 1e-9\n#define MAX_STEP (1000 * MAX_PIECE)\n'
                     'return "must be >= 0.001 kg";\nreturn "must be in 0 ... 2147483647";\n',
                     encoding="utf-8")
    assert sorted(t for _, _, t in _copies(PLANT, [plant])) == [
        "#define MAX_STEP (1000 * MAX_PIECE)", "#define TIME_TOLERANCE 1e-9",
        "must be >= 0.001 kg", "must be in 0 ... 2147483647"]
    # The nonlinear plant's physical ranges as check_physics had them by hand (its
    # integrator's constants as its first C code hard-coded them).
    nonlinear = tmp_path / "nonlinear.c"
    nonlinear.write_text(
        '#define RHO_ANR 1.185\n#define SAFETY 0.9\n'
        'static const struct { int vr; const char *name, *unit; } positive[] = {\n'
        '    {VR_m, "m", "kg"}, {VR_A_e, "A_e", "m^2"}, {VR_V_b, "V_b", "m3"}};\n'
        'snprintf(why, n, "nonlinear plant parameter n_poly must be in [1, 1.67], got %s", a);\n'
        'snprintf(why, n, "nonlinear plant parameter G_minus must be < 0 kg/s, got %s", a);\n'
        'snprintf(why, n, "nonlinear plant parameter b must be in (0, 1), got %s", a);\n',
        encoding="utf-8")
    assert sorted({(kind, t) for _, kind, t in _copies(NONLINEAR, [nonlinear])}) == [
        ("check text", "must be < 0"), ("check text", "must be in (0, 1)"),
        ("check text", "must be in [1, 1.67]"),
        ("constant", "#define RHO_ANR 1.185"), ("constant", "#define SAFETY 0.9"),
        ("unit", "kg"), ("unit", "m"), ("unit", "m3")]
    # The closed loop's wiring: a part's variable name as a literal of its own.
    loop = tmp_path / "loop.c"
    loop.write_text('static const char *const IN = "u";\nf("the command u is held");\n',
                    encoding="utf-8")
    assert [(k, t) for _, k, t in _copies(CLOSED_LOOP, [loop])] == [("constant text", "u")]


def test_source_files_are_every_compilation_unit(native_fmus):
    # <SourceFiles> lists what a host compiles: the layer's units and model.c; a model's
    # other C files are included by its model.c (so they must not be listed as well).
    from xml.etree.ElementTree import fromstring
    assert SOURCE_FILES == ("fmi2Functions.c", "cosimulation.c", "fmu_util.c", "model.c")
    for model in MODELS:
        with zipfile.ZipFile(native_fmus[model]) as z:
            cs = fromstring(z.read("modelDescription.xml")).find("CoSimulation")
            names = set(z.namelist())
            code = [z.read(n).decode() for n in names
                    if n.startswith("sources/") and n.endswith((".c", ".h"))]
        listed = [f.get("name") for f in cs.find("SourceFiles")]
        # the closed loop: one more unit per part
        assert listed == list(source_files(CATALOGUE[model]))
        assert listed[:len(SOURCE_FILES)] == list(SOURCE_FILES)
        assert {f"sources/{n}" for n in listed} <= names
        others = {n[len("sources/"):] for n in names
                  if n.startswith("sources/") and n.endswith(".c")} - set(listed)
        # included by name, or by a part's macro (#define PART_MODEL "plant_model.c")
        assert all(any(f'#include "{n}"' in c or f'#define PART_MODEL "{n}"' in c
                       for c in code) for n in others), (model, others)
