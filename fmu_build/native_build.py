"""Build the native (C99) FMUs from the same variable tables as the pythonfmu builds.

For each model, from its Python slave class (the ``VARIABLES`` table and the
class attributes that fmu_support/slave.py turns into modelDescription.xml):

- ``config.h``: ``MODEL_IDENTIFIER``, ``MODEL_GUID``, ``N_VARIABLES``, one
  ``VR_<name>`` enumerator per variable and the variable table (type,
  causality, variability, start value, bound and the variable's complete
  :class:`~fmu_support.variables.Check`: kind, bounds, open flags, allowed
  values and its text, which the layer applies to every set), the build
  options as ``FMU_OPTION_<NAME>`` macros, and the constants the C code shares
  with the Python build: the layer's, for every model
  (:data:`fmu_support.fmi_states.LAYER_CONSTANTS`: ``FMU_CONST_TIME_RTOL``, the
  time tolerance of :data:`table_model.timegrid.TIME_RTOL`, and
  ``FMU_CONST_EMPTY_STEP_NOTE``) and the slave class's ``NATIVE_CONSTANTS``
  (numbers as ``#define FMU_CONST_<NAME>``, lists of texts as constant string
  tables ``FMU_CONST_<NAME>[]`` with ``FMU_CONST_<NAME>_LENGTH``);
- ``modelDescription.xml``: written by :mod:`fmu_support.model_description`
  from the same table, then marked as native: ``needsExecutionTool="false"``,
  ``canNotUseMemoryManagementFunctions="false"`` (the C code allocates through
  the host's callbacks), the native ``generationTool`` and ``<SourceFiles>``;
  the GUID is recomputed over the result the same way;
- ``binaries/linux64/<model>.so``: compiled by the system C compiler with
  ``-std=c99 -O2 -Wall -Wextra -Werror``, linked against libm only;
- ``binaries/win64/<model>.dll``: the same sources and flags cross-compiled by
  mingw-w64 (:data:`WIN64_COMPILER`), when it is installed (:func:`default_platforms`);
  without it the FMU carries the linux64 binary and ``sources/`` only;
- ``sources/``: the C files (declared in ``<SourceFiles>``) and headers, so
  that a host on another platform compiles the binary itself;
- ``documentation/``: the model's README and its reference results
  (:func:`fmu_build.staging.write_documentation`).

A model may compile other FMUs of the catalogue in as parts
(:attr:`~fmu_build.catalogue.NativeSources.parts`: the closed loop holds the
plant and the controller): each part's ``config.h`` is generated from its own
table under another name, its ``model.c`` ships renamed, and the model's
extra compilation units (one per part) are listed in ``<SourceFiles>``.

Build options (e.g. the number of inputs of the rate transition) change the
variable table; the table is therefore read in a child interpreter from a
copy of the packages with the options written in, as the pythonfmu build does.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from xml.etree.ElementTree import SubElement, fromstring, tostring

from .archive import write_archive
from .catalogue import CATALOGUE, LOOP_SOURCE, REPO, build_folder, loop_library_path, native_models
from .staging import GUID_FILE, read_options, stage_packages, write_documentation

__all__ = ["DEFAULT_NATIVE_OUTPUT", "build_native_fmu", "build_native_all", "build_each",
           "build_loop_library",
           "available", "buildable_platforms", "stage_model_sources",
           "default_platforms", "win64_compiler", "source_files", "C_FLAGS", "HEADERS",
           "LAYER_SOURCES", "SOURCE_FILES", "PLATFORMS", "WIN64_COMPILER", "WIN64_LINK_FLAGS"]

DEFAULT_NATIVE_OUTPUT = build_folder("native")
NATIVE_DIR = REPO / "fmu_support" / "native"
#: The layer's files copied into every FMU's sources/ (FMI headers: BSD, Modelica Association).
HEADERS = ("fmu_model.h", "cosimulation.h", "fmi2Functions.h", "fmi2FunctionTypes.h",
           "fmi2TypesPlatform.h")
#: The layer's compilation units (the FMI entry points, the instance, the shared helpers).
LAYER_SOURCES = ("fmi2Functions.c", "cosimulation.c", "fmu_util.c")
#: Every compilation unit of a native FMU, as ``<SourceFiles>`` lists them (the model's
#: other C files are included by its model.c).
SOURCE_FILES = LAYER_SOURCES + ("model.c",)
C_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared")
#: Every platform a native FMU can carry a binary for: FMI 2.0's folder name and the
#: binary's suffix.
PLATFORMS = {"linux64": ".so", "win64": ".dll"}
#: The mingw-w64 cross compiler of the win64 DLLs (Debian: gcc-mingw-w64-x86-64); the
#: environment variable ``CC_WIN64`` names another.
WIN64_COMPILER = "x86_64-w64-mingw32-gcc"
#: Link flags of the win64 DLLs, besides :data:`C_FLAGS`. ld writes the link time into
#: the PE header and derives the image base from the output's path unless told not to:
#: without the last two flags two builds of the same sources differ. ``-s``: no debug
#: sections (mingw-w64's runtime's: the plant's DLL is 465 KB with them, 123 KB without);
#: ``-static-libgcc``: no libgcc DLL to ship (the DLLs import only KERNEL32.dll and
#: msvcrt.dll).
WIN64_LINK_FLAGS = ("-s", "-static-libgcc", "-Wl,--no-insert-timestamp",
                    "-Wl,--disable-auto-image-base")
GENERATION_TOOL = "multirate-mpc-fmu native_build.py (C99, system C compiler)"


def available():
    """Names of the models whose C sources exist (the default set to build)."""
    return [name for name in native_models() if not _missing_sources(CATALOGUE[name])]


def win64_compiler():
    """Path of the mingw-w64 cross compiler (``$CC_WIN64`` or :data:`WIN64_COMPILER`), or None."""
    return shutil.which(os.environ.get("CC_WIN64", WIN64_COMPILER))


def default_platforms():
    """The platforms :func:`build_native_fmu` compiles for by default on this machine.

    ``linux64`` always (the system C compiler), ``win64`` when :func:`win64_compiler`
    finds the cross compiler.
    """
    return ("linux64", "win64") if win64_compiler() else ("linux64",)


def _missing_sources(spec):
    src = spec.native
    return ([f"{src.c_dir}/{f}" for f in src.c_sources if not (REPO / src.c_dir / f).is_file()]
            + [f for f in src.shared_sources if not (REPO / f).is_file()]
            + [f for f, _ in src.renamed_sources if not (REPO / f).is_file()])


def source_files(spec):
    """The compilation units of a native FMU, as its ``<SourceFiles>`` lists them."""
    return SOURCE_FILES + tuple(spec.native.units)


# -- the variable table, read from the Python slave ----------------------------------------

def _check_of(var):
    """The variable's :class:`~fmu_support.variables.Check` as data, or None."""
    check = var.check
    if check is None:
        return None
    if check.kind not in ("finite", "range", "one_of"):
        raise ValueError(f"variable {var.name}: no native form of the check kind {check.kind!r}")
    return {"kind": check.kind, "lo": float(check.lo), "hi": float(check.hi),
            "lo_open": bool(check.lo_open), "hi_open": bool(check.hi_open),
            "values": [float(x) for x in check.values], "text": check.text}


