#!/usr/bin/env bash
# The README's test command: set up .venv, lint, type-check and run the default
# (not slow) test suite. Extra arguments go to pytest (e.g. -m slow). The tests run on
# up to 4 cores (pytest-xdist), a file per worker so module fixtures are built once.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh dev,bench,dask,sb3,envs
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
.venv/bin/lint-imports --no-logo
# The report's browser test needs Chromium: installed where the machine lets it (root with
# apt-get, as in CI, about 30 s); elsewhere the test is skipped and says why.
if ! command -v chromium >/dev/null && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    { apt-get install -y -q chromium >/dev/null 2>&1 \
        || { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q chromium >/dev/null 2>&1; }; } \
        || echo "note: Chromium could not be installed; the report's browser test is skipped"
fi
.venv/bin/python -m pytest -n auto --maxprocesses 4 --dist loadfile "$@"
