"""``TrainConfig.team_reward``: training rewards share the team's lift reward, costs stay own."""

from __future__ import annotations

import numpy as np

from policies.train.config import TrainConfig
from policies.train.loop import share_lift_rewards, train
from testbed.world.scenario import Scenario

TINY = Scenario(grid_size=5, task_size=3, horizon=40, boxes={"on_grid": 2}).with_(
    **{"team.standard": 2, "team.disturbance": 1}
)


def test_share_lift_rewards_by_hand() -> None:
    # one world, 4 robots, step cost 0.01: robots 0 and 1 lifted a heavy box (0.5 each),
    # robot 2 failed a lift (cost 0.1) and sent a message (cost 0.05), robot 3 is dead
    env = np.array([[0.49, 0.49, -0.11, 0.0]])
    sent = np.array([[0.0, 0.0, 0.05, 0.0]])
    success = np.array([[True, True, False, False]])
    alive = np.array([[True, True, True, False]])
    own = share_lift_rewards(env - sent, env, success, alive, 0.01, 0.0)
    np.testing.assert_allclose(own, env - sent)  # weight 0: the scenario's rewards
    team = share_lift_rewards(env - sent, env, success, alive, 0.01, 1.0)
    # every live robot gets the team's 1.0 lift reward, minus its own costs; the dead get 0
    np.testing.assert_allclose(team, [[0.99, 0.99, 1.0 - 0.16, 0.0]])
    half = share_lift_rewards(env - sent, env, success, alive, 0.01, 0.5)
    np.testing.assert_allclose(half, [[0.74, 0.74, 0.5 - 0.16, 0.0]])


def test_team_reward_changes_training_but_not_the_curve_returns() -> None:
    """The curve reports the scenario's returns; only replay (so learning) sees the share."""
    budget = TrainConfig(
        total_steps=400,
        n_worlds=8,
        learning_starts=16,
        batch_size=16,
        buffer_size=500,
        team_reward=0.0,
    )
    team = {"team_reward": 1.0}
    # without updates the acting is the same, so the curves must be identical
    frozen = budget.model_copy(update={"learning_starts": 10_000})
    a = train("dqn", TINY, frozen, seed=3, progress=False).curve
    b = train("dqn", TINY, frozen.model_copy(update=team), seed=3, progress=False).curve
    assert len(a) and a.drop(columns="wall_s").equals(b.drop(columns="wall_s"))
    # with updates the shared reward changes what is learned
    plain = train("dqn", TINY, budget, seed=3, progress=False).policy.q
    shared = train("dqn", TINY, budget.model_copy(update=team), seed=3, progress=False).policy.q
    diff = [
        float((x - y).detach().abs().max())
        for x, y in zip(plain.parameters(), shared.parameters(), strict=True)
    ]
    assert max(diff) > 1e-4