def _rules_of(cls):
    """The slave class's joint rules (:mod:`fmu_support.rules`, ``RULES``) as data."""
    from fmu_support.rules import ARGS_MAX, EXPR_MAX
    rules = []
    for rule in getattr(cls, "RULES", ()):
        exprs = (rule.a, rule.b, *rule.args)
        if len(rule.args) > ARGS_MAX or any(len(e.terms) > EXPR_MAX for e in exprs):
            raise ValueError(f"rule {rule.name}: beyond the C table's sizes")
        when = rule.when
        rules.append({"name": rule.name, "kind": rule.kind, "text": rule.text,
                      "when": None if when is None else [when.name, float(when.value),
                                                         bool(when.equal)],
                      "a": [list(t) for t in rule.a.terms], "b": [list(t) for t in rule.b.terms],
                      "args": [[list(t) for t in e.terms] for e in rule.args]})
    return rules


def _constants(cls):
    """The constants generated into config.h: the layer's and the class's NATIVE_CONSTANTS.

    The layer's: :data:`fmu_support.fmi_states.LAYER_CONSTANTS` (the time tolerance,
    the empty step's note), the same for every model.
    """
    from fmu_support.fmi_states import LAYER_CONSTANTS
    own = dict(getattr(cls, "NATIVE_CONSTANTS", {}))
    for name in LAYER_CONSTANTS:
        if name in own:
            raise ValueError(f"{cls.__name__}.NATIVE_CONSTANTS: {name} is the layer's own")
    return {**LAYER_CONSTANTS, **own}


