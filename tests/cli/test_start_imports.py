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


def test_the_command_line_starts_without_the_engines() -> None:
    code = f"import sys, testbed.cli.main; print([m for m in {HEAVY!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_every_foreign_name_resolves_from_its_module_on_first_use() -> None:
    for name in testbed.foreign.__all__:
        home = testbed.foreign._HOME[name]
        assert getattr(testbed.foreign, name) is getattr(importlib.import_module(home), name)
    with pytest.raises(AttributeError, match="has no attribute 'Nothing'"):
        testbed.foreign.Nothing  # noqa: B018
