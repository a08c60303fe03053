"""Running a campaign: train what is missing, run the missing cells, store each cell atomically.

The coordinating process owns the store; workers (a process pool or Dask)
only compute cells and send back their records. Results are written one
cell per transaction as they arrive, so a killed run loses at most the cells
in flight and a rerun computes exactly those.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import shutil
import signal
import socket
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import get_all_start_methods, get_context
from pathlib import Path
from typing import Any, NamedTuple, Protocol

from testbed.campaign.envs import env_code, run_env_cell
from testbed.campaign.folders import check_folder
from testbed.campaign.imports import user_code
from testbed.campaign.keys import spec_hash
from testbed.campaign.policies import (
    build_policy,
    check_stored_checksum,
    dqn_phase_keys,
    train_policy,
    trained_on_disk,
)
from testbed.campaign.spec import (
    CampaignError,
    CampaignSpec,
    Cell,
    ExecutorSpec,
    PolicySpec,
    check_distinct,
    iter_cells,
    training_key,
)
from testbed.campaign.store import STORE_NAME, Store, fewer_episodes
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


class Task(NamedTuple):
    """A job for a worker: what it is (``train``, ``cell`` or ``job``), the function it
    runs and that function's arguments."""

    tag: str
    fn: Callable[..., Any]
    args: tuple[Any, ...]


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
    store = Store.open(out)
    try:
        check_store(spec, store, extend)
    finally:
        store.close()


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


