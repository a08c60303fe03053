"""``BatchedWorld.rollout`` is T calls of ``step``, exactly: the same observations,
rewards, flags, final state, episode returns and random streams, auto-resets included."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from testbed.world.batched import BatchedWorld
from testbed.world.scenario import Scenario, paper_team
from tests.support.strategies import scenarios


def assert_same_world(a: BatchedWorld, b: BatchedWorld) -> None:
    """Same state, same episode returns, same position in every world's random stream."""
    for name, value in a.state.__dict__.items():
        other = getattr(b.state, name)
        assert value.dtype == other.dtype, name
        np.testing.assert_array_equal(value, other, err_msg=name)
    np.testing.assert_array_equal(a.episode_return, b.episode_return)
    for rng_a, rng_b in zip(a._rngs, b._rngs, strict=True):
        assert rng_a.bit_generator.state == rng_b.bit_generator.state


@settings(max_examples=120, deadline=None)
@given(
    scenario=scenarios(),
    batch=st.integers(1, 5),
    seed=st.integers(0, 2**32 - 1),
    data=st.data(),
)
def test_rollout_equals_steps(
    scenario: Scenario, batch: int, seed: int, data: st.DataObject
) -> None:
    n = scenario.n_robots
    # up to three horizons of steps (at most 40 each), so episodes end and restart
    steps = data.draw(st.integers(0, 3 * scenario.horizon + 2), label="steps")
    rng = np.random.default_rng(seed)
    actions = rng.choice([0, 1, 2, 3, 4, 5, 5, 5], size=(steps, batch, n))
    stepped, rolled = BatchedWorld(scenario, batch), BatchedWorld(scenario, batch)
    np.testing.assert_array_equal(stepped.reset(seed), rolled.reset(seed))
    if data.draw(st.booleans(), label="kill first"):  # deaths carry into a rollout
        dead = rng.random((batch, n)) < 0.3
        stepped.kill(dead)
        rolled.kill(dead)
    cut = data.draw(st.integers(0, steps), label="cut")  # two rollouts back to back
    results = [stepped.step(a) for a in actions]
    parts = [rolled.rollout(actions[:cut]), rolled.rollout(actions[cut:])]
    for field, dtype in (
        ("obs", np.float32),
        ("rewards", np.float64),
        ("terminated", np.bool_),
        ("truncated", np.bool_),
    ):
        expected = np.array([getattr(r, field) for r in results], dtype=dtype).reshape(
            (steps, *getattr(parts[0], field).shape[1:])
        )
        got = np.concatenate([getattr(p, field) for p in parts])
        assert got.dtype == dtype, field
        np.testing.assert_array_equal(got, expected, err_msg=field)
    assert_same_world(stepped, rolled)
    last = rng.choice([0, 1, 2, 3, 4, 5], size=(batch, n))  # and on from there alike
    np.testing.assert_array_equal(stepped.step(last).obs, rolled.step(last).obs)
    assert_same_world(stepped, rolled)


def test_rollout_of_every_world_ending_at_once() -> None:
    """Horizon 1: every world ends at every step, so the loop comes back each step."""
    scenario = paper_team(4, horizon=1)
    actions = np.random.default_rng(0).integers(0, 6, size=(7, 3, scenario.n_robots))
    stepped, rolled = BatchedWorld(scenario, 3), BatchedWorld(scenario, 3)
    stepped.reset(4)
    rolled.reset(4)
    obs = np.array([stepped.step(a).obs for a in actions])
    result = rolled.rollout(actions)
    assert result.truncated.all()
    np.testing.assert_array_equal(result.obs, obs)
    assert_same_world(stepped, rolled)


def test_rollout_refuses_bad_actions_before_changing_anything() -> None:
    scenario = paper_team(1, horizon=2)  # episodes end before the bad action
    world, twin = BatchedWorld(scenario, 2), BatchedWorld(scenario, 2)
    world.reset(1)
    twin.reset(1)
    before = world.state
    actions = np.zeros((4, 2, scenario.n_robots), dtype=np.int64)
    actions[3, 1, 2] = 6
    with pytest.raises(ValueError, match=r"in \[0, 5\]"):
        world.rollout(actions)
    actions[3, 1, 2] = -1
    with pytest.raises(ValueError, match=r"in \[0, 5\]"):
        world.rollout(actions)
    with pytest.raises(ValueError, match="shape"):
        world.rollout(np.zeros((4, 3, scenario.n_robots), dtype=np.int64))
    assert world.state is before
    assert_same_world(world, twin)  # returns and random streams untouched too
    empty = world.rollout(np.zeros((0, 2, scenario.n_robots), dtype=np.int64))
    assert empty.obs.shape == (0, 2, scenario.n_robots, world.obs_size)
    assert world.state.t.tolist() == [0, 0]
