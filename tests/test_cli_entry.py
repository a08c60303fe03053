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


def test_help_prints_square_brackets_as_written() -> None:
    """Help text with [tables] and [default: ...] reaches the reader whole (markup off)."""
    from typer.testing import CliRunner

    from testbed.cli import app

    train = CliRunner().invoke(app, ["train", "--help"], terminal_width=200).output
    assert "[default: 200,000]" in train
    evaluate = CliRunner().invoke(app, ["evaluate", "--help"], terminal_width=200).output
    assert "[runtime], [runtime.network] and [[faults]] tables" in evaluate


def test_version() -> None:
    from importlib.metadata import version

    from typer.testing import CliRunner

    from testbed.cli import app

    out = CliRunner().invoke(app, ["--version"])
    assert out.exit_code == 0 and out.output.strip() == f"testbed {version('robot-fault-testbed')}"
