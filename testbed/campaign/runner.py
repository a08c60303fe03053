"""Running a campaign: train what is missing, run the missing cells, store each cell atomically.

The coordinating process owns the store; workers (a process pool or Dask)
only compute cells and send back their records. Results are written one
cell per transaction as they arrive, so a killed run loses at most the cells
in flight and a rerun computes exactly those.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from testbed.campaign.policies import build_policy, train_policy, trained_on_disk
from testbed.campaign.spec import CampaignError, CampaignSpec, Cell, expand, training_key
from testbed.campaign.store import Store
from testbed.perf import limit_threads
from testbed.runtime import Runtime
from testbed.runtime.record import EpisodeRecord

CellResult = tuple[str, list[tuple[int, int, EpisodeRecord]], list[dict[str, Any]] | None]
Job = tuple[Cell, str | None, bool]


def spec_hash(spec: CampaignSpec) -> str:
    """What makes two campaign files the same campaign: everything but the report-only
    ``factors``, so adding a factor to a finished campaign reruns nothing, and with each
    policy as its cell keys see it (``PolicySpec.key_fields``)."""
    dump = spec.model_dump(mode="json", exclude={"factors"})
    dump["policies"] = [policy.key_fields() for policy in spec.policies]
    return hashlib.sha256(json.dumps(dump, sort_keys=True).encode()).hexdigest()


def run_cell(cell: Cell, checkpoint: str | None, replay: bool = False) -> CellResult:
    """Every episode of one cell; a pure function of the cell (workers call this).

    With ``replay``, episode 0 also returns world snapshots once per control
    period, for the report's replay figure.
    """
    limit_threads(1)
    records = []
    snapshots = None
    for episode in range(cell.episodes):
        every = cell.runtime.period if replay and episode == 0 else None
        runtime = episode_runtime(cell, checkpoint, episode, snapshot_every=every)
        records.append((episode, runtime.seed, runtime.run()))
        if every:
            snapshots = runtime.snapshots
    return cell.key, records, snapshots


def episode_runtime(
    cell: Cell,
    checkpoint: str | None,
    episode: int,
    snapshot_every: float | None = None,
    trace: bool = False,
) -> Runtime:
    """The runtime of episode ``episode`` of ``cell``, ready to run: a fresh policy, the
    episode's root seed (shared by every cell of the same pairing key)."""
    config = cell.runtime.model_copy(update={"trace": True}) if trace else cell.runtime
    return Runtime(
        cell.scenario,
        build_policy(cell.policy, cell.scenario, checkpoint),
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

    @property
    def episodes_per_second(self) -> float:
        return self.episodes / self.seconds if self.seconds > 0 else 0.0


def open_store(spec: CampaignSpec, out: Path, extend: bool) -> Store:
    """The campaign folder's store, refusing a different campaign unless ``extend``."""
    store = Store(out)
    known = store.get_meta("spec_hash")
    digest = spec_hash(spec)
    if known is not None and known != digest and not extend:
        store.close()
        raise CampaignError(
            f"{out}: holds results of a different campaign file; "
            "use --extend to add this one's cells, or choose another --out"
        )
    store.set_meta(
        {
            "spec_hash": digest,
            "spec": json.dumps(spec.model_dump(mode="json")),
            "name": spec.name,
        }
    )
    return store


@contextmanager
def folder_lock(out: Path) -> Iterator[None]:
    """Hold ``out/.lock`` (an advisory ``fcntl`` lock) while a campaign runs into ``out``:
    a second run into the same folder stops at once, naming the holder, instead of
    computing everything a second time. The lock dies with its process (a crash or a
    kill never leaves the folder locked)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / ".lock"
    with open(path, "a+") as handle:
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
) -> RunSummary:
    """Run what is missing of ``spec`` into ``out``; returns what was done."""
    out = Path(out)
    with folder_lock(out):
        return _run_campaign(spec, out, executor, workers, address, extend, on_progress, on_phase)


def _run_campaign(
    spec: CampaignSpec,
    out: Path,
    executor: str | None,
    workers: int | None,
    address: str | None,
    extend: bool,
    on_progress: Callable[[int, int], None] | None,
    on_phase: Callable[[str, int], None] | None,
) -> RunSummary:
    start = time.perf_counter()
    cells = expand(spec)
    store = open_store(spec, out, extend)
    try:
        stale = store.cell_keys() - {c.key for c in cells}
        if stale and not extend:
            raise CampaignError(
                f"{out}: holds {len(stale)} cells this campaign file no longer produces (its "
                "resolved settings changed, e.g. a library default of training); run it into "
                "a new --out folder, or pass --extend to keep both"
            )
        store.register_cells(cells)
        done = store.done_keys()
        todo = [c for c in cells if c.key not in done]
        kind = executor or spec.executor.kind
        n_workers = workers or spec.executor.workers or os.cpu_count() or 1
        dask_address = address or spec.executor.address
        checkpoints = _train_missing(
            todo, out / "policies", store, on_phase, (kind, n_workers, dask_address)
        )
        if on_phase:
            on_phase("episodes", sum(c.episodes for c in todo))
        episodes = 0
        first_seed = spec.seeds[0]
        jobs = [
            (c, checkpoints.get(training_key(c) or "", None), c.seed == first_seed) for c in todo
        ]
        for key, records, snapshots in execute(jobs, kind, n_workers, dask_address):
            if snapshots is not None:
                write_replay(out / "replays" / f"{key}.jsonl", snapshots)
            store.write_cell(key, records)
            episodes += len(records)
            if on_progress:
                on_progress(len(records), episodes)
        return RunSummary(
            len(cells), len(todo), len(cells) - len(todo), episodes, time.perf_counter() - start
        )
    finally:
        store.close()


def _train_missing(
    todo: list[Cell],
    folder: Path,
    store: Store,
    on_phase: Callable[[str, int], None] | None,
    executor: tuple[str, int, str | None],
) -> dict[str, str]:
    """Train (once) each distinct learned policy the pending cells need; key -> checkpoint."""
    needed: dict[str, Cell] = {}
    for cell in todo:
        key = training_key(cell)
        if key is not None and key not in needed:
            needed[key] = cell
    checkpoints: dict[str, str] = {}
    missing = []
    for key, cell in needed.items():
        row = store.training_row(key) or trained_on_disk(cell, folder)
        if row is not None and (folder.parent / row["checkpoint"]).exists():
            store.write_training(row)
            checkpoints[key] = str(folder.parent / row["checkpoint"])
        else:
            missing.append(cell)
    if missing and on_phase:
        on_phase("training", len(missing))
    for row in map_jobs(train_policy, [(cell, folder) for cell in missing], *executor):
        store.write_training(row)
        checkpoints[row["key"]] = str(folder.parent / row["checkpoint"])
        if on_phase:
            on_phase("trained", 1)
    return checkpoints


def write_replay(path: Path, snapshots: list[dict[str, Any]]) -> None:
    """Write snapshots as JSON Lines atomically (a rename), so a kill leaves no half file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(json.dumps(s) + "\n" for s in snapshots))
    tmp.replace(path)