def describe_here(module, model, units=()):
    """The table and the native modelDescription.xml of a slave class, as JSON-ready data.

    Run in the child interpreter (see the module docstring); ``units``: the model's
    compilation units beside :data:`SOURCE_FILES`.
    """
    import importlib

    from fmu_support.model_description import _GUID_NAMESPACE, model_description_element

    cls = getattr(importlib.import_module(module), model)
    root = model_description_element(
        model_name=model, description=cls.MODEL_DESCRIPTION, variables=cls.VARIABLES,
        version=cls.MODEL_VERSION, generation_tool=GENERATION_TOOL,
        default_experiment=cls.DEFAULT_EXPERIMENT, log_categories=cls.log_categories,
        can_get_and_set_state=cls.CAN_GET_AND_SET_STATE,
        variable_step_size=cls.VARIABLE_STEP_SIZE)
    cs = root.find("CoSimulation")
    cs.set("needsExecutionTool", "false")         # nothing but the binary itself
    cs.set("canNotUseMemoryManagementFunctions", "false")
    files = SubElement(cs, "SourceFiles")
    for name in SOURCE_FILES + tuple(units):
        SubElement(files, "File", {"name": name})
    root.set("guid", "{00000000-0000-0000-0000-000000000000}")
    root.set("guid", "{" + str(uuid.uuid5(_GUID_NAMESPACE, tostring(root, encoding="unicode")))
             + "}")
    table = []
    for var in cls.VARIABLES:
        table.append({"name": var.name, "unit": var.unit, "type": var.type,
                      "causality": var.causality, "variability": var.variability,
                      "start": (float(var.start) if var.start is not None else 0.0),
                      "bound": var.bound or 0.0, "allow_nonfinite": bool(var.allow_nonfinite),
                      "check": _check_of(var)})
    return {"xml": tostring(root, encoding="unicode"), "table": table,
            "categories": list(cls.log_categories), "guid": root.get("guid"),
            "variable_step": bool(cls.VARIABLE_STEP_SIZE),
            "state": bool(cls.CAN_GET_AND_SET_STATE), "constants": _constants(cls),
            "rules": _rules_of(cls)}


def _describe(spec, options, stage, describer=("fmu_build.native_build", "describe_here")):
    """Run ``describer`` (module, function: :func:`describe_here` or another with its
    signature, e.g. the FMI 3.0 build's) in a child interpreter; its data."""
    root = REPO
    if options:
        root = stage / "packages"
        root.mkdir()
        stage_packages(spec, root, options)
    code = (f"import json, sys; from {describer[0]} import {describer[1]} as describe; "
            f"print(json.dumps(describe({spec.module!r}, {spec.model!r}, "
            f"{tuple(spec.native.units)!r})))")
    # The staged packages (with the options written in) first; this package from the
    # repository.
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(dict.fromkeys((str(root), str(REPO)))))
    proc = subprocess.run([sys.executable, "-c", code], cwd=str(root), env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{spec.model}: reading the variable table failed:\n{proc.stderr[-2000:]}")
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    data["options"] = read_options(root / spec.options_module) if spec.options_module else {}
    return data


# -- config.h -----------------------------------------------------------------------------

def c_identifier(name):
    """``VR_`` enumerator of a variable name: non-identifier characters become '_'."""
    return "VR_" + "".join(c if c.isalnum() or c == "_" else "_" for c in name)


def _c_double(x):
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"a start value or bound {x!r} is not finite")
    return repr(x) if ("e" in repr(x) or "." in repr(x)) else repr(x) + ".0"


