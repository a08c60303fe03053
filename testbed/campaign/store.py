"""The results store: one SQLite file per campaign folder, crash-safe and resumable.

Only the coordinating process writes (WAL mode). A cell's episode rows and its
``done`` status go in one transaction, so a campaign killed at any instant
(SIGKILL included) holds every finished cell completely and nothing of an
unfinished one; running it again runs only the missing cells.

Tables: ``meta`` (the campaign's resolved config, its hash and the store's
schema version), ``cells`` (a row per cell: key, pairing key, swept params,
policy, seed, status, its configuration as the addresses of its parts, and a
digest), ``parts`` (each distinct part of a configuration once: a scenario (or an
``[env]`` campaign's env table, testbed.campaign.envs), a
runtime, a fault schedule, a policy spec, by content address), ``episodes`` (a
row per episode under its cell's integer id: its root seed ``episode_seed``, which is
also the record's ``seed``, and every other field of the runtime's ``EpisodeRecord``),
and ``training`` (learned policies: checkpoint path, learning-curve path, summary).

Configurations are stored by parts because a campaign's cells share most of
theirs (a sweep varies one fault level at a time): each part is stored once,
and a cell names its parts. A cell's ``digest`` is the SHA-256 of its whole row
as it was written (configuration, swept params, pairing key, policy name, seed,
episodes), and every read of a cell's configuration checks it, so a store
edited by hand is refused instead of read.

Replaying. An episode's every random stream is split from its root seed by
``testbed.runtime.run_seeds``, so a cell's stored config, its policy and the
row's ``episode_seed`` re-run the episode exactly
(``testbed.campaign.replay.replay_episode``). Rows of different cells with
equal ``episode_seed`` played the same episode (common random numbers).

Schema versions: 2 added pairing keys and common random numbers; 3 stores
configurations by parts, with digests; 4 keys episode rows by their cell's integer id
and keeps their seed once (a third lighter, the same rows). A store of version 1 is
refused (its episodes were drawn differently) with a one-line message saying how to
regenerate it; one of version 2 or 3 with how to upgrade it (``upgrade_store``: the same
rows, rewritten, nothing recomputed).
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
from collections.abc import Iterable, Iterator
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from testbed.campaign.schema import CampaignError, Cell
from testbed.campaign.training import training_key
from testbed.runtime.record import EpisodeRecord, PlayedEpisode

if TYPE_CHECKING:
    import pandas as pd

STORE_NAME = "results.sqlite"
SCHEMA_VERSION = 4
UPGRADABLE = (2, 3)  # versions upgrade_store rewrites
TABLES = frozenset({"meta", "cells", "parts", "episodes", "training"})
CONFIG_PARTS = ("scenario", "runtime", "faults", "policy")
# an [env] campaign's cell holds its env's table (testbed.campaign.envs) in the scenario's
# place; the parts a cell names are listed in its config column, so both read back
ENV_CONFIG_PARTS = ("env", "runtime", "faults", "policy")


class StoreVersionError(CampaignError):
    """A store written by an older testbed: refused, with how to regenerate it."""


_RECORD_COLUMNS = [f.name for f in fields(EpisodeRecord)]
# an episode row holds every record field but ``seed``, which is its ``episode_seed``
_STORED_COLUMNS = [c for c in _RECORD_COLUMNS if c != "seed"]
# an episode as read: the cell's key, the episode, its seed (twice, as the record has it)
# and the record's other fields, in the order stores have always been read
_EPISODE_COLUMNS = "c.key AS cell, e.episode, e.episode_seed, e.episode_seed AS seed, " + ", ".join(
    f"e.{c}" for c in _STORED_COLUMNS
)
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


def cell_config(c: Cell) -> dict[str, Any]:
    """A cell's resolved config as stored: everything that decides its episodes but
    their number."""
    world = (
        {"env": c.env.table(roots=True)}
        if c.env is not None
        else {"scenario": c.scenario.model_dump(mode="json")}
    )
    return {
        **world,
        "runtime": c.runtime.model_dump(mode="json"),
        "faults": c.faults.model_dump(mode="json"),
        "policy": c.policy.model_dump(mode="json"),
        # the key of the policy it was evaluated with, as resolved then
        "training": training_key(c),
    }


def _canonical(value: Any) -> str:
    """The one JSON text of a value that addresses and digests are taken over."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def _address(body: str) -> str:
    """A part's content address: 128 bits of its SHA-256 (the cell digest covers the
    whole row with all 256)."""
    return hashlib.sha256(body.encode()).hexdigest()[:32]


