"""Each committed results folder holds exactly the cells its campaign files expand to (its
own and those it was extended with).

Cell keys hash the resolved settings and training configs, so a new field, default or
serialisation that changes them silently orphans stored results: a rerun would then
recompute everything, and the report would mix old and new cells. This checks every
committed store against its campaign file under the code as it is.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from testbed.campaign.load import load_campaign
from testbed.campaign.sweep import expand

ROOT = Path(__file__).parents[2]
STORES = sorted((ROOT / "docs" / "results").glob("*/results.sqlite"))
# folders whose campaign file has moved on and whose results are to be regenerated
AWAITING_REGENERATION: dict[str, str] = {}


def _read(db: Path, query: str) -> list[tuple[str, ...]]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return con.execute(query).fetchall()
    finally:
        con.close()


def _stored(db: Path) -> tuple[list[str], set[str]]:
    """The names of the folder's campaigns (its own first) and its stored cell keys."""
    meta = dict(_read(db, "SELECT key, value FROM meta"))
    keys = {k for (k,) in _read(db, "SELECT key FROM cells")}
    extensions = json.loads(meta.get("extensions", "[]"))
    return [meta["name"], *(e["name"] for e in extensions)], keys


@pytest.mark.parametrize("db", STORES, ids=[p.parent.name for p in STORES])
def test_store_matches_its_campaign_file(db: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if db.parent.name in AWAITING_REGENERATION:
        pytest.skip(AWAITING_REGENERATION[db.parent.name])
    monkeypatch.chdir(ROOT)
    names, stored = _stored(db)
    expanded = {
        c.key
        for name in names
        for c in expand(load_campaign(ROOT / "campaigns" / f"{name}.toml", import_targets=False))
    }
    assert stored - expanded == set(), f"{len(stored - expanded)} stored cells no longer expand"
    assert expanded - stored == set(), f"{len(expanded - stored)} cells of the file not stored"


@pytest.mark.parametrize("db", STORES, ids=[p.parent.name for p in STORES])
def test_stored_commands_regenerate_the_folder_from_the_repository(db: Path) -> None:
    """The run commands a store keeps (its report prints them to regenerate it) name the
    repository's campaign files and the folder itself, not where the run happened."""
    meta = dict(_read(db, "SELECT key, value FROM meta"))
    folder = db.parent.relative_to(ROOT).as_posix()
    commands = [meta.get("command")]
    commands += [e.get("command") for e in json.loads(meta.get("extensions", "[]"))]
    for command in filter(None, commands):
        words = command.split()
        campaign = words[words.index("run") + 1]
        assert (ROOT / campaign).is_file() and campaign.startswith("campaigns/"), command
        assert words[words.index("--out") + 1] == folder, command
