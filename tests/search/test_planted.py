"""The search against a planted vulnerability (tests/support/planted_policy.py): greedy, which
stalls for good once robot 2 is seen down during [50, 60].

Stated budget: 40 evaluations of 4 paired episodes (the search), 300 for shrinking (a
cap), 8 fresh episodes for the check. The only schedules that cost success are outages
of robot 2 overlapping [50, 60]; the search must find one, and shrinking must return
exactly one such outage and nothing else.
"""

from __future__ import annotations

import gzip
import json
import sqlite3
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from faults.schedule import FaultSchedule, Outage
from testbed.campaign.executors import Executor, job_runner
from testbed.campaign.run import episode_runtime
from testbed.cli.main import app
from testbed.search.harm import with_schedule
from testbed.search.report import EPISODE_FILE
from testbed.search.run import Search, SearchResult
from testbed.search.shrink import weaker
from testbed.search.space import Event
from testbed.search.spec import load_break

PLANTED = Path(__file__).with_name("planted.toml")
SERIAL = Executor("serial", 1, None, 60.0)


runner = CliRunner()


@pytest.fixture(scope="module")
def planted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Search, SearchResult, Any]:
    """``testbed break planted.toml --compare-random`` into a fresh folder, then the search
    rebuilt from that folder (every evaluation is stored, so nothing is played twice)."""
    root = tmp_path_factory.mktemp("planted")
    out = root / "out"
    for robot in (2, 3):  # an outage the planted policy stalls on, and one it does not
        (root / f"robot{robot}.toml").write_text(
            f'[[faults]]\nkind = "outage"\nrobots = {{ ids = [{robot}] }}\n'
            "start = 45.0\nend = 70.0\n"
        )
    extra = ["--evaluate", str(root / "robot2.toml"), "--evaluate", str(root / "robot3.toml")]
    result = runner.invoke(
        app, ["break", str(PLANTED), "--out", str(out), "--compare-random", *extra]
    )
    assert result.exit_code == 0, result.stderr
    assert "minimal breaking schedule: outage robot 2" in result.stdout
    with job_runner(SERIAL) as run:
        search = Search(load_break(PLANTED), out, run)
        found = search.run_all()
    return search, found, json.loads(gzip.decompress((out / EPISODE_FILE).read_bytes()))


def test_every_fault_free_episode_completes_after_the_window(planted: Any) -> None:
    """The test's premise: without faults the planted policy completes every search and
    check episode, after t = 60, so a stall is the only way to lose one."""
    search, result, _ = planted
    fresh = search.outcomes([()], search.check_episodes)[0]
    for outcome in [*result.base, *fresh]:
        assert outcome.completed and outcome.time > 61.0


def test_the_search_finds_the_planted_outage_within_its_budget(planted: Any) -> None:
    _, result, _ = planted
    assert len(result.trials) == 40
    assert result.worst.value == 1.0  # every search episode lost
    assert any(e.family == "outage" and e.robot == 2 for e in result.worst.schedule)


def test_shrinking_leaves_exactly_one_outage_of_robot_2_overlapping_the_window(
    planted: Any,
) -> None:
    search, result, _ = planted
    assert result.local_minimum
    (event,) = result.minimal
    assert (event.family, event.robot) == ("outage", 2)
    assert event.start < 60.0 and event.end > 50.0
    # locally minimal: every weaker version of it and the empty schedule break nothing
    for candidate in weaker(event, search.space):
        assert not search.breaks((candidate,))
    assert result.check_minimal is not None and result.check_minimal.mean == 1.0


def test_the_check_plays_episodes_the_search_never_saw(planted: Any) -> None:
    search, result, _ = planted
    first, last = search.check_episodes
    assert first == search.spec.campaign.episodes and last - first == 8
    assert result.check_minimal.episodes == 8
    seen = {o.episode for o in result.base}
    assert seen.isdisjoint(range(first, last))


def test_the_traced_episode_replays_from_its_seeds(planted: Any) -> None:
    search, _, episode = planted
    assert episode["with_schedule"]["record"]["completed"] is False
    assert episode["fault_free"]["record"]["completed"] is True
    cell = next(c for c in search.cells if c.seed == episode["policy_seed"])
    schedule = tuple(Event.model_validate(e) for e in episode["schedule"])
    again = episode_runtime(
        with_schedule(cell, schedule, episode["episode"] + 1),
        search.checkpoints[cell.seed],
        episode["episode"],
        trace=True,
    )
    assert again.seed == episode["episode_seed"]
    assert again.run().as_row() == episode["with_schedule"]["record"]
    crashes = [e for e in episode["with_schedule"]["trace"] if e["event"] == "crash"]
    assert [c["robot"] for c in crashes] == [2]


def test_tpe_finds_at_least_what_random_search_finds(planted: Any) -> None:
    search, result, _ = planted
    spec = search.spec
    rival_spec = spec.model_copy(
        update={"settings": spec.settings.model_copy(update={"sampler": "random"})}
    )
    with job_runner(SERIAL) as run:
        rival = Search(rival_spec, search.out / "random", run)
        rival.prepare()
        random_result = rival.searched()
    best = np.maximum.accumulate([t.value for t in result.trials])
    best_random = np.maximum.accumulate([t.value for t in random_result.trials])
    assert len(best_random) == len(best) == 40
    assert best[-1] >= best_random[-1]


def test_the_folder_holds_a_schedule_a_campaign_can_read(planted: Any) -> None:
    search, _, _ = planted
    out = search.out
    for name in ("history.csv", "worst.toml", "minimal.toml", EPISODE_FILE, "report.md"):
        assert (out / name).is_file(), name
    for figure in ("search_curve.png", "timeline.png"):
        assert (out / "figures" / figure).stat().st_size > 0
    assert (out / "random" / "history.csv").is_file()
    faults = FaultSchedule.model_validate(tomllib.loads((out / "minimal.toml").read_text()))
    (fault,) = faults.faults
    assert isinstance(fault, Outage) and fault.robots.ids == (2,)
    assert fault.start < 60 and fault.end > 50
    report = (out / "report.md").read_text()
    assert "Against random search with the same 40 evaluations" in report
    # --evaluate: the same fresh episodes under two given schedules
    rows = [line for line in report.splitlines() if line.startswith("| `")]
    assert "+100.0 [+100.0, +100.0]" in next(r for r in rows if "robot2.toml" in r)
    assert "+0.0 [+0.0, +0.0]" in next(r for r in rows if "robot3.toml" in r)
    assert "a local minimum" in report


def test_a_rerun_plays_nothing_again_and_gives_the_same_answer(planted: Any) -> None:
    out = planted[0].out
    before = (out / "minimal.toml").read_text(), _evaluations(out)
    (out / "minimal.toml").unlink()
    again = runner.invoke(app, ["break", str(PLANTED), "--out", str(out), "--compare-random"])
    assert again.exit_code == 0
    assert ((out / "minimal.toml").read_text(), _evaluations(out)) == before


def _evaluations(out: Path) -> int:
    with sqlite3.connect(out / "search.sqlite") as db:
        return int(db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0])
