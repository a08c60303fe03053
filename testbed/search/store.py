"""A search folder's SQLite store: every evaluation and every trial, written as they end.

Evaluations are keyed by (schedule, first episode, last episode): a schedule already
played on those episodes is never played again, which is what lets shrinking and the
final check resume for free. Trials keep what the optimiser needs to be rebuilt exactly
(its parameters and their distributions) and the batch they were asked in; a batch is
stored in one transaction, so a killed search loses at most the batch in flight.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from testbed.campaign.folders import SEARCH_STORE_NAME as STORE_NAME
from testbed.campaign.schema import CampaignError
from testbed.campaign.store import check_store_file
from testbed.search.harm import EpisodeResult
from testbed.search.space import Event, Schedule, canonical

SCHEMA = 1

_TABLES = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS evaluations (
    schedule TEXT NOT NULL, first INTEGER NOT NULL, last INTEGER NOT NULL,
    outcomes TEXT NOT NULL, PRIMARY KEY (schedule, first, last));
CREATE TABLE IF NOT EXISTS trials (
    number INTEGER PRIMARY KEY, batch INTEGER NOT NULL, params TEXT NOT NULL,
    distributions TEXT NOT NULL, schedule TEXT NOT NULL, value REAL NOT NULL);
"""


def schedule_json(schedule: Schedule) -> str:
    """The store's key of a schedule: its events in the one order they are played in."""
    return json.dumps([e.model_dump(mode="json") for e in canonical(schedule)], sort_keys=True)


def schedule_from_json(text: str) -> Schedule:
    return tuple(Event.model_validate(e) for e in json.loads(text))


@dataclass(frozen=True)
class TrialRow:
    number: int
    batch: int
    params: dict[str, Any]
    distributions: dict[str, str]  # optuna's JSON form of each distribution
    schedule: Schedule
    value: float


class SearchStore:
    """The store of one search folder, bound to one break file's digest (``digests``: the
    current one first, then older forms of the same file's, which a store may hold)."""

    def __init__(self, folder: Path, digests: str | tuple[str, ...]) -> None:
        digests = (digests,) if isinstance(digests, str) else digests
        digest = digests[0]
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / STORE_NAME
        check_store_file(path, create=True, what="search store")
        self.db = sqlite3.connect(path)
        self.db.execute("PRAGMA journal_mode=WAL")
        try:
            self.db.executescript(_TABLES)
        except sqlite3.DatabaseError as err:
            raise CampaignError(f"{path}: unreadable ({err}); choose another --out") from None
        known = dict(self.db.execute("SELECT key, value FROM meta").fetchall())
        if known.get("digest", digest) not in digests:
            self.db.close()
            raise CampaignError(
                f"{folder}: holds a search of another break file (or other [break] settings); "
                "choose another --out"
            )
        with self.db:
            self.db.executemany(
                "INSERT OR REPLACE INTO meta VALUES (?, ?)",
                [("digest", digest), ("schema", str(SCHEMA))],
            )

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> SearchStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def holds_evaluations(path: Path) -> bool:
        """Whether the search store at ``path`` holds any evaluation (read-only; a file
        that is not a readable search store counts as holding something foreign)."""
        try:
            with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
                return bool(db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0])
        except sqlite3.Error:
            return True

    def evaluation(
        self, schedule: Schedule, episodes: tuple[int, int]
    ) -> list[EpisodeResult] | None:
        row = self.db.execute(
            "SELECT outcomes FROM evaluations WHERE schedule = ? AND first = ? AND last = ?",
            (schedule_json(schedule), *episodes),
        ).fetchone()
        return None if row is None else [EpisodeResult(**o) for o in json.loads(row[0])]

    def put_evaluations(
        self,
        rows: list[tuple[Schedule, tuple[int, int], list[EpisodeResult]]],
        trials: Sequence[TrialRow] = (),
    ) -> None:
        """Store evaluations (and the trials they answer) in one transaction."""
        with self.db:
            self.db.executemany(
                "INSERT OR REPLACE INTO evaluations VALUES (?, ?, ?, ?)",
                [
                    (schedule_json(s), lo, hi, json.dumps([asdict(o) for o in outcomes]))
                    for s, (lo, hi), outcomes in rows
                ],
            )
            self.db.executemany(
                "INSERT INTO trials VALUES (?, ?, ?, ?, ?, ?)",
                [
                    (
                        t.number,
                        t.batch,
                        json.dumps(t.params),
                        json.dumps(t.distributions),
                        schedule_json(t.schedule),
                        t.value,
                    )
                    for t in trials
                ],
            )

    def trials(self) -> list[TrialRow]:
        rows = self.db.execute(
            "SELECT number, batch, params, distributions, schedule, value "
            "FROM trials ORDER BY number"
        ).fetchall()
        return [
            TrialRow(n, b, json.loads(p), json.loads(d), schedule_from_json(s), v)
            for n, b, p, d, s, v in rows
        ]
