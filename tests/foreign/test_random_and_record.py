"""``UniformRandom`` (a campaign's ``kind = "random"`` on a foreign env) and
``ForeignEpisode.record`` (an episode in the store's columns).

The random policy draws every action inside its agent's space, from that agent's policy
stream only: one root seed gives one episode, whatever runs beside it. The record says
completed from the success predicate when there is one, else from termination, with the
length as the completion time and nothing for a censored episode.
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from examples.counter_env import CounterEnv, all_counted
from testbed.foreign import ForeignRunner, UniformRandom
from tests.foreign.helpers import config


def test_uniform_random_draws_inside_each_space_from_the_policy_stream() -> None:
    table = {
        "d": spaces.Discrete(3, start=2),
        "m": spaces.MultiDiscrete([2, 5]),
        "b": spaces.MultiBinary(4),
        "x": spaces.Box(-1.0, 2.0, (3,), np.float32),
        "i": spaces.Box(0, 4, (2,), np.int64),
    }
    policy = UniformRandom()
    policy.bind(table)
    draws = []
    for _ in range(2):
        policy.reset({a: np.random.default_rng(7) for a in table})
        draws.append([policy.act(dict.fromkeys(table, np.zeros(1))) for _ in range(50)])
    for step in draws[0]:
        assert all(table[a].contains(action) for a, action in step.items())
    for first, again in zip(*draws, strict=True):  # the streams alone decide
        assert all(np.array_equal(first[a], again[a]) for a in table)
    assert {int(step["d"]) for step in draws[0]} == {2, 3, 4}


def test_uniform_random_refuses_a_space_it_cannot_draw_from() -> None:
    with pytest.raises(ValueError, match="finite Box bounds"):
        UniformRandom().bind({"a": spaces.Box(-np.inf, np.inf, (1,))})


def test_random_episodes_depend_on_the_seed_alone() -> None:
    runner = ForeignRunner(lambda: CounterEnv(3, 30), UniformRandom(), config(30))
    first = [runner.episode(seed).returns for seed in range(4)]
    again = [runner.episode(seed).returns for seed in range(4)]
    assert first == again and len({str(r) for r in first}) > 1
    assert all(0 < total < 90 for r in first for total in [sum(r.values())])


def test_the_record_reads_success_or_termination() -> None:
    reached = ForeignRunner(lambda: CounterEnv(2, 40, target=5), lambda obs: 1, config(50))
    record = reached.episode(0).record(50)
    assert record.completed and record.completion_time == 5.0 and record.horizon == 50.0
    assert record.team_return == 10.0 and record.decisions == 10 and record.robot_downtime == 0
    judged = ForeignRunner(
        lambda: CounterEnv(2, 8, target=5), lambda obs: int(obs[0] < 3), config(50), all_counted
    )
    censored = judged.episode(0).record(50)  # truncated at 8 steps, counters at 3
    assert not censored.completed and censored.completion_time is None
    assert censored.team_return == 6.0
