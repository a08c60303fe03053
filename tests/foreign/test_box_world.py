"""The foreign runner on the box world's own PettingZoo env, and the differential test.

Run lock-step (period 1, zero phase, no jitter, no faults) through the foreign runner,
the box world's PettingZoo env must play exactly the episode the native path plays:
``BatchedWorld(scenario, 1).reset(seed=reset_seed)`` stepped with the same deterministic
policy (the greedy baseline on the same observations with the same per-robot streams,
or a fixed action table). Equal team returns (bit for bit), lengths and completion.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pytest

from policies.baselines import GreedyPolicy
from testbed.adapters.pettingzoo import BoxLiftingParallelEnv, parallel_env
from testbed.foreign import Action, EnvSpec, ForeignRunner, foreign_seeds
from testbed.world.batched import BatchedWorld
from testbed.world.scenario import Action as Move
from testbed.world.scenario import Scenario
from tests.foreign.helpers import config, schedule

WORLDS: dict[str, dict[str, Any]] = {
    "team1": {"task_size": 4, "horizon": 100},
    "team4": {"team": 4, "task_size": 6, "horizon": 80},
}
LOCKSTEP = {"lockstep": True, "phase": "zero"}


def lifted_all(env: BoxLiftingParallelEnv, infos: Mapping[str, Mapping[str, object]]) -> bool:
    return bool(env.world_state.lifted[0] >= env.scenario.task_size)


class GreedyTeam:
    """The greedy baseline on the PettingZoo observations, robot i on its own stream."""

    def __init__(self, scenario: Scenario) -> None:
        self.greedy = GreedyPolicy(scenario)
        self.rngs: dict[str, np.random.Generator] = {}

    def reset(self, rngs: Mapping[str, np.random.Generator]) -> None:
        self.greedy.reset()
        self.rngs = dict(rngs)

    def act(self, observations: Mapping[str, np.ndarray]) -> Mapping[str, Action]:
        out: dict[str, Action] = {}
        for agent, obs in observations.items():
            robot = np.array([int(agent.removeprefix("robot_"))])
            out[agent] = int(self.greedy.act(obs[None], robot, None, self.rngs[agent]).actions[0])
        return out


class Table:
    """A fixed action table [T, N] read by decision count (lock-step: the tick)."""

    def __init__(self, table: np.ndarray) -> None:
        self.table, self.calls = table, 0

    def reset(self, rngs: Mapping[str, np.random.Generator]) -> None:
        self.calls = 0

    def act(self, observations: Mapping[str, np.ndarray]) -> Mapping[str, Action]:
        row = self.table[self.calls]
        self.calls += 1
        return {a: int(row[int(a.removeprefix("robot_"))]) for a in observations}


def native(
    scenario: Scenario, reset_seed: int, choose: Any, horizon: int
) -> tuple[float, int, bool]:
    """The batched world's episode: team return (summed per robot, then over robots),
    length, completed."""
    world = BatchedWorld(scenario, 1)
    obs = world.reset(seed=reset_seed)
    returns = np.zeros(scenario.n_robots)
    for k in range(horizon):
        result = world.step(np.array([choose(k, obs[0])]))
        for i in range(scenario.n_robots):
            returns[i] += result.rewards[0, i]
        obs = result.obs
        if result.terminated[0] or result.truncated[0]:
            return float(sum(returns.tolist())), k + 1, bool(result.terminated[0])
    raise AssertionError("the native episode did not end at its horizon")


def native_greedy(scenario: Scenario, seed: int) -> Any:
    """The greedy baseline on the batched world's observations, robot i on the stream the
    foreign runner gives agent i."""
    greedy, n = GreedyPolicy(scenario), scenario.n_robots
    rngs = [np.random.default_rng(s) for s in foreign_seeds(seed, n).policies]

    def choose(k: int, obs: np.ndarray) -> list[int]:
        return [
            int(greedy.act(obs[i][None], np.array([i]), None, rngs[i]).actions[0]) for i in range(n)
        ]

    return choose


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_greedy_through_the_foreign_runner_equals_the_batched_world(world: str) -> None:
    fields = WORLDS[world]
    scenario = parallel_env(**fields).scenario
    n, horizon = scenario.n_robots, scenario.horizon
    runner = ForeignRunner(
        lambda: parallel_env(**fields),
        GreedyTeam(scenario),
        config(horizon, clocks=LOCKSTEP),
        success=lifted_all,  # type: ignore[arg-type]
    )
    completed = 0
    for seed in range(25):
        record = runner.episode(seed)
        choose = native_greedy(scenario, seed)
        team, length, done = native(scenario, record.reset_seed, choose, horizon)
        assert record.team_return == team, seed  # bit for bit
        assert (record.length, record.terminated, record.success) == (length, done, done)
        assert record.truncated == (not done)
        assert record.n_decisions == n * length
        completed += done
    assert completed > 0  # the comparison covers completed episodes too


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_a_fixed_action_table_through_the_foreign_runner_equals_the_batched_world(
    world: str,
) -> None:
    fields = WORLDS[world]
    scenario = parallel_env(**fields).scenario
    n, horizon = scenario.n_robots, scenario.horizon
    for seed in range(15):
        table = np.random.default_rng(seed).choice([0, 1, 2, 3, 4, 5, 5, 5], size=(horizon, n))
        runner = ForeignRunner(
            lambda: parallel_env(**fields), Table(table), config(horizon, clocks=LOCKSTEP)
        )
        record = runner.episode(1000 + seed)
        team, length, done = native(
            scenario, record.reset_seed, lambda k, o, t=table: t[k], horizon
        )
        assert (record.team_return, record.length, record.terminated) == (team, length, done)


class RandomTeam:
    def reset(self, rngs: Mapping[str, np.random.Generator]) -> None:
        self.rngs = dict(rngs)

    def act(self, observations: Mapping[str, np.ndarray]) -> Mapping[str, Action]:
        return {a: int(self.rngs[a].integers(6)) for a in observations}


def test_random_policy_on_the_box_world_under_faults() -> None:
    """A few episodes from an EnvSpec, with clocks out of phase, crashes, slip, latency,
    noise and dropout: records that add up."""
    spec = EnvSpec(
        factory="testbed.adapters.pettingzoo:parallel_env",
        kwargs={"team": 3, "task_size": 3, "horizon": 120},
        name="box_lifting",
    )
    cfg = config(
        120,
        noop=int(Move.STAY),
        trace=True,
        dropout_fill="last",
        clocks={"period": 1.5, "jitter": 0.2, "latency": 1},
    )
    faults = schedule(
        {"kind": "crash_recover", "robots": {"fraction": 0.5}, "mtbf": 30.0, "mttr": 8.0},
        {"kind": "actuator_slip", "robots": {"count": 2}, "p": 0.2},
        {"kind": "sensor_noise", "robots": {"ids": [0]}, "std": 0.05},
        {"kind": "sensor_dropout", "robots": {"ids": [1]}, "p": 0.3},
    )
    runner = ForeignRunner(spec, RandomTeam(), cfg, success=lifted_all)  # type: ignore[arg-type]
    for seed in range(3):
        record = runner.episode(seed, faults)
        assert record.env == "box_lifting"
        assert 0 < record.length <= 120 and record.trace is not None
        assert len(record.trace) == record.length
        assert record.success == record.terminated  # no env-side crashes here
        assert record.truncated == (not record.terminated)
        for agent in runner.agents:
            down = {t.tick for t in record.trace if agent in t.down}
            assert not down & set(record.decisions[agent])
        totals = record.fault_totals()
        assert totals["slips"] > 0 and totals["noisy_senses"] > 0 and totals["dropouts"] > 0
        assert np.isfinite(record.team_return)
    runner.close()


def test_a_noop_outside_the_action_space_is_refused_in_one_line() -> None:
    """The box world's message mode has Dict actions: a declared no-op of 0 is not one
    (Dict no-ops are not expressible yet)."""
    with pytest.raises(ValueError, match=r"^noop: 0 for agent 'robot_0' is outside Dict") as err:
        ForeignRunner(
            lambda: parallel_env(task_size=2, horizon=20, message_size=2),
            lambda obs: 0,
            config(20),
        )
    assert "\n" not in str(err.value)
