"""Build the native (C99) FMUs from the same variable tables as the pythonfmu builds.

For each model, from its Python slave class (the ``VARIABLES`` table and the
class attributes that fmu_support/slave.py turns into modelDescription.xml):

- ``config.h``: ``MODEL_IDENTIFIER``, ``MODEL_GUID``, ``N_VARIABLES``, one
  ``VR_<name>`` enumerator per variable and the variable table (type,
  causality, variability, start value, bound, standard check), plus the build
  options as ``FMU_OPTION_<NAME>`` macros;
- ``modelDescription.xml``: written by :mod:`fmu_support.model_description`
  from the same table, then marked as native: ``needsExecutionTool="false"``,
  ``canNotUseMemoryManagementFunctions="false"`` (the C code allocates through
  the host's callbacks), the native ``generationTool`` and ``<SourceFiles>``;
  the GUID is recomputed over the result the same way;
- ``binaries/linux64/<model>.so``: compiled by the system C compiler with
  ``-std=c99 -O2 -Wall -Wextra -Werror``, linked against libm only;
- ``sources/``: the C files (declared in ``<SourceFiles>``) and headers, so
  that a host on another platform compiles the binary itself;
- ``documentation/``: the model's README.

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
import zipfile
from pathlib import Path
from xml.etree.ElementTree import SubElement, fromstring, tostring

from .catalogue import CATALOGUE, REPO, build_folder, native_models
from .python_build import GUID_FILE, _write_options

__all__ = ["DEFAULT_NATIVE_OUTPUT", "build_native_fmu", "build_native_all", "available",
           "C_FLAGS", "HEADERS"]

DEFAULT_NATIVE_OUTPUT = build_folder("native")
NATIVE_DIR = REPO / "fmu_support" / "native"
#: The layer's files copied into every FMU's sources/ (FMI headers: BSD, Modelica Association).
HEADERS = ("fmu_model.h", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
LAYER_SOURCES = ("fmi2Functions.c",)
C_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared")
GENERATION_TOOL = "multirate-mpc-fmu native_build.py (C99, system C compiler)"


def available():
    """Names of the models whose C sources exist (the default set to build)."""
    return [name for name in native_models() if not _missing_sources(CATALOGUE[name])]


def _missing_sources(spec):
    src = spec.native
    return ([f"{src.c_dir}/{f}" for f in src.c_sources if not (REPO / src.c_dir / f).is_file()]
            + [f for f in src.shared_sources if not (REPO / f).is_file()])


# -- the variable table, read from the Python slave ----------------------------------------

def _check_kind(var):
    from fmu_support.variables import check_finite, check_nonnegative, check_positive
    known = {check_finite: "FMU_CHECK_FINITE", check_nonnegative: "FMU_CHECK_NONNEGATIVE",
             check_positive: "FMU_CHECK_POSITIVE"}
    if var.check is None:
        return "FMU_CHECK_NONE"
    return known.get(var.check, "FMU_CHECK_MODEL")


def describe_here(module, model):
    """The table and the native modelDescription.xml of a slave class, as JSON-ready data.

    Run in the child interpreter (see the module docstring).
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
    for name in ("fmi2Functions.c", "model.c"):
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
                      "check": _check_kind(var)})
    return {"xml": tostring(root, encoding="unicode"), "table": table,
            "categories": list(cls.log_categories), "guid": root.get("guid"),
            "variable_step": bool(cls.VARIABLE_STEP_SIZE),
            "state": bool(cls.CAN_GET_AND_SET_STATE)}


def _options_of(path):
    known = {}
    exec(compile(Path(path).read_text(encoding="utf-8"), str(path), "exec"), known)
    return {k: v for k, v in known.items() if k.isupper() and type(v) is int}


def _describe(spec, options, stage):
    root = REPO
    if options:
        root = stage / "packages"
        root.mkdir()
        for package in spec.packages:
            shutil.copytree(REPO / package, root / package,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        _write_options(spec, root, options)
    code = ("import json, sys; from fmu_build.native_build import describe_here; "
            f"print(json.dumps(describe_here({spec.module!r}, {spec.model!r})))")
    # The staged packages (with the options written in) first; this package from the
    # repository.
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(dict.fromkeys((str(root), str(REPO)))))
    proc = subprocess.run([sys.executable, "-c", code], cwd=str(root), env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{spec.model}: reading the variable table failed:\n{proc.stderr[-2000:]}")
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    data["options"] = _options_of(root / spec.options_module) if spec.options_module else {}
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


def _c_string(text):
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def config_header(spec, data):
    """Text of the generated ``config.h``."""
    table = data["table"]
    lines = [f"/* config.h of {spec.model}: generated by fmu_build/native_build.py from the "
             f"variable table of {spec.module}; do not edit. */",
             "#ifndef FMU_CONFIG_H", "#define FMU_CONFIG_H", "",
             f"#define MODEL_IDENTIFIER {_c_string(spec.model)}",
             f"#define MODEL_GUID {_c_string(data['guid'])}",
             f"#define N_VARIABLES {len(table)}",
             f"#define FMU_VARIABLE_STEP_SIZE {int(data['variable_step'])}",
             f"#define FMU_CAN_GET_AND_SET_STATE {int(data['state'])}", ""]
    for name, value in sorted(data["options"].items()):
        lines.append(f"#define FMU_OPTION_{name} {value}")
    lines += ["", "enum {"]
    seen = set()
    for vr, var in enumerate(table):
        ident = c_identifier(var["name"])
        if ident in seen:
            raise ValueError(f"{spec.model}: two variables map to the C name {ident}")
        seen.add(ident)
        lines.append(f"    {ident} = {vr},")
    lines += ["};", "", "/* name, unit, type, causality, variability, start, bound, "
              "allow_nonfinite, check */", "#define FMU_VARIABLE_TABLE \\"]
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
                    f"{int(var['allow_nonfinite'])}, {var['check']} }}")
    lines.append(", \\\n".join(rows))
    lines += ["", "#endif /* FMU_CONFIG_H */", ""]
    return "\n".join(lines)