def _c_limit(x):
    """A bound of a range check: a double, or +-HUGE_VAL (no bound)."""
    x = float(x)
    if math.isinf(x):
        return "HUGE_VAL" if x > 0 else "(-HUGE_VAL)"
    return _c_double(x)


def _c_string(text):
    """A C string literal of ``text``: ASCII as it is, other bytes (UTF-8) as octal escapes."""
    out = []
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        if ch in '"\\?':                  # '?': no trigraph can form
            out.append("\\" + ch)
        elif 32 <= byte < 127:
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


_C_CHECK_KIND = {None: "FMU_CHECK_NONE", "finite": "FMU_CHECK_FINITE",
                 "range": "FMU_CHECK_RANGE", "one_of": "FMU_CHECK_ONE_OF"}


def _c_check(check, max_values):
    """The initializer of an FmuCheck (fmu_model.h)."""
    if check is None:
        return "{ FMU_CHECK_NONE, 0.0, 0.0, 0, 0, 0, { 0.0 }, NULL }"
    values = ", ".join(_c_double(x) for x in check["values"]) or "0.0"
    assert len(check["values"]) <= max_values
    return (f"{{ {_C_CHECK_KIND[check['kind']]}, {_c_limit(check['lo'])}, "
            f"{_c_limit(check['hi'])}, {int(check['lo_open'])}, {int(check['hi_open'])}, "
            f"{len(check['values'])}, {{ {values} }}, {_c_string(check['text'])} }}")


def _c_constant(model, name, value):
    """config.h lines of one generated constant ``FMU_CONST_<name>``."""
    if not name.isidentifier() or not name.isupper():
        raise ValueError(f"{model}: constant name {name!r} is not an upper-case C identifier")
    ident = f"FMU_CONST_{name}"
    if type(value) is int:
        return [f"#define {ident} {value}"]
    if type(value) is float:
        return [f"#define {ident} {_c_double(value)}"]
    if isinstance(value, (list, tuple)) and all(isinstance(t, str) for t in value):
        rows = ",\n".join(f"    {_c_string(t)}" for t in value)
        return [f"#define {ident}_LENGTH {len(value)}",
                f"static const char *const {ident}[{max(len(value), 1)}] FMU_CONST_UNUSED = {{",
                rows if value else "    NULL",
                "};"]
    raise ValueError(f"{model}: constant {name} = {value!r}: only int, float and lists of "
                     f"str can be generated")


_C_RULE_KIND = {"whole_multiple": "FMU_RULE_WHOLE_MULTIPLE", "at_most": "FMU_RULE_AT_MOST",
                "less_than": "FMU_RULE_LESS_THAN", "equal": "FMU_RULE_EQUAL"}
_C_OP = {"var": "FMU_OP_VAR", "const": "FMU_OP_CONST", "add": "FMU_OP_ADD", "sub": "FMU_OP_SUB",
         "mul": "FMU_OP_MUL", "div": "FMU_OP_DIV", "round": "FMU_OP_ROUND"}


