"""Lock-step runtime == batched world, messages included.

A tiny CE-DQN is trained here; then, for many seeds, one episode runs (a) in the
batched world with the trainer's ``Mailbox`` fed by the network model as a
tick channel (``faults.channel.NetworkChannel``) and (b) in the lock-step
runtime with the same network configuration. Same root seed, so the same
world, the same per-robot policy streams and the same per-link network
streams: every action, every send decision, every ``b_i`` and the episode
record must be identical, with losses, late copies and reordering.
"""

from __future__ import annotations

import numpy as np
import pytest

from faults.channel import NetworkChannel
from faults.network import DelayModel, LossModel, NetworkConfig
from policies.cedqn import CEDQNPolicy
from policies.train.config import TrainConfig
from policies.train.loop import train
from testbed.runtime import Runtime, RuntimeConfig, run_seeds
from testbed.world.batched import BatchedWorld
from testbed.world.comms import Mailbox
from testbed.world.protocol import Decision
from testbed.world.rules import message_costs
from testbed.world.scenario import Scenario, paper_team

SEEDS = range(50)
NETWORKS = {
    "late_and_lossy": NetworkConfig(
        delay=DelayModel(kind="constant", mean=1.5), loss=LossModel(kind="bernoulli", p=0.3)
    ),
    "reordering": NetworkConfig(
        delay=DelayModel(kind="exponential", mean=0.8), loss=LossModel(kind="bernoulli", p=0.2)
    ),
}


def scenario_of(team: int) -> Scenario:
    return paper_team(team, task_size=4, horizon=30, grid_size=6).with_(
        **{"rewards.message_cost": 0.02}
    )


@pytest.fixture(scope="module", params=[1, 4], ids=["team1", "team4"])
def talker(request: pytest.FixtureRequest) -> tuple[Scenario, CEDQNPolicy]:
    scenario = scenario_of(request.param)
    config = TrainConfig(
        total_steps=1500, n_worlds=8, learning_starts=100, hidden=(32,), gate_hidden=(16,)
    )
    policy = train("cedqn", scenario, config, seed=0, progress=False).policy
    assert isinstance(policy, CEDQNPolicy)
    # a threshold at the median send probability, so the gate both opens and shuts
    world = BatchedWorld(scenario, 16)
    obs = world.reset(seed=1)
    policy.threshold = float(np.median(policy.send_probability(obs)))
    return scenario, policy


class Recorder:
    """Wraps a communicating policy and logs every decision the runtime asks of it."""

    communicates = True

    def __init__(self, inner: CEDQNPolicy) -> None:
        self.inner, self.name = inner, inner.name
        self.message_size, self.integrated_size = inner.message_size, inner.integrated_size
        self.log: list[tuple[int, int, bool, np.ndarray]] = []

    def encode(self, obs: np.ndarray) -> np.ndarray:
        return self.inner.encode(obs)

    def integrate(self, messages: np.ndarray, ages: np.ndarray, receiver: np.ndarray) -> np.ndarray:
        return self.inner.integrate(messages, ages, receiver)

    def reset(self, batch_rows: np.ndarray | None = None) -> None:
        self.inner.reset(batch_rows)

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        decision = self.inner.act(obs, robot, integrated, rng)
        assert decision.send is not None and integrated is not None
        self.log.append(
            (int(robot[0]), int(decision.actions[0]), bool(decision.send[0]), integrated[0].copy())
        )
        return decision