def _split(config: dict[str, Any]) -> tuple[str, dict[str, str]]:
    """A configuration as stored: the cell's ``config`` column (each part's address and
    the training key) and the parts' bodies by address."""
    names = ENV_CONFIG_PARTS if "env" in config else CONFIG_PARTS
    bodies = {name: _canonical(config[name]) for name in names}
    column = {name: _address(body) for name, body in bodies.items()}
    if "training" in config:  # stores from before it was kept have none
        column["training"] = config["training"]
    return _canonical(column), {_address(b): b for b in bodies.values()}


def _digest(
    config: dict[str, Any], params: str, pair_key: str, policy: str, seed: int, episodes: int
) -> str:
    """The SHA-256 of a cell's row as written: what an edit of the store would change."""
    row = [config, json.loads(params), pair_key, policy, seed, episodes]
    return hashlib.sha256(_canonical(row).encode()).hexdigest()


_CELL_COLUMNS = "key, pair_key, params, policy, seed, episodes, status, config, digest"
_INSERT_CELL = f"INSERT OR IGNORE INTO cells ({_CELL_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)"
_INSERT_PART = "INSERT OR IGNORE INTO parts VALUES (?, ?)"


def _cell_rows(
    key: str,
    pair_key: str,
    params: str,
    policy: str,
    seed: int,
    episodes: int,
    status: str,
    config: dict[str, Any],
) -> tuple[tuple[Any, ...], dict[str, str]]:
    """A cell's ``cells`` row and the ``parts`` rows it names."""
    column, parts = _split(config)
    digest = _digest(config, params, pair_key, policy, seed, episodes)
    return (key, pair_key, params, policy, seed, episodes, status, column, digest), parts


def _new_cell_rows(c: Cell) -> tuple[tuple[Any, ...], dict[str, str]]:
    params = json.dumps(c.params, sort_keys=True)
    return _cell_rows(
        c.key, c.pair_key, params, c.policy.name, c.seed, c.episodes, "pending", cell_config(c)
    )


class StoredCell(NamedTuple):
    """A cell as its store holds it (its configuration checked against its digest)."""

    key: str
    pair_key: str
    params: dict[str, Any]
    policy: str
    seed: int
    episodes: int
    status: str
    config: dict[str, Any]


def fewer_episodes(path: Path, wanted: int, stored: int) -> CampaignError:
    """The refusal of a run asking fewer episodes per cell than the store holds."""
    return CampaignError(
        f"{path}: episodes = {wanted} is fewer than the {stored} stored per cell; --extend "
        "only adds episodes (use a new --out to run fewer)"
    )


def _insert_cells(
    db: sqlite3.Connection, rows: Iterable[tuple[tuple[Any, ...], dict[str, str]]]
) -> None:
    """Insert cells rows and the parts they name (inside the caller's transaction)."""
    for row, parts in rows:
        db.executemany(_INSERT_PART, parts.items())
        db.execute(_INSERT_CELL, row)


def _version(path: Path, row: tuple[Any, ...] | None) -> int:
    """A store's schema version from its meta row (none: version 1)."""
    if row is None:
        return 1
    try:
        return int(row[0])
    except (TypeError, ValueError):
        raise CampaignError(
            f"{path}: a damaged campaign store (schema_version {row[0]!r} is not a number)"
        ) from None