def _c_expr(terms, parameters):
    """The initializer of an FmuExpr (fmu_model.h): the count of its postfix terms and
    the terms, a compound literal (static storage: the table holds only these)."""
    out = []
    for term in terms:
        op = term[0]
        if op == "var":
            if term[1] not in parameters:
                raise ValueError(f"a rule reads {term[1]!r}, which is not a parameter")
            out.append(f"{{ FMU_OP_VAR, {c_identifier(term[1])}, 0.0 }}")
        elif op == "const":
            out.append(f"{{ FMU_OP_CONST, 0, {_c_double(term[1])} }}")
        else:
            out.append(f"{{ {_C_OP[op]}, 0, 0.0 }}")
    if not out:
        return "{ 0, 0 }"
    return f"{{ {len(out)}, (const FmuTerm[]){{ " + ", ".join(out) + " } }"


def _c_rule(rule, parameters):
    """The initializer of an FmuRule (fmu_model.h)."""
    when = rule["when"]
    if when is None:
        switch = "-1, 0.0, 1"
    elif when[0] not in parameters:
        raise ValueError(f"rule {rule['name']}: its switch {when[0]!r} is not a parameter")
    else:
        switch = f"{c_identifier(when[0])}, {_c_double(when[1])}, {int(when[2])}"
    args = ", ".join(_c_expr(e, parameters) for e in rule["args"]) or "{ 0, 0 }"
    return (f"    {{ {_C_RULE_KIND[rule['kind']]}, {switch}, \\\n"
            f"      {_c_expr(rule['a'], parameters)}, \\\n"
            f"      {_c_expr(rule['b'], parameters)}, \\\n"
            f"      {len(rule['args'])}, {{ {args} }}, \\\n"
            f"      {_c_string(rule['text'])}, {_c_string(rule['name'])} }}")


def config_header(spec, data):
    """Text of the generated ``config.h``."""
    table = data["table"]
    lines = [f"/* config.h of {spec.model}: generated by fmu_build/native_build.py from the "
             f"variable table of {spec.module}; do not edit. */",
             "#ifndef FMU_CONFIG_H", "#define FMU_CONFIG_H", "",
             "#include <math.h>   /* HUGE_VAL: a range check without a bound */", "",
             f"#define MODEL_IDENTIFIER {_c_string(spec.model)}",
             f"#define MODEL_GUID {_c_string(data['guid'])}",
             f"#define N_VARIABLES {len(table)}",
             f"#define FMU_VARIABLE_STEP_SIZE {int(data['variable_step'])}",
             f"#define FMU_CAN_GET_AND_SET_STATE {int(data['state'])}", ""]
    for name, value in sorted(data["options"].items()):
        lines.append(f"#define FMU_OPTION_{name} {value}")
    lines += ["", "/* Constants shared with the Python build (NATIVE_CONSTANTS of the slave "
              "class; the layer's: fmu_support.fmi_states.LAYER_CONSTANTS). */",
              "#if defined(__GNUC__)", "#define FMU_CONST_UNUSED __attribute__((unused))",
              "#else", "#define FMU_CONST_UNUSED", "#endif"]
    for name, value in data["constants"].items():
        lines += _c_constant(spec.model, name, value)
    lines += ["", "enum {"]
    seen = set()
    for vr, var in enumerate(table):
        ident = c_identifier(var["name"])
        if ident in seen:
            raise ValueError(f"{spec.model}: two variables map to the C name {ident}")
        seen.add(ident)
        lines.append(f"    {ident} = {vr},")
    max_values = max([len(v["check"]["values"]) for v in table if v["check"]] + [1])
    lines += ["};", "", "/* The most allowed values of a one-of check (FmuCheck.values). */",
              f"#define FMU_CHECK_MAX_VALUES {max_values}", "",
              "/* name, unit, type, causality, variability, start, bound, allow_nonfinite, "
              "check { kind, lo, hi, lo_open, hi_open, n_values, values, text } */",
              "#define FMU_VARIABLE_TABLE \\"]
    enum = {"Real": "FMU_REAL", "Integer": "FMU_INTEGER", "Boolean": "FMU_BOOLEAN",
            "parameter": "FMU_PARAMETER", "input": "FMU_INPUT", "output": "FMU_OUTPUT",
            "local": "FMU_LOCAL", "fixed": "FMU_FIXED", "tunable": "FMU_TUNABLE",
            "continuous": "FMU_CONTINUOUS", "discrete": "FMU_DISCRETE",
            "constant": "FMU_CONSTANT"}
    rows = []
    for var in table:
        unit = _c_string(var["unit"]) if var["unit"] is not None else "NULL"
        rows.append(f"    {{ {_c_string(var['name'])}, {unit}, {enum[var['type']]}, "
                    f"{enum[var['causality']]}, {enum[var['variability']]}, "
                    f"{_c_double(var['start'])}, {_c_double(var['bound'])}, "
                    f"{int(var['allow_nonfinite'])}, {_c_check(var['check'], max_values)} }}")
    lines.append(", \\\n".join(rows))
    rules = data.get("rules", [])
    parameters = {v["name"] for v in table if v["causality"] == "parameter"}
    lines += ["", "/* The joint rules (the slave class's RULES, fmu_support/rules.py), applied in "
              "order by fmu_check_rules: kind, switch { vr, value, equal }, a, b, n_args, args, "
              "text, name. */", f"#define FMU_N_RULES {len(rules)}"]
    if rules:
        lines += ["#define FMU_RULE_TABLE \\",
                  ", \\\n".join(_c_rule(rule, parameters) for rule in rules)]
    lines += ["", "#endif /* FMU_CONFIG_H */", ""]
    return "\n".join(lines)


