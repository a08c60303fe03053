"""``testbed break``'s errors (the run itself is tested end to end in test_planted.py;
the corpus of bad break files is in tests/cli/test_bad_input_corpus.py)."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from testbed.cli.main import app

runner = CliRunner()


def test_errors_keep_the_toml_table_names(tmp_path: Path) -> None:
    (tmp_path / "b.toml").write_text("seeds = [0]\n")
    result = runner.invoke(app, ["break", str(tmp_path / "b.toml"), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "no [break] table" in result.stderr
