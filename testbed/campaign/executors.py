"""Where a campaign's jobs run: serially, on a process pool, or on a Dask cluster.

One driver loop per executor (:func:`drive`) hands out jobs as they become ready (a
dependency graph: ``testbed.campaign.run.CampaignJobs``), keeps at most
:func:`in_flight` submitted at once and yields each result with the seconds its worker
was busy. Workers are forked from a forkserver that has loaded the campaign's modules
once (``testbed.campaign.preload``); Ctrl-C and SIGTERM stop the pool without orphans.
"""

from __future__ import annotations

import logging
import os
import signal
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

from testbed.campaign.envs import env_code
from testbed.campaign.imports import user_code
from testbed.campaign.schema import CampaignError, Cell, ExecutorSpec, PolicySpec
from testbed.world.protocol import PolicyError


class Task(NamedTuple):
    """A job for a worker: what it is (``train``, ``cell`` or ``job``), the function it
    runs and that function's arguments."""

    tag: str
    fn: Callable[..., Any]
    args: tuple[Any, ...]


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
    """Jobs handed out as they become ready (``testbed.campaign.run.CampaignJobs``,
    :class:`_Listed`)."""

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
    context.set_forkserver_preload(["testbed.campaign.run", "testbed.campaign.preload", *preload])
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
    (:func:`_drive_dask` raises it; the store keeps every cell stored so far).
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
