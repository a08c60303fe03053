"""The worst-case search over a foreign env (campaigns/break_counter_env.toml): schedules
are played through the foreign runner on paired episodes, the search finds an outage that
stops the scripted count-to-10, shrinking keeps one that still breaks it on fresh
episodes, and a rerun of the finished search plays nothing again."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from testbed.campaign.executors import Executor, job_runner
from testbed.campaign.run import run_cell
from testbed.search.harm import with_schedule
from testbed.search.report import write_outputs
from testbed.search.run import Search
from testbed.search.spec import load_break

FILE = Path(__file__).parents[2] / "campaigns" / "break_counter_env.toml"
SERIAL = Executor("serial", 1, None, 60.0)


def counting(jobs: list[int]) -> Callable[..., Iterator[Any]]:
    def run(fn: Callable[..., Any], batch: list[tuple[Any, ...]]) -> Iterator[Any]:
        for job in batch:
            jobs.append(1)
            yield fn(*job)

    return run


def test_the_counter_env_search_breaks_the_scripted_policy_and_resumes(tmp_path: Path) -> None:
    spec = load_break(FILE)
    assert spec.cells()[0].env is not None
    assert set(spec.space().families) == {"outage"}
    out = tmp_path / "out"
    with job_runner(SERIAL) as run:
        search = Search(spec, out, run)
        result = search.run_all()
        episode = search.trace_episode(result.minimal) if result.minimal else None
    # the fault-free run is the campaign's env cells' own episodes (common random numbers)
    for cell in search.cells:
        _, records, _ = run_cell(cell, None)
        mine = [o for o in result.base if o.seed == cell.seed]
        assert [r.completed for _, _, r in records] == [o.completed for o in mine]
    assert result.minimal is not None and result.minimal_damage is not None
    assert result.minimal_damage.breaks(spec.settings.threshold)
    assert all(e.family == "outage" for e in result.minimal)
    assert len(result.minimal) <= len(result.worst.schedule if result.worst else ())
    assert result.check_base_success == 1.0  # the scripted policy counts in time unfaulted
    assert result.check_minimal is not None
    assert result.check_minimal.breaks(spec.settings.threshold)  # on fresh episodes too
    # the traced episode: the foreign runner's ticks, the outage's agent down in them
    assert episode is not None
    assert episode["fault_free"]["record"]["completed"]
    assert not episode["with_schedule"]["record"]["completed"]
    down = {a for tick in episode["with_schedule"]["trace"] for a in tick["down"]}
    assert down == {f"a{e.robot}" for e in result.minimal}
    report = write_outputs(out, spec, result, episode, "testbed break", None, {})
    assert "3 agents" in report.read_text()
    # the env's faulted ones are agents in what a reader sees, the box world's robots
    shown = report.read_text().split("Shrinking took", 1)[1]
    assert f"outage agent {result.minimal[0].robot}" in shown and "outage robot" not in shown
    history = (out / "history.csv").read_text()
    assert "outage agent" in history and "outage robot" not in history
    # the schedule as campaign faults, played as an env cell: it still fails there
    played = with_schedule(search.cells[0], result.minimal, 2)
    assert not any(r.completed for _, _, r in run_cell(played, None)[1])

    jobs: list[int] = []
    again = Search(load_break(FILE), out, counting(jobs)).run_all()
    assert jobs == []  # every evaluation, shrink step and check is in the store
    assert again.minimal == result.minimal
    assert [t.value for t in again.trials] == [t.value for t in result.trials]
