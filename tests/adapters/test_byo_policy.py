"""Bring-your-own policies: the example wall follower in the runtime and through a campaign."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from examples.wall_follower import WallFollower, policy
from faults.network import NetworkConfig
from policies.base import CallablePolicy, wrap_callable
from testbed.adapters.pettingzoo import parallel_env
from testbed.campaign.imports import import_policy
from testbed.campaign.load import load_campaign
from testbed.campaign.run import run_campaign
from testbed.campaign.store import Store
from testbed.campaign.sweep import expand
from testbed.runtime import Runtime, RuntimeConfig
from testbed.world.gym_spaces import observation_space
from testbed.world.scenario import Action, Scenario

ROOT = Path(__file__).parents[2]


def test_policy_returns_valid_actions_and_lifts_an_adjacent_box() -> None:
    scenario = Scenario()
    space = observation_space(scenario)
    space.seed(0)
    for _ in range(200):
        assert 0 <= policy(space.sample()) <= 5
    obs = np.zeros(78, dtype=np.float32)
    obs[1 * 5 + 2] = 1.0  # a box right above the centre cell (2, 2) of the 5x5 window
    assert policy(obs) == Action.LIFT
    with pytest.raises(ValueError, match="layout"):
        policy(np.zeros(10, dtype=np.float32))


def test_policy_plays_in_the_pettingzoo_env() -> None:
    env = parallel_env(task_size=4, horizon=300)
    obs, _ = env.reset(seed=0)
    lifted = 0
    while env.agents:
        obs, _, _, _, infos = env.step({a: policy(obs[a]) for a in env.agents})
        lifted = infos["robot_0"]["lifted"]
    assert lifted >= 1


def test_import_targets_resolve_to_policies() -> None:
    scenario = Scenario()
    as_function = import_policy("examples.wall_follower:policy", scenario)
    as_class = import_policy("examples.wall_follower:WallFollower", scenario)
    assert isinstance(as_function, CallablePolicy)
    assert isinstance(as_class, WallFollower) and as_class.scenario == scenario
    obs = observation_space(scenario).sample()[None, :]
    robot = np.zeros(1, dtype=np.int64)
    assert np.array_equal(as_function.act(obs, robot).actions, as_class.act(obs, robot).actions)


def test_outside_policy_runs_in_the_runtime_under_faults() -> None:
    from faults.schedule import FaultSchedule

    scenario = Scenario(task_size=4, horizon=150)
    faults = FaultSchedule.model_validate(
        {"faults": [{"kind": "crash_stop", "robots": {"ids": [0, 1]}, "at": 5.0}]}
    )
    record = Runtime(
        scenario, wrap_callable(policy, scenario), RuntimeConfig(jitter=0.1), seed=0, faults=faults
    ).run()
    assert record.decisions > 0 and record.robot_downtime > 0


def test_byo_campaign_file_expands_with_its_import_policies() -> None:
    spec = load_campaign(ROOT / "examples" / "byo_policy.toml")
    cells = expand(spec)
    assert {c.policy.name for c in cells} == {
        "wall_follower",
        "wall_follower_class",
        "beacon",
        "random",
        "greedy",
    }
    assert all(c.faults.faults for c in cells)  # every cell is evaluated under faults


def test_outside_policy_runs_through_a_small_campaign(tmp_path: Path) -> None:
    text = (ROOT / "examples" / "byo_policy.toml").read_text()
    text = text.replace("seeds = [0, 1]", "seeds = [0]").replace("episodes = 2", "episodes = 1")
    text = text.replace("team = [1, 3]", "team = [3]")
    path = tmp_path / "byo.toml"
    path.write_text(text)
    summary = run_campaign(load_campaign(path), tmp_path / "out", executor="serial")
    assert summary.ran == summary.cells == 10 and summary.episodes == 10
    store = Store(tmp_path / "out")
    try:
        frame = store.episodes_frame()
    finally:
        store.close()
    assert len(frame) == 10
    ours = frame[frame["policy"].str.startswith("wall_follower")]
    assert len(ours) == 4 and (ours["decisions"] > 0).all()
    talking = frame[frame["policy"] == "beacon"]
    assert (talking["messages_sent"] > 0).all() and (talking["messages_delivered"] > 0).all()
    assert (frame[frame["policy"] != "beacon"]["messages_sent"] == 0).all()
    again = run_campaign(load_campaign(path), tmp_path / "out", executor="serial")
    assert again.ran == 0 and again.skipped == 10  # resumable like any campaign


def test_a_communicating_outside_policy_acts_on_its_teammates_reports() -> None:
    """The beacon's own format: a robot that sees no box heads for the box a teammate
    reported, and the runtime delivers those reports without knowing their format."""
    from examples.beacon import Beacon

    scenario = Scenario()
    beacon = Beacon(scenario)
    side = 2 * scenario.sight_radius + 1
    sees = np.zeros(3 * side * side + 3, dtype=np.float32)
    sees[-3:] = (0.0, 0.0, 1.0)  # at (0, 0), capacity 1
    sees[2 * side * side : 3 * side * side] = 1.0  # walls all round (nothing in sight)
    sees[2 * side * side + (2 * side + 3)] = 0.0  # ...but the cell to the right is free
    sees[2 * side * side + (3 * side + 2)] = 0.0  # ...and the cell below
    report = np.array([[0.0, 7.0, 1.0, 2.0]], dtype=np.float32)  # a box at (0, 7), age 2
    towards = beacon.act(sees[None], np.array([0]), report).actions[0]
    away = beacon.act(sees[None], np.array([0]), report * [1, 0, 1, 1] + [9, 0, 0, 0]).actions[0]
    assert towards == Action.RIGHT and away == Action.DOWN
    messages = np.array([[[-1, -1, 0], [4, 4, 2.0], [1, 1, 1.0]]], dtype=np.float32)
    fresh = beacon.integrate(messages, np.array([[np.inf, 3.0, 1.0]]), np.array([0]))
    assert fresh.tolist() == [[1.0, 1.0, 1.0, 1.0]]  # the freshest report wins
    record = Runtime(
        Scenario(task_size=4, horizon=150),
        Beacon(),
        RuntimeConfig(jitter=0.1, network=NetworkConfig()),
        seed=0,
    ).run()
    assert record.messages_sent > 0 and record.messages_delivered > 0
