#!/usr/bin/env bash
# The tests: set up .venv, then run pytest (the tests build their own FMUs).
#   scripts/test.sh [PYTEST ARGS]          every test (what .ci/run calls); first the Debian
#                                          packages they need (scripts/system_packages.sh)
#   scripts/test.sh --fast [PYTEST ARGS]   the fast tier: deselects (never skips) the tests
#                                          marked slow, native, valgrind or dask (pyproject.toml),
#                                          which are the ones that need those packages
# Both on two pytest-xdist workers (one per core of the machines it is measured on; a
# study's own Dask workers are processes of their own); -n 0 after them runs serially.
# loadgroup: tests marked xdist_group(NAME) share a worker (and its module fixtures).
set -euo pipefail
XDIST=(-n 2 --dist loadgroup)
# Bytecode caches on, whatever the shell says: pytest keeps its rewritten test modules
# (6 s of each worker's collection) only where Python may write them, and every
# interpreter the tests start (the CLI, Dask workers) reads the project's from there.
# They go to __pycache__ folders, which git ignores.
unset PYTHONDONTWRITEBYTECODE
if [ "${1:-}" = "--fast" ]; then
    shift
    source "$(dirname "$0")/_env.sh"
    python -m pytest "${XDIST[@]}" -m "not slow and not native and not valgrind and not dask" "$@"
else
    source "$(dirname "$0")/system_packages.sh"
    require_system_packages         # before the virtualenv: a missing package stops at once
    source "$(dirname "$0")/_env.sh"
    python -m pytest "${XDIST[@]}" "$@"
fi
