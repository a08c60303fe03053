"""What one asynchronous episode produced: a flat record, and an optional event trace."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from typing import Any, NamedTuple

from testbed.world.events import TraceEvent


@dataclass
class EpisodeRecord:
    """One episode's outcome. A censored episode has ``completion_time = None``."""

    seed: int
    completed: bool = False
    completion_time: float | None = None
    horizon: float = 0.0
    boxes_lifted: int = 0
    failed_lifts: int = 0
    collisions: int = 0
    decisions: int = 0
    messages_sent: int = 0
    messages_delivered: int = 0
    messages_dropped: int = 0
    messages_duplicated: int = 0
    mean_delivery_delay: float | None = None
    mean_age_at_use: float | None = None
    robot_downtime: float = 0.0
    team_return: float = 0.0

    @property
    def censored(self) -> bool:
        return not self.completed

    def as_row(self) -> dict[str, Any]:
        row = asdict(self)
        row["censored"] = self.censored
        return row


class PlayedEpisode(NamedTuple):
    """One played episode of a campaign cell: its index in the cell, its root seed, and
    its record (what a worker hands the store)."""

    episode: int
    seed: int
    record: EpisodeRecord


@dataclass
class Trace:
    """Every event of a run, in order: enough to replay and read it."""

    events: list[TraceEvent] = field(default_factory=list)

    def __call__(self, event: TraceEvent) -> None:
        self.events.append(event)

    def digest(self) -> str:
        """A hash of the whole trace, for determinism checks."""
        h = hashlib.sha256()
        for event in self.events:
            h.update(json.dumps(event, sort_keys=True, default=plain_json).encode())
        return h.hexdigest()


def plain_json(value: object) -> object:
    """``json.dumps``'s ``default`` for trace events and records: numpy values as lists."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"cannot serialise {type(value).__name__} in a trace")
