"""Running a campaign: train what is missing, run the missing cells, store each cell atomically.

The coordinating process owns the store; workers (a process pool or Dask)
only compute cells and send back their records. Results are written one
cell per transaction as they arrive, so a killed run loses at most the cells
in flight and a rerun computes exactly those.
"""

from __future__ import annotations

import json
import shutil
import socket
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from testbed.campaign.envs import run_env_cell
from testbed.campaign.executors import Executor, Task, drive
from testbed.campaign.folders import check_folder, folder_lock
from testbed.campaign.keys import spec_hash
from testbed.campaign.policies import (
    build_policy,
    check_stored_checksum,
    dqn_phase_keys,
    train_policy,
    trained_on_disk,
)
from testbed.campaign.schema import CampaignError, CampaignSpec, Cell, PolicySpec
from testbed.campaign.store import STORE_NAME, Store, fewer_episodes
from testbed.campaign.sweep import check_distinct, iter_cells
from testbed.campaign.training import training_key
from testbed.runtime import Runtime
from testbed.runtime.record import PlayedEpisode
from testbed.world.perf import limit_threads
from testbed.world.protocol import Policy, PolicyError

# Policy kinds whose ``reset`` forgets every episode's state, so one object (one checkpoint
# read) serves all the episodes of a cell; an imported policy is built for every episode.
REUSABLE = ("random", "greedy", "sharing_greedy", "dqn", "dqn_shared", "cedqn")


class CellResult(NamedTuple):
    """What a worker returns for one cell: its key, the episodes it played, and episode
    0's world snapshots when the report's replay asked for them."""

    key: str
    episodes: list[PlayedEpisode]
    snapshots: list[dict[str, Any]] | None


def replay_every(cell: Cell) -> float:
    """How often the replay of a cell's episode 0 snapshots the world: once per control
    period (the report draws it)."""
    return cell.runtime.period


def run_cell(
    cell: Cell, checkpoint: str | None, replay: bool = False, first: int = 0
) -> CellResult:
    """Episodes ``first`` .. ``cell.episodes - 1`` of one cell; a pure function of the cell
    (workers call this). Each episode's seed depends on its index only, so a cell grown
    from ``first`` stored episodes holds what a whole run would.

    With ``replay``, episode 0 also returns world snapshots once per control
    period, for the report's replay figure.
    """
    limit_threads(1)
    if cell.env is not None:  # a foreign env's cell: no snapshots (no box world to draw)
        return CellResult(cell.key, run_env_cell(cell, first), None)
    records: list[PlayedEpisode] = []
    snapshots = None
    policy: Policy | None = None
    for episode in range(first, cell.episodes):
        every = replay_every(cell) if replay and episode == 0 else None
        try:
            if policy is None or cell.policy.kind not in REUSABLE:
                policy = build_policy(cell.policy, cell.scenario, checkpoint)
            runtime = episode_runtime(cell, checkpoint, episode, every, policy=policy)
        except ValueError as err:  # an outside policy this worker cannot import, load or build
            if cell.policy.kind not in ("import", "sb3") or isinstance(err, PolicyError):
                raise
            raise PolicyError(
                f"policies.{cell.policy.name} (cell {cell.key}, on worker host "
                f"{socket.gethostname()}): {err}"
            ) from None
        try:
            records.append(PlayedEpisode(episode, runtime.seed, runtime.run()))
        except PolicyError as err:  # the campaign's name for the policy, and where
            raise PolicyError(
                f"policies.{cell.policy.name} (cell {cell.key}, episode {episode}): {err}"
            ) from None
        if every:
            snapshots = runtime.snapshots
    return CellResult(cell.key, records, snapshots)


def episode_runtime(
    cell: Cell,
    checkpoint: str | None,
    episode: int,
    snapshot_every: float | None = None,
    trace: bool = False,
    policy: Policy | None = None,
) -> Runtime:
    """The runtime of episode ``episode`` of ``cell``, ready to run: its policy (a fresh
    one unless given; the runtime resets it), the episode's root seed (shared by every
    cell of the same pairing key). A foreign env's cell has no box runtime: refused."""
    if cell.env is not None:
        raise ValueError(f"cell {cell.key}: runs a foreign env, not the box world's runtime")
    config = cell.runtime.model_copy(update={"trace": True}) if trace else cell.runtime
    return Runtime(
        cell.scenario,
        policy if policy is not None else build_policy(cell.policy, cell.scenario, checkpoint),
        config,
        seed=cell.episode_seed(episode),
        faults=cell.faults if cell.faults.faults else None,
        snapshot_every=snapshot_every,
    )


