"""`testbed evaluate`: the episodes of a one-policy campaign with the same settings, the
fault file wired in, its records and traces written and replayable."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
from typer.testing import CliRunner

from testbed.campaign.load import load_campaign
from testbed.campaign.run import run_campaign
from testbed.campaign.store import Store
from testbed.cli.main import app

OUTAGE = """
[[faults]]
kind = "outage"
robots = { ids = [0, 1, 2] }
start = 5.0
end = 120.0
"""
COLUMNS = ["seed", "episode", "completed", "completion_time", "boxes_lifted", "robot_downtime"]


def _evaluate(tmp: Path, *extra: str) -> pd.DataFrame:
    records = tmp / f"records{len(list(tmp.glob('records*')))}.csv"
    argv = ["evaluate", "zoo:dqn", "--team", "3", "--episodes", "3", "--seeds", "2"]
    result = CliRunner().invoke(
        app, [*argv, "--executor", "serial", "--records", str(records), *extra]
    )
    assert result.exit_code == 0, result.output
    return pd.read_csv(records)


def test_evaluate_plays_the_campaigns_episodes_with_the_fault_file(tmp_path: Path) -> None:
    faults = tmp_path / "outage.toml"
    faults.write_text(OUTAGE)
    evaluated = _evaluate(tmp_path, "--faults", str(faults))
    campaign = tmp_path / "same.toml"
    campaign.write_text(
        """
name = "same"
seeds = [0, 1]
episodes = 3
[scenario]
task_size = 20
horizon = 400
[runtime]
jitter = 0.05
[runtime.network]
delay = { kind = "constant", mean = 0.1 }
[sweep]
team = [3]
[[policies]]
name = "dqn"
kind = "dqn"
checkpoint = "zoo:dqn"
"""
        + OUTAGE
    )
    run_campaign(load_campaign(campaign), tmp_path / "c", executor="serial")
    store = Store(tmp_path / "c")
    try:
        played = store.episodes_frame()
    finally:
        store.close()
    key = ["seed", "episode"]
    pd.testing.assert_frame_equal(
        evaluated[COLUMNS].sort_values(key).reset_index(drop=True),
        played[COLUMNS].sort_values(key).reset_index(drop=True),
        check_dtype=False,
    )
    # the fault is wired in: three robots down for 115 time units each, and slower work
    assert (evaluated["robot_downtime"] == 3 * 115.0).all()
    clean = _evaluate(tmp_path)
    assert (clean["robot_downtime"] == 0).all()
    assert evaluated["completion_time"].mean() > clean["completion_time"].mean()


def test_traces_replay_the_recorded_episodes(tmp_path: Path) -> None:
    records = _evaluate(tmp_path, "--trace", str(tmp_path / "traces"), "--out", str(tmp_path / "o"))
    traces = sorted((tmp_path / "traces").glob("*.json"))
    assert len(traces) == len(records) == 6
    for path in traces:
        trace = json.loads(path.read_text())
        row = records[records["episode_seed"] == trace["episode_seed"]]
        assert row["cell_seed"].item() == trace["policy_seed"]
        assert trace["record"]["completion_time"] == row["completion_time"].item()
        assert trace["events"], path
    # --out keeps a campaign folder that the report reads
    result = CliRunner().invoke(app, ["report", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output


def test_demo_plays_a_named_policy_in_the_runtime() -> None:
    """`demo --policy` plays the policy asynchronously: the zoo's DQN completes the team-1
    task that random moves leave censored on the same seed."""
    learned = CliRunner().invoke(app, ["demo", "--policy", "zoo:dqn", "--team", "1"])
    assert learned.exit_code == 0, learned.output
    assert "asynchronous runtime: completed" in " ".join(learned.output.split())
    rand = CliRunner().invoke(app, ["demo", "--team", "1"])
    assert rand.exit_code == 0 and "censored" in rand.output


def test_the_report_regenerates_with_the_command_that_ran(tmp_path: Path) -> None:
    """The report's "Regenerate with" names the command that made the folder: the campaign
    file as given (not one guessed from the campaign's name), or the evaluate command."""
    from tests.reports.test_report_e2e import tiny_quick

    file = tiny_quick(tmp_path)
    data = file.read_text().replace('"episodes" = 2', '"episodes" = 1')
    small = tmp_path / "elsewhere.toml"
    small.write_text(data.replace('"seeds" = [0, 1]', '"seeds" = [0]'))
    out = tmp_path / "c"
    run = CliRunner().invoke(app, ["campaign", "run", str(small), "--out", str(out)])
    assert run.exit_code == 0, run.output
    CliRunner().invoke(app, ["report", str(out)])
    assert f"testbed campaign run {small} --out {out} &&" in (out / "report.md").read_text()
    ev = tmp_path / "ev"
    argv = ["evaluate", "greedy", "--episodes", "1", "--executor", "serial", "--out", str(ev)]
    assert CliRunner().invoke(app, argv).exit_code == 0
    CliRunner().invoke(app, ["report", str(ev)])
    assert "testbed evaluate greedy --team 1" in (ev / "report.md").read_text()
