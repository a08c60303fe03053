"""Common random numbers: every policy and every fault level plays the same episodes.

The env's reset seed, the clock instants and the crash instants come from the root seed
alone; a fault's level moves none of them, nor another fault's draws.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from examples.counter_env import CounterEnv
from testbed.adapters.pettingzoo import parallel_env
from testbed.foreign import Action, ForeignRunner
from tests.foreign.helpers import Logging, config, increments, schedule

CLOCKS = {"periods": [1.0, 2.5, 1.7], "jitter": 0.4}  # random phases


class RandomTeam:
    """Uniform random actions from each agent's policy stream (``reset``)."""

    def __init__(self, n_actions: int) -> None:
        self.n_actions = n_actions
        self.rngs: dict[str, np.random.Generator] = {}

    def reset(self, rngs: Mapping[str, np.random.Generator]) -> None:
        self.rngs = dict(rngs)

    def act(self, observations: Mapping[str, np.ndarray]) -> Mapping[str, Action]:
        return {a: int(self.rngs[a].integers(self.n_actions)) for a in observations}


def test_two_policies_see_the_same_resets_clocks_and_crashes() -> None:
    faults = schedule(
        {"kind": "crash_recover", "robots": {"ids": [1, 2]}, "mtbf": 8.0, "mttr": 3.0}
    )
    cfg = config(40, clocks=CLOCKS, trace=True)
    for seed in range(4):
        records = []
        for policy in (Logging(lambda a, n: 1), Logging(lambda a, n: n % 2), RandomTeam(2)):
            env = CounterEnv(n_agents=3, max_steps=40)
            records.append(ForeignRunner(lambda env=env: env, policy, cfg).episode(seed, faults))
        first = records[0]
        assert first.n_decisions > 0 and first.fault_totals()["crashes"] > 0
        for other in records[1:]:
            assert other.reset_seed == first.reset_seed
            assert other.decisions == first.decisions
            assert other.faults == first.faults
            assert [t.down for t in other.trace or ()] == [t.down for t in first.trace or ()]
        # ... and another seed moves them
        assert (
            records[0].decisions
            != ForeignRunner(lambda: CounterEnv(3, 40), Logging(), cfg)
            .episode(seed + 100, faults)
            .decisions
        )


def test_fault_levels_the_policy_ignores_play_the_same_episode() -> None:
    """Slip levels and noise levels (the always-increment policy ignores what it sees): the
    same reset, clocks and crash instants; noise levels even the same counters."""
    crash = {"kind": "crash_recover", "robots": {"ids": [0]}, "mtbf": 6.0, "mttr": 2.0}
    cfg = config(60, clocks=CLOCKS)
    by_level = {}
    for kind, key, levels in [
        ("actuator_slip", "p", (0.0, 0.3, 0.9)),
        ("sensor_noise", "std", (0.0, 0.05, 0.5)),
    ]:
        for level in levels:
            env = CounterEnv(n_agents=3, max_steps=60)
            faults = schedule(crash, {"kind": kind, "robots": {"ids": [1, 2]}, key: level})
            record = ForeignRunner(lambda env=env: env, Logging(), cfg).episode(5, faults)
            by_level[kind, level] = (
                record,
                [increments(env.history, a) for a in env.possible_agents],
            )
    base, base_counts = by_level["actuator_slip", 0.0]
    for (kind, level), (record, counts) in by_level.items():
        assert record.reset_seed == base.reset_seed
        np.testing.assert_equal(record.reset_observations, base.reset_observations)
        assert record.decisions == base.decisions, (kind, level)
        assert record.faults["a0"] == base.faults["a0"]  # the crash instants
        if kind == "sensor_noise":
            assert counts == base_counts
    # a higher slip level slips a superset of the lower's ticks (the same uniforms)
    low, high = (by_level["actuator_slip", p][1][1] for p in (0.3, 0.9))
    assert set(high) <= set(low)


def test_box_world_policies_share_resets_and_decision_instants() -> None:
    """On the box world's own env: a random and an always-stay policy see the same first
    observations and decide at the same instants (up to the shorter episode)."""
    cfg = config(80, noop=0, clocks={"period": 1.0, "jitter": 0.5})
    faults = schedule({"kind": "crash_recover", "robots": {"count": 2}, "mtbf": 20.0, "mttr": 5.0})
    for seed in range(3):
        a = ForeignRunner(lambda: parallel_env(task_size=3, horizon=80), RandomTeam(6), cfg)
        b = ForeignRunner(lambda: parallel_env(task_size=3, horizon=80), lambda obs: 0, cfg)
        ra, rb = a.episode(seed, faults), b.episode(seed, faults)
        assert ra.reset_seed == rb.reset_seed
        np.testing.assert_equal(ra.reset_observations, rb.reset_observations)
        cut = min(ra.length, rb.length)
        for agent in a.agents:
            assert [t for t in ra.decisions[agent] if t < cut] == [
                t for t in rb.decisions[agent] if t < cut
            ]