@contextmanager
def folder_lock(out: Path) -> Iterator[None]:
    """Hold ``out/.lock`` (an advisory ``fcntl`` lock) while a campaign runs into ``out``:
    a second run into the same folder stops at once, naming the holder, instead of
    computing everything a second time. The lock dies with its process (a crash or a
    kill never leaves the folder locked)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / ".lock"
    with open(path, "a+", encoding="utf-8") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            raise CampaignError(
                f"{out}: a campaign is already running into this folder ({holder}); "
                "wait for it, or choose another --out"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()}")
        handle.flush()
        try:
            yield
        finally:
            handle.seek(0)
            handle.truncate()
            fcntl.flock(handle, fcntl.LOCK_UN)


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
    try:
        counts = store.counts()
        trained = len(store.training_frame())
    finally:
        store.close()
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


@dataclass(frozen=True)
class Executor:
    """Where jobs run: ``kind`` serial, process or dask, with ``workers`` processes (a local
    pool or cluster) or the Dask scheduler at ``address``, waited for ``timeout`` seconds."""

    kind: str
    workers: int
    address: str | None
    timeout: float
    # the user's own modules (files or package folders) a Dask cluster's workers need
    uploads: tuple[Path, ...] = ()

    @classmethod
    def choose(
        cls,
        given: ExecutorSpec,
        kind: str | None,
        workers: int | None,
        address: str | None,
        policies: Sequence[PolicySpec] = (),
        env: Mapping[str, Any] | None = None,
    ) -> Executor:
        """The file's executor with the command line's choices over it (workers default to
        the file's, else every core); ``policies``' imported modules and the ``env``
        table's factory and success predicate that are the user's own code are shipped to
        Dask workers."""
        code = [(p.target or "", p.import_root) for p in policies if p.kind == "import"]
        code += [(target, root) for _, target, root in env_code(env or {})]
        found = (user_code(target, root) for target, root in code)
        uploads = tuple(dict.fromkeys(path for path in found if path is not None))
        return cls(
            kind or given.kind,
            workers or given.workers or os.cpu_count() or 1,
            address or given.address,
            given.worker_timeout,
            uploads,
        )


Jobs = Iterable[tuple[Any, ...]]
RunJobs = Callable[[Callable[..., Any], Jobs], Iterator[Any]]

# Jobs submitted ahead per worker. Only this many are in flight at once, and a finished
# job's future is dropped once its result is handed over, so the coordinator's memory
# stays flat however many cells a campaign has (bench/coordinator.py measures it).
IN_FLIGHT_PER_WORKER = 4


def in_flight(workers: int) -> int:
    """How many jobs a run keeps submitted at once on ``workers`` workers."""
    return IN_FLIGHT_PER_WORKER * max(1, workers)


class ReadyJobs(Protocol):
    """Jobs handed out as they become ready (:class:`CampaignJobs`, :class:`_Listed`)."""

    def take(self) -> Task | None:
        """A job that can run now, or None when none can until a running job ends."""

    def unfinished(self) -> bool:
        """Whether jobs remain that never became ready (a bug once nothing runs)."""


class _Listed:
    """``fn(*job)`` for each job of an iterable, all ready at once, drawn lazily."""

    def __init__(self, fn: Callable[..., Any], jobs: Jobs) -> None:
        self.fn, self.jobs = fn, iter(jobs)

    def take(self) -> Task | None:
        job = next(self.jobs, None)
        return None if job is None else Task("job", self.fn, tuple(job))

    def unfinished(self) -> bool:
        return False


def _timed(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    """``fn(*args)`` and the seconds it took, where it ran (a worker's busy time)."""
    start = time.perf_counter()
    result = fn(*args)
    return result, time.perf_counter() - start


def map_jobs(fn: Callable[..., Any], jobs: Jobs, where: Executor) -> Iterator[Any]:
    """``fn(*job)`` for every job on the chosen executor, yielded as each completes (any
    order). ``jobs`` may be a generator: it is drawn as the window allows
    (:func:`in_flight`), and no pool starts when it is empty."""
    for _, result, _ in drive(_Listed(fn, jobs), where):
        yield result


def drive(jobs: ReadyJobs, where: Executor) -> Iterator[tuple[str, Any, float]]:
    """Run ``jobs`` on the chosen executor as they become ready: ``(tag, result, seconds
    busy)`` for each, as each ends. The caller's handling of a result (a training
    stored) may make more jobs ready; they are taken once it has. No pool starts when no
    job is ready at first."""
    first = jobs.take()
    if first is None:
        _check_finished(jobs)
        return
    with _driver(where) as run:
        yield from run(_Prefixed(first, jobs))


class _Prefixed:
    """``jobs`` with one job already taken put back in front."""

    def __init__(self, first: Task, jobs: ReadyJobs) -> None:
        self.first: Task | None = first
        self.jobs = jobs

    def take(self) -> Task | None:
        if self.first is not None:
            job, self.first = self.first, None
            return job
        return self.jobs.take()

    def unfinished(self) -> bool:
        return self.jobs.unfinished()


Drive = Callable[[ReadyJobs], Iterator[tuple[str, Any, float]]]


@contextmanager
def job_runner(where: Executor) -> Iterator[RunJobs]:
    """A ``run(fn, jobs)`` that maps jobs like :func:`map_jobs` on one pool or cluster kept
    for the whole block: for callers that submit many small batches (a search)."""
    with _driver(where) as run:
        yield lambda fn, jobs: (result for _, result, _ in run(_Listed(fn, jobs)))


@contextmanager
def _driver(where: Executor) -> Iterator[Drive]:
    """The executor's loop over ready jobs: at most :func:`in_flight` submitted at once,
    refilled after each result is handed over, on one pool or cluster for the block."""
    if where.kind == "serial":
        yield _drive_serial
    elif where.kind == "process":
        pool = ProcessPoolExecutor(
            max_workers=where.workers, mp_context=_worker_context(), initializer=_worker_signals
        )

        def run(jobs: ReadyJobs) -> Iterator[tuple[str, Any, float]]:
            running: dict[Any, str] = {}

            def fill() -> None:
                while len(running) < in_flight(where.workers):
                    job = jobs.take()
                    if job is None:
                        return
                    tag, fn, args = job
                    running[pool.submit(_timed, fn, *args)] = tag

            try:
                fill()
                while running:
                    done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                    for future in done:
                        tag = running.pop(future)
                        result, seconds = future.result()
                        yield tag, result, seconds
                        fill()
            except BaseException:  # interrupted, or the caller stopped: stop now, not later
                _stop_pool(pool)
                raise
            _check_finished(jobs)

        try:
            yield run
        except BaseException:
            _stop_pool(pool)
            raise
        pool.shutdown(wait=True)
    elif where.kind == "dask":
        with _dask_client(where) as client:
            yield lambda jobs: _drive_dask(client, jobs)
    else:
        raise CampaignError(f"executor: kind must be serial, process or dask, got {where.kind!r}")


def _drive_serial(jobs: ReadyJobs) -> Iterator[tuple[str, Any, float]]:
    while (job := jobs.take()) is not None:
        tag, fn, args = job
        result, seconds = _timed(fn, *args)
        yield tag, result, seconds
    _check_finished(jobs)


def _check_finished(jobs: ReadyJobs) -> None:
    if jobs.unfinished():
        raise RuntimeError("jobs wait on jobs that never run (a dependency cycle)")


def _worker_signals() -> None:
    """Pool workers leave Ctrl-C to the coordinator (it reaches the whole process group),
    which stops them itself: no worker tracebacks, one line from the coordinator."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and terminate the workers running the rest, at once
    (``shutdown(wait=True)`` would let every queued job run to its end first)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5.0)


def _worker_context(preload: Sequence[str] = ()) -> Any:
    """Workers forked from a clean server that has already imported the runner and
    warmed up (:mod:`testbed.campaign.preload`: the policy modules and the compiled kernels).

    Forking the coordinator itself is unsafe (it may hold threads: progress bars,
    BLAS pools); spawning re-imports numpy, pandas and the testbed in every worker.
    A forkserver with the runner (and ``preload``) preloaded pays that import once per
    coordinator; the process pool and a local Dask cluster share it.
    """
    try:
        context = get_context("forkserver")
    except ValueError:  # no forkserver on this platform (Windows)
        return get_context("spawn")
    context.set_forkserver_preload(
        ["testbed.campaign.runner", "testbed.campaign.preload", *preload]
    )
    return context


def start_worker_server(preload: Sequence[str] = ()) -> None:
    """Start the workers' forkserver now, importing ``preload`` besides the runner and its
    warm-up; without this it starts on a run's first worker, with that run's imports.

    One server serves a whole coordinator process, and what it imported at its start is
    what every worker forked from it holds. A coordinator that will use both a process
    pool and a local Dask cluster passes ``("distributed",)``: otherwise, if the pool
    starts the server, each Dask worker imports ``distributed`` itself (about a second
    per worker, per cluster). Returns once the server has imported everything (it forks
    one empty process to know), so its cost falls here and not in the next run. No-op
    without a forkserver (Windows) or once it runs.
    """
    context = _worker_context(preload)
    if context.get_start_method() == "forkserver":
        process = context.Process(target=_nothing)
        process.start()
        process.join()


def _nothing() -> None:
    """The empty job :func:`start_worker_server` waits on."""


# A local cluster's housekeeping, made quieter than Dask's defaults. On a campaign's
# cells the workers and the scheduler (in the coordinator) spent about 5 CPU-seconds per
# 13 s of cells on it, taken from the cells on 2 cores: the statistical profiler samples
# every thread's stack every 10 ms, the event-loop health tick runs every 20 ms, the
# system and memory monitors every 0.5 s and 0.1 s. Without the profiler and with the
# others at 1-2 s it is about 1.6 (docs/benchmarks.md, "Campaign executors"); the memory
# limit is then enforced within a second instead of a tenth.
LOCAL_CLUSTER_CONFIG: dict[str, object] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


@contextmanager
def _local_cluster_context() -> Iterator[None]:
    """Dask settings for a local cluster (:data:`LOCAL_CLUSTER_CONFIG`), and its workers
    forked from the same forkserver as the process pool's (:func:`_worker_context`), not
    spawned: Dask's default spawns each worker, which then imports the testbed, seconds
    per cluster that the pool does not pay. Dask's own first call sets its preload list;
    ours replaces it before the server starts (a server already running, e.g. the
    pool's, keeps its own, which holds the runner: :func:`start_worker_server`)."""
    import dask
    from distributed.utils import get_mp_context

    forked = "forkserver" in get_all_start_methods()
    settings = dict(LOCAL_CLUSTER_CONFIG)
    if forked:
        settings["distributed.worker.multiprocessing-method"] = "forkserver"
    with dask.config.set(settings):
        if forked:
            get_mp_context()  # Dask's first call sets its own preload list ...
            _worker_context(preload=("distributed",))  # ... which this replaces
        yield


@contextmanager
def _dask_client(where: Executor) -> Iterator[Any]:
    """A client of the Dask cluster at ``address`` (or of a local one), with a worker.

    A scheduler that does not answer, or has no worker within ``timeout`` seconds, ends as
    a one-line :class:`CampaignError`, and so does a scheduler lost while jobs run
    (:func:`_submit_dask` raises it; the store keeps every cell stored so far).
    """
    address, timeout = where.address, where.timeout
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise CampaignError(
            "executor: dask needs the 'dask' extra (pip install '.[dask]')"
        ) from None
    # the client logs its own failures on stderr; the one line below says them instead
    quiet = _Quiet("distributed")
    cluster: Any = None
    try:
        if address:
            client = Client(address, timeout=timeout)
        else:
            with _local_cluster_context():
                cluster = LocalCluster(
                    n_workers=where.workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                )
            client = Client(cluster)
    except (OSError, TimeoutError) as err:
        quiet.restore()
        raise CampaignError(
            f"executor: cannot reach the Dask scheduler at {address} within {timeout:g} s "
            f"({type(err).__name__})"
        ) from None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise CampaignError(
                f"executor: no Dask worker joined the scheduler at {address} within "
                f"{timeout:g} s (executor.worker_timeout); start workers, then rerun"
            ) from None
        _upload(client, where.uploads)
        yield client
    except CampaignError:
        raise
    except (OSError, TimeoutError) as err:  # the scheduler went away between results
        raise _cluster_error(err, "the campaign") from None
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        quiet.restore()


def _upload(client: Any, sources: Sequence[Path]) -> None:
    """Ship the user's modules to every worker, present and future (``Client.upload_file``
    registers them for workers that join later): a module file as it is, into the
    worker's folder on its import path, imported when a cell needs it; a package folder
    as a zip of its ``.py`` files, which the worker puts on its import path by importing
    the package (its ``__init__`` runs there at upload)."""
    for source in sources:
        with tempfile.TemporaryDirectory() as tmp:
            if source.is_dir():
                shipped = Path(tmp) / f"{source.name}.zip"
                with zipfile.ZipFile(shipped, "w") as archive:
                    for file in sorted(source.rglob("*.py")):
                        archive.write(file, Path(source.name) / file.relative_to(source))
            else:
                shipped = source
            try:
                client.upload_file(str(shipped), load=source.is_dir())
            except Exception as err:  # the cluster's failure, about the user's file
                raise CampaignError(
                    f"executor: could not ship {source} to the Dask workers "
                    f"({type(err).__name__}: {err})"
                ) from None


def _drive_dask(client: Any, jobs: ReadyJobs) -> Iterator[tuple[str, Any, float]]:
    """Ready jobs on the cluster, yielded as each ends. Each result is released from the
    cluster as soon as it is handed over, so a worker lost later never makes the scheduler
    recompute a cell that is already stored. A task that killed its workers
    (``KilledWorker``, naming the job) and a lost scheduler end as one line."""
    from distributed import as_completed as dask_completed

    names: dict[object, tuple[str, str]] = {}
    threads = sum(client.nthreads().values())
    completed = dask_completed([])  # holds each future until it is handed over, no longer

    def fill() -> None:
        while len(names) < in_flight(threads):
            job = jobs.take()
            if job is None:
                return
            tag, fn, args = job
            future = client.submit(_timed, fn, *args, pure=False)
            names[future.key] = (tag, _job_name(args))
            completed.add(future)

    try:
        fill()
        for future in completed:
            tag, name = names.pop(future.key, ("job", "a job"))
            try:
                result, seconds = future.result()
            except Exception as err:
                raise _cluster_error(err, name) from None
            future.release()  # stored by the caller: the cluster may forget it
            yield tag, result, seconds
            fill()
    except CampaignError:
        raise
    except (OSError, TimeoutError) as err:  # the scheduler went away between results
        raise _cluster_error(err, "the campaign") from None
    _check_finished(jobs)


class _Quiet:
    """Every logger under ``prefix`` held at CRITICAL until :meth:`restore`."""

    def __init__(self, prefix: str) -> None:
        names = [prefix, *(n for n in logging.root.manager.loggerDict if n.startswith(prefix))]
        self.levels = {name: logging.getLogger(name).level for name in names}
        for name in names:
            logging.getLogger(name).setLevel(logging.CRITICAL)

    def restore(self) -> None:
        for name, level in self.levels.items():
            logging.getLogger(name).setLevel(level)


def _job_name(job: tuple[Any, ...]) -> str:
    first = job[0] if job else None
    if isinstance(first, Cell):
        return f"cell {first.key} (policy {first.policy.name}, seed {first.seed})"
    return "a job"


def _cluster_error(err: Exception, name: str) -> Exception:
    """A job's failure on the cluster as the error to report: user errors pass through,
    cluster failures become one line with a resume hint, anything else is a bug."""
    kind = type(err).__name__
    if isinstance(err, CampaignError | PolicyError):
        return err
    if kind == "KilledWorker":
        return CampaignError(
            f"executor: {name} killed every Dask worker that ran it (KilledWorker); "
            "the store keeps every finished cell: rerun to resume, or run that cell alone"
        )
    if kind in ("CancelledError", "FutureCancelledError", "CommClosedError") or isinstance(
        err, OSError | TimeoutError
    ):
        return CampaignError(
            f"executor: lost the Dask scheduler while running {name} ({kind}); the store "
            "keeps every finished cell: rerun to resume"
        )
    return err
