"""Shared fixtures: the real FMUs, built once per test session into a temporary folder."""

import pytest

from fmu_support.build import build_all


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """``{model name: path}`` of freshly built FMUs (not the ones in build/)."""
    return build_all(tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def plant_fmu_path(fmus):
    return fmus["PneumaticIsolationTable"]