def execute(jobs: list[Job], kind: str, workers: int, address: str | None) -> Iterator[CellResult]:
    """Run cells on an executor, yielding results as they complete (any order)."""
    yield from map_jobs(run_cell, jobs, kind, workers, address)


def map_jobs(
    fn: Callable[..., Any],
    jobs: list[tuple[Any, ...]],
    kind: str,
    workers: int,
    address: str | None,
) -> Iterator[Any]:
    """``fn(*job)`` for every job on the chosen executor, yielded as each completes."""
    if not jobs:
        return
    if kind == "serial":
        for job in jobs:
            yield fn(*job)
    elif kind == "process":
        with ProcessPoolExecutor(max_workers=workers, mp_context=_worker_context()) as pool:
            futures = [pool.submit(fn, *job) for job in jobs]
            for future in as_completed(futures):
                yield future.result()
    elif kind == "dask":
        yield from _map_dask(fn, jobs, workers, address)
    else:
        raise CampaignError(f"executor: kind must be serial, process or dask, got {kind!r}")


def _worker_context() -> Any:
    """Workers forked from a clean server that has already imported the runner.

    Forking the coordinator itself is unsafe (it may hold threads: progress bars,
    BLAS pools); spawning re-imports numpy, pandas and the testbed in every worker.
    A forkserver with the runner preloaded pays that import once.
    """
    try:
        context = get_context("forkserver")
    except ValueError:  # no forkserver on this platform (Windows)
        return get_context("spawn")
    context.set_forkserver_preload(["testbed.campaign.runner"])
    return context


def _map_dask(
    fn: Callable[..., Any], jobs: list[tuple[Any, ...]], workers: int, address: str | None
) -> Iterator[Any]:
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError:
        raise CampaignError(
            "executor: dask needs the 'dask' extra (pip install '.[dask]')"
        ) from None
    cluster: Any = None
    if address:
        client = Client(address)
    else:
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    try:
        futures = [client.submit(fn, *job, pure=False) for job in jobs]
        for future in dask_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
