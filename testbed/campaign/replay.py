"""Re-running one stored episode exactly, from a campaign folder alone.

A cell's row holds its resolved config (scenario, runtime, faults, policy) and
each episode row its root seed; learned policies are found through the
``training`` table, whose paths are relative to the campaign folder (so a
copied folder replays with its own checkpoints). Everything random in an
episode is split from the root seed, so the replayed record equals the
stored one, and a trace can be asked for.
"""

from __future__ import annotations

import json
from pathlib import Path

from faults.schedule import FaultSchedule
from testbed.campaign.runner import episode_runtime
from testbed.campaign.spec import CampaignError, Cell, PolicySpec, training_key
from testbed.campaign.store import Store
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.kernel import Runtime
from testbed.runtime.record import EpisodeRecord, Trace
from testbed.scenario import Scenario


def stored_cell(store: Store, key: str) -> tuple[Cell, str | None]:
    """The cell ``key`` of a store, rebuilt from its stored config, and the training key
    of the policy it was evaluated with (as stored: library defaults may have changed)."""
    row = store.db.execute(
        "SELECT pair_key, params, seed, episodes, config FROM cells WHERE key = ?", (key,)
    ).fetchone()
    if row is None:
        raise CampaignError(f"{store.path}: no cell {key!r}")
    pair, params, seed, episodes, config = row
    parts = json.loads(config)
    cell = Cell(
        key=key,
        pair_key=pair,
        params=json.loads(params),
        scenario=Scenario.model_validate(parts["scenario"]),
        runtime=RuntimeConfig.model_validate(parts["runtime"]),
        faults=FaultSchedule.model_validate(parts["faults"]),
        policy=PolicySpec.model_validate(parts["policy"]),
        seed=int(seed),
        episodes=int(episodes),
    )
    # stores from before the training key was recorded: resolve it with today's defaults
    return cell, parts["training"] if "training" in parts else training_key(cell)


def replay_episode(
    folder: str | Path, key: str, episode: int, trace: bool = False
) -> tuple[EpisodeRecord, Trace | None]:
    """Run episode ``episode`` of cell ``key`` again; returns its record (and trace)."""
    runtime, record = replay_runtime(folder, key, episode, trace)
    return record, runtime.trace


def replay_runtime(
    folder: str | Path,
    key: str,
    episode: int,
    trace: bool = False,
    snapshot_every: float | None = None,
) -> tuple[Runtime, EpisodeRecord]:
    """Run episode ``episode`` of cell ``key`` again; returns the runtime that ran it (its
    ``trace`` and ``snapshots`` of the world every ``snapshot_every`` time units) and its
    record."""
    folder = Path(folder)
    store = Store.open(folder)
    try:
        cell, train = stored_cell(store, key)
        row = store.db.execute(
            "SELECT episode_seed FROM episodes WHERE cell = ? AND episode = ?", (key, episode)
        ).fetchone()
        if row is None:
            raise CampaignError(f"{store.path}: cell {key!r} has no stored episode {episode}")
        checkpoint = _checkpoint(store, cell, train, folder)
    finally:
        store.close()
    if int(row[0]) != cell.episode_seed(episode):
        raise CampaignError(
            f"{folder}: episode {episode} of cell {key!r} was stored with another seed"
        )
    runtime = episode_runtime(cell, checkpoint, episode, snapshot_every, trace=trace)
    return runtime, runtime.run()


def _checkpoint(store: Store, cell: Cell, train: str | None, folder: Path) -> str | None:
    if train is None:
        return None
    row = store.training_row(train)
    if row is None:
        raise CampaignError(f"{store.path}: no trained policy {train!r} for cell {cell.key!r}")
    return str(folder / row["checkpoint"])  # stored relative to the campaign folder
