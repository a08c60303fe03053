#!/usr/bin/env bash
# Create .venv (once) and install the package with its dev, bench, dask and sb3 extras,
# pinned by constraints.txt (CPU torch). Safe to run again: it reinstalls only
# when pyproject.toml or constraints.txt changed.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
stamp=".venv/.installed-$(cat pyproject.toml constraints.txt | sha256sum | cut -c1-16)"
if [ ! -f "$stamp" ]; then
    .venv/bin/python -m pip install --quiet --upgrade pip >/dev/null 2>&1 || true
    if ! .venv/bin/python -m pip install -c constraints.txt -e ".[dev,bench,dask,sb3]" > .venv/install.log 2>&1; then
        tail -40 .venv/install.log >&2
        echo "setup: pip install failed; full log in .venv/install.log" >&2
        exit 1
    fi
    rm -f .venv/.installed-*
    touch "$stamp"
fi
