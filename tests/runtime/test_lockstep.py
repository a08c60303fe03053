"""Lock-step equivalence: the SimPy runtime reproduces the batched world exactly."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policies.base import ScriptedPolicy
from testbed.runtime import Runtime, RuntimeConfig, run_seeds
from testbed.world.batched import BatchedWorld
from testbed.world.rules import step
from testbed.world.scenario import Scenario
from testbed.world.state import draw_episode, initial_state
from tests.support.strategies import scenarios

LOCKSTEP = RuntimeConfig(lockstep=True, phase="zero")


@settings(max_examples=60, deadline=None)
@given(scenario=scenarios(), seed=st.integers(0, 2**31 - 1), data=st.data())
def test_lockstep_runtime_matches_batched_rules(
    scenario: Scenario, seed: int, data: st.DataObject
) -> None:
    n = scenario.n_robots
    table = np.array(
        data.draw(
            st.lists(
                st.lists(st.sampled_from([0, 1, 2, 3, 4, 5, 5]), min_size=n, max_size=n),
                min_size=scenario.horizon,
                max_size=scenario.horizon,
            )
        )
    )
    runtime = Runtime(scenario, ScriptedPolicy(table), LOCKSTEP, seed=seed, keep_history=True)
    record = runtime.run()

    rng = np.random.default_rng(run_seeds(seed, n).world)
    state = initial_state(scenario, [draw_episode(rng, scenario)])
    assert runtime.history is not None
    team_return, failed = 0.0, 0
    for k, expected in enumerate(runtime.history):
        for name, value in state.__dict__.items():
            np.testing.assert_array_equal(getattr(expected, name), value, err_msg=f"{name} @ {k}")
        if k == len(runtime.history) - 1:
            break
        state, outcome = step(state, table[k][None], scenario)
        np.testing.assert_array_equal(runtime.rewards_history[k], outcome.rewards[0])
        team_return += float(outcome.rewards.sum())
        failed += int(outcome.lift_failed.sum())
    # the runtime's scoring (step cost per decision, failed lifts once) is the batched world's
    assert record.team_return == pytest.approx(team_return, abs=1e-9)
    assert record.failed_lifts == failed
    done = bool(state.lifted[0] >= scenario.task_size)
    assert record.completed == done
    assert done or int(state.t[0]) == scenario.horizon
    if done:
        assert record.completion_time == float(state.t[0])


def test_lockstep_matches_batched_world_object() -> None:
    """Same check through BatchedWorld's public API, on a paper team."""
    from testbed.world.scenario import paper_team

    scenario = paper_team(2, task_size=3, horizon=60, grid_size=5)
    table = np.random.default_rng(4).choice([0, 1, 2, 3, 4, 5, 5, 5], size=(60, 6))
    runtime = Runtime(scenario, ScriptedPolicy(table), LOCKSTEP, seed=9, keep_history=True)
    record = runtime.run()
    world = BatchedWorld(scenario, 1)
    world.reset([run_seeds(9, 6).world])
    assert runtime.history is not None
    for k in range(len(runtime.history) - 1):
        np.testing.assert_array_equal(world.state.robot_pos, runtime.history[k].robot_pos)
        result = world.step(table[k][None])
    assert bool(result.terminated[0]) == record.completed
    assert record.boxes_lifted == int(result.info["lifted"][0])
