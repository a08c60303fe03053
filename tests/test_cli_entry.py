"""The CLI as a module."""

from __future__ import annotations

from pathlib import Path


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


def test_files_are_read_as_utf8_whatever_the_locale(tmp_path: Path) -> None:
    """TOML is UTF-8 by definition: a campaign file with non-ASCII text plans under an
    ASCII locale (C locale, neither coerced to UTF-8 nor in UTF-8 mode), where reading it
    with the locale's encoding raised UnicodeDecodeError."""
    import os
    import subprocess
    import sys

    file = tmp_path / "c.toml"
    file.write_text(
        'name = "c"\ndescription = "équipe à deux éclaireurs"\nseeds = [0]\nepisodes = 1\n'
        '[scenario]\npreset = "scouts"\n[sweep]\nteam = [3]\n'
        '[[policies]]\nname = "sharing_greedy"\nkind = "sharing_greedy"\n',
        encoding="utf-8",
    )
    env = {**os.environ, "LC_ALL": "C", "PYTHONCOERCECLOCALE": "0", "PYTHONUTF8": "0"}
    code = "from testbed.cli import app; app()"
    done = subprocess.run(
        [sys.executable, "-c", code, "campaign", "plan", str(file)],
        capture_output=True,
        text=True,
        env=env,
        encoding="utf-8",
    )
    assert done.returncode == 0, done.stderr
    assert "1 cells" in done.stdout


def test_piped_tables_print_whole(tmp_path: Path) -> None:
    """Piped, a table is not cut to 80 columns: ``testbed evaluate`` of a policy with a
    long name prints the name and every column header whole."""
    import subprocess
    import sys

    done = subprocess.run(
        [
            sys.executable, "-m", "testbed.cli", "evaluate", "sharing_greedy",
            "--scenario", "scouts", "--team", "3", "--episodes", "2", "--seeds", "1",
            "--horizon", "20", "--out", str(tmp_path / "ev"),
        ],
        capture_output=True,
        text=True,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "…" not in done.stdout
    assert "sharing_greedy" in done.stdout and "completion (restricted mean)" in done.stdout