# -- compile and pack ---------------------------------------------------------------------

def compile_binary(sources_dir, output, extra_flags=(), compiler=None):
    """Compile the FMU's sources/ into a shared library.

    Parameters
    ----------
    sources_dir : path-like
        Folder with fmi2Functions.c, model.c and the headers.
    output : path-like
        The ``.so`` to write.
    extra_flags : sequence of str
        More compiler flags (e.g. sanitizers for tests).
    compiler : str, optional
        The C compiler; default ``$CC`` or ``cc``.
    """
    sources_dir = Path(sources_dir)
    cc = compiler or os.environ.get("CC", "cc")
    cmd = [cc, *C_FLAGS, *extra_flags, "-I", str(sources_dir), "-o", str(output),
           str(sources_dir / "fmi2Functions.c"), str(sources_dir / "model.c"), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {output} failed ({' '.join(cmd)}):\n{proc.stderr[-4000:]}")


def stage_sources(spec, data, folder):
    """Write the FMU's sources/ (layer, model, headers, config.h) into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name in HEADERS + LAYER_SOURCES:
        shutil.copyfile(NATIVE_DIR / name, folder / name)
    for path in spec.native.shared_sources:
        shutil.copyfile(REPO / path, folder / Path(path).name)
    for name in spec.native.c_sources:
        shutil.copyfile(REPO / spec.native.c_dir / name, folder / name)
    (folder / "config.h").write_text(config_header(spec, data), encoding="utf-8")


def build_native_fmu(spec, dest=DEFAULT_NATIVE_OUTPUT, options=None, validate=True,
                     extra_flags=()):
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
        More compiler flags (tests: ``-fsanitize=address``).

    Returns
    -------
    pathlib.Path
        ``dest / f"{spec.model}.fmu"``.
    """
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    if spec.native is None:
        raise ValueError(f"{spec.model} has no native build (no C sources)")
    missing = _missing_sources(spec)
    if missing:
        raise ValueError(f"{spec.model} has no native sources yet ({missing[0]})")
    fmu = dest / f"{spec.model}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"native_{spec.model}_") as tmp:
        tmp = Path(tmp)
        data = _describe(spec, options, tmp)
        sources = tmp / "fmu" / "sources"
        stage_sources(spec, data, sources)
        binary = tmp / "fmu" / "binaries" / "linux64" / f"{spec.model}.so"
        binary.parent.mkdir(parents=True)
        compile_binary(sources, binary, extra_flags)
        # fmi2Instantiate checks that the host's resource location is this FMU's folder.
        resources = tmp / "fmu" / "resources"
        resources.mkdir()
        (resources / GUID_FILE).write_text(data["guid"] + "\n", encoding="utf-8")
        docs = tmp / "fmu" / "documentation"
        docs.mkdir()
        readme = (REPO / spec.readme).read_text(encoding="utf-8")
        (docs / "README.md").write_text(readme, encoding="utf-8")
        escaped = readme.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
        (docs / "index.html").write_text(
            f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{spec.model}</title>"
            f"</head><body><pre>\n{escaped}</pre></body></html>\n", encoding="utf-8")
        xml = '<?xml version="1.0" encoding="UTF-8"?>\n' + data["xml"]
        fromstring(data["xml"])                     # well-formed, or fail here
        (tmp / "fmu" / "modelDescription.xml").write_text(xml, encoding="utf-8")
        partial = fmu.with_suffix(".fmu.part")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted((tmp / "fmu").rglob("*")):
                if path.is_file():
                    # A fixed date and mode: the same sources give the same bytes (and the
                    # same SHA-256, which the sweep's store keys its runs on).
                    info = zipfile.ZipInfo(path.relative_to(tmp / "fmu").as_posix(),
                                           date_time=(1980, 1, 1, 0, 0, 0))
                    info.compress_type = zipfile.ZIP_DEFLATED
                    info.external_attr = (0o755 if path.suffix == ".so" else 0o644) << 16
                    archive.writestr(info, path.read_bytes())
        os.replace(partial, fmu)
    if validate:
        from fmpy.validation import validate_fmu
        problems = validate_fmu(str(fmu))
        if problems:
            raise RuntimeError(f"{fmu.name} (native) fails fmpy validation:\n  "
                               + "\n  ".join(problems))
    return fmu


def build_native_all(dest=DEFAULT_NATIVE_OUTPUT, names=None, options=None, extra_flags=()):
    """Build the named native FMUs (default: all with sources); return ``{name: path}``."""
    names = available() if names is None else list(names)
    unknown = [n for n in names if n not in native_models()]
    if unknown:
        raise KeyError(f"unknown native FMU {unknown[0]!r}; known: {', '.join(native_models())}")
    options = options or {}
    return {name: build_native_fmu(CATALOGUE[name], dest, options.get(name),
                                   extra_flags=extra_flags) for name in names}
