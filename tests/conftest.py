"""Shared fixtures: the real FMUs, built once per test session into a temporary folder.

The tiers (markers declared in pyproject.toml): ``native`` is added here to every
test that uses the native FMUs (the ``native_fmus`` fixture, directly or through
another fixture) and to every test of a ``test_native_*.py`` file (they compile C
code of their own); the other marks are written at the tests. ``./scripts/test.sh``
runs every test, ``./scripts/test.sh --fast`` deselects the marked ones.
"""

import pytest

from fmu_build.python_build import build_all
from helpers import CONTROLLER, PLANT


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """``{model name: path}`` of freshly built FMUs (not the ones in build/)."""
    return build_all(tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def native_fmus(tmp_path_factory):
    """``{model name: path}`` of freshly built native (C) FMUs, those with C sources."""
    from fmu_build.native_build import build_native_all
    return build_native_all(tmp_path_factory.mktemp("native_fmus"))


@pytest.fixture(scope="session")
def plant_fmu_path(fmus):
    return fmus[PLANT]


from hypothesis import settings  # noqa: E402

# Reproducible property tests: the same examples on every run and machine.
settings.register_profile("project", derandomize=True, database=None, deadline=None,
                          max_examples=150)
settings.load_profile("project")


@pytest.fixture(scope="session")
def controller_fmu_path(fmus):
    return fmus[CONTROLLER]


@pytest.fixture(scope="session")
def build_fmus(request):
    """``build_fmus(build)``: ``{model name: path}`` of the ``"python"`` or ``"native"`` build.

    The native FMUs are built only when a test asks for them (mark such a test's
    native case ``native``: see :func:`helpers.by_build`).
    """
    def get(build):
        return request.getfixturevalue({"python": "fmus", "native": "native_fmus"}[build])
    return get


def pytest_collection_modifyitems(config, items):
    for item in items:
        if ("native_fmus" in getattr(item, "fixturenames", ())
                or item.path.name.startswith("test_native_")):
            item.add_marker(pytest.mark.native)
