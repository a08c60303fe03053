"""Messages encode what a robot sees; the gate learns to open only where a message pays."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policies.cedqn import CEDQNPolicy, GateLearner
from policies.messages import (
    encode_message,
    integrate,
    integrated_size,
    message_size,
    slot_size,
)
from policies.train.config import TrainConfig
from policies.train.loop import train
from testbed.world.batched import BatchedWorld
from testbed.world.scenario import N_ACTIONS, Action, Scenario, paper_team


def test_message_holds_absolute_box_cells() -> None:
    scenario = paper_team(1)
    world = BatchedWorld(scenario, 8)
    obs = world.reset(2)
    state = world.state
    msg = encode_message(obs.reshape(-1, obs.shape[-1]), scenario).reshape(8, 6, -1)
    assert msg.shape[-1] == message_size(scenario) == 16
    g = scenario.grid_size - 1
    for w in range(8):
        boxes = {
            (int(r), int(c), float(wt))
            for (r, c), wt, on in zip(
                state.box_pos[w], state.box_weight[w], state.box_active[w], strict=True
            )
            if on
        }
        for i in range(6):
            m = msg[w, i]
            assert m[0] == 1.0 and m[1] * g == pytest.approx(state.robot_pos[w, i, 0])
            for k in range(scenario.boxes_on_grid):
                present, r, c, wt = m[4 + 4 * k : 8 + 4 * k]
                if present:
                    assert (round(r * g), round(c * g), float(wt)) in boxes


def test_integrate_skips_receiver_and_squashes_age() -> None:
    scenario = paper_team(1)
    n, size = scenario.n_robots, message_size(scenario)
    messages = np.arange(n, dtype=np.float32)[None, :, None].repeat(size, axis=2)
    ages = np.array([[0.0, 1.0, np.inf, 3.0, 0.0, 0.0]])
    b = integrate(messages, ages, np.array([1]), scenario)
    assert b.shape == (1, integrated_size(scenario))
    slots = b.reshape(n - 1, slot_size(scenario))
    assert slots[:, 0].tolist() == [1, 0, 1, 1, 1]  # teammates 0, 2, 3, 4, 5
    assert slots[:, 1].tolist() == pytest.approx([1.0, 0.0, 0.25, 1.0, 1.0])
    assert slots[0, 2] == 0.0 and slots[2, 2] == 3.0 and not slots[1, 2:].any()


class BoxMessageQ:
    """A stand-in Q: LIFT (0.5) is best iff a teammate's message reports a box, else STAY."""

    def __init__(self, scenario: Scenario, obs_size: int) -> None:
        self.scenario, self.obs_size = scenario, obs_size

    def numpy_forward(self, x: np.ndarray) -> np.ndarray:
        slots = x[..., self.obs_size :].reshape(*x.shape[:-1], -1, slot_size(self.scenario))
        box_known = (slots[..., 0] * slots[..., 2 + 4]).sum(axis=-1) > 0  # first box present
        q = np.zeros((*x.shape[:-1], N_ACTIONS), dtype=np.float32)
        q[..., Action.STAY] = 0.1
        q[..., Action.LIFT] = np.where(box_known, 0.5, 0.0)
        return q


def sees_box(obs: np.ndarray, scenario: Scenario) -> np.ndarray:
    side = 2 * scenario.sight_radius + 1
    return (obs[..., : side * side] > 0).any(axis=-1)


