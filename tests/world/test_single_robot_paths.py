"""The runtime's single-robot fast paths agree with the batched rulebook and observations."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from testbed.world.observe import observe, observe_one
from testbed.world.rules import act, move_one
from testbed.world.scenario import Scenario
from testbed.world.state import draw_episode, initial_state
from tests.support.strategies import scenarios


@settings(max_examples=200, deadline=None)
@given(scenario=scenarios(), seed=st.integers(0, 2**32 - 1), data=st.data())
def test_move_one_and_observe_one_match_batched(
    scenario: Scenario, seed: int, data: st.DataObject
) -> None:
    state = initial_state(scenario, [draw_episode(np.random.default_rng(seed), scenario)])
    n = scenario.n_robots
    for _ in range(15):
        if data.draw(st.integers(0, 7), label="kill roll") == 0:
            alive = state.alive.copy()
            alive[0, data.draw(st.integers(0, n - 1), label="victim")] = False
            state = state.with_alive(alive)
        full = observe(state, scenario)
        for i in range(n):
            np.testing.assert_array_equal(observe_one(state, scenario, 0, i), full[0, i])
        robot = data.draw(st.integers(0, n - 1), label="robot")
        action = data.draw(st.integers(0, 4), label="action")
        actions = np.zeros((1, n), dtype=np.int64)
        actions[0, robot] = action
        expected, outcome = act(state, actions, scenario)
        state_one, blocked = move_one(state, 0, robot, action, scenario)
        for name, value in expected.__dict__.items():  # every array, not just positions
            np.testing.assert_array_equal(getattr(state_one, name), value, err_msg=name)
        assert blocked == bool(outcome.collided[0, robot])
        state = state_one