def batched_episode(
    policy: CEDQNPolicy, scenario: Scenario, network: NetworkConfig, seed: int, period: float
) -> tuple[list[list[tuple[int, int, bool, np.ndarray]]], dict[str, float]]:
    """One episode in the batched world with the trainer's mailbox on the network channel;
    per tick, each robot's (robot, action, send, b_i), and the episode's figures."""
    n = scenario.n_robots
    seeds = run_seeds(seed, n)
    world = BatchedWorld(scenario, 1)
    obs = world.reset([seeds.world])
    rngs = [np.random.default_rng(s) for s in seeds.policies]
    channel = NetworkChannel(network, seeds.network, n, policy.message_size, period)
    box = Mailbox(1, n, policy.message_size, channel)
    policy.reset()
    ticks, team_return, sent = [], 0.0, 0
    for _ in range(scenario.horizon):
        box.deliver()
        b = box.integrated(policy)[0]
        decisions = [
            policy.act(obs[0, i][None], np.array([i]), b[i][None], rngs[i]) for i in range(n)
        ]
        actions = np.array([[int(d.actions[0]) for d in decisions]])
        send = np.array([[bool(d.send[0]) for d in decisions if d.send is not None]])
        result = world.step(actions)
        box.send(send, np.stack([d.message[0] for d in decisions if d.message is not None])[None])
        team_return += float(result.rewards.sum() - message_costs(send, scenario.rewards).sum())
        sent += int(send.sum())
        ticks.append([(i, int(actions[0, i]), bool(send[0, i]), b[i]) for i in range(n)])
        obs = result.obs
        if result.info["done"][0]:
            break
    done = bool(result.terminated[0])
    figures = {
        "completed": float(done),
        "completion_time": float(result.info["t"][0]) * period if done else np.nan,
        "boxes_lifted": float(result.info["lifted"][0]),
        "team_return": team_return,
        "messages_sent": float(sent),
        "messages_delivered": float(channel.network.stats.delivered),
        "messages_dropped": float(channel.network.stats.dropped),
    }
    return ticks, figures


@pytest.mark.parametrize(
    ("network", "period"),
    [
        ("late_and_lossy", 1.0),
        ("reordering", 2.0),
        pytest.param("late_and_lossy", 2.0, marks=pytest.mark.slow),
        pytest.param("reordering", 1.0, marks=pytest.mark.slow),
    ],
)
def test_lockstep_runtime_equals_batched_world_with_messages(
    talker: tuple[Scenario, CEDQNPolicy], network: str, period: float
) -> None:
    scenario, policy = talker
    config = NETWORKS[network]
    if period != 1.0:  # delays scale with the period: the same schedule in periods
        config = config.model_copy(
            update={"delay": config.delay.model_copy(update={"mean": config.delay.mean * period})}
        )
    sends = silences = late = 0
    for seed in SEEDS:
        ticks, batched = batched_episode(policy, scenario, config, seed, period)
        recorder = Recorder(policy)
        runtime_config = RuntimeConfig(lockstep=True, phase="zero", period=period, network=config)
        record = Runtime(scenario, recorder, runtime_config, seed=seed).run()
        per_robot: dict[int, list[tuple[int, int, bool, np.ndarray]]] = {}
        for entry in recorder.log:
            per_robot.setdefault(entry[0], []).append(entry)
        for k, tick in enumerate(ticks):
            for robot, action, send, b in tick:
                _, r_action, r_send, r_b = per_robot[robot][k]
                assert (r_action, r_send) == (action, send), (seed, k, robot)
                np.testing.assert_array_equal(r_b, b, err_msg=f"b_i seed {seed} tick {k} {robot}")
                sends += send
                silences += not send
        assert all(len(v) >= len(ticks) for v in per_robot.values())
        assert record.completed == bool(batched["completed"]), seed
        if record.completed:
            assert record.completion_time == pytest.approx(batched["completion_time"])
        assert record.boxes_lifted == batched["boxes_lifted"]
        assert record.team_return == pytest.approx(batched["team_return"], abs=1e-9)
        assert record.messages_sent == batched["messages_sent"]
        assert record.messages_delivered == batched["messages_delivered"]
        assert record.messages_dropped == batched["messages_dropped"]
        late += record.messages_dropped
    assert sends > 100 and silences > 100  # the gate both opened and shut
    assert late > 0  # copies were really lost
