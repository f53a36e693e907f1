"""Build the native FMUs as FMI 3.0 co-simulation FMUs, from the same model.c and variable tables.

Beside the FMI 2.0 build of :mod:`fmu_build.native_build` (whose FMUs this
module does not touch), each native model of the catalogue is built as
``build/fmus/fmi3/<model>.fmu``:

- ``modelDescription.xml``: FMI 3.0, written by :mod:`fmu_build.fmi3_description`
  from the slave class's table (the same names, value references, units, start
  values, bounds, log categories and default experiment as the FMI 2 FMU), with
  its own ``instantiationToken``;
- ``sources/``: the FMI 3.0 layer (``fmi3Functions.c`` instead of
  ``fmi2Functions.c``; ``cosimulation.c``, ``fmu_util.c``, the model's C files and
  its generated ``config.h`` as in the FMI 2 FMU, with the token as ``MODEL_GUID``),
  the FMI 3.0 headers, ``fmi3_config.h`` (which variables are Enumerations, which
  value references are arrays of how many elements) and
  ``buildDescription.xml`` naming the compilation units;
- ``binaries/x86_64-linux/<model>.so`` and, with mingw-w64,
  ``binaries/x86_64-windows/<model>.dll``: the same compilers and flags as the FMI 2
  binaries (:func:`fmu_build.native_build.compile_binary`);
- ``resources/model_guid.txt`` (the token: the shared resource check reads it) and
  ``documentation/`` as in the FMI 2 FMU.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from xml.etree.ElementTree import fromstring, tostring

from .archive import write_archive
from .catalogue import CATALOGUE, build_folder, native_models
from .native_build import (GENERATION_TOOL, NATIVE_DIR, PLATFORMS, _describe,
                           build_each, buildable_platforms, compile_binary, describe_here,
                           stage_sources)
from .staging import GUID_FILE, write_documentation

__all__ = ["DEFAULT_FMI3_OUTPUT", "FMI3_HEADERS", "FMI3_LAYER_SOURCES", "FMI3_PLATFORMS",
           "fmi3_source_files", "describe3_here", "fmi3_config_header", "build_fmi3_fmu",
           "build_fmi3_all", "fmi3_fmu_path"]

#: Folder of the FMI 3.0 FMUs: ``build/fmus/fmi3``.
DEFAULT_FMI3_OUTPUT = build_folder("python") / "fmi3"
#: The FMI 3.0 headers of the Modelica Association (2-clause BSD), beside the layer's.
FMI3_HEADERS = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
#: The layer's compilation units of an FMI 3.0 FMU.
FMI3_LAYER_SOURCES = ("fmi3Functions.c", "cosimulation.c", "fmu_util.c")
#: FMI 3.0's folder of each platform of :data:`fmu_build.native_build.PLATFORMS`.
FMI3_PLATFORMS = {"linux64": "x86_64-linux", "win64": "x86_64-windows"}
GENERATION_TOOL_FMI3 = GENERATION_TOOL.replace("native_build.py", "fmi3_build.py")


def fmi3_source_files(spec):
    """The compilation units of the FMI 3.0 FMU of ``spec``, as buildDescription.xml lists them."""
    return FMI3_LAYER_SOURCES + ("model.c",) + tuple(spec.native.units)


def fmi3_fmu_path(model, root=None):
    """Where :func:`build_fmi3_fmu` puts a model's FMU: ``build/fmus/fmi3/<model>.fmu``."""
    if model not in native_models():
        raise KeyError(f"{model!r} has no native build, so no FMI 3.0 FMU; known: "
                       f"{', '.join(native_models())}")
    return (DEFAULT_FMI3_OUTPUT if root is None else Path(root) / "fmi3") / f"{model}.fmu"


def _categories(categories):
    """The log categories of an FMI 3.0 FMU: the slave's, whose texts may name fmi2Discard."""
    return {name: text.replace("(fmi2Discard)", "(FMI 2.0 only: FMI 3.0 refuses a step with "
                               "fmi3Error, logged as logStatusError)")
            for name, text in categories.items()}


