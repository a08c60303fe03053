"""The batch-1 message paths used by the SimPy runtime equal the batched ones exactly."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from policies.messages import encode_message, integrate, message_size
from testbed.observe import observe
from testbed.scenario import Scenario
from testbed.state import draw_episode, initial_state
from tests.strategies import scenarios


@settings(max_examples=80, deadline=None)
@given(scenario=scenarios(), seed=st.integers(0, 2**32 - 1))
def test_batch_one_paths_match_batched(scenario: Scenario, seed: int) -> None:
    rng = np.random.default_rng(seed)
    states = initial_state(scenario, [draw_episode(rng, scenario) for _ in range(3)])
    obs = observe(states, scenario).reshape(-1, observe(states, scenario).shape[-1])
    batched = encode_message(obs, scenario)
    for k in range(len(obs)):
        np.testing.assert_array_equal(encode_message(obs[k : k + 1], scenario)[0], batched[k])

    n = scenario.n_robots
    if n < 2:
        return
    messages = rng.random((4, n, message_size(scenario))).astype(np.float32)
    ages = np.where(rng.random((4, n)) < 0.3, np.inf, rng.exponential(3.0, (4, n)))
    receiver = rng.integers(0, n, size=4)
    together = integrate(messages, ages, receiver, scenario)
    for k in range(4):
        one = integrate(messages[k : k + 1], ages[k : k + 1], receiver[k : k + 1], scenario)
        np.testing.assert_array_equal(one[0], together[k])
