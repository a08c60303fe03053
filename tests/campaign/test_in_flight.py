"""The executors keep a bounded number of jobs submitted: the coordinator takes the next
job only as one finishes, so its memory does not grow with the number of cells."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from testbed.campaign.executors import Executor, in_flight, job_runner


class CountingJobs(list[tuple[Any, ...]]):
    """A job list that counts how many jobs the runner has taken from it."""

    taken = 0

    def __iter__(self) -> Iterator[tuple[Any, ...]]:
        for job in super().__iter__():
            self.taken += 1
            yield job


def square(x: int) -> int:
    return x * x


@pytest.mark.parametrize("kind", ["process", "dask"])
def test_jobs_are_taken_as_results_are_handed_over(kind: str) -> None:
    if kind == "dask":
        pytest.importorskip("distributed")
    workers = 2
    jobs = CountingJobs((i,) for i in range(200))
    where = Executor(kind, workers, None, 60.0)
    with job_runner(where) as run:
        results = run(square, jobs)
        first = next(results)
        window = in_flight(workers)  # the local Dask cluster runs a thread per worker
        # the window, plus at most one job per result handed over so far
        assert jobs.taken <= window + 1
        rest = list(results)
    assert sorted([first, *rest]) == [i * i for i in range(200)]  # nothing lost or doubled
    assert jobs.taken == 200
