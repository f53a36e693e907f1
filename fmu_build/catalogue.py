"""The project's FMUs: names, roles, builds, sources and where the built files are.

The one list of the FMUs. The builds (:mod:`fmu_build.python_build`,
:mod:`fmu_build.native_build`), ``scripts/build_fmus.py``, the co-simulation
driver (its CLI, runner and studies) and the tests find an FMU, its role in
the loop and its file here, never by a name typed elsewhere.

- :data:`CATALOGUE`: ``{model name: Fmu}``; the model name is the FMU's
  ``modelName``, ``modelIdentifier`` and slave class.
- Roles: ``"plant"`` (input ``u``, the state outputs), ``"controller"``
  (measurements in, ``U[1..n]`` out), ``"rate_transition"`` (``U[1..n]`` in,
  ``u`` out), ``"closed_loop"`` (the plant and the controller in one FMU:
  input ``f_d``, the plant's and the controller's outputs). Plant FMUs also
  name their plant model, ``"linear"`` or ``"nonlinear"``.
- Builds: ``"python"`` (pythonfmu, every FMU but the closed loop, into
  ``build/fmus/``) and ``"native"`` (C99, the FMUs with C sources, into
  ``build/fmus/native/``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Fmu", "NativeSources", "CATALOGUE", "BUILDS", "ROLES", "PLANT_MODELS", "REPO",
           "DEFAULT_OUTPUT", "build_folder", "fmu_path", "plant_fmu", "controller_fmu",
           "rate_transition_fmu", "closed_loop_fmu", "plant_model_of", "python_models",
           "native_models", "has_native", "build_of_description", "LOOP_LIBRARY", "LOOP_SOURCE",
           "loop_library_path"]

REPO = Path(__file__).resolve().parents[1]
#: Folder of the pythonfmu build; the native build is its ``native/`` subfolder.
DEFAULT_OUTPUT = REPO / "build" / "fmus"
BUILDS = ("python", "native")
ROLES = ("plant", "controller", "rate_transition", "closed_loop")
#: The C loop of the engine ``c`` (cosim/host/native_loop.py): a shared library built
#: beside the native FMUs (not an FMU: the master's loop over two FMUs' functions).
LOOP_LIBRARY = "cosim_loop"
#: Its source, relative to the repository (its header beside it).
LOOP_SOURCE = "cosim/host/native/cosim_loop.c"

_NUMERICS = (("numpy", "1.26"), ("scipy", "1.11"))
#: The shared numerics (balancing, matrix exponential, ZOH) of the native plants and
#: controller: the C twin of table_model/discretization.py (and of scipy.linalg.expm).
_DENSE = ("table_model/native/dense.h", "table_model/native/dense.c")
#: What both plants' C models share: the sensor-noise generator and the transport delay.
_PLANT_SHARED = ("plant_fmu/native/sensor_noise.c", "plant_fmu/native/delay_line.c")
#: The controller's numerics beside its model.c (which includes them).
_CONTROLLER_NUMERICS = ("linalg.h", "linalg.c", "design.h", "design.c", "laws.h", "laws.c",
                        "estimator.h", "estimator.c", "settling.h", "settling.c")


@dataclass(frozen=True)
class NativeSources:
    """The C sources of a native build.

    Attributes
    ----------
    c_dir : str
        Folder of the model's C files, relative to the repository.
    c_sources : tuple of str
        The model's files in ``c_dir`` (``model.c`` first; the shared FMI layer is added).
    shared_sources : tuple of str
        Files elsewhere in the repository (relative paths) that the model compiles in,
        shipped in ``sources/`` by their file name.
    units : tuple of str
        More compilation units in ``c_dir`` beside ``model.c`` (listed in
        ``<SourceFiles>`` after it); also in ``c_sources``.
    renamed_sources : tuple of (str, str)
        Files elsewhere in the repository shipped in ``sources/`` under another name
        (repository path, name in ``sources/``): another model's ``model.c``.
    parts : tuple of (str, str)
        Other FMUs of the catalogue that this model compiles in, each with the
        name under which its generated ``config.h`` ships (``plant_config.h``).
    """

    c_dir: str
    c_sources: tuple = ("model.c",)
    shared_sources: tuple = ()
    units: tuple = ()
    renamed_sources: tuple = ()
    parts: tuple = ()


@dataclass(frozen=True)
class Fmu:
    """One FMU of the project.

    Attributes
    ----------
    model : str
        Model name = modelIdentifier = slave class name.
    role : str
        One of :data:`ROLES`.
    module : str
        Module of the slave class (its ``VARIABLES`` table is the interface of both builds).
    packages : tuple of str
        Project packages bundled into the pythonfmu FMU's ``resources``.
    readme : str
        The FMU's readme, relative to the repository.
    requires : tuple of (str, str)
        Host packages and minimum versions the pythonfmu build needs at run time.
    options_module : str or None
        Build-time options (path relative to the repository), rewritten in the
        FMU's copy when options are given.
    plant_model : str or None
        For a plant: ``"linear"`` or ``"nonlinear"``.
    native : NativeSources or None
        The C sources, for an FMU that has a native build.
    pythonfmu : bool
        Whether it has a pythonfmu build (the closed loop is native only).
    """

    model: str
    role: str
    module: str
    packages: tuple
    readme: str
    requires: tuple = field(default=_NUMERICS)
    options_module: str | None = None
    plant_model: str | None = None
    native: NativeSources | None = None
    pythonfmu: bool = True

    @property
    def builds(self):
        """The builds this FMU has: ``("python",)``, ``("python", "native")`` or ``("native",)``."""
        return tuple(b for b, has in zip(BUILDS, (self.pythonfmu, self.native is not None))
                     if has)


CATALOGUE = {fmu.model: fmu for fmu in (
    Fmu("PneumaticIsolationTable", "plant", "plant_fmu.slave",
        ("fmu_support", "table_model", "plant_fmu"), "plant_fmu/README.md",
        plant_model="linear",
        native=NativeSources("plant_fmu/native", shared_sources=_DENSE + _PLANT_SHARED)),
    Fmu("PneumaticIsolationTableNonlinear", "plant", "plant_fmu.nonlinear.slave",
        ("fmu_support", "table_model", "plant_fmu"), "plant_fmu/nonlinear/README.md",
        plant_model="nonlinear",
        native=NativeSources("plant_fmu/nonlinear/native",
                             shared_sources=_DENSE + _PLANT_SHARED)),
    Fmu("MultirateMPCController", "controller", "controller_fmu.slave",
        ("fmu_support", "table_model", "controller_fmu"), "controller_fmu/README.md",
        requires=_NUMERICS + (("control", "0.10.1"),),
        options_module="controller_fmu/build_options.py",
        # model.c compiles the numerics in (one translation unit); the rest ships as sources
        native=NativeSources("controller_fmu/native", ("model.c",) + _CONTROLLER_NUMERICS,
                             _DENSE)),
    Fmu("RateTransition", "rate_transition", "rate_transition_fmu.slave",
        ("fmu_support", "table_model", "rate_transition_fmu"), "rate_transition_fmu/README.md",
        requires=(), options_module="rate_transition_fmu/build_options.py",
        native=NativeSources("rate_transition_fmu/native")),
    # The plant and the controller in one native FMU: their model.c compiled as parts,
    # each in its own translation unit with its own config.h (closed_loop_fmu/native/).
    Fmu("PneumaticIsolationTableMPC", "closed_loop", "closed_loop_fmu.table",
        ("fmu_support", "table_model", "plant_fmu", "controller_fmu", "closed_loop_fmu"),
        "closed_loop_fmu/README.md", pythonfmu=False,
        native=NativeSources(
            "closed_loop_fmu/native",
            ("model.c", "parts.h", "part.c", "plant_part.c", "controller_part.c"),
            _DENSE + _PLANT_SHARED
            + tuple(f"controller_fmu/native/{f}" for f in _CONTROLLER_NUMERICS),
            units=("plant_part.c", "controller_part.c"),
            renamed_sources=(("plant_fmu/native/model.c", "plant_model.c"),
                             ("controller_fmu/native/model.c", "controller_model.c")),
            parts=(("PneumaticIsolationTable", "plant_config.h"),
                   ("MultirateMPCController", "controller_config.h")))),
)}

#: The plant models (``"linear"``, ``"nonlinear"``), read from the plant FMUs above, in the
#: order the CLI lists them.
PLANT_MODELS = tuple(f.plant_model for f in CATALOGUE.values() if f.role == "plant")


def _entry(model):
    try:
        return CATALOGUE[model]
    except KeyError:
        raise KeyError(f"unknown FMU {model!r}; known: {', '.join(CATALOGUE)}") from None


def build_folder(build="python", root=None):
    """Folder of the built FMUs of one build.

    Parameters
    ----------
    build : {"python", "native"}
        ``python``: the pythonfmu FMUs in ``root``; ``native``: the C FMUs in
        ``root/native``.
    root : path-like, optional
        The build's output folder (default :data:`DEFAULT_OUTPUT`, ``build/fmus``).

    Returns
    -------
    pathlib.Path
    """
    if build not in BUILDS:
        raise ValueError(f"build {build!r} is not one of {', '.join(BUILDS)}")
    root = Path(DEFAULT_OUTPUT if root is None else root)
    return root if build == "python" else root / "native"


def fmu_path(model, build="python", root=None):
    """Where the build puts one FMU: ``build_folder(build, root) / "<model>.fmu"``.

    Raises
    ------
    KeyError
        An unknown model.
    ValueError
        A build the FMU does not have.
    """
    fmu = _entry(model)
    if build not in fmu.builds:
        raise ValueError(f"{model} has no {build} build (it has: {', '.join(fmu.builds)})")
    return build_folder(build, root) / f"{model}.fmu"


def loop_library_path(root=None):
    """Where the build puts the engine ``c``'s library: ``build/fmus/native/cosim_loop.so``.

    The suffix is the host platform's (``.dll`` on Windows, ``.dylib`` on macOS).
    """
    import sys
    suffix = {"win32": ".dll", "darwin": ".dylib"}.get(sys.platform, ".so")
    return build_folder("native", root) / f"{LOOP_LIBRARY}{suffix}"


def plant_fmu(plant_model="linear"):
    """The catalogue entry of the plant FMU of a plant model (``"linear"``, ``"nonlinear"``)."""
    for fmu in CATALOGUE.values():
        if fmu.role == "plant" and fmu.plant_model == plant_model:
            return fmu
    raise ValueError(f"plant model {plant_model!r} is not one of {', '.join(PLANT_MODELS)}")


def controller_fmu():
    """The catalogue entry of the controller FMU."""
    return next(f for f in CATALOGUE.values() if f.role == "controller")


def rate_transition_fmu():
    """The catalogue entry of the rate-transition FMU."""
    return next(f for f in CATALOGUE.values() if f.role == "rate_transition")


def closed_loop_fmu():
    """The catalogue entry of the closed-loop FMU (plant and controller in one)."""
    return next(f for f in CATALOGUE.values() if f.role == "closed_loop")


def plant_model_of(model_name):
    """``"linear"`` or ``"nonlinear"`` for a plant FMU's model name, None for another FMU."""
    fmu = CATALOGUE.get(model_name)
    return fmu.plant_model if fmu is not None else None


def has_native(plant_model):
    """Whether the plant FMU of ``plant_model`` has a native build."""
    return "native" in plant_fmu(plant_model).builds


def python_models():
    """Names of the FMUs that have a pythonfmu build, in catalogue order."""
    return [name for name, fmu in CATALOGUE.items() if fmu.pythonfmu]


def native_models():
    """Names of the FMUs that have a native build, in catalogue order."""
    return [name for name, fmu in CATALOGUE.items() if fmu.native is not None]


def build_of_description(model_description):
    """``"native"`` or ``"python"``: which build an FMU is, from its fmpy model description.

    A pythonfmu FMU needs the host's Python (``needsExecutionTool="true"``);
    a native FMU needs nothing but its binary.
    """
    cs = model_description.coSimulation
    return "python" if cs is not None and cs.needsExecutionTool else "native"
