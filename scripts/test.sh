#!/usr/bin/env bash
# The tests: set up .venv, then run pytest (the tests build their own FMUs).
#   scripts/test.sh [PYTEST ARGS]          every test (what .ci/run calls)
#   scripts/test.sh --fast [PYTEST ARGS]   the fast tier: deselects (never skips) the tests
#                                          marked slow, native, valgrind or dask (pyproject.toml)
source "$(dirname "$0")/_env.sh"
if [ "${1:-}" = "--fast" ]; then
    shift
    python -m pytest -m "not slow and not native and not valgrind and not dask" "$@"
else
    python -m pytest "$@"
fi