def _schema() -> str:
    record_columns = ", ".join(f"{c} {_column_type(c)}" for c in _STORED_COLUMNS)
    return f"""
        CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
        CREATE TABLE IF NOT EXISTS cells (
            id INTEGER PRIMARY KEY, key TEXT NOT NULL UNIQUE, pair_key TEXT NOT NULL,
            params TEXT NOT NULL,
            policy TEXT NOT NULL,
            seed INTEGER NOT NULL, episodes INTEGER NOT NULL, status TEXT NOT NULL,
            config TEXT NOT NULL, digest TEXT NOT NULL
        );
        CREATE TABLE IF NOT EXISTS parts (digest TEXT PRIMARY KEY, body TEXT NOT NULL)
            WITHOUT ROWID;
        CREATE TABLE IF NOT EXISTS episodes (
            cell INTEGER NOT NULL REFERENCES cells(id), episode INTEGER NOT NULL,
            episode_seed INTEGER NOT NULL, {record_columns},
            PRIMARY KEY (cell, episode)
        ) WITHOUT ROWID;
        CREATE TABLE IF NOT EXISTS training (
            key TEXT PRIMARY KEY, policy TEXT NOT NULL, kind TEXT NOT NULL,
            seed INTEGER NOT NULL, scenario TEXT NOT NULL, checkpoint TEXT NOT NULL,
            curve TEXT NOT NULL, summary TEXT NOT NULL
        );
        """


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
        self._cells_checked = False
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

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_contents(self) -> set[str]:
        """Refuse a damaged SQLite file (``PRAGMA quick_check``), another program's
        database (a fault search's store included) or a store missing tables, before
        anything reads or writes it; returns the file's table names."""
        try:
            verdict = self.db.execute("PRAGMA quick_check").fetchone()[0]
            tables = {
                r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type='table'")
            }
        except sqlite3.DatabaseError as err:
            raise CampaignError(f"{self.path}: a damaged SQLite file ({err})") from None
        if verdict != "ok":
            raise CampaignError(f"{self.path}: a damaged SQLite file (quick_check: {verdict})")
        if tables and "cells" not in tables:
            raise CampaignError(
                f"{self.path}: an SQLite database of something else (tables: "
                f"{', '.join(sorted(tables)[:5])}), not a campaign store"
            )
        return tables

    def _check_version(self, tables: set[str]) -> None:
        """Refuse a store of another schema version, or one missing tables; a new (empty)
        file is fine."""
        if "cells" not in tables:
            return
        row = None
        if "meta" in tables:
            row = self.db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        version = _version(self.path, row)
        if version in UPGRADABLE:
            raise StoreVersionError(
                f"{self.path}: results store of schema version {version}, this testbed reads "
                f"version {SCHEMA_VERSION}; upgrade it with `testbed campaign upgrade "
                f"{self.folder}` (the same rows, rewritten; nothing is recomputed)"
            )
        if version != SCHEMA_VERSION:
            raise StoreVersionError(
                f"{self.path}: results store of schema version {version}, this testbed "
                f"reads version {SCHEMA_VERSION} (episodes are now paired by common random "
                "numbers); regenerate it by running its campaign into a new --out folder "
                "(trained policies can be reused by copying its policies/ folder there)"
            )
        if missing := sorted(TABLES - tables):
            raise CampaignError(
                f"{self.path}: a damaged campaign store (no {', '.join(missing)} table)"
            )

    def _create(self) -> None:
        self.db.executescript(_schema())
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
            self._insert_cells(_new_cell_rows(c) for c in cells)  # streamed

    def _insert_cells(self, rows: Iterable[tuple[tuple[Any, ...], dict[str, str]]]) -> None:
        _insert_cells(self.db, rows)
        self._cells_checked = False  # new rows: the next read checks them

    def grow_cells(self, cells: Iterable[Cell]) -> int:
        """``--extend`` with a new episode count: each stored cell that differs from one of
        ``cells`` only in its number of episodes hands its episodes over to it (moved, one
        transaction per cell, never recomputed); the runner then computes only the
        missing ones. Fewer episodes than stored is refused, before anything moves.
        Returns the cells grown."""
        stored = {
            (config, seed): (key, episodes)
            for key, config, seed, episodes in self.db.execute(
                "SELECT key, config, seed, episodes FROM cells WHERE status = 'done'"
            )
        }
        moves = []
        for cell in cells:
            match = stored.get((_split(cell_config(cell))[0], cell.seed))
            if match is None or match[0] == cell.key:
                continue
            old_key, old_episodes = match
            if cell.episodes < old_episodes:
                raise fewer_episodes(self.path, cell.episodes, old_episodes)
            moves.append((cell, old_key))
        for cell, old_key in moves:
            with self.db:
                self.db.execute("BEGIN IMMEDIATE")
                self._insert_cells([_new_cell_rows(cell)])
                self.db.execute(
                    "UPDATE episodes SET cell = (SELECT id FROM cells WHERE key = ?) "
                    "WHERE cell = (SELECT id FROM cells WHERE key = ?)",
                    (cell.key, old_key),
                )
                self.db.execute("DELETE FROM cells WHERE key = ?", (old_key,))
        return len(moves)

    def stored_cells(self, key: str | None = None) -> Iterator[StoredCell]:
        """The stored cells (or the one ``key``), in the order they were registered, each
        configuration rebuilt from its parts and checked against the cell's digest."""
        parts = dict(self.db.execute("SELECT digest, body FROM parts"))
        where, args = ("WHERE key = ?", (key,)) if key is not None else ("", ())
        query = (
            "SELECT key, pair_key, params, policy, seed, episodes, status, config, digest "
            f"FROM cells {where} ORDER BY rowid"
        )
        for row in self.db.execute(query, args):
            yield self._checked(row, parts)

    def _checked(self, row: tuple[Any, ...], parts: dict[str, str]) -> StoredCell:
        key, pair_key, params, policy, seed, episodes, status, column, digest = row
        try:
            names = json.loads(column)
            held = ENV_CONFIG_PARTS if "env" in names else CONFIG_PARTS
            config: dict[str, Any] = {p: json.loads(parts[names[p]]) for p in held}
            if "training" in names:
                config["training"] = names["training"]
            ok = _digest(config, params, pair_key, policy, seed, episodes) == digest
        except (KeyError, TypeError, ValueError):
            ok = False
        if not ok:
            raise CampaignError(
                f"{self.path}: cell {key} does not match its digest (its configuration, swept "
                "params, policy, seed or episode count was edited); its results cannot be "
                "trusted: rerun the campaign into a new --out"
            )
        return StoredCell(key, pair_key, json.loads(params), policy, seed, episodes, status, config)

    def check_cells(self) -> None:
        """Check every cell against its digest (CampaignError naming the first that fails),
        once per open store: the CLI checks before it reads, and the frame readers do."""
        if self._cells_checked:
            return
        for _ in self.stored_cells():
            pass
        self._cells_checked = True

    def stored_cell(self, key: str) -> StoredCell:
        """One stored cell, checked (CampaignError when there is none)."""
        for cell in self.stored_cells(key):
            return cell
        raise CampaignError(f"{self.path}: no cell {key!r}")

    def episode_row(self, key: str, episode: int) -> dict[str, Any] | None:
        """Episode ``episode`` of cell ``key`` as stored, by column name (None: not stored)."""
        cur = self.db.execute(
            f"SELECT {_EPISODE_COLUMNS} FROM episodes e JOIN cells c ON e.cell = c.id "
            "WHERE c.key = ? AND e.episode = ?",
            (key, episode),
        )
        row = cur.fetchone()
        return None if row is None else dict(zip([d[0] for d in cur.description], row, strict=True))

    def done_episode_counts(self) -> set[int]:
        """The episode counts of the finished cells (one, unless a grow was interrupted)."""
        rows = self.db.execute("SELECT DISTINCT episodes FROM cells WHERE status = 'done'")
        return {int(n) for (n,) in rows}

    def policy_definitions(self) -> dict[str, dict[str, Any]]:
        """Each policy name of the store and the spec it names (one per name)."""
        return {c.policy: c.config["policy"] for c in self.stored_cells()}

    def pending_episodes(self) -> dict[str, int]:
        """Episodes already stored for each pending cell that has any (a cell being grown)."""
        rows = self.db.execute(
            "SELECT c.key, COUNT(*) FROM episodes e JOIN cells c ON e.cell = c.id "
            "WHERE c.status = 'pending' GROUP BY c.key"
        ).fetchall()
        return {str(k): int(n) for k, n in rows}

    def cell_listing(self) -> list[tuple[str, str, str]]:
        """Every cell's key, policy name and raw params JSON, in the order they were
        registered (``testbed replay``'s choice of cell reads them)."""
        rows = self.db.execute("SELECT key, policy, params FROM cells ORDER BY rowid")
        return [(str(k), str(p), str(params)) for k, p, params in rows]

    def episode_counts(self) -> dict[str, int]:
        """Episodes stored per cell (cells with none are absent)."""
        rows = self.db.execute(
            "SELECT c.key, COUNT(*) FROM episodes e JOIN cells c ON e.cell = c.id GROUP BY c.key"
        )
        return {str(k): int(n) for k, n in rows}

    def cell_keys(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT key FROM cells")}

    def done_keys(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT key FROM cells WHERE status = 'done'")}

    def write_cell(self, key: str, records: list[PlayedEpisode]) -> None:
        """Store one cell's episodes and mark it done, atomically; a repeat is ignored."""
        if bad := [e for e, seed, rec in records if rec.seed != seed]:
            raise ValueError(f"cell {key}: episodes {bad} hold a record of another seed")
        placeholders = ", ".join("?" for _ in range(3 + len(_STORED_COLUMNS)))
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            row = self.db.execute("SELECT id, status FROM cells WHERE key = ?", (key,)).fetchone()
            if row is None:
                raise KeyError(f"unknown cell {key}")
            cell, status = row
            if status == "done":
                return
            rows = [
                (cell, episode, seed, *(getattr(rec, c) for c in _STORED_COLUMNS))
                for episode, seed, rec in records
            ]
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

        self.check_cells()
        frame = pd.read_sql_query(
            f"SELECT {_EPISODE_COLUMNS}, c.policy, c.seed AS cell_seed, c.pair_key, c.params "
            "FROM episodes e JOIN cells c ON e.cell = c.id ORDER BY c.id, e.episode",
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


def upgrade_store(folder: str | Path) -> int | None:
    """Rewrite ``folder``'s store of an earlier schema version (:data:`UPGRADABLE`) as
    this one: the same meta, cells, episodes and training rows; a version 2 store's
    configurations split into their parts and digested, every episode row put under its
    cell's integer id with its seed once. The new store is written beside the old one and
    replaces it in one rename, so a crash leaves either the old store or the new one.
    Returns the number of cells (None: the store is of this version already)."""
    path = Path(folder) / STORE_NAME
    check_store_file(path, create=False)
    old = sqlite3.connect(path, isolation_level=None)
    try:
        row = old.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        version = _version(path, row)
        if version == SCHEMA_VERSION:
            return None
        if version not in UPGRADABLE:
            raise StoreVersionError(
                f"{path}: a store of schema version {version}: only versions "
                f"{' and '.join(map(str, UPGRADABLE))} can be upgraded; regenerate it by "
                "running its campaign into a new --out folder"
            )
        old.execute("PRAGMA wal_checkpoint(TRUNCATE)")  # its log holds nothing after this
        columns = {r[1] for r in old.execute("PRAGMA table_info(episodes)")}
        if "seed" in columns:
            other = old.execute("SELECT COUNT(*) FROM episodes WHERE seed IS NOT episode_seed")
            if n := other.fetchone()[0]:
                raise CampaignError(f"{path}: {n} episode rows hold a record of another seed")
        fresh = path.with_name(STORE_NAME + ".upgrade")
        fresh.unlink(missing_ok=True)
        new = sqlite3.connect(fresh, isolation_level=None)
        try:
            new.executescript(_schema())
            new.execute("BEGIN")
            meta = dict(old.execute("SELECT key, value FROM meta"))
            meta["schema_version"] = str(SCHEMA_VERSION)
            new.executemany("INSERT INTO meta VALUES (?, ?)", meta.items())
            _copy_cells(old, new, version)
            ids = dict(new.execute("SELECT key, id FROM cells"))
            names = ", ".join(["cell", "episode", "episode_seed", *_STORED_COLUMNS])
            marks = ", ".join("?" for _ in range(3 + len(_STORED_COLUMNS)))
            new.executemany(
                f"INSERT INTO episodes ({names}) VALUES ({marks})",
                ((ids[row[0]], *row[1:]) for row in old.execute(f"SELECT {names} FROM episodes")),
            )
            new.executemany(
                "INSERT INTO training VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                old.execute(
                    "SELECT key, policy, kind, seed, scenario, checkpoint, curve, summary "
                    "FROM training"
                ),
            )
            new.execute("COMMIT")
            counts = [
                (
                    db.execute("SELECT COUNT(*) FROM cells").fetchone(),
                    db.execute("SELECT COUNT(*) FROM episodes").fetchone(),
                )
                for db in (old, new)
            ]
            if counts[0] != counts[1]:  # pragma: no cover - a failed copy must not replace
                raise CampaignError(f"{path}: the upgrade lost rows ({counts}); store unchanged")
            new.execute("VACUUM")
        finally:
            new.close()
    except sqlite3.DatabaseError as err:
        raise CampaignError(f"{path}: a damaged SQLite file ({err})") from None
    finally:
        old.close()
    os.replace(fresh, path)
    for log in ("-wal", "-shm"):
        path.with_name(STORE_NAME + log).unlink(missing_ok=True)
    return int(counts[1][0][0])


def _copy_cells(old: sqlite3.Connection, new: sqlite3.Connection, version: int) -> None:
    """The cells (and parts) of a version-``version`` store into a new one, in order."""
    if version == 2:  # configurations inline: split into parts and digested now
        cells = old.execute(
            "SELECT key, pair_key, params, policy, seed, episodes, status, config "
            "FROM cells ORDER BY rowid"
        ).fetchall()
        for key, pair_key, params, policy, seed, episodes, status, config in cells:
            row = (key, pair_key, params, policy, seed, episodes, status, json.loads(config))
            _insert_cells(new, [_cell_rows(*row)])
        return
    new.executemany(_INSERT_PART, old.execute("SELECT digest, body FROM parts"))
    new.executemany(_INSERT_CELL, old.execute(f"SELECT {_CELL_COLUMNS} FROM cells ORDER BY rowid"))
