"""Zip archives whose bytes depend on their contents only: the FMUs of both builds, the SSP file.

A zip entry carries a date and a mode, by default the source file's modification
time (a checkout's time) or the time of writing. Written here, every entry gets
the zip format's earliest date and a fixed mode, in name order: the same
contents give the same bytes, and so the same SHA-256, which the studies' store
keys its runs on and a user can compare against a published build.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

__all__ = ["FIXED_DATE", "write_archive", "read_archive"]

#: Date of every entry: 1980-01-01 00:00:00, the earliest the zip format can hold.
FIXED_DATE = (1980, 1, 1, 0, 0, 0)

_EXECUTABLE = (".so", ".dll", ".dylib")


def read_archive(path):
    """The entries of a zip archive, ``{name: bytes}`` (folders left out)."""
    with zipfile.ZipFile(path) as archive:
        return {info.filename: archive.read(info) for info in archive.infolist()
                if not info.is_dir()}


def write_archive(path, entries):
    """Write ``{name: bytes}`` as a byte-reproducible zip archive at ``path``.

    Entries are deflated and written in name order, each dated :data:`FIXED_DATE`
    with mode 0755 for shared libraries (``.so``, ``.dll``, ``.dylib``) and 0644
    for the rest. The archive is written beside ``path`` first and moved there
    when complete: a failed write leaves what was at ``path`` as it was.

    Parameters
    ----------
    path : path-like
        The archive to write (``.fmu``, ``.ssp``).
    entries : dict of str to bytes
        Archive names (``/``-separated, relative) and contents.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    partial = path.with_name(path.name + ".part")
    try:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            for name in sorted(entries):
                info = zipfile.ZipInfo(name, date_time=FIXED_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = (0o755 if name.endswith(_EXECUTABLE) else 0o644) << 16
                archive.writestr(info, entries[name])
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return path