@pytest.mark.parametrize(("cost", "expect_open"), [(0.0, True), (5.0, False)])
def test_gate_opens_where_message_pays(cost: float, expect_open: bool) -> None:
    torch.manual_seed(0)
    scenario = paper_team(1, sight_radius=1)
    # Q input: obs + b, one gate network per robot
    config = TrainConfig(gate_lr=5e-3, gate_hidden=(32,), memory="none", shared=False)
    policy = CEDQNPolicy(scenario, config, torch.Generator().manual_seed(0))
    policy.q = BoxMessageQ(scenario, policy.obs_size)  # type: ignore[assignment]
    learner = GateLearner(policy, config, message_cost=cost)
    world = BatchedWorld(scenario, 64)
    obs = world.reset(0)
    rng = np.random.default_rng(0)
    b = np.zeros((64, 6, policy.b_size), dtype=np.float32)
    alive = np.ones((64, 6))
    for _ in range(300):
        obs = world.step(rng.integers(0, 6, size=(64, 6))).obs
        learner.update(obs, b, alive)
    test_obs = world.step(rng.integers(0, 6, size=(64, 6))).obs
    p = policy.send_probability(test_obs)
    seen = sees_box(test_obs, scenario)
    assert seen.any() and (~seen).any()
    assert (p[~seen] < 0.5).mean() > 0.95  # an empty message never pays
    if expect_open:
        assert (p[seen] > 0.5).mean() > 0.95
    else:
        assert (p[seen] < 0.5).mean() > 0.95


@pytest.mark.slow
def test_gate_send_rate_falls_as_cost_rises() -> None:
    scenario = paper_team(1, task_size=10, horizon=200)
    rates = []
    for cost in (0.0, 0.05, 1.0):
        config = TrainConfig(total_steps=40_000, message_cost=cost)
        curve = train("cedqn", scenario, config, seed=0, progress=False).curve
        rates.append(float(curve["send_rate"].tail(20).mean()))
    assert rates[0] > rates[1] > rates[2]
    assert rates[2] < 0.05


def _box_world(radius: int) -> Scenario:
    """A 6x6 grid, 2 standard robots, one light box on the grid at a time, K = 6."""
    return Scenario(
        grid_size=6,
        task_size=6,
        horizon=60,
        sight_radius=radius,
        boxes={"on_grid": 1, "heavy_fraction": 0.0},
    ).with_(**{"team.standard": 2, "team.disturbance": 0})


def _gate_rates(policy: CEDQNPolicy, scenario: Scenario) -> tuple[float, float]:
    """The trained gate's send rate over states of random play, overall and when the
    sender sees the box."""
    world = BatchedWorld(scenario, 256)
    world.reset(7)
    rng = np.random.default_rng(7)
    sent, sent_seeing, seeing = 0.0, 0.0, 0.0
    for _ in range(20):
        obs = world.step(rng.integers(0, 6, size=(256, 2))).obs
        send = policy.send_probability(obs) > policy.threshold
        sees = sees_box(obs, scenario)
        sent += send.mean()
        sent_seeing += (send & sees).sum()
        seeing += sees.sum()
    return sent / 20, sent_seeing / max(seeing, 1.0)


@pytest.mark.slow
def test_after_training_the_gate_sends_only_where_messages_inform() -> None:
    """Full CE-DQN training at message cost 0.01 on two tasks. With sight radius 1 a robot
    sees 3x3 of the 6x6 grid, so its teammate's message is often the only news of the
    box: the gate opens when the sender sees the box (measured: 64% of such states, 34%
    overall). With sight radius 6 every robot sees the whole grid and a message tells
    nothing new: the gate shuts (measured: 0%). Bounds: at least 40% and 1.5x the
    overall rate in the first, at most 5% in the second."""
    config = TrainConfig(
        total_steps=30_000, message_cost=0.01, n_worlds=16, learning_starts=500, memory="none"
    )
    partial = _box_world(1)
    informed = train("cedqn", partial, config, seed=1, progress=False).policy
    assert isinstance(informed, CEDQNPolicy)
    overall, seeing = _gate_rates(informed, partial)
    assert seeing >= 0.4 and seeing > 1.5 * overall
    full = _box_world(6)
    uninformed = train("cedqn", full, config, seed=1, progress=False).policy
    assert isinstance(uninformed, CEDQNPolicy)
    assert _gate_rates(uninformed, full)[0] <= 0.05
