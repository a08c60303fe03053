"""Stopping a campaign, and real Dask clusters failing under it.

* SIGTERM stops a process-pool run promptly: one line on stderr, exit 130, every worker
  gone, the store consistent; a rerun completes with the rows of an uninterrupted run.
* A scheduler that never answers, or has no workers, fails within the configured timeout
  in one line.
* With real ``dask scheduler`` / ``dask worker`` processes, killing a worker mid-run loses
  and duplicates no row, and no cell that was already stored is computed again.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from tests.campaign.test_resume_and_executors import rows
from tests.support.toml_writer import dumps

ROOT = Path(__file__).parents[2]
SMOKE: dict[str, Any] = tomllib.loads((ROOT / "campaigns" / "smoke.toml").read_text())
ENV = {**os.environ, "PYTHONHASHSEED": "0", "PYTHONPATH": str(ROOT)}


def _campaign(tmp: Path, **changes: Any) -> Path:
    data = {**SMOKE, **changes}
    file = tmp / "c.toml"
    file.write_text(dumps(data))
    return file


def _done(folder: Path) -> int:
    try:
        db = sqlite3.connect(f"file:{folder / 'results.sqlite'}?mode=ro", uri=True, timeout=5)
        try:
            return int(db.execute("SELECT COUNT(*) FROM cells WHERE status='done'").fetchone()[0])
        finally:
            db.close()
    except sqlite3.Error:
        return 0


def _descendants(pid: int) -> set[int]:
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(entry.name)] = int(fields[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


def _wait_for(condition: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process tree from /proc")
def test_sigterm_stops_the_pool_at_once_and_a_rerun_resumes(tmp_path: Path) -> None:
    file = _campaign(tmp_path, seeds=list(range(12)), episodes=3)
    reference, out = tmp_path / "reference", tmp_path / "out"
    run = [sys.executable, "-m", "testbed.cli.main", "campaign", "run", str(file)]
    subprocess.run(
        [*run, "--out", str(reference), "--executor", "serial"],
        env=ENV,
        check=True,
        capture_output=True,
        timeout=300,
    )
    proc = subprocess.Popen(
        [*run, "--out", str(out), "--executor", "process", "--workers", "2"],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    _wait_for(lambda: _done(out) >= 2, 120, "two stored cells")
    family = _descendants(proc.pid)
    assert len(family) >= 2, "expected pool workers under the run"
    proc.send_signal(signal.SIGTERM)
    start = time.monotonic()
    code = proc.wait(timeout=30)
    stopped = time.monotonic() - start
    stderr = proc.stderr.read().decode() if proc.stderr else ""
    assert code == 130, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "interrupted" in lines[0] and "rerun resumes" in lines[0], lines
    assert stopped < 10.0
    _wait_for(lambda: not _alive(family), 10, "the pool's workers to exit")
    partial = rows(out)
    assert not partial.duplicated(["cell", "episode"]).any()
    assert (partial.groupby("cell").size() == 3).all()  # whole cells only
    subprocess.run(
        [*run, "--out", str(out), "--executor", "serial"],
        env=ENV,
        check=True,
        capture_output=True,
        timeout=300,
    )
    pd.testing.assert_frame_equal(rows(out), rows(reference))


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "testbed.cli.main", *args],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_an_unreachable_scheduler_fails_in_one_line_within_the_timeout(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    file = _campaign(tmp_path, executor={"kind": "dask", "worker_timeout": 3.0})
    start = time.monotonic()
    # nothing listens on this port
    result = _cli(
        "campaign", "run", str(file), "--out", str(tmp_path / "o"), "--address", "tcp://127.0.0.1:9"
    )
    assert result.returncode == 2, result.stderr
    assert time.monotonic() - start < 60
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot reach the Dask scheduler" in lines[0], lines


def _start(*argv: str, log: Path, env: dict[str, str] = ENV) -> subprocess.Popen[bytes]:
    handle = open(log, "wb")  # noqa: SIM115 (lives as long as the process)
    return subprocess.Popen(list(argv), env=env, stdout=handle, stderr=subprocess.STDOUT, cwd=ROOT)


def _dask(name: str) -> str:
    path = Path(sys.executable).with_name("dask")
    if not path.exists():
        pytest.skip("the dask command line is not installed (pip install '.[dask]')")
    return str(path)


@pytest.fixture
def scheduler(tmp_path: Path) -> Any:
    pytest.importorskip("distributed")
    info = tmp_path / "scheduler.json"
    proc = _start(
        _dask("scheduler"),
        "scheduler",
        "--scheduler-file",
        str(info),
        "--port",
        "0",
        "--no-dashboard",
        "--no-show",
        log=tmp_path / "scheduler.log",
    )
    _wait_for(info.exists, 60, "the scheduler file")
    import json

    address = ""

    def ready() -> bool:
        nonlocal address
        try:
            address = json.loads(info.read_text())["address"]
            return True
        except (ValueError, KeyError):
            return False

    _wait_for(ready, 30, "the scheduler address")
    yield address, info, proc
    proc.kill()
    proc.wait()


def _run_on(address: str, file: Path, out: Path) -> subprocess.Popen[bytes]:
    """``campaign run`` on the cluster at ``address``, in the background (stderr kept)."""
    argv = ["campaign", "run", str(file), "--out", str(out), "--address", address]
    return subprocess.Popen(
        [sys.executable, "-m", "testbed.cli.main", *argv],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        cwd=ROOT,
    )


def _worker(
    info: Path, log: Path, count_file: Path | None = None, nanny: bool = False
) -> subprocess.Popen[bytes]:
    """A one-process ``dask worker`` (under a nanny, which restarts it, when ``nanny``);
    with ``count_file``, the counting policy it runs appends there."""
    argv = ["worker", "--scheduler-file", str(info), "--nworkers", "1", "--nthreads", "1"]
    argv += ["--no-dashboard", "--nanny" if nanny else "--no-nanny"]
    env = {**ENV, "TESTBED_COUNT_FILE": str(count_file)} if count_file else ENV
    return _start(_dask("worker"), *argv, log=log, env=env)


def test_no_workers_fails_within_the_timeout(scheduler: Any, tmp_path: Path) -> None:
    address, _, _ = scheduler
    file = _campaign(tmp_path, executor={"kind": "dask", "worker_timeout": 3.0})
    start = time.monotonic()
    result = _cli("campaign", "run", str(file), "--out", str(tmp_path / "o"), "--address", address)
    assert result.returncode == 2, result.stderr
    assert time.monotonic() - start < 60
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "no Dask worker joined" in lines[0], lines


@pytest.mark.slow
def test_killing_a_real_worker_recomputes_no_stored_cell(scheduler: Any, tmp_path: Path) -> None:
    address, info, _ = scheduler
    policy = {
        "name": "counting",
        "kind": "import",
        "target": "tests.support.counting_policy:Counting",
    }
    file = _campaign(
        tmp_path,
        seeds=list(range(10)),
        episodes=3,
        policies=[policy],
        executor={"kind": "dask", "worker_timeout": 60.0},
    )
    reference = tmp_path / "reference"
    assert (
        _cli(
            "campaign", "run", str(file), "--out", str(reference), "--executor", "serial"
        ).returncode
        == 0
    )
    counts = tmp_path / "counts.txt"
    workers = [_worker(info, tmp_path / f"w{i}.log", counts) for i in range(2)]
    out = tmp_path / "out"
    proc = _run_on(address, file, out)
    try:
        _wait_for(lambda: _done(out) >= 8, 180, "eight stored cells")
        workers[0].kill()  # SIGKILL: its in-memory results are gone with it
        code = proc.wait(timeout=300)
        assert code == 0, proc.stderr.read().decode() if proc.stderr else ""
    finally:
        for worker in workers:
            worker.kill()
            worker.wait()
    pd.testing.assert_frame_equal(rows(out), rows(reference))
    episodes = 10 * 2 * 2 * 3  # seeds x teams x loss rates x episodes per cell
    built = len(counts.read_text().splitlines())
    # at most the cell the killed worker was running is computed twice
    assert episodes <= built <= episodes + 3, built


@pytest.mark.slow
def test_losing_the_scheduler_is_one_line_and_a_rerun_resumes(
    scheduler: Any, tmp_path: Path
) -> None:
    address, info, sched = scheduler
    worker = _worker(info, tmp_path / "w.log", tmp_path / "counts.txt")
    file = _campaign(
        tmp_path,
        seeds=list(range(10)),
        episodes=3,
        executor={"kind": "dask", "worker_timeout": 60.0},
    )
    out = tmp_path / "out"
    try:
        proc = _run_on(address, file, out)
        _wait_for(lambda: _done(out) >= 2, 180, "two stored cells")
        sched.kill()
        code = proc.wait(timeout=120)
        stderr = proc.stderr.read().decode() if proc.stderr else ""
        lines = stderr.strip().splitlines()
        assert code == 2, stderr
        assert len(lines) == 1 and "scheduler" in lines[0] and "rerun" in lines[0], lines
    finally:
        worker.kill()
        worker.wait()
    stored = rows(out)
    assert (stored.groupby("cell").size() == 3).all()
    assert (
        _cli("campaign", "run", str(file), "--out", str(out), "--executor", "serial").returncode
        == 0
    )
    assert len(rows(out)) == 10 * 4 * 2 * 3  # seeds x points x policies x episodes


@pytest.mark.slow
def test_a_cell_that_kills_its_workers_is_named_in_one_line(scheduler: Any, tmp_path: Path) -> None:
    address, info, _ = scheduler
    worker = _worker(info, tmp_path / "w.log", nanny=True)
    try:
        policy = {
            "name": "killer",
            "kind": "import",
            "target": "tests.support.hostile_policies:KillsItsProcess",
        }
        file = _campaign(
            tmp_path,
            seeds=[0],
            episodes=1,
            policies=[policy],
            sweep={"team": [1]},
            executor={"kind": "dask"},
        )
        result = _cli(
            "campaign",
            "run",
            str(file),
            "--out",
            str(tmp_path / "o"),
            "--address",
            address,
            timeout=240,
        )
    finally:
        worker.kill()
        worker.wait()
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr[-500:]
    assert len(lines) == 1 and "KilledWorker" in lines[0] and "cell " in lines[0], lines
