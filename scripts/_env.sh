# Sourced by main.sh and test.sh: make .venv with the project and its test tools installed.
# Re-installs only when pyproject.toml or this file changed since the last install.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PYTHON="${PYTHON:-python3}"
VENV="$ROOT/.venv"
if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV"
fi
stamp="$VENV/.installed-$(cat "$ROOT/pyproject.toml" "${BASH_SOURCE[0]}" | sha1sum | cut -c1-12)"
if [ ! -f "$stamp" ]; then
    # compat: the checkout on sys.path through a plain .pth line. The default
    # editable finder is imported by site at every interpreter start (20 ms, pathlib
    # and re: Dask workers, the CLI, the fresh-interpreter tests) before any of our
    # code can take Ctrl-C (cosim/__main__.py). setuptools calls the mode
    # transitional: where it is gone, the default mode.
    # uv (from PyPI) resolves and installs the same pins as pip in about 6 s instead
    # of about 40 (a fresh machine's set-up, CI's and the main job's); pip where uv
    # cannot be had or fails.
    if "$VENV/bin/python" -m pip install --quiet uv 2>/dev/null \
            && "$VENV/bin/uv" pip install --quiet --python "$VENV/bin/python" -e "$ROOT[test]" \
                --config-settings editable_mode=compat; then
        :
    else
        "$VENV/bin/python" -m pip install --quiet --upgrade pip
        "$VENV/bin/python" -m pip install --quiet -e "$ROOT[test]" \
                --config-settings editable_mode=compat 2>/dev/null \
            || "$VENV/bin/python" -m pip install --quiet -e "$ROOT[test]"
    fi
    rm -f "$VENV"/.installed-*
    touch "$stamp"
fi
export PATH="$VENV/bin:$PATH"
cd "$ROOT"
