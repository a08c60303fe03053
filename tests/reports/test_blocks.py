"""The report document's layout: a table of contents whose anchors are the headings',
long tables shown in part with the rest collapsed (each row once), the whole table in
tables/, the configuration collapsed."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

from reports.document.blocks import (
    LONG_TABLE,
    SHOWN_ROWS,
    Report,
    TableBlock,
    anchor,
    write_document,
)


def test_a_long_table_shows_its_first_rows_and_collapses_the_rest(tmp_path: Path) -> None:
    frame = pd.DataFrame({"row": [f"r{i:02d}" for i in range(30)], "value": range(30)})
    short = pd.DataFrame({"row": [f"s{i:02d}" for i in range(LONG_TABLE)], "value": 0})
    report = Report(tmp_path)
    report.add("CE-DQN against DQN (paired)", TableBlock(frame, "long", "A long table."))
    report.add("Short one", TableBlock(short, "short", "A short table."))
    md = write_document(report, {"name": "t", "policies": []}).read_text()
    page = (tmp_path / "report.html").read_text()
    for text in (md, page):
        assert all(text.count(f"r{i:02d}") == 1 for i in range(30))  # each row once
        assert all(text.count(f"s{i:02d}") == 1 for i in range(LONG_TABLE))  # short: whole, open
    shown, rest = md.split("<details><summary>", 1)[0], md.split("<details><summary>", 1)[1]
    assert all(f"r{i:02d}" in shown for i in range(SHOWN_ROWS))
    assert all(f"r{i:02d}" in rest for i in range(SHOWN_ROWS, 30))
    assert f"{30 - SHOWN_ROWS} more rows" in md and "tables/long.csv" in md
    assert pd.read_csv(tmp_path / "tables" / "long.csv").equals(frame)  # the whole table


def test_the_table_of_contents_links_every_heading(tmp_path: Path) -> None:
    report = Report(tmp_path)
    titles = ["Campaign", "CE-DQN against DQN", "Completion time (per team × K)", "Replay"]
    for title in titles:
        report.add(title, "text")
    md = write_document(report, {"name": "t"}).read_text()
    page = (tmp_path / "report.html").read_text()
    links = re.findall(r"\]\(#([^)]+)\)", md)
    assert links == [anchor(t) for t in [*titles, "Configuration"]]
    ids = set(re.findall(r'<h2 id="([^"]+)"', page))
    assert set(links) == ids and len(ids) == len(titles) + 1
    assert anchor("CE-DQN against DQN") == "ce-dqn-against-dqn"  # GitHub's rule
    assert "<details><summary>The campaign as resolved</summary>" in md
