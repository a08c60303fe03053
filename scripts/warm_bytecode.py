"""Leave the venv byte-compiled for what the commands and the tests import.

Where ``PYTHONDONTWRITEBYTECODE`` is set (CI, these machines) and the install ran with
``--no-compile``, nothing is ever cached: every command would compile torch, pandas,
numba and scipy from source again at its start, seconds each time. Set-up runs this once
per install, with bytecode writing on: it imports every module of the package (which
pulls the libraries they import at the top) and the libraries the commands import
inside functions, so later starts read the cached bytecode. Importing, rather than
``compileall`` of all site-packages, compiles only what is used (a fraction of the
1.4 GB); a module first imported elsewhere compiles then, as before.

    python scripts/warm_bytecode.py
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("testbed", "faults", "policies", "reports")
# imported inside functions (commands, workers, tests), so not pulled by the package
LAZY = (
    "torch",
    "torch.optim",
    "pandas",
    "scipy.stats",
    "matplotlib.pyplot",
    "matplotlib.animation",
    "distributed",
    "optuna",
    "hypothesis",
    "pytest",
    "pettingzoo",
    "gymnasium",
    "stable_baselines3",
    "xdist",
)


def main() -> int:
    sys.dont_write_bytecode = False
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
    sys.path.insert(0, str(ROOT))
    names = list(LAZY)
    for package in PACKAGES:
        module = importlib.import_module(package)
        names += [m.name for m in pkgutil.walk_packages(module.__path__, f"{package}.")]
    failed = []
    for name in names:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as err:
            if (err.name or "").split(".")[0] in PACKAGES:  # one of ours: worth saying
                failed.append(f"{name} ({err})")
            # else an optional extra that is not installed (stable_baselines3, ...)
        except ImportError as err:
            if "extra" not in str(err):  # ours say which extra they need: not a failure
                failed.append(f"{name} (ImportError: {err})")
        except Exception as err:
            failed.append(f"{name} ({type(err).__name__}: {err})")
    if failed:
        print(f"warm_bytecode: could not import {', '.join(failed)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
