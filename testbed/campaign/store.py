"""The results store: one SQLite file per campaign folder, crash-safe and resumable.

Only the coordinating process writes (WAL mode). A cell's episode rows and its
``done`` status go in one transaction, so a campaign killed at any instant
(SIGKILL included) holds every finished cell completely and nothing of an
unfinished one; running it again runs only the missing cells.

Tables: ``meta`` (the campaign's resolved config, its hash and the store's
schema version), ``cells`` (a row per cell: key, pairing key, swept params,
policy, seed, status, resolved config), ``episodes`` (a row per episode: its
root seed ``episode_seed`` and every field of the runtime's ``EpisodeRecord``),
and ``training`` (learned policies: checkpoint path, learning-curve path,
summary).

Replaying. An episode's every random stream is split from its root seed by
``testbed.runtime.run_seeds``, so a cell's stored config, its policy and the
row's ``episode_seed`` re-run the episode exactly
(``testbed.campaign.replay.replay_episode``). Rows of different cells with
equal ``episode_seed`` played the same episode (common random numbers).

Schema versions: 2 added pairing keys and common random numbers; a store of
an older version is refused (its episodes were drawn differently) with a
one-line message saying how to regenerate it.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from testbed.campaign.spec import CampaignError, Cell, training_key
from testbed.runtime.record import EpisodeRecord

if TYPE_CHECKING:
    import pandas as pd

STORE_NAME = "results.sqlite"
SCHEMA_VERSION = 2


class StoreVersionError(CampaignError):
    """A store written by an older testbed: refused, with how to regenerate it."""


_RECORD_COLUMNS = [f.name for f in fields(EpisodeRecord)]
_SQL_TYPES = {"int": "INTEGER", "float": "REAL", "bool": "INTEGER"}


def _column_type(name: str) -> str:
    annotation = str(EpisodeRecord.__dataclass_fields__[name].type)
    for key, sql in _SQL_TYPES.items():
        if annotation.startswith(key):
            return sql
    return "REAL"


_SQLITE_HEADER = b"SQLite format 3\x00"


def check_store_file(path: Path, create: bool, what: str = "campaign store") -> None:
    """What can be said of a store file (a ``what``) before SQLite opens it: it is a file,
    and an SQLite one. A run (``create``) may start from no file or an empty one; a reader
    may not."""
    if not path.exists():
        if create:
            return
        raise CampaignError(f"{path.parent}: no {what} ({path.name}) here")
    if not path.is_file():
        raise CampaignError(f"{path}: not a file, so not a {what}")
    size = path.stat().st_size
    if size == 0:
        if create:
            return
        raise CampaignError(f"{path}: an empty file (0 bytes), not a {what}")
    with open(path, "rb") as handle:
        head = handle.read(len(_SQLITE_HEADER))
    if head != _SQLITE_HEADER:
        raise CampaignError(f"{path}: not an SQLite file, so not a {what}")


def _config_json(c: Cell) -> str:
    """A cell's resolved config as stored: everything that decides its episodes but
    their number."""
    return json.dumps(
        {
            "scenario": c.scenario.model_dump(mode="json"),
            "runtime": c.runtime.model_dump(mode="json"),
            "faults": c.faults.model_dump(mode="json"),
            "policy": c.policy.model_dump(mode="json"),
            # the key of the policy it was evaluated with, as resolved then
            "training": training_key(c),
        }
    )


_INSERT_CELL = "INSERT OR IGNORE INTO cells VALUES (?, ?, ?, ?, ?, ?, ?, ?)"


def _cell_row(c: Cell) -> tuple[Any, ...]:
    return (
        c.key,
        c.pair_key,
        json.dumps(c.params, sort_keys=True),
        c.policy.name,
        c.seed,
        c.episodes,
        "pending",
        _config_json(c),
    )


class Store:
    """A campaign's SQLite store."""

    def __init__(self, folder: str | Path, create: bool = True) -> None:
        """Open the store of ``folder``; with ``create``, make the folder and an empty store
        when there is none (a run), else refuse a folder without one (a reader)."""
        self.folder = Path(folder)
        self.path = self.folder / STORE_NAME
        check_store_file(self.path, create)
        if create:
            self.folder.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        try:
            self._check_version(self._check_contents())
        except CampaignError:
            self.db.close()
            raise
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self._create()

    @classmethod
    def open(cls, folder: str | Path) -> Store:
        """An existing campaign store (for reading); CampaignError in one line otherwise."""
        return cls(folder, create=False)

    def _check_contents(self) -> set[str]:
        """Refuse a damaged SQLite file (``PRAGMA quick_check``) or another program's
        database, before anything reads or writes it; returns the file's table names."""
        try:
            verdict = self.db.execute("PRAGMA quick_check").fetchone()[0]
            tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master")}
        except sqlite3.DatabaseError as err:
            raise CampaignError(f"{self.path}: a damaged SQLite file ({err})") from None
        if verdict != "ok":
            raise CampaignError(f"{self.path}: a damaged SQLite file (quick_check: {verdict})")
        if tables and not tables & {"cells", "meta"}:
            raise CampaignError(
                f"{self.path}: an SQLite database of something else (tables: "
                f"{', '.join(sorted(tables)[:5])}), not a campaign store"
            )
        return tables

    def _check_version(self, tables: set[str]) -> None:
        """Refuse a store of another schema version; a new (empty) file is fine."""
        if "cells" not in tables:
            return
        row = None
        if "meta" in tables:
            row = self.db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        version = int(row[0]) if row is not None else 1
        if version != SCHEMA_VERSION:
            raise StoreVersionError(
                f"{self.path}: results store of schema version {version}, this testbed "
                f"reads version {SCHEMA_VERSION} (episodes are now paired by common random "
                "numbers); regenerate it by running its campaign into a new --out folder "
                "(trained policies can be reused by copying its policies/ folder there)"
            )

    def _create(self) -> None:
        record_columns = ", ".join(f"{c} {_column_type(c)}" for c in _RECORD_COLUMNS)
        self.db.executescript(
            f"""
            CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
            CREATE TABLE IF NOT EXISTS cells (
                key TEXT PRIMARY KEY, pair_key TEXT NOT NULL, params TEXT NOT NULL,
                policy TEXT NOT NULL,
                seed INTEGER NOT NULL, episodes INTEGER NOT NULL, status TEXT NOT NULL,
                config TEXT NOT NULL
            );
            CREATE TABLE IF NOT EXISTS episodes (
                cell TEXT NOT NULL REFERENCES cells(key), episode INTEGER NOT NULL,
                episode_seed INTEGER NOT NULL, {record_columns},
                PRIMARY KEY (cell, episode)
            );
            CREATE TABLE IF NOT EXISTS training (
                key TEXT PRIMARY KEY, policy TEXT NOT NULL, kind TEXT NOT NULL,
                seed INTEGER NOT NULL, scenario TEXT NOT NULL, checkpoint TEXT NOT NULL,
                curve TEXT NOT NULL, summary TEXT NOT NULL
            );
            """
        )
        self.db.execute(
            "INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),)
        )

    def close(self) -> None:
        self.db.close()

    # -- meta ---------------------------------------------------------------------------------
    def get_meta(self, key: str) -> str | None:
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else str(row[0])

    def set_meta(self, values: dict[str, str]) -> None:
        with self.db:
            self.db.execute("BEGIN")
            self.db.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)", list(values.items()))

    # -- cells --------------------------------------------------------------------------------
    def register_cells(self, cells: Iterable[Cell]) -> None:
        """Add cells not yet known, as 'pending' (known cells keep their status)."""
        with self.db:
            self.db.execute("BEGIN")
            self.db.executemany(_INSERT_CELL, (_cell_row(c) for c in cells))  # streamed

    def grow_cells(self, cells: Iterable[Cell]) -> int:
        """``--extend`` with a new episode count: each stored cell that differs from one of
        ``cells`` only in its number of episodes hands its episodes over to it (moved, one
        transaction per cell, never recomputed); the runner then computes only the
        missing ones. Fewer episodes than stored is refused. Returns the cells grown."""
        stored = {
            (config, seed): (key, episodes)
            for key, config, seed, episodes in self.db.execute(
                "SELECT key, config, seed, episodes FROM cells WHERE status = 'done'"
            )
        }
        grown = 0
        for cell in cells:
            match = stored.get((_config_json(cell), cell.seed))
            if match is None or match[0] == cell.key:
                continue
            old_key, old_episodes = match
            if cell.episodes < old_episodes:
                raise CampaignError(
                    f"{self.path}: episodes = {cell.episodes} is fewer than the {old_episodes} "
                    "stored per cell; --extend only adds episodes (use a new --out to run fewer)"
                )
            with self.db:
                self.db.execute("BEGIN IMMEDIATE")
                self.db.execute(_INSERT_CELL, _cell_row(cell))
                self.db.execute("UPDATE episodes SET cell = ? WHERE cell = ?", (cell.key, old_key))
                self.db.execute("DELETE FROM cells WHERE key = ?", (old_key,))
            grown += 1
        return grown

    def pending_episodes(self) -> dict[str, int]:
        """Episodes already stored for each pending cell that has any (a cell being grown)."""
        rows = self.db.execute(
            "SELECT e.cell, COUNT(*) FROM episodes e JOIN cells c ON e.cell = c.key "
            "WHERE c.status = 'pending' GROUP BY e.cell"
        ).fetchall()
        return {str(k): int(n) for k, n in rows}

    def cell_keys(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT key FROM cells")}

    def done_keys(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT key FROM cells WHERE status = 'done'")}

    def write_cell(self, key: str, records: list[tuple[int, int, EpisodeRecord]]) -> None:
        """Store one cell's episodes and mark it done, atomically; a repeat is ignored."""
        placeholders = ", ".join("?" for _ in range(3 + len(_RECORD_COLUMNS)))
        rows = [
            (key, episode, seed, *(getattr(rec, c) for c in _RECORD_COLUMNS))
            for episode, seed, rec in records
        ]
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            status = self.db.execute("SELECT status FROM cells WHERE key = ?", (key,)).fetchone()
            if status is None:
                raise KeyError(f"unknown cell {key}")
            if status[0] == "done":
                return
            self.db.executemany(f"INSERT INTO episodes VALUES ({placeholders})", rows)
            self.db.execute("UPDATE cells SET status = 'done' WHERE key = ?", (key,))

    def counts(self) -> dict[str, int]:
        rows = self.db.execute("SELECT status, COUNT(*) FROM cells GROUP BY status").fetchall()
        out = {str(s): int(n) for s, n in rows}
        out["episodes"] = int(self.db.execute("SELECT COUNT(*) FROM episodes").fetchone()[0])
        return out

    # -- training -----------------------------------------------------------------------------
    def training_row(self, key: str) -> dict[str, Any] | None:
        cur = self.db.execute("SELECT * FROM training WHERE key = ?", (key,))
        row = cur.fetchone()
        if row is None:
            return None
        return dict(zip([d[0] for d in cur.description], row, strict=True))

    def write_training(self, row: dict[str, Any]) -> None:
        with self.db:
            self.db.execute("BEGIN")
            self.db.execute(
                "INSERT OR REPLACE INTO training VALUES (:key, :policy, :kind, :seed, :scenario, "
                ":checkpoint, :curve, :summary)",
                row,
            )

    # -- reading ------------------------------------------------------------------------------
    def episodes_frame(self) -> pd.DataFrame:
        """Every episode with its cell's policy, seed and swept params as columns."""
        import pandas as pd  # only the readers of a store's frames pay for pandas

        frame = pd.read_sql_query(
            "SELECT e.*, c.policy, c.seed AS cell_seed, c.pair_key, c.params "
            "FROM episodes e JOIN cells c ON e.cell = c.key ORDER BY c.rowid, e.episode",
            self.db,
        )
        if frame.empty:
            return frame
        params = pd.DataFrame([json.loads(p) for p in frame.pop("params")], index=frame.index)
        for column in ("completed",):
            frame[column] = frame[column].astype(bool)
        frame["censored"] = ~frame["completed"]
        return pd.concat([frame, params], axis=1)

    def training_frame(self) -> pd.DataFrame:
        import pandas as pd

        return pd.read_sql_query("SELECT * FROM training ORDER BY policy, seed", self.db)
