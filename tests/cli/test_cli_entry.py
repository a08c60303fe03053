"""The CLI as a module."""

from __future__ import annotations

from pathlib import Path

import pytest


def test_python_m_lists_every_command() -> None:
    """``python -m testbed.cli.main --help`` lists what ``testbed --help`` does, train included
    (it was defined after the ``__main__`` guard, so ``-m`` ran before it existed)."""
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "testbed.cli.main", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for command in ("train", "evaluate", "scenarios", "campaign", "break"):
        assert f" {command} " in out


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
    code = "from testbed.cli.main import app; app()"
    done = subprocess.run(
        [sys.executable, "-c", code, "campaign", "plan", str(file)],
        capture_output=True,
        text=True,
        env=env,
        encoding="utf-8",
    )
    assert done.returncode == 0, done.stderr
    assert "1 cells" in done.stdout


def _on_a_terminal(argv: list[str], env: dict[str, str], stderr_too: bool) -> tuple[int, str]:
    """``python -m testbed.cli.main argv`` with stdout (and stderr, ``stderr_too``; else a
    pipe) on a pseudo-terminal: its exit code and what the terminal received, without
    escape sequences."""
    import os
    import pty
    import re
    import subprocess
    import sys

    master, slave = pty.openpty()
    child = subprocess.Popen(
        [sys.executable, "-m", "testbed.cli.main", *argv],
        stdin=subprocess.DEVNULL,
        stdout=slave,
        stderr=slave if stderr_too else subprocess.PIPE,
        env=env,
    )
    os.close(slave)
    chunks = []
    while True:
        try:
            chunk = os.read(master, 1 << 16)
        except OSError:  # EIO: the child closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(master)
    piped = child.stderr.read() if child.stderr is not None else b""
    code = child.wait(timeout=120)
    text = (b"".join(chunks) + piped).decode("utf-8", "replace").replace("\r", "")
    return code, re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text)


@pytest.mark.parametrize(
    "setting",
    [{"TERM": "dumb"}, {"NO_COLOR": "1"}, {"COLUMNS": "5"}, {"COLUMNS": "0"}, {"PIPE": "1"}],
    ids=["TERM=dumb", "NO_COLOR=1", "COLUMNS=5", "COLUMNS=0", "stderr piped"],
)
def test_terminal_settings_never_silence_the_output(
    setting: dict[str, str], stored: Path, tmp_path: Path
) -> None:
    """On a terminal whatever its settings (``COLUMNS=0`` made rich print nothing: exit 2
    and no error line, an empty ``campaign status``; ``COLUMNS=5`` cut every line in
    five-letter pieces), the error is one line and ``campaign status`` its summary."""
    import os

    env = {**os.environ, **setting}
    stderr_too = env.pop("PIPE", None) is None
    code, text = _on_a_terminal(["campaign", "plan", str(tmp_path / "no.toml")], env, stderr_too)
    assert code == 2 and text.strip().splitlines() == [
        f"error: {tmp_path / 'no.toml'}: no such file"
    ]
    code, text = _on_a_terminal(["campaign", "status", str(stored)], env, stderr_too)
    assert code == 0, text
    assert "cells: 1 done, 0 pending; episodes: 1" in text and "greedy" in text, text


@pytest.fixture(scope="module")
def stored(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from typer.testing import CliRunner

    from testbed.cli.main import app

    out = tmp_path_factory.mktemp("terminal") / "ev"
    argv = ["evaluate", "greedy", "--task-size", "4", "--horizon", "60", "--episodes", "1"]
    result = CliRunner().invoke(app, [*argv, "--executor", "serial", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out
