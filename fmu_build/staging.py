"""What both builds do alike: a staged copy of an FMU's packages with its options, its docs.

The pythonfmu build bundles the staged packages; the native build reads the
variable table from them (build options change the table). Both write the
same ``documentation/`` folder (the readme and the reference results) and the
same GUID file into ``resources/``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from .catalogue import REPO

__all__ = ["GUID_FILE", "stage_packages", "read_options", "write_options",
           "write_documentation"]

#: File in an FMU's resources holding the GUID its build wrote into modelDescription.xml.
GUID_FILE = "model_guid.txt"

_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "tests", "*.egg-info")


def stage_packages(spec, stage, options=None):
    """Copy the packages of ``spec`` into ``stage``, with ``options`` written in.

    Parameters
    ----------
    spec : fmu_build.catalogue.Fmu
    stage : pathlib.Path
        An existing, empty folder.
    options : dict, optional
        Build options, e.g. ``{"N_BUILT": 6}`` (see :func:`write_options`).
    """
    for package in spec.packages:
        shutil.copytree(REPO / package, stage / package, ignore=_IGNORE)
    if options:
        write_options(spec, stage, options)


def read_options(path):
    """``{NAME: value}`` of the upper-case integer options an options module defines."""
    known = {}
    exec(compile(Path(path).read_text(encoding="utf-8"), str(path), "exec"), known)
    return {k: v for k, v in known.items() if k.isupper() and type(v) is int}


def write_options(spec, stage, options):
    """Append ``options`` to the staged copy of the FMU's options module.

    Raises
    ------
    ValueError
        The FMU has no options module, an option it does not have, or a value of
        another type than the option's default.
    """
    if spec.options_module is None:
        raise ValueError(f"{spec.model} has no build options")
    path = stage / spec.options_module
    known = read_options(path)
    text = path.read_text(encoding="utf-8")
    for name, value in options.items():
        if name not in known:
            raise ValueError(f"{spec.model} has no build option {name!r}")
        if type(value) is not type(known[name]):
            raise ValueError(f"build option {name} must be a {type(known[name]).__name__}")
        text += f"{name} = {value!r}  # set by the build\n"
    path.write_text(text, encoding="utf-8")


def write_documentation(spec, folder):
    """Write the FMU's ``documentation/``: its readme, as Markdown and as ``index.html``,
    and its reference results with their input files (:mod:`fmu_build.references`),
    copied byte for byte from beside the readme.

    Raises
    ------
    FileNotFoundError
        A reference file is missing (``python scripts/reference_results.py`` writes them).
    """
    from .references import reference_files
    readme = (REPO / spec.readme).read_text(encoding="utf-8")
    folder = Path(folder)
    folder.mkdir()
    for source, name in reference_files(spec.model):
        if not source.is_file():
            raise FileNotFoundError(f"{spec.model}: no reference file {source} (python "
                                    f"scripts/reference_results.py writes it)")
        shutil.copyfile(source, folder / name)
    (folder / "README.md").write_text(readme, encoding="utf-8")
    escaped = readme.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    (folder / "index.html").write_text(
        f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{spec.model}</title></head>"
        f"<body><pre>\n{escaped}</pre></body></html>\n", encoding="utf-8")