@dataclass
class RunSummary:
    cells: int
    ran: int
    skipped: int
    episodes: int
    seconds: float
    # of ``seconds``: until the last policy the run needed was trained (cells whose
    # policy was ready ran meanwhile)
    training_seconds: float = 0.0
    # worker-seconds spent training and playing episodes, and the share of the workers'
    # time (workers x the span of the jobs) they spent waiting instead
    training_busy: float = 0.0
    episodes_busy: float = 0.0
    idle_share: float = 0.0

    @property
    def episodes_per_second(self) -> float:
        return self.episodes / self.seconds if self.seconds > 0 else 0.0


def check_run_folder(spec: CampaignSpec, out: Path, extend: bool) -> None:
    """Refuse a run of ``spec`` into ``out`` that the folder forbids, reading only, before
    anything is written there (its lock file included): another command's folder
    (:func:`check_folder`), and what the folder's store refuses (:func:`check_store`)."""
    check_folder(out, "campaign")
    path = out / STORE_NAME
    if not path.is_file() or path.stat().st_size == 0:  # a run makes (or fills) it
        return
    with Store.open(out) as store:
        check_store(spec, store, extend)


def check_store(
    spec: CampaignSpec, store: Store, extend: bool, planned: set[str] | None = None
) -> None:
    """Every refusal a campaign folder's store owes a run of ``spec`` (whose cell keys are
    ``planned``, computed when not given), from reads only; ``extend`` allows a different
    campaign, which may not run fewer episodes per cell than stored nor give a stored
    policy's name another definition. A trained policy the run would play must still be
    the one the store recorded (``check_stored_checksum``)."""
    known = store.get_meta("spec_hash")
    if known is None:  # a new store
        return
    _check_trained_policies(spec, store)
    if not extend:
        if known != spec_hash(spec):
            raise CampaignError(
                f"{store.folder}: holds results of a different campaign file; "
                "use --extend to add this one's cells, or choose another --out"
            )
        if planned is None:
            planned = set(check_distinct(c.key for c in iter_cells(spec)))
        stale = store.cell_keys() - planned
        if stale:
            raise CampaignError(
                f"{store.folder}: holds {len(stale)} cells this campaign file no longer "
                "produces (its resolved settings changed, e.g. a library default of training); "
                "run it into a new --out folder, or pass --extend to keep both"
            )
        return
    _check_no_fewer_episodes(spec, store)
    _check_policy_definitions(spec, store)


def _check_trained_policies(spec: CampaignSpec, store: Store) -> None:
    """Refuse a stored trained policy that a cell still to run would play when its
    checkpoint on disk is no longer the one recorded, or no longer loads (damaged):
    ``_trainings`` checks both again."""
    done = store.done_keys()
    needed: dict[str, Cell] = {}
    for c in iter_cells(spec):
        key = training_key(c)
        if c.key not in done and key is not None:
            needed.setdefault(key, c)
    for key in sorted(needed):
        row = store.training_row(key)
        if row is not None and (store.folder / row["checkpoint"]).exists():
            check_stored_checksum(row, store.folder)
            _check_reused(needed[key], store.folder / row["checkpoint"])


def _check_no_fewer_episodes(spec: CampaignSpec, store: Store) -> None:
    """Refuse ``spec`` when a stored finished cell is one of its own with more episodes:
    ``--extend`` only adds episodes (``Store.grow_cells`` moves a cell's episodes over)."""
    more = sorted(n for n in store.done_episode_counts() if n > spec.episodes)
    done = store.done_keys() if more else set()
    for episodes in more:
        longer = spec.model_copy(update={"episodes": episodes})
        if any(c.key in done for c in iter_cells(longer)):
            raise fewer_episodes(store.path, spec.episodes, episodes)


def _check_policy_definitions(spec: CampaignSpec, store: Store) -> None:
    """Refuse a policy of ``spec`` whose name the store's cells already give to another
    definition (compared as cell keys see them, ``PolicySpec.key_fields``): its episodes
    would be reported as that policy's."""
    stored = store.policy_definitions()
    for policy in spec.policies:
        if policy.name in stored and _definition(stored[policy.name]) != policy.key_fields():
            kind = stored[policy.name].get("kind")
            raise CampaignError(
                f"policies.{policy.name}: {store.folder} already holds a policy of that name "
                f"defined differently (there of kind {kind!r}, here {policy.kind!r}); rename "
                "it, or choose another --out"
            )


def _definition(dump: dict[str, Any]) -> dict[str, Any]:
    """A stored policy spec as its cell keys see it (as stored, when no longer valid)."""
    try:
        return PolicySpec.model_validate(dump).key_fields()
    except ValueError:  # pydantic's ValidationError, or a spec's own check
        return dump


