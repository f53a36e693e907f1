"""What produced a result: package versions, the git commit, the identity of each FMU.

Every result the driver writes (a scenario's ``metrics.json``, a study's
store) records these, so that a result can be traced to the code and the
FMUs that made it.
"""

from __future__ import annotations

import hashlib
import platform
import subprocess
from importlib import metadata

from fmu_build.catalogue import REPO, build_of_description

__all__ = ["PACKAGES", "package_versions", "git_state", "describe_fmu"]

#: Packages whose versions every result records.
PACKAGES = ("numpy", "scipy", "control", "fmpy", "pythonfmu", "matplotlib", "multirate-mpc-fmu")


def package_versions():
    """``{package: version}`` of Python and the packages of :data:`PACKAGES` (None if absent)."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_state():
    """``{"commit": hash, "dirty": bool}`` of the repository, or None outside a git checkout."""
    try:
        def git(*args):
            return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True,
                                  text=True, timeout=10, check=True).stdout.strip()
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": dirty}


def describe_fmu(fmu):
    """Path, model name, FMI version, build, GUID, SHA-256 and generation tool of one FMU.

    Parameters
    ----------
    fmu : cosim.host.fmi.ExtractedFmu or cosim.host.fmi3.ExtractedFmu3

    Returns
    -------
    dict
        The path is relative to the repository for an FMU inside it (the built
        ones), absolute otherwise.
    """
    md = fmu.model_description
    digest = hashlib.sha256(fmu.path.read_bytes()).hexdigest()
    path = fmu.path.resolve()
    try:
        shown = str(path.relative_to(REPO))
    except ValueError:
        shown = str(path)
    return {"path": shown, "model_name": md.modelName, "fmi_version": md.fmiVersion,
            "build": build_of_description(md),
            "guid": md.guid, "sha256": digest, "generation_tool": md.generationTool}
