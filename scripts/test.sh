#!/usr/bin/env bash
# The tests: set up .venv, then run pytest (the tests build their own FMUs).
#   scripts/test.sh [PYTEST ARGS]          every test (what .ci/run calls); first the Debian
#                                          packages they need (scripts/system_packages.sh)
#   scripts/test.sh --fast [PYTEST ARGS]   the fast tier: deselects (never skips) the tests
#                                          marked slow, native, valgrind or dask (pyproject.toml),
#                                          which are the ones that need those packages
source "$(dirname "$0")/_env.sh"
if [ "${1:-}" = "--fast" ]; then
    shift
    python -m pytest -m "not slow and not native and not valgrind and not dask" "$@"
else
    source scripts/system_packages.sh
    require_system_packages
    python -m pytest "$@"
fi
