"""Resume after SIGKILL, and identical rows from every executor."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from testbed.campaign.load import load_campaign
from testbed.campaign.run import run_campaign
from testbed.campaign.store import Store
from testbed.campaign.sweep import expand
from tests.support.toml_writer import dumps

SMOKE = Path(__file__).parents[2] / "campaigns" / "smoke.toml"


def rows(folder: Path) -> pd.DataFrame:
    store = Store(folder)
    try:
        frame = store.episodes_frame()
    finally:
        store.close()
    return frame.sort_values(["cell", "episode"]).reset_index(drop=True)


def cli(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "testbed.cli.main", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "PYTHONHASHSEED": "0"},
    )


def test_resume_after_sigkill_loses_and_duplicates_nothing(tmp_path: Path) -> None:
    data = tomllib.loads(SMOKE.read_text())
    data["episodes"] = 5  # long enough to be killed mid-run
    file = tmp_path / "longer.toml"
    file.write_text(dumps(data))
    spec = load_campaign(file)
    reference = tmp_path / "reference"
    run = ("campaign", "run", str(file), "--executor", "serial")
    assert cli(*run, "--out", str(reference)).wait(timeout=300) == 0  # also fills numba's cache
    start = time.perf_counter()  # a second, warm, uninterrupted run sets the kill instants
    assert cli(*run, "--out", str(tmp_path / "timed")).wait(timeout=300) == 0
    duration = time.perf_counter() - start
    expected = rows(reference)
    n_expected = sum(c.episodes for c in expand(spec))
    assert len(expected) == n_expected

    target = tmp_path / "killed"
    rng = np.random.default_rng(0)
    kills = 0
    for _ in range(12):
        proc = cli(*run, "--out", str(target))
        time.sleep(float(rng.uniform(0.15, 0.8)) * duration)
        if proc.poll() is not None:
            break
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills += 1
        if (target / "results.sqlite").exists():
            partial = rows(target)
            assert not partial.duplicated(["cell", "episode"]).any()
            # a cell is stored whole or not at all
            assert (partial.groupby("cell").size() == spec.episodes).all()
    final = cli(*run, "--out", str(target))
    assert final.wait(timeout=120) == 0
    assert kills >= 1
    pd.testing.assert_frame_equal(rows(target), expected)


def test_changed_campaign_is_refused_unless_extended(tmp_path: Path) -> None:
    spec = load_campaign(SMOKE)
    small = spec.model_copy(update={"seeds": [0]})
    run_campaign(small, tmp_path, executor="serial")
    with pytest.raises(ValueError, match="different campaign file"):
        run_campaign(spec, tmp_path, executor="serial")
    summary = run_campaign(spec, tmp_path, executor="serial", extend=True, command="grow it")
    assert (
        summary.skipped == len(expand(small)) and summary.ran == len(expand(spec)) - summary.skipped
    )
    # the folder stays the first campaign's; the extension is listed once, however often run
    # or grown
    more = spec.model_copy(update={"episodes": spec.episodes + 1})
    run_campaign(more, tmp_path, executor="serial", extend=True, command="grow it")
    from testbed.campaign.keys import spec_hash
    from testbed.campaign.store import Store

    store = Store.open(tmp_path)
    try:
        assert store.get_meta("spec_hash") == spec_hash(small)
        assert json.loads(store.get_meta("spec") or "{}")["seeds"] == [0]
        extensions = json.loads(store.get_meta("extensions") or "[]")
    finally:
        store.close()
    assert [(e["spec_hash"], e["command"]) for e in extensions] == [(spec_hash(more), "grow it")]


def test_serial_process_and_dask_give_identical_rows(tmp_path: Path) -> None:
    spec = load_campaign(SMOKE)
    spec = spec.model_copy(update={"sweep": {"team": [1, 4]}})
    results = {}
    for executor in ("serial", "process", "dask"):
        run_campaign(spec, tmp_path / executor, executor=executor, workers=2)
        results[executor] = rows(tmp_path / executor)
    assert len(results["serial"]) == sum(c.episodes for c in expand(spec))
    pd.testing.assert_frame_equal(results["serial"], results["process"])
    pd.testing.assert_frame_equal(results["serial"], results["dask"])


def test_a_second_run_into_a_locked_folder_stops_naming_the_holder(tmp_path: Path) -> None:
    """Two runs into one folder would both compute everything: the second stops at once,
    naming the process that holds the folder, and runs normally once it is free."""
    import fcntl

    from testbed.campaign.schema import CampaignError

    spec = load_campaign(SMOKE)
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "a+") as holder:
        fcntl.flock(holder, fcntl.LOCK_EX | fcntl.LOCK_NB)
        holder.write(f"pid {os.getpid()}")
        holder.flush()
        with pytest.raises(CampaignError, match=f"already running.*pid {os.getpid()}"):
            run_campaign(spec, out, executor="serial")
        assert not (out / "results.sqlite").exists()
        fcntl.flock(holder, fcntl.LOCK_UN)
    summary = run_campaign(spec, out, executor="serial")
    assert summary.ran == summary.cells > 0


def test_extend_with_more_episodes_adds_them_and_reruns_nothing(tmp_path: Path) -> None:
    """``--extend`` after raising ``episodes``: each stored cell keeps its episodes and only
    the new ones run; the rows equal a fresh run with the larger count. Fewer is refused."""
    spec = load_campaign(SMOKE)
    more = spec.model_copy(update={"episodes": spec.episodes + 2})
    run_campaign(spec, tmp_path / "grown", executor="serial")
    before = rows(tmp_path / "grown")
    summary = run_campaign(more, tmp_path / "grown", executor="serial", extend=True)
    cells = len(expand(more))
    assert summary.episodes == cells * 2  # only the two new episodes of every cell ran
    run_campaign(more, tmp_path / "fresh", executor="serial")
    grown, fresh = rows(tmp_path / "grown"), rows(tmp_path / "fresh")
    pd.testing.assert_frame_equal(grown, fresh)

    def same_order(frame: pd.DataFrame) -> pd.DataFrame:  # cell keys changed: sort by all else
        frame = frame.drop(columns="cell")
        return frame.sort_values(list(frame.columns)).reset_index(drop=True)

    kept = grown[grown["episode"] < spec.episodes]
    pd.testing.assert_frame_equal(same_order(kept), same_order(before))
    with pytest.raises(ValueError, match="only adds episodes"):
        run_campaign(spec, tmp_path / "grown", executor="serial", extend=True)


def worker_pid(x: int) -> tuple[int, int]:
    return x, os.getpid()


def test_a_job_runner_keeps_one_pool_across_batches() -> None:
    """A search submits many small batches: ``job_runner`` runs them all on the pool it
    started, where ``map_jobs`` would start a new one per batch."""
    from testbed.campaign.executors import Executor, job_runner, map_jobs

    where = Executor("process", 2, None, 60.0)
    with job_runner(where) as run:
        first = dict(run(worker_pid, [(i,) for i in range(8)]))
        second = dict(run(worker_pid, [(i,) for i in range(8)]))
    assert sorted(first) == sorted(second) == list(range(8))
    pids = set(first.values()) | set(second.values())
    assert len(pids) <= 2 and os.getpid() not in pids
    fresh = {pid for _, pid in map_jobs(worker_pid, [(i,) for i in range(8)], where)}
    assert fresh.isdisjoint(pids)  # map_jobs: a pool of its own