def describe3_here(module, model, units=()):
    """The table and the FMI 3.0 modelDescription.xml of a slave class, as JSON-ready data.

    Run in the child interpreter (:func:`fmu_build.native_build._describe`): the data of
    :func:`fmu_build.native_build.describe_here` (table, constants, rules) with the FMI 3.0
    description as ``xml``, its token as ``guid`` and, per value reference, whether the
    variable is an Enumeration (``enumeration``) and its dimension (``dimension``:
    :func:`fmu_build.fmi3_description.dimensions`).
    """
    import importlib

    from .fmi3_description import (add_scheduled_execution, clock_value_references, dimensions,
                                   fmi3_type, model_description3_element)

    data = describe_here(module, model, units)
    cls = getattr(importlib.import_module(module), model)
    root = model_description3_element(
        model_name=model, description=cls.MODEL_DESCRIPTION, variables=cls.VARIABLES,
        version=cls.MODEL_VERSION, generation_tool=GENERATION_TOOL_FMI3,
        default_experiment=cls.DEFAULT_EXPERIMENT, log_categories=_categories(cls.log_categories),
        can_get_and_set_state=cls.CAN_GET_AND_SET_STATE,
        variable_step_size=cls.VARIABLE_STEP_SIZE,
        array_descriptions=getattr(cls, "ARRAY_DESCRIPTIONS", None))
    clocks = tuple(getattr(cls, "FMI3_CLOCKS", ()))
    add_scheduled_execution(root, cls.VARIABLES, clocks)
    vr_of = {v.name: vr for vr, v in enumerate(cls.VARIABLES)}
    data["clocks"] = [{"name": c.name, "vr": vr, "interval_vr": vr_of[c.interval],
                       "zero_vr": -1 if c.must_be_zero is None else vr_of[c.must_be_zero]}
                      for c, vr in zip(clocks, clock_value_references(cls.VARIABLES,
                                                                      clocks).values())]
    data["xml"] = tostring(root, encoding="unicode")
    data["guid"] = root.get("instantiationToken")
    data["enumeration"] = [fmi3_type(v) == "Enumeration" for v in cls.VARIABLES]
    data["dimension"] = dimensions(cls.VARIABLES)
    return data


def fmi3_config_header(spec, data):
    """Text of the generated ``fmi3_config.h``: what the FMI 3.0 layer adds to config.h."""
    flags = ", ".join("1" if e else "0" for e in data["enumeration"]) or "0"
    dims = ", ".join(str(d) for d in data["dimension"]) or "0"
    return "\n".join([
        f"/* fmi3_config.h of {spec.model}: generated by fmu_build/fmi3_build.py from the "
        f"variable table of {spec.module}; do not edit. */",
        "#ifndef FMU3_CONFIG_H", "#define FMU3_CONFIG_H", "",
        "/* Per value reference: 1 if the variable is an FMI 3.0 Enumeration (an Integer of "
        "the table, read and written by fmi3GetInt64/fmi3SetInt64), else 0. */",
        f"#define FMU3_ENUMERATION {flags}", "",
        "/* Per value reference: 0 a scalar; N > 0 the first element of an FMI 3.0 array of N "
        "elements (the array's value reference); -1 another element of an array (no value "
        "reference of the FMI 3.0 FMU). */",
        f"#define FMU3_DIMENSION {dims}", "",
        "/* The value reference of the independent variable time (after the table's). */",
        f"#define FMU3_VR_TIME {len(data['enumeration'])}", "",
        *_clock_lines(data.get("clocks", ())),
        "#endif /* FMU3_CONFIG_H */", ""])


def _clock_lines(clocks):
    """The Scheduled Execution part of fmi3_config.h: the clock (at most one), or none."""
    if len(clocks) > 1:
        raise ValueError(f"the FMI 3.0 layer serves one clock, not {len(clocks)}")
    lines = ["/* Scheduled Execution: the number of periodic input clocks (0: the FMU has no "
             "ScheduledExecution interface); the clock's value reference and name, the value "
             "reference of the Float64 parameter that is its interval [s], and of the one that "
             "must be 0 in a Scheduled Execution instance (-1: none). */",
             f"#define FMU3_N_CLOCKS {len(clocks)}"]
    for clock in clocks:
        lines += [f"#define FMU3_CLOCK_VR {clock['vr']}",
                  f"#define FMU3_CLOCK_NAME \"{clock['name']}\"",
                  f"#define FMU3_CLOCK_INTERVAL_VR {clock['interval_vr']}",
                  f"#define FMU3_CLOCK_ZERO_VR {clock['zero_vr']}"]
    return lines + [""]