def open_store(
    spec: CampaignSpec,
    out: Path,
    extend: bool,
    command: str | None = None,
    planned: set[str] | None = None,
) -> Store:
    """The campaign folder's store, after :func:`check_store`'s refusals (``planned``: the
    campaign's cell keys, when known); keeps the ``command`` that ran it, when given.

    The folder's first campaign stays its own (``name``, ``spec``, ``command``: what its
    report describes); a campaign added with ``extend`` is listed under ``extensions``
    (its name, description, spec hash and command), once per name: a grown version of
    the same file replaces its entry."""
    store = Store(out)
    try:
        check_store(spec, store, extend, planned)
    except CampaignError:
        store.close()
        raise
    known = store.get_meta("spec_hash")
    digest = spec_hash(spec)
    if known is not None and known != digest:
        extensions = json.loads(store.get_meta("extensions") or "[]")
        entry = {
            "name": spec.name,
            "description": spec.description,
            "spec_hash": digest,
            "command": command,
        }
        extensions = [e for e in extensions if e.get("name") != spec.name] + [entry]
        store.set_meta({"extensions": json.dumps(extensions)})
        return store
    meta = {
        "spec_hash": digest,
        "spec": json.dumps(spec.model_dump(mode="json")),
        "name": spec.name,
    }
    store.set_meta(meta | ({"command": command} if command else {}))
    return store


def run_campaign(
    spec: CampaignSpec,
    out: str | Path,
    executor: str | None = None,
    workers: int | None = None,
    address: str | None = None,
    extend: bool = False,
    on_progress: Callable[[int, int], None] | None = None,
    on_phase: Callable[[str, int], None] | None = None,
    command: str | None = None,
) -> RunSummary:
    """Run what is missing of ``spec`` into ``out``; returns what was done. ``command`` is
    the shell command that runs it (stored: the report prints it to regenerate the folder).

    A first run that fails on a user error (a policy that breaks the protocol, a bad
    executor) before anything was trained or stored removes the folder it made, so a
    refused run leaves nothing behind; any other folder is left as it was. What the folder
    itself refuses (:func:`check_run_folder`) is refused before its lock is taken: its
    files stay byte for byte as they were.
    """
    out = Path(out)
    check_run_folder(spec, out, extend)
    made = not out.exists()
    try:
        with folder_lock(out):
            return _run_campaign(
                spec, out, executor, workers, address, extend, on_progress, on_phase, command
            )
    except (CampaignError, PolicyError):
        if made and out.is_dir() and _holds_nothing(out):
            shutil.rmtree(out, ignore_errors=True)
        raise


def _holds_nothing(out: Path) -> bool:
    """True when ``out`` holds no stored cell, no trained policy and no replay."""
    if any((out / "policies").glob("*.safetensors")) or any((out / "replays").glob("*")):
        return False
    try:
        store = Store.open(out)
    except CampaignError:
        return not (out / STORE_NAME).exists()
    with store:
        counts = store.counts()
        trained = len(store.training_frame())
    return counts.get("done", 0) == 0 and trained == 0


def _run_campaign(
    spec: CampaignSpec,
    out: Path,
    executor: str | None,
    workers: int | None,
    address: str | None,
    extend: bool,
    on_progress: Callable[[int, int], None] | None,
    on_phase: Callable[[str, int], None] | None,
    command: str | None = None,
) -> RunSummary:
    start = time.perf_counter()

    # The plan is passed over, never held: each pass expands the cells again (cheap next
    # to running them), so the coordinator's memory does not grow with the campaign.
    def cells() -> Iterator[Cell]:
        return iter_cells(spec)

    planned = set(check_distinct(c.key for c in cells()))
    store = open_store(spec, out, extend, command, planned)
    try:
        if extend:
            grown = store.grow_cells(cells())
            if grown and on_phase:
                on_phase("grown", grown)
        store.register_cells(cells())
        done = store.done_keys()

        def todo() -> Iterator[Cell]:
            return (c for c in cells() if c.key not in done)

        n_todo = len(planned - done)
        stored = store.pending_episodes()
        where = Executor.choose(spec.executor, executor, workers, address, spec.policies, spec.env)
        checkpoints, missing = _trainings(todo(), out / "policies", store)
        if missing and on_phase:
            on_phase("training", len(missing))
        if on_phase:
            on_phase("episodes", sum(c.episodes - stored.get(c.key, 0) for c in todo()))
        jobs = CampaignJobs(todo, missing, checkpoints, out / "policies", stored, spec.seeds[0])
        episodes, trained_at = 0, 0.0
        busy = {"train": 0.0, "cell": 0.0}
        jobs_start = time.perf_counter()
        for tag, result, seconds in drive(jobs, where):
            busy[tag] += seconds
            if tag == "train":
                store.write_training(result)
                jobs.trained(result["key"], str(out / result["checkpoint"]))
                trained_at = time.perf_counter() - start
                if on_phase:
                    on_phase("trained", 1)
                continue
            key, records, snapshots = result
            if snapshots is not None:
                write_replay(out / "replays" / f"{key}.jsonl", snapshots)
            store.write_cell(key, records)
            episodes += len(records)
            if on_progress:
                on_progress(len(records), episodes)
        span = time.perf_counter() - jobs_start
        slots = (1 if where.kind == "serial" else where.workers) * span
        return RunSummary(
            len(planned),
            n_todo,
            len(planned) - n_todo,
            episodes,
            time.perf_counter() - start,
            trained_at,
            busy["train"],
            busy["cell"],
            max(0.0, 1.0 - sum(busy.values()) / slots) if slots > 0 else 0.0,
        )
    finally:
        store.close()


