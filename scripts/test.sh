#!/usr/bin/env bash
# The README's test command: set up .venv, lint, type-check and run the default
# (not slow) test suite. Extra arguments go to pytest (e.g. -m slow). The tests run on
# up to 4 cores (pytest-xdist), a file per worker so module fixtures are built once.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh dev,bench,dask,sb3
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
.venv/bin/lint-imports --no-logo
.venv/bin/python -m pytest -n auto --maxprocesses 4 --dist loadfile "$@"
