#!/usr/bin/env bash
# Create .venv (once) and install the package, pinned by constraints.txt (CPU torch),
# with the extras given as the first argument (comma-separated; scripts/test.sh asks for
# dev,bench,dask,sb3,envs; the main job needs none). Safe to run again: it reinstalls only
# when pyproject.toml, constraints.txt or the extras asked for changed; an install with
# extras also serves a plain one. --no-compile, then scripts/warm_bytecode.py: only what
# the commands and tests import is byte-compiled (a fraction of the 1.4 GB), once, so a
# machine that never writes bytecode (PYTHONDONTWRITEBYTECODE) still starts fast.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
EXTRAS="${1:-}"
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
hash="$(cat pyproject.toml constraints.txt | sha256sum | cut -c1-16)"
stamp=".venv/.installed-$hash-${EXTRAS:-plain}"
served=false
if [ -f "$stamp" ]; then
    served=true
elif [ -z "$EXTRAS" ] && compgen -G ".venv/.installed-$hash-*" >/dev/null; then
    served=true
fi
if [ "$served" = false ]; then
    target="."
    [ -n "$EXTRAS" ] && target=".[$EXTRAS]"
    .venv/bin/python -m pip install --quiet --upgrade pip >/dev/null 2>&1 || true
    if ! .venv/bin/python -m pip install --no-compile -c constraints.txt -e "$target" > .venv/install.log 2>&1; then
        tail -40 .venv/install.log >&2
        echo "setup: pip install failed; full log in .venv/install.log" >&2
        exit 1
    fi
    find .venv -maxdepth 1 -name ".installed-*" ! -name ".installed-$hash-*" -delete
    .venv/bin/python scripts/warm_bytecode.py
    touch "$stamp"
fi
