"""A campaign store vouches for what it holds: each cell's row carries a digest, every read
of a configuration checks it, a replayed episode must reproduce its stored record, and a
store of version 2 or 3 upgrades to the same rows.

Edited stores are refused as the bad-input contract says: exit 2, one ``error:`` line
naming what is wrong, no traceback, nothing written.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from testbed.campaign.schema import CampaignError
from testbed.campaign.store import STORE_NAME, Store, upgrade_store
from testbed.cli.main import app

runner = CliRunner()


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small stored evaluation: two greedy cells' worth of episodes."""
    out = tmp_path_factory.mktemp("store") / "ev"
    argv = ["evaluate", "greedy", "--team", "4", "--task-size", "4", "--horizon", "80"]
    result = runner.invoke(
        app, [*argv, "--episodes", "3", "--executor", "serial", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture
def folder(made: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "ev"
    shutil.copytree(made, copy)
    return copy


def _sql(folder: Path, *statements: str) -> None:
    db = sqlite3.connect(folder / STORE_NAME)
    for statement in statements:
        db.execute(statement)
    db.commit()
    db.close()


def _first_cell(folder: Path) -> str:
    with Store.open(folder) as store:
        return next(store.stored_cells()).key


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _refused(argv: list[str], folder: Path, *words: str) -> None:
    before = _snapshot(folder)
    result = runner.invoke(app, argv)
    assert isinstance(result.exception, SystemExit), f"traceback: {result.exception!r}"
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1, (result.exit_code, lines)
    assert lines[0].startswith("error:"), lines
    for word in words:
        assert word in lines[0], lines
    assert _snapshot(folder) == before, "the command wrote or changed files"


READERS: list[Callable[[Path], list[str]]] = [
    lambda f: ["report", str(f)],
    lambda f: ["campaign", "status", str(f)],
    lambda f: ["campaign", "export", str(f), "--out", str(f.parent / "out.csv")],
    lambda f: ["replay", str(f), "--episode", "0", "--out", str(f.parent / "r.gif")],
]
EDITS: dict[str, Callable[[Path], None]] = {
    "a fault part": lambda f: _sql(
        f,
        'UPDATE parts SET body = \'{"faults":[{"kind":"sensor_dropout","p":0.5}]}\' '
        "WHERE body = '{\"faults\":[]}'",
    ),
    "a runtime part": lambda f: _sql(
        f, "UPDATE parts SET body = replace(body, '\"jitter\":0.05', '\"jitter\":0.5')"
    ),
    "a scenario part": lambda f: _sql(
        f, "UPDATE parts SET body = replace(body, '\"task_size\":4', '\"task_size\":5')"
    ),
    "the swept params": lambda f: _sql(f, "UPDATE cells SET params = '{\"team\": 3}'"),
    "the episode count": lambda f: _sql(f, "UPDATE cells SET episodes = episodes + 1"),
    "the policy's name": lambda f: _sql(f, "UPDATE cells SET policy = 'other'"),
}


@pytest.mark.parametrize("edit", list(EDITS), ids=list(EDITS))
@pytest.mark.parametrize(
    "reader", range(len(READERS)), ids=["report", "status", "export", "replay"]
)
def test_an_edited_cell_is_refused_by_every_reader(folder: Path, edit: str, reader: int) -> None:
    EDITS[edit](folder)
    _refused(READERS[reader](folder), folder, "does not match its digest")


def test_the_edits_change_what_the_digest_covers(folder: Path) -> None:
    """Each edit above does change the store (a no-op edit would pass the test above for
    nothing): after it, some cell's columns or parts differ."""

    def contents(f: Path) -> tuple[list[tuple[object, ...]], list[tuple[object, ...]]]:
        db = sqlite3.connect(f / STORE_NAME)
        try:
            cells = db.execute("SELECT * FROM cells ORDER BY key").fetchall()
            return cells, db.execute("SELECT * FROM parts ORDER BY digest").fetchall()
        finally:
            db.close()

    for name, edit in EDITS.items():
        copy = folder.parent / f"copy-{len(name)}-{name[:5].strip()}"
        shutil.copytree(folder, copy)
        edit(copy)
        assert contents(copy) != contents(folder), name
        with Store.open(copy) as store, pytest.raises(CampaignError, match="digest"):
            list(store.stored_cells())


def test_replay_refuses_an_episode_that_does_not_reproduce_its_record(folder: Path) -> None:
    key = _first_cell(folder)
    _sql(
        folder,
        "UPDATE episodes SET boxes_lifted = boxes_lifted + 1 WHERE episode = 0 AND cell = "
        f"(SELECT id FROM cells WHERE key = '{key}')",
    )
    argv = ["replay", str(folder), "--episode", "0", "--out", str(folder.parent / "r.gif")]
    _refused(argv, folder, "does not reproduce its stored record", "boxes_lifted")


def test_replay_of_the_untouched_store_reproduces_it(folder: Path) -> None:
    out = folder.parent / "r.gif"
    result = runner.invoke(app, ["replay", str(folder), "--episode", "0", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.is_file()


@pytest.mark.parametrize(
    ("damage", "words"),
    [
        ("DROP TABLE training", ("no training table",)),
        ("DROP TABLE parts", ("no parts table",)),
        ("UPDATE meta SET value = 'three' WHERE key = 'schema_version'", ("'three'",)),
    ],
    ids=["no training table", "no parts table", "schema version not a number"],
)
def test_a_damaged_store_is_refused(folder: Path, damage: str, words: tuple[str, ...]) -> None:
    _sql(folder, damage)
    for reader in READERS[:3]:
        _refused(reader(folder), folder, *words)


def test_a_fault_search_store_is_not_a_campaign_store(folder: Path, tmp_path: Path) -> None:
    """A search store copied in as results.sqlite (it has a meta table too) is refused, and
    no campaign table is created inside it."""
    search = tmp_path / "search"
    search.mkdir()
    db = sqlite3.connect(search / STORE_NAME)
    db.executescript(
        "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);"
        "CREATE TABLE trials (number INTEGER PRIMARY KEY, value REAL NOT NULL);"
    )
    db.close()
    for reader in READERS[:3]:
        _refused(reader(search), search, "not a campaign store")


# -- earlier versions -------------------------------------------------------------------------
def _as_version_3(folder: Path) -> None:
    """Rewrite a store as version 3 wrote it: cells without an integer id, episode rows
    under their cell's key with the record's seed beside ``episode_seed``."""
    db = sqlite3.connect(folder / STORE_NAME)
    columns = [r[1] for r in db.execute("PRAGMA table_info(episodes)")][3:]
    cell_columns = [r[1] for r in db.execute("PRAGMA table_info(cells)")][1:]
    typed = ", ".join(f"{c} {'REAL' if c in REAL else 'INTEGER'}" for c in columns)
    db.executescript(
        f"""
        CREATE TABLE cells3 (key TEXT PRIMARY KEY, pair_key TEXT NOT NULL, params TEXT NOT
            NULL, policy TEXT NOT NULL, seed INTEGER NOT NULL, episodes INTEGER NOT NULL,
            status TEXT NOT NULL, config TEXT NOT NULL, digest TEXT NOT NULL);
        INSERT INTO cells3 SELECT {", ".join(cell_columns)} FROM cells ORDER BY id;
        CREATE TABLE episodes3 (cell TEXT NOT NULL, episode INTEGER NOT NULL, episode_seed
            INTEGER NOT NULL, seed INTEGER, {typed}, PRIMARY KEY (cell, episode)) WITHOUT ROWID;
        INSERT INTO episodes3 SELECT c.key, e.episode, e.episode_seed, e.episode_seed,
            {", ".join(f"e.{c}" for c in columns)} FROM episodes e JOIN cells c ON e.cell = c.id;
        DROP TABLE episodes; DROP TABLE cells;
        ALTER TABLE cells3 RENAME TO cells; ALTER TABLE episodes3 RENAME TO episodes;
        UPDATE meta SET value = '3' WHERE key = 'schema_version';
        """
    )
    db.commit()
    db.close()


REAL = {"completion_time", "horizon", "mean_delivery_delay", "mean_age_at_use"}
REAL |= {"robot_downtime", "team_return"}


def _as_version_2(folder: Path) -> None:
    """Rewrite a store as version 2 wrote it: version 3's episodes, each cell's whole
    configuration inline in its row, no parts table, no digests."""
    with Store.open(folder) as store:
        cells = list(store.stored_cells())
    _as_version_3(folder)
    _sql(
        folder,
        "ALTER TABLE cells RENAME TO cells3",
        "CREATE TABLE cells (key TEXT PRIMARY KEY, pair_key TEXT NOT NULL, params TEXT NOT "
        "NULL, policy TEXT NOT NULL, seed INTEGER NOT NULL, episodes INTEGER NOT NULL, status "
        "TEXT NOT NULL, config TEXT NOT NULL)",
        "DROP TABLE parts",
        "UPDATE meta SET value = '2' WHERE key = 'schema_version'",
    )
    db = sqlite3.connect(folder / STORE_NAME)
    db.executemany(
        "INSERT INTO cells VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        [
            (
                c.key,
                c.pair_key,
                json.dumps(c.params),
                c.policy,
                c.seed,
                c.episodes,
                c.status,
                json.dumps(c.config),
            )
            for c in cells
        ],
    )
    db.execute("DROP TABLE cells3")
    db.commit()
    db.close()


def test_a_version_2_store_is_refused_with_how_to_upgrade_it(folder: Path) -> None:
    _as_version_2(folder)
    _refused(["campaign", "status", str(folder)], folder, "testbed campaign upgrade")


@pytest.mark.parametrize("version", [2, 3])
def test_upgrading_an_earlier_store_keeps_every_row(folder: Path, version: int) -> None:
    with Store.open(folder) as store:
        cells = list(store.stored_cells())
        episodes = store.episodes_frame()
        training = store.training_frame()
        meta = dict(store.db.execute("SELECT key, value FROM meta"))
    size = (folder / STORE_NAME).stat().st_size
    (_as_version_2 if version == 2 else _as_version_3)(folder)
    with pytest.raises(CampaignError, match=f"schema version {version}.*campaign upgrade"):
        Store.open(folder)
    assert upgrade_store(folder) == len(cells)
    assert not (folder / f"{STORE_NAME}-wal").exists()
    with Store.open(folder) as store:
        assert list(store.stored_cells()) == cells
        assert store.episodes_frame().equals(episodes)
        assert store.training_frame().equals(training)
        assert dict(store.db.execute("SELECT key, value FROM meta")) == meta
    assert upgrade_store(folder) is None  # already current: nothing to do
    assert (folder / STORE_NAME).stat().st_size <= size  # rewritten compactly


def test_an_upgrade_refuses_episodes_whose_record_has_another_seed(folder: Path) -> None:
    _as_version_3(folder)
    _sql(folder, "UPDATE episodes SET seed = seed + 1 WHERE episode = 0")
    before = _snapshot(folder)
    with pytest.raises(CampaignError, match="record of another seed"):
        upgrade_store(folder)
    assert _snapshot(folder) == before