# -- compile and pack ---------------------------------------------------------------------

def compile_binary(sources_dir, output, extra_flags=(), compiler=None, platform="linux64",
                   units=SOURCE_FILES):
    """Compile the FMU's sources/ into a shared library.

    Parameters
    ----------
    sources_dir : path-like
        Folder with the compilation units of :data:`SOURCE_FILES` and the headers.
    output : path-like
        The ``.so`` (linux64) or ``.dll`` (win64) to write.
    extra_flags : sequence of str
        More compiler flags (e.g. sanitizers for tests).
    compiler : str, optional
        The C compiler; default ``$CC`` or ``cc`` for linux64, :func:`win64_compiler`
        for win64.
    platform : {"linux64", "win64"}
        The binary's platform; win64 adds :data:`WIN64_LINK_FLAGS`.
    units : sequence of str
        The compilation units (:func:`source_files` of the FMU).
    """
    sources_dir = Path(sources_dir)
    if platform == "linux64":
        cc, flags = compiler or os.environ.get("CC", "cc"), C_FLAGS
    elif platform == "win64":
        cc, flags = compiler or win64_compiler(), C_FLAGS + WIN64_LINK_FLAGS
        if cc is None:
            raise RuntimeError(f"win64: no {WIN64_COMPILER} (install mingw-w64: apt-get "
                               f"install gcc-mingw-w64-x86-64), or build without win64")
    else:
        raise ValueError(f"unknown platform {platform!r}; known: {', '.join(PLATFORMS)}")
    cmd = [cc, *flags, *extra_flags, "-I", str(sources_dir), "-o", str(output),
           *(str(sources_dir / name) for name in units), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {output} failed ({' '.join(cmd)}):\n{proc.stderr[-4000:]}")


def stage_sources(spec, data, folder, parts=None):
    """Write the FMU's sources/ (layer, model, headers, config.h) into ``folder``.

    ``parts``: ``{config header name: (part spec, its described table)}`` of the
    model's parts, whose config.h files are written under those names.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name in HEADERS + LAYER_SOURCES:
        shutil.copyfile(NATIVE_DIR / name, folder / name)
    for path in spec.native.shared_sources:
        shutil.copyfile(REPO / path, folder / Path(path).name)
    for path, name in spec.native.renamed_sources:
        shutil.copyfile(REPO / path, folder / name)
    for name in spec.native.c_sources:
        shutil.copyfile(REPO / spec.native.c_dir / name, folder / name)
    for header, (part, part_data) in (parts or {}).items():
        (folder / header).write_text(config_header(part, part_data), encoding="utf-8")
    (folder / "config.h").write_text(config_header(spec, data), encoding="utf-8")


def buildable_platforms(spec, platforms=None):
    """The platforms to compile ``spec`` for, after checking that it can be built.

    ``platforms``: of :data:`PLATFORMS`, ``linux64`` among them; default
    :func:`default_platforms`. Raises ValueError for an FMU without (all of its) C
    sources or for other platforms.
    """
    if spec.native is None:
        raise ValueError(f"{spec.model} has no native build (no C sources)")
    missing = _missing_sources(spec)
    if missing:
        raise ValueError(f"{spec.model} has no native sources yet ({missing[0]})")
    chosen = default_platforms() if platforms is None else tuple(platforms)
    unknown = [p for p in chosen if p not in PLATFORMS]
    if unknown or "linux64" not in chosen:
        raise ValueError(f"platforms {', '.join(chosen) or '(none)'}: give linux64 and, "
                         f"optionally, the others of {', '.join(PLATFORMS)}")
    return chosen


def stage_model_sources(spec, folder, options=None):
    """Write the sources/ of ``spec``'s native FMU into ``folder``, without compiling.

    For programs that compile a model without its FMI layer (scripts/build_target.py:
    the controller library and the closed loop on a microcontroller,
    fmu_support/native/fmu_embedded.c): the same generated config.h files and C files
    as the FMU's ``sources/``.

    Parameters
    ----------
    spec : fmu_build.catalogue.Fmu
        An FMU with native sources.
    folder : path-like
        Created if missing.
    options : dict, optional
        Build options, as for :func:`build_native_fmu`.

    Returns
    -------
    list of str
        The FMU's compilation units (:func:`source_files`), by file name in ``folder``.
    """
    if spec.native is None or _missing_sources(spec):
        raise ValueError(f"{spec.model} has no native sources")
    with tempfile.TemporaryDirectory(prefix=f"stage_{spec.model}_") as tmp:
        tmp = Path(tmp)
        data = _describe(spec, options, tmp)
        parts = {header: (CATALOGUE[name], _describe(CATALOGUE[name], None, tmp))
                 for name, header in spec.native.parts}
        stage_sources(spec, data, folder, parts)
    return list(source_files(spec))


def build_native_fmu(spec, dest=DEFAULT_NATIVE_OUTPUT, options=None, validate=True,
                     extra_flags=(), platforms=None):
    """Build one native FMU into ``dest`` and return its path.

    Parameters
    ----------
    spec : fmu_build.catalogue.Fmu
        An FMU with native sources.
    dest : path-like
        Output folder; created if missing.
    options : dict, optional
        Build options (as for the pythonfmu build), e.g. ``{"N_INPUTS": 6}``.
    validate : bool
        Run ``fmpy.validation.validate_fmu`` and raise if it finds problems.
    extra_flags : sequence of str
        More compiler flags of the linux64 binary (tests: ``-fsanitize=address``).
    platforms : sequence of str, optional
        The binaries to compile, of :data:`PLATFORMS` (linux64 always among them);
        default :func:`default_platforms` (win64 when mingw-w64 is installed). Asking for
        win64 without mingw-w64 raises RuntimeError.

    Returns
    -------
    pathlib.Path
        ``dest / f"{spec.model}.fmu"``.
    """
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    chosen = buildable_platforms(spec, platforms)
    fmu = dest / f"{spec.model}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"native_{spec.model}_") as tmp:
        tmp = Path(tmp)
        data = _describe(spec, options, tmp)
        parts = {header: (CATALOGUE[name], _describe(CATALOGUE[name], None, tmp))
                 for name, header in spec.native.parts}
        sources = tmp / "fmu" / "sources"
        stage_sources(spec, data, sources, parts)
        for platform in chosen:
            binary = tmp / "fmu" / "binaries" / platform / (spec.model + PLATFORMS[platform])
            binary.parent.mkdir(parents=True)
            compile_binary(sources, binary, extra_flags if platform == "linux64" else (),
                           platform=platform, units=source_files(spec))
        # fmi2Instantiate checks that the host's resource location is this FMU's folder.
        resources = tmp / "fmu" / "resources"
        resources.mkdir()
        (resources / GUID_FILE).write_text(data["guid"] + "\n", encoding="utf-8")
        write_documentation(spec, tmp / "fmu" / "documentation")
        xml = '<?xml version="1.0" encoding="UTF-8"?>\n' + data["xml"]
        fromstring(data["xml"])                     # well-formed, or fail here
        (tmp / "fmu" / "modelDescription.xml").write_text(xml, encoding="utf-8")
        root = tmp / "fmu"
        write_archive(fmu, {path.relative_to(root).as_posix(): path.read_bytes()
                            for path in root.rglob("*") if path.is_file()})
    if validate:
        from fmpy.validation import validate_fmu
        problems = validate_fmu(str(fmu))
        if problems:
            raise RuntimeError(f"{fmu.name} (native) fails fmpy validation:\n  "
                               + "\n  ".join(problems))
    return fmu


def build_native_all(dest=DEFAULT_NATIVE_OUTPUT, names=None, options=None, extra_flags=(),
                     platforms=None):
    """Build the named native FMUs (default: all with sources); return ``{name: path}``.

    ``platforms``: as for :func:`build_native_fmu` (default :func:`default_platforms`).
    """
    return build_each(build_native_fmu, dest, names, options, extra_flags, platforms)


def build_each(build_one, dest, names=None, options=None, extra_flags=(), platforms=None):
    """``build_one(CATALOGUE[name], dest, options[name], extra_flags=, platforms=)`` for each
    named native model (default: all with sources), in parallel; ``{name: path}``.

    Raises KeyError for a name that is not a native model, before anything is built.
    """
    names = available() if names is None else list(names)
    unknown = [n for n in names if n not in native_models()]
    if unknown:
        raise KeyError(f"unknown native FMU {unknown[0]!r}; known: {', '.join(native_models())}")
    options = options or {}
    # The FMUs are independent (each in its own temporary folder; the work is the
    # compilers' and the describing interpreters', in other processes): one thread per
    # core halves the build on two. The first failure in ``names`` order is raised.
    with ThreadPoolExecutor(max_workers=max(1, min(len(names), os.cpu_count() or 1))) as pool:
        futures = {name: pool.submit(build_one, CATALOGUE[name], dest, options.get(name),
                                     extra_flags=extra_flags, platforms=platforms)
                   for name in names}
        return {name: future.result() for name, future in futures.items()}


def build_loop_library(dest=DEFAULT_NATIVE_OUTPUT, extra_flags=()):
    """Build the engine ``c``'s C loop (:data:`~fmu_build.catalogue.LOOP_SOURCE`) into ``dest``.

    Not an FMU: the co-simulation master's loop over two native FMUs' FMI
    functions (``cosim/host/native_loop.py`` loads it with ctypes), compiled
    for this host with the FMUs' flags (:data:`C_FLAGS`), the FMI headers of
    the native layer and libm only.

    Parameters
    ----------
    dest : path-like
        The native build's folder (default ``build/fmus/native``).
    extra_flags : sequence of str
        More compiler flags (tests: sanitizers).

    Returns
    -------
    pathlib.Path
        ``dest / "cosim_loop.so"`` (:func:`~fmu_build.catalogue.loop_library_path`).
    """
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    out = dest / loop_library_path().name
    source = REPO / LOOP_SOURCE
    cc = os.environ.get("CC", "cc")
    part = out.with_name(out.name + ".part")
    cmd = [cc, *C_FLAGS, *extra_flags, "-I", str(source.parent), "-I", str(NATIVE_DIR),
           "-o", str(part), str(source), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        part.unlink(missing_ok=True)
        raise RuntimeError(f"compiling {out} failed ({' '.join(cmd)}):\n{proc.stderr[-4000:]}")
    os.replace(part, out)        # a library a process has loaded is never rewritten in place
    return out
