"""Byte-reproducible archives: the pythonfmu FMUs and the SSP file, like the native FMUs.

A zip entry is dated by its file's modification time (a checkout's, a build's) unless
the writer fixes it: the same contents then gave other bytes, another SHA-256, and the
studies' store (keyed on the FMUs' SHA-256) computed its runs again.
"""

import os
import time
import zipfile
from pathlib import Path

import pytest

from cosim.export.systems import write_ssp
from fmu_build.archive import FIXED_DATE, read_archive, write_archive
from fmu_build.catalogue import CATALOGUE
from fmu_build.python_build import build_fmu
from fmu_build.staging import GUID_FILE
from helpers import CONTROLLER, PLANT


def _at_least_two_seconds_after(path):
    # The zip format dates to 2 s: a later build is told apart only after that.
    wait = Path(path).stat().st_mtime + 2.1 - time.time()
    if wait > 0:
        time.sleep(wait)


def test_archive_entries_carry_the_fixed_date_and_mode_in_name_order(tmp_path):
    out = write_archive(tmp_path / "a.zip", {"b/x.so": b"\x7fELF", "a.txt": b"text",
                                             "b/y.dll": b"MZ"})
    with zipfile.ZipFile(out) as z:
        infos = z.infolist()
    assert [i.filename for i in infos] == ["a.txt", "b/x.so", "b/y.dll"]
    assert {i.date_time for i in infos} == {FIXED_DATE}
    assert [i.external_attr >> 16 for i in infos] == [0o644, 0o755, 0o755]
    assert read_archive(out) == {"a.txt": b"text", "b/x.so": b"\x7fELF", "b/y.dll": b"MZ"}
    # The same entries in another order, later: the same bytes.
    again = write_archive(tmp_path / "b.zip", {"b/y.dll": b"MZ", "a.txt": b"text",
                                               "b/x.so": b"\x7fELF"})
    assert again.read_bytes() == out.read_bytes()


def test_a_failed_write_leaves_the_archive_as_it_was(tmp_path):
    path = write_archive(tmp_path / "a.zip", {"a.txt": b"old"})
    before = path.read_bytes()
    with pytest.raises(TypeError):
        write_archive(path, {"a.txt": b"new", "b.txt": None})
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["a.zip"]


@pytest.mark.slow
def test_a_pythonfmu_rebuild_gives_the_same_bytes(fmus, tmp_path):
    _at_least_two_seconds_after(fmus[PLANT])
    again = build_fmu(CATALOGUE[PLANT], tmp_path, validate=False)
    assert again.read_bytes() == Path(fmus[PLANT]).read_bytes()
    entries = read_archive(again)
    with zipfile.ZipFile(again) as z:
        assert {i.date_time for i in z.infolist()} == {FIXED_DATE}
    # The GUID file the slave checks is still there, equal to the description's GUID.
    guid = entries[f"resources/{GUID_FILE}"].decode()
    assert f'guid="{guid}"' in entries["modelDescription.xml"].decode()
    assert f"binaries/linux64/{PLANT}.so" in entries


@pytest.mark.slow
def test_the_ssp_file_is_the_same_bytes_when_written_again(fmus, tmp_path):
    first = tmp_path / "a.ssp"
    write_ssp(first, fmus[PLANT], fmus[CONTROLLER])
    _at_least_two_seconds_after(first)
    second = tmp_path / "b.ssp"
    write_ssp(second, fmus[PLANT], fmus[CONTROLLER])
    assert second.read_bytes() == first.read_bytes()
    entries = read_archive(second)
    assert entries[f"resources/{PLANT}.fmu"] == Path(fmus[PLANT]).read_bytes()
    assert "SystemStructure.ssd" in entries and not any(n.endswith(".part") for n in entries)
