#!/usr/bin/env bash
# The README's main-job command: set up .venv, run campaigns/quick.toml (the zoo's
# trained policies and the baselines under crash faults) into runs/quick and write its report.
# `bash scripts/main.sh --demo` runs one random-policy episode instead.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if [ "${1:-}" = "--demo" ]; then
    shift
    exec .venv/bin/testbed demo "$@"
fi
.venv/bin/testbed campaign run campaigns/quick.toml --out runs/quick "$@"
.venv/bin/testbed report runs/quick
echo "report: runs/quick/report.md (and runs/quick/report.html)"
