"""``testbed break`` end to end on the planted vulnerability: the folder it writes, and
the schedule file a campaign can read back."""

from __future__ import annotations

import sqlite3
import tomllib
from pathlib import Path

from typer.testing import CliRunner

from faults.schedule import FaultSchedule, Outage
from testbed.cli import app

PLANTED = Path(__file__).with_name("planted.toml")
runner = CliRunner()


def test_break_writes_a_minimal_schedule_a_campaign_can_read(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = runner.invoke(app, ["break", str(PLANTED), "--out", str(out), "--compare-random"])
    assert result.exit_code == 0, result.stderr
    assert "minimal breaking schedule: outage robot 2" in result.stdout
    for name in ("history.csv", "worst.toml", "minimal.toml", "episode.json", "report.md"):
        assert (out / name).is_file(), name
    for figure in ("search_curve.png", "timeline.png"):
        assert (out / "figures" / figure).stat().st_size > 0
    assert (out / "random" / "history.csv").is_file()
    faults = FaultSchedule.model_validate(tomllib.loads((out / "minimal.toml").read_text()))
    (fault,) = faults.faults
    assert isinstance(fault, Outage) and fault.robots.ids == (2,)
    assert fault.start < 60 and fault.end > 50
    report = (out / "report.md").read_text()
    assert "Random search with the same 40 evaluations" in report
    assert "a local minimum" in report
    # rerun: everything is stored, so nothing is played again and the answer is the same
    before = (out / "minimal.toml").read_text(), _evaluations(out)
    (out / "minimal.toml").unlink()
    again = runner.invoke(app, ["break", str(PLANTED), "--out", str(out), "--compare-random"])
    assert again.exit_code == 0
    assert ((out / "minimal.toml").read_text(), _evaluations(out)) == before


def _evaluations(out: Path) -> int:
    with sqlite3.connect(out / "search.sqlite") as db:
        return int(db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0])


def test_errors_keep_the_toml_table_names(tmp_path: Path) -> None:
    (tmp_path / "b.toml").write_text("seeds = [0]\n")
    result = runner.invoke(app, ["break", str(tmp_path / "b.toml"), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "no [break] table" in result.stderr