def _stage_fmi3_sources(spec, data, folder, parts):
    """sources/ of the FMI 3.0 FMU: the FMI 2 FMU's, with the FMI 3.0 layer for the FMI 2 one."""
    from .fmi3_description import build_description_element
    stage_sources(spec, data, folder, parts)
    (folder / "fmi2Functions.c").unlink()          # not a unit of the FMI 3.0 FMU
    for name in FMI3_HEADERS + ("fmi3Functions.c",):
        (folder / name).write_bytes((NATIVE_DIR / name).read_bytes())
    (folder / "fmi3_config.h").write_text(fmi3_config_header(spec, data), encoding="utf-8")
    build = build_description_element(spec.model, fmi3_source_files(spec))
    (folder / "buildDescription.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(build, encoding="unicode") + "\n",
        encoding="utf-8")


def build_fmi3_fmu(spec, dest=DEFAULT_FMI3_OUTPUT, options=None, validate=True,
                   extra_flags=(), platforms=None):
    """Build the FMI 3.0 co-simulation FMU of one native model into ``dest``; return its path.

    Parameters
    ----------
    spec : fmu_build.catalogue.Fmu
        An FMU with native sources.
    dest : path-like
        Output folder (default ``build/fmus/fmi3``); created if missing.
    options : dict, optional
        Build options, as for :func:`fmu_build.native_build.build_native_fmu`.
    validate : bool
        Run ``fmpy.validation.validate_fmu`` and raise if it finds problems.
    extra_flags : sequence of str
        More compiler flags of the linux64 binary (tests: sanitizers).
    platforms : sequence of str, optional
        Of :data:`fmu_build.native_build.PLATFORMS` (``linux64`` always among them);
        default :func:`fmu_build.native_build.default_platforms`.

    Returns
    -------
    pathlib.Path
        ``dest / f"{spec.model}.fmu"``.
    """
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    chosen = buildable_platforms(spec, platforms)
    fmu = dest / f"{spec.model}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"fmi3_{spec.model}_") as tmp:
        tmp = Path(tmp)
        data = _describe(spec, options, tmp, ("fmu_build.fmi3_build", "describe3_here"))
        parts = {header: (CATALOGUE[name], _describe(CATALOGUE[name], None, tmp))
                 for name, header in spec.native.parts}
        root = tmp / "fmu"
        sources = root / "sources"
        sources.mkdir(parents=True)
        _stage_fmi3_sources(spec, data, sources, parts)
        for platform in chosen:
            binary = (root / "binaries" / FMI3_PLATFORMS[platform]
                      / (spec.model + PLATFORMS[platform]))
            binary.parent.mkdir(parents=True)
            compile_binary(sources, binary, extra_flags if platform == "linux64" else (),
                           platform=platform, units=fmi3_source_files(spec))
        resources = root / "resources"
        resources.mkdir()
        (resources / GUID_FILE).write_text(data["guid"] + "\n", encoding="utf-8")
        write_documentation(spec, root / "documentation")
        fromstring(data["xml"])                     # well-formed, or fail here
        (root / "modelDescription.xml").write_text(
            '<?xml version="1.0" encoding="UTF-8"?>\n' + data["xml"], encoding="utf-8")
        write_archive(fmu, {path.relative_to(root).as_posix(): path.read_bytes()
                            for path in root.rglob("*") if path.is_file()})
    if validate:
        from fmpy.validation import validate_fmu
        problems = validate_fmu(str(fmu))
        if problems:
            raise RuntimeError(f"{fmu.name} (FMI 3.0) fails fmpy validation:\n  "
                               + "\n  ".join(problems))
    return fmu


def build_fmi3_all(dest=DEFAULT_FMI3_OUTPUT, names=None, options=None, extra_flags=(),
                   platforms=None):
    """Build the FMI 3.0 FMUs of the named native models (default: all); ``{name: path}``."""
    return build_each(build_fmi3_fmu, dest, names, options, extra_flags, platforms)