def _trainings(
    todo: Iterable[Cell], folder: Path, store: Store
) -> tuple[dict[str, str], list[Cell]]:
    """The distinct learned policies the pending cells need: those already trained (key ->
    checkpoint, recorded in the store) and one cell for each that must be trained."""
    needed: dict[str, Cell] = {}
    for cell in todo:
        key = training_key(cell)
        if key is not None and key not in needed:
            needed[key] = cell
    checkpoints: dict[str, str] = {}
    missing = []
    for key, cell in needed.items():
        known = store.training_row(key)
        row = known or trained_on_disk(cell, folder)
        if row is not None and (folder.parent / row["checkpoint"]).exists():
            if known is not None:
                check_stored_checksum(known, folder.parent)
            _check_reused(cell, folder.parent / row["checkpoint"])
            store.write_training(row)
            checkpoints[key] = str(folder.parent / row["checkpoint"])
        else:
            missing.append(cell)
    return checkpoints, missing


def _check_reused(cell: Cell, checkpoint: Path) -> None:
    """Refuse in one line a trained policy's checkpoint that its cells could not load (its
    files damaged or replaced since it was trained), before any job starts, rather than
    in a worker."""
    from policies.checkpoint_files import check

    try:
        check(str(checkpoint), cell.scenario)
    except ValueError as err:
        raise CampaignError(f"policies.{cell.policy.name}: {err}") from None


class CampaignJobs:
    """A campaign's jobs as a dependency graph: a cell runs once the policy it plays is
    trained, a warm start trains once the DQN phase it starts from is (``dqn_phase_keys``),
    and nothing else waits. Trainings are handed out first (the long jobs), then every cell
    that is ready, so no worker sits idle while one policy still trains.

    Cells are not held: a pass over ``cells()`` hands out the ready ones (a set of the keys
    handed out remembers them), and a new pass starts when a training has made more cells
    ready, so the coordinator's memory stays flat however many cells the campaign has.
    """

    def __init__(
        self,
        cells: Callable[[], Iterator[Cell]],
        missing: list[Cell],
        checkpoints: dict[str, str],
        folder: Path,
        stored: dict[str, int],
        first_seed: int,
    ) -> None:
        self.cells, self.folder, self.stored, self.first_seed = cells, folder, stored, first_seed
        self.checkpoints = checkpoints
        keys = {training_key(c) for c in missing}
        # a training waits for the DQN phase it warm-starts from, when this run trains it
        self.waiting = {
            training_key(c) or "": (c, {k for k in dqn_phase_keys(c) if k in keys}) for c in missing
        }
        self.untrained = set(keys) - {None}
        self.handed: set[str] = set()  # cell keys handed out
        self._pass: Iterator[Cell] | None = None
        self._stale = True  # more cells may be ready than the current pass has seen

    def trained(self, key: str, checkpoint: str) -> None:
        """The policy ``key`` is trained: its cells, and trainings that wait for it, may run."""
        self.checkpoints[key] = checkpoint
        self.untrained.discard(key)
        for _, needs in self.waiting.values():
            needs.discard(key)
        self._stale = True

    def take(self) -> Task | None:
        """A job that can run now, or None when none can (until a job ends)."""
        for key, (cell, needs) in list(self.waiting.items()):
            if not needs:
                del self.waiting[key]
                return Task("train", train_policy, (cell, self.folder))
        while True:
            if self._pass is None:
                if not self._stale:
                    return None
                self._pass, self._stale = self.cells(), False
            for cell in self._pass:
                if cell.key in self.handed:
                    continue
                policy = training_key(cell)
                if policy is not None and policy not in self.checkpoints:
                    continue
                self.handed.add(cell.key)
                # run_cell snapshots episode 0 only, if it runs it
                job = (cell, self.checkpoints.get(policy or ""), cell.seed == self.first_seed)
                return Task("cell", run_cell, (*job, self.stored.get(cell.key, 0)))
            self._pass = None

    def unfinished(self) -> bool:
        return bool(self.waiting or self.untrained)


def write_replay(path: Path, snapshots: list[dict[str, Any]]) -> None:
    """Write snapshots as JSON Lines atomically (a rename), so a kill leaves no half file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(json.dumps(s) + "\n" for s in snapshots), encoding="utf-8")
    tmp.replace(path)
