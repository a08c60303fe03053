"""Smoke training of every policy kind, determinism, checkpoints and baselines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from policies.base import RandomPolicy
from policies.baselines import GreedyPolicy, OracleController, evaluate_oracle
from policies.checkpoint import load, save
from policies.checkpoint_files import read_metadata
from policies.lockstep import lockstep_episodes
from policies.train.config import TrainConfig
from policies.train.curves import CURVE_COLUMNS
from policies.train.loop import train
from testbed.world.batched import BatchedWorld
from testbed.world.scenario import Scenario, paper_team

TINY = Scenario(grid_size=5, task_size=3, horizon=40, boxes={"on_grid": 2}).with_(
    **{"team.standard": 2, "team.disturbance": 1}
)
BUDGET = TrainConfig(
    total_steps=400, n_worlds=8, learning_starts=16, batch_size=16, buffer_size=500
)


@pytest.mark.parametrize("kind", ["dqn", "cedqn"])
@pytest.mark.parametrize("shared", [False, True])
def test_smoke_training(kind: str, shared: bool, tmp_path: Path) -> None:
    config = BUDGET.model_copy(update={"shared": shared, "robot_dropout": 0.01})
    result = train(kind, TINY, config, seed=3, progress=False, curve_path=tmp_path / "c.csv")
    assert list(result.curve.columns) == CURVE_COLUMNS
    assert len(result.curve) > 0
    assert pd.read_csv(tmp_path / "c.csv").shape == result.curve.shape
    df = lockstep_episodes(result.policy, TINY, episodes=5, seed=1)
    assert len(df) == 5
    if kind == "cedqn":
        assert result.curve["send_rate"].between(0, 1).all()


def test_training_is_deterministic() -> None:
    a = train("cedqn", TINY, BUDGET, seed=7, progress=False)
    b = train("cedqn", TINY, BUDGET, seed=7, progress=False)
    pd.testing.assert_frame_equal(
        a.curve.drop(columns=["wall_s"]), b.curve.drop(columns=["wall_s"])
    )
    for pa, pb in zip(a.policy.q.parameters(), b.policy.q.parameters(), strict=True):
        assert np.array_equal(pa.detach().numpy(), pb.detach().numpy())


@pytest.mark.parametrize("kind", ["dqn", "cedqn"])
def test_checkpoint_round_trip(kind: str, tmp_path: Path) -> None:
    result = train(kind, TINY, BUDGET, seed=1, progress=False)
    path = save(tmp_path / "pol", result.policy, TINY, result.config, result.summary, seed=1)
    assert path.suffix == ".safetensors"
    meta = read_metadata(path)
    assert meta["kind"] == kind and meta["observation_layout"]["size"] == 3 * 25 + 3
    loaded = load(path, TINY)
    world = BatchedWorld(TINY, 4)
    obs = world.reset(5).reshape(4 * TINY.n_robots, -1)
    robots = np.tile(np.arange(TINY.n_robots), 4)
    integrated = None
    if result.policy.communicates:
        integrated = np.random.default_rng(0).random((len(obs), loaded.b_size)).astype(np.float32)  # type: ignore[union-attr]
    before = result.policy.act(obs, robots, integrated, np.random.default_rng(9))
    after = loaded.act(obs, robots, integrated, np.random.default_rng(9))
    assert np.array_equal(before.actions, after.actions)
    if kind == "cedqn":
        assert before.send is not None and after.send is not None
        assert np.array_equal(before.send, after.send)


def test_mismatched_checkpoint_is_refused(tmp_path: Path) -> None:
    result = train("dqn", TINY, BUDGET, seed=1, progress=False)
    path = save(tmp_path / "pol", result.policy, TINY, result.config)
    with pytest.raises(ValueError, match="observation layout does not match"):
        load(path, TINY.with_(sight_radius=1))
    with pytest.raises(ValueError, match="observation layout does not match"):
        load(path, TINY.with_(grid_size=6))
    with pytest.raises(ValueError, match="robots"):
        load(path, TINY.with_(**{"team.standard": 3}))


def test_baselines_rank_as_expected() -> None:
    scenario = paper_team(1, task_size=6, horizon=200)
    rnd = lockstep_episodes(RandomPolicy(), scenario, episodes=10, seed=0)
    greedy = lockstep_episodes(GreedyPolicy(scenario), scenario, episodes=10, seed=0)
    oracle = pd.DataFrame(evaluate_oracle(scenario, episodes=10, seed=0))
    assert oracle["success"].mean() == 1.0
    assert greedy["success"].mean() >= rnd["success"].mean()
    assert oracle["length"].mean() < greedy["length"].mean() < rnd["length"].mean()


def test_oracle_actions_shape_and_greedy_batch1() -> None:
    scenario = paper_team(4)
    world = BatchedWorld(scenario, 3)
    obs = world.reset(0)
    actions = OracleController(0).act_state(world.state, scenario)
    assert actions.shape == (3, scenario.n_robots)
    greedy = GreedyPolicy(scenario)
    rng = np.random.default_rng(0)
    d = greedy.act(obs[0, 2][None], np.array([2]), None, rng)
    assert d.actions.shape == (1,) and 0 <= d.actions[0] <= 5
    greedy.reset()
    assert greedy.waits == {}
