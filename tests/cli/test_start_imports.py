"""What the command line loads to start: its modules and the models that validate a
campaign file, not the engines that run one (``bench/cli.py`` times the start)."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import testbed.foreign

ROOT = Path(__file__).parents[2]
#: Loaded by the commands that compute, never to start one: compiled kernels, learning,
#: tables and plots, a cluster, env libraries, the network model and the env runner.
HEAVY = (
    "numba",
    "simpy",
    "scipy",
    "torch",
    "pandas",
    "matplotlib",
    "distributed",
    "pettingzoo",
    "gymnasium",
    "faults.network",
    "faults.wire",
    "testbed.foreign.runner",
)


@pytest.mark.parametrize(
    "argv", [["--help"], ["campaign", "plan", "campaigns/quick.toml"]], ids=["help", "plan"]
)
def test_the_command_line_starts_and_plans_without_the_engines(argv: list[str]) -> None:
    """``--help``, and ``campaign plan``, which checks a campaign's zoo checkpoints from
    their files: neither loads an engine."""
    code = (
        "import atexit, sys\n"
        f"atexit.register(lambda: print([m for m in {HEAVY!r} if m in sys.modules]))\n"
        "from testbed.cli.main import app\n"
        f"sys.argv = ['testbed', *{argv!r}]\n"
        "app()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[-1] == "[]"


def test_every_foreign_name_resolves_from_its_module_on_first_use() -> None:
    for name in testbed.foreign.__all__:
        home = testbed.foreign._HOME[name]
        assert getattr(testbed.foreign, name) is getattr(importlib.import_module(home), name)
    with pytest.raises(AttributeError, match="has no attribute 'Nothing'"):
        testbed.foreign.Nothing  # noqa: B018
