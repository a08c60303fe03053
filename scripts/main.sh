#!/usr/bin/env bash
# The README's main-job command: set up .venv and run the quick demo end to end.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/testbed demo "$@"
