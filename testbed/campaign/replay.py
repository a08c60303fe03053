"""Re-running one stored episode exactly, from a campaign folder alone.

A cell's row holds its resolved config (scenario, runtime, faults, policy) and
each episode row its root seed; learned policies are found through the
``training`` table, whose paths are relative to the campaign folder (so a
copied folder replays with its own checkpoints). A trained checkpoint that is not
in the folder (results folders commit no checkpoints) is taken from the policy zoo
when the zoo ships the very weights, by the SHA-256 the store recorded. Everything
random in an episode is split from the root seed, so the replayed record equals the
stored one (checked: a record that does not reproduce is refused, naming the field),
and a trace can be asked for.

A foreign env's cell (``[env]``) is replayed by :func:`replay_episode` (its runner
built again, the episode re-run from its seed and checked against the stored record
the same way); it has no runtime to hand out, so :func:`replay_runtime`, whose
snapshots and trace draw the box world, refuses it in one line.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from faults.schedule import FaultSchedule
from policies import zoo
from testbed.campaign.envs import env_runner, env_setting, play_env_episode
from testbed.campaign.imports import looked_for
from testbed.campaign.policies import build_policy, check_stored_checksum
from testbed.campaign.run import episode_runtime, replay_every
from testbed.campaign.schema import CampaignError, Cell, PolicySpec
from testbed.campaign.store import Store
from testbed.campaign.training import training_key
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.kernel import Runtime
from testbed.runtime.record import EpisodeRecord, Trace
from testbed.world.protocol import Policy
from testbed.world.scenario import Scenario


def stored_cell(store: Store, key: str) -> tuple[Cell, str | None]:
    """The cell ``key`` of a store, rebuilt from its stored config, and the training key
    of the policy it was evaluated with (as stored: library defaults may have changed)."""
    stored = store.stored_cell(key)
    parts = stored.config
    runtime = RuntimeConfig.model_validate(parts["runtime"])
    env = env_setting(parts["env"], runtime) if "env" in parts else None
    cell = Cell(
        key=key,
        pair_key=stored.pair_key,
        params=stored.params,
        scenario=Scenario() if env else Scenario.model_validate(parts["scenario"]),
        runtime=runtime,
        faults=FaultSchedule.model_validate(parts["faults"]),
        policy=PolicySpec.model_validate(parts["policy"]),
        seed=stored.seed,
        episodes=stored.episodes,
        env=env,
    )
    # stores from before the training key was recorded: resolve it with today's defaults
    return cell, parts["training"] if "training" in parts else training_key(cell)


def replay_episode(
    folder: str | Path, key: str, episode: int, trace: bool = False
) -> tuple[EpisodeRecord, Trace | None]:
    """Run episode ``episode`` of cell ``key`` again; returns its record (and trace; none
    for a foreign env's cell), refusing one that does not reproduce its stored record."""
    folder = Path(folder)
    cell, checkpoint, stored = _stored(folder, key, episode)
    if cell.env is not None:
        return _replay_env(folder, cell, episode, stored), None
    runtime, record = _rerun(folder, cell, checkpoint, episode, stored, trace, None)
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
    cell, checkpoint, stored = _stored(folder, key, episode)
    return _rerun(folder, cell, checkpoint, episode, stored, trace, snapshot_every)


def run_replay(folder: str | Path, key: str) -> Runtime:
    """The replay a campaign run writes for the report (``run_cell``'s: episode 0 with a
    snapshot every ``replay_every(cell)``), made again from the store and checked."""
    folder = Path(folder)
    cell, checkpoint, stored = _stored(folder, key, 0)
    runtime, _ = _rerun(folder, cell, checkpoint, 0, stored, False, replay_every(cell))
    return runtime


def _stored(folder: Path, key: str, episode: int) -> tuple[Cell, str | None, dict[str, Any]]:
    """Cell ``key``, its checkpoint and its stored episode ``episode`` (whose seed must be
    the cell's own), read in one pass over the store, or a one-line CampaignError."""
    with Store.open(folder) as store:
        cell, train = stored_cell(store, key)
        stored = store.episode_row(key, episode)
        if stored is None:
            raise CampaignError(f"{store.path}: cell {key!r} has no stored episode {episode}")
        checkpoint = _checkpoint(store, cell, train, folder)
    cell = _model_found(cell, folder)
    if int(stored["episode_seed"]) != cell.episode_seed(episode):
        raise CampaignError(
            f"{folder}: episode {episode} of cell {key!r} was stored with another seed"
        )
    return cell, checkpoint, stored


def _model_found(cell: Cell, folder: Path) -> Cell:
    """``cell`` with its SB3 model where it lies now: at its stored path, or else (a store
    made on another machine or clone) the file of the same SHA-256 under the results
    ``folder``, the model's name first; a one-line CampaignError when there is none."""
    policy = cell.policy
    if policy.path is None or policy.model_sha256 is None or Path(policy.path).is_file():
        return cell
    from policies.checkpoint_files import sha256

    stored = Path(policy.path)
    candidates = [folder / stored.name, *sorted(folder.rglob("*.zip"))]
    for candidate in candidates:
        if candidate.is_file() and sha256(candidate) == policy.model_sha256:
            found = policy.model_copy(update={"path": str(candidate)})
            return replace(cell, policy=found)
    raise CampaignError(
        f"{folder}: cell {cell.key!r}: policies.{policy.name}.path: {stored} is gone, and no "
        f".zip under {folder} has its SHA-256 {policy.model_sha256[:12]}..."
    )


def _check_reproduced(
    folder: Path, key: str, episode: int, record: EpisodeRecord, stored: Mapping[str, Any]
) -> None:
    if differences := record_differences(asdict(record), stored):
        raise CampaignError(
            f"{folder}: episode {episode} of cell {key!r} does not reproduce its stored "
            f"record ({differences[0]}): the store was edited, or the code or the policy's "
            "files changed since it was written"
        )


def _replay_env(folder: Path, cell: Cell, episode: int, stored: Mapping[str, Any]) -> EpisodeRecord:
    """Episode ``episode`` of a foreign env's cell again, on a runner of its own."""
    assert cell.env is not None
    try:
        runner = env_runner(cell.env, cell.policy)
    except ValueError as err:
        raise CampaignError(f"{folder}: cell {cell.key!r}: {err}") from None
    try:
        record = play_env_episode(runner, cell, episode)
    finally:
        runner.close()
    _check_reproduced(folder, cell.key, episode, record, stored)
    return record


def _rerun(
    folder: Path,
    cell: Cell,
    checkpoint: str | None,
    episode: int,
    stored: Mapping[str, Any],
    trace: bool,
    snapshot_every: float | None,
) -> tuple[Runtime, EpisodeRecord]:
    """A box-world episode run again on the runtime, checked against its stored record."""
    if cell.env is not None:
        raise CampaignError(
            f"{folder}: cell {cell.key!r} runs the foreign env {cell.env.spec.label!r}: "
            "rendering needs the box world (its record replays with replay_episode)"
        )
    policy = _outside_policy(cell, folder) if cell.policy.kind in ("import", "sb3") else None
    runtime = episode_runtime(cell, checkpoint, episode, snapshot_every, trace, policy)
    record = runtime.run()
    _check_reproduced(folder, cell.key, episode, record, stored)
    return runtime, record


def record_differences(record: dict[str, Any], stored: Mapping[str, Any]) -> list[str]:
    """Each field of a replayed record that is not the stored one: NaN and NULL are both
    missing, booleans are stored as 0 or 1, and numbers agree to a relative 1e-9 (SQLite
    keeps float64, so a reproduced episode agrees exactly; the slack only absorbs
    summation order)."""
    out = []
    for name, value in record.items():
        if name not in stored:
            out.append(f"{name}: no such column in the store, replayed {value!r}")
            continue
        was = stored[name]
        if _missing(value) or _missing(was):
            same = _missing(value) and _missing(was)
        elif isinstance(value, bool):
            same = was in (0, 1) and bool(was) == value
        else:
            same = math.isclose(was, value, rel_tol=1e-9, abs_tol=1e-12)
        if not same:
            out.append(f"{name}: stored {was!r}, replayed {value!r}")
    return out


def _outside_policy(cell: Cell, folder: Path) -> Policy:
    """An imported (or SB3) policy built again as the cell stored it: an imported module
    from its stored ``import_root`` (the folder it was found in when the campaign was
    loaded), so a replay from any working directory imports the same file; when that
    fails, a one-line CampaignError naming the module and where it was looked for."""
    try:
        return build_policy(cell.policy, cell.scenario, None)
    except ValueError as err:
        where = ""
        if cell.policy.kind == "import":
            where = looked_for(cell.policy.target or "", cell.policy.import_root)
        raise CampaignError(
            f"{folder}: cell {cell.key!r}: policies.{cell.policy.name}.{err}{where}"
        ) from None


def _missing(value: object) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _checkpoint(store: Store, cell: Cell, train: str | None, folder: Path) -> str | None:
    if train is None:
        return None
    row = store.training_row(train)
    if row is None:
        raise CampaignError(f"{store.path}: no trained policy {train!r} for cell {cell.key!r}")
    check_stored_checksum(row, folder)
    path = folder / row["checkpoint"]  # stored relative to the campaign folder
    if not path.exists():  # not committed: the zoo may ship these very weights
        sha = json.loads(row["summary"]).get("weights_sha256")
        held = [e for e in zoo.entries().values() if sha is not None and e.sha256 == sha]
        if held:
            return str(held[0].path)
    return str(path)
