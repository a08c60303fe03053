"""Each committed campaign folder's report regenerates, from the folder alone, to the tables
it holds: byte for byte, every ``tables/*.csv``, and the same learning-curve sentences
(their numbers come from every episode's return). The store (schema 3, configurations by
parts) and the light learning curves (8 significant digits, gzip, links between folders)
are what the tables were computed from, so this is the check that lightening the results
changed no number. The small folder runs by default, the others with ``-m slow``."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from reports.document.report import write_report

ROOT = Path(__file__).parents[2]
RESULTS = ROOT / "docs" / "results"
FOLDERS = sorted(p.parent for p in RESULTS.glob("*/results.sqlite"))
QUICK = {"cedqn-warm-lr", "cedqn-warm"}  # seconds (learning sentences in the second)


@pytest.mark.parametrize(
    "folder",
    [
        pytest.param(f, id=f.name, marks=() if f.name in QUICK else pytest.mark.slow)
        for f in FOLDERS
    ],
)
def test_the_report_regenerates_the_committed_tables(folder: Path, tmp_path: Path) -> None:
    copy = tmp_path / folder.name
    # the store, the curves (links followed: a copy holds the files) and nothing generated
    shutil.copytree(
        folder, copy, ignore=shutil.ignore_patterns("tables", "report.*", "*-wal", "*-shm")
    )
    write_report(copy)
    committed = sorted(p.name for p in (folder / "tables").glob("*.csv"))
    regenerated = sorted(p.name for p in (copy / "tables").glob("*.csv"))
    assert regenerated == committed
    differ = [
        name
        for name in committed
        if (copy / "tables" / name).read_bytes() != (folder / "tables" / name).read_bytes()
    ]
    assert not differ, f"{folder.name}: tables that differ from the committed ones: {differ}"
    learning = _section((folder / "report.md").read_text(), "Learning curves")
    assert _section((copy / "report.md").read_text(), "Learning curves") == learning


def _section(markdown: str, title: str) -> str:
    """The text of one ``## title`` section of a report."""
    _, _, rest = markdown.partition(f"\n## {title}\n")
    return rest.split("\n## ", 1)[0]
