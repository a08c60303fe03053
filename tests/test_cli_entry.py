"""The CLI as a module."""

from __future__ import annotations


def test_python_m_lists_every_command() -> None:
    """``python -m testbed.cli --help`` lists what ``testbed --help`` does, train included
    (it was defined after the ``__main__`` guard, so ``-m`` ran before it existed)."""
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "testbed.cli", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for command in ("train", "evaluate", "scenarios", "campaign", "break"):
        assert f" {command} " in out
