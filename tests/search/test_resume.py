"""Determinism of the search: the same seed gives the same history, another seed another,
and a search killed in the middle of a batch and resumed from its folder ends with the
history the uninterrupted search has."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from testbed.campaign.executors import Executor, job_runner
from testbed.search.run import Search
from testbed.search.spec import BreakSpec, load_break

PLANTED = Path(__file__).with_name("planted.toml")
SERIAL = Executor("serial", 1, None, 60.0)


def history(spec: BreakSpec, out: Path, run: Any = None) -> list[tuple[Any, ...]]:
    with job_runner(SERIAL) as serial:
        search = Search(spec, out, run or serial)
        search.prepare()
        trials = search.search()
    return [(t.number, t.batch, t.params, t.value) for t in trials]


def spec(**overrides: Any) -> BreakSpec:
    return load_break(PLANTED, **{"evaluations": 16, **overrides})


def test_same_seed_same_history_another_seed_another(tmp_path: Path) -> None:
    a = history(spec(), tmp_path / "a")
    b = history(spec(), tmp_path / "b")
    c = history(spec(seed=1), tmp_path / "c")
    assert a == b
    assert [t[2] for t in a] != [t[2] for t in c]


class Killed(Exception):
    pass


def killing_runner(after_jobs: int) -> Callable[..., Iterator[Any]]:
    """A serial runner that dies after ``after_jobs`` jobs, wherever that falls."""
    done = [0]

    def run(fn: Callable[..., Any], jobs: list[tuple[Any, ...]]) -> Iterator[Any]:
        for job in jobs:
            if done[0] == after_jobs:
                raise Killed
            done[0] += 1
            yield fn(*job)

    return run


@pytest.mark.parametrize("after_jobs", [3, 11])  # within the 1st trial batch, within the 3rd
def test_killed_mid_batch_and_resumed_gives_the_uninterrupted_history(
    tmp_path: Path, after_jobs: int
) -> None:
    whole = history(spec(), tmp_path / "whole")
    with pytest.raises(Killed):
        history(spec(), tmp_path / "killed", killing_runner(after_jobs))
    partial = Search(spec(), tmp_path / "killed", killing_runner(10**9)).store.trials()
    assert len(partial) < 16 and len(partial) % 4 == 0  # only whole batches were stored
    assert history(spec(), tmp_path / "killed") == whole


def test_a_folder_refuses_another_search_and_reuses_its_own_for_a_new_threshold(
    tmp_path: Path,
) -> None:
    from testbed.campaign.schema import CampaignError

    stored = history(spec(), tmp_path / "x")
    with pytest.raises(CampaignError, match="another break file"):
        Search(load_break(PLANTED, objective="completion"), tmp_path / "x", killing_runner(0))
    # the threshold acts after the search: the stored search is reused, nothing replayed
    # (this runner dies on the first job it is given)
    assert history(spec(threshold=0.25), tmp_path / "x", killing_runner(0)) == stored


def test_the_process_pool_gives_the_serial_history(tmp_path: Path) -> None:
    """Schedules travel to pool workers (forkserver: pickled cells, the imported policy
    re-imported there) and come back with the outcomes the serial run gets."""
    serial = history(spec(evaluations=8), tmp_path / "serial")
    with job_runner(Executor("process", 2, None, 60.0)) as pool:
        search = Search(spec(evaluations=8), tmp_path / "pool", pool)
        search.prepare()
        trials = search.search()
    assert [(t.number, t.batch, t.params, t.value) for t in trials] == serial
