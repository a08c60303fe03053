"""Differential test: the batched rulebook against the literal reference, step by step."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from testbed.world.observe import observe
from testbed.world.rules import step
from testbed.world.scenario import Scenario
from testbed.world.state import WorldState, draw_episode, initial_state
from tests.support.reference_world import RefWorld
from tests.support.strategies import lift_heavy_actions, scenarios


def assert_same(state: WorldState, ref: RefWorld) -> None:
    assert [tuple(p) for p in state.robot_pos[0].tolist()] == ref.robots
    assert state.alive[0].tolist() == ref.alive
    for slot, box in enumerate(ref.slots):
        if box is None:
            assert not state.box_active[0, slot]
        else:
            assert state.box_active[0, slot]
            assert tuple(state.box_pos[0, slot].tolist()) == (box.row, box.col)
            assert state.box_weight[0, slot] == box.weight
    assert int(state.spawned[0]) == ref.spawned
    assert int(state.lifted[0]) == ref.lifted
    assert int(state.t[0]) == ref.t


def assert_same_obs(state: WorldState, scenario: Scenario, ref: RefWorld) -> None:
    obs = observe(state, scenario)
    expected = np.array([ref.observe(i) for i in range(scenario.n_robots)], dtype=np.float32)
    np.testing.assert_array_equal(obs[0], expected)


@settings(max_examples=150, deadline=None)
@given(data=st.data(), scenario=scenarios(), seed=st.integers(0, 2**32 - 1))
def test_batched_rules_match_reference(data: st.DataObject, scenario: Scenario, seed: int) -> None:
    play_against_reference(data, scenario, seed)


@st.composite
def crowded_scenarios(draw: st.DrawFn) -> Scenario:
    """A scenario with more robots than window cells (radius 1 or 2), on a 7-9 grid."""
    base = draw(scenarios(max_grid=9))
    radius = draw(st.sampled_from([1, 2]))
    n = draw(st.integers((2 * radius + 1) ** 2 + 1, 40))
    disturbance = draw(st.integers(0, n))
    kind_sight = st.one_of(st.none(), st.integers(0, radius))
    return base.with_(
        grid_size=draw(st.integers(7, 9)),
        sight_radius=radius,
        **{
            "team.standard": n - disturbance,
            "team.disturbance": disturbance,
            "team.standard_sight": draw(kind_sight),
            "team.disturbance_sight": draw(kind_sight),
        },
    )


@settings(max_examples=60, deadline=None)
@given(data=st.data(), scenario=crowded_scenarios(), seed=st.integers(0, 2**32 - 1))
def test_crowded_teams_match_reference(data: st.DataObject, scenario: Scenario, seed: int) -> None:
    """More robots than window cells: the observation reads teammates off a grid of who
    stands where (``observe._teammates_by_cell``), and must still say what the reference
    says."""
    play_against_reference(data, scenario, seed)


def play_against_reference(data: st.DataObject, scenario: Scenario, seed: int) -> None:
    """One episode with random actions and deaths, state and observations compared with the
    literal reference after every step."""
    draws = draw_episode(np.random.default_rng(seed), scenario)
    state = initial_state(scenario, [draws])
    ref = RefWorld(scenario, draws)
    assert_same(state, ref)
    assert_same_obs(state, scenario, ref)
    n = scenario.n_robots
    for _ in range(scenario.horizon):
        if data.draw(st.integers(0, 9), label="kill roll") == 0:
            victim = data.draw(st.integers(0, n - 1), label="victim")
            ref.kill(victim)
            alive = state.alive.copy()
            alive[0, victim] = False
            state = state.with_alive(alive)
        actions = data.draw(lift_heavy_actions(n), label="actions")
        state, outcome = step(state, np.array([actions]), scenario)
        rewards, terminated, truncated = ref.step(actions)
        np.testing.assert_allclose(outcome.rewards[0], rewards, rtol=0, atol=1e-12)
        assert bool(outcome.terminated[0]) == terminated
        assert bool(outcome.truncated[0]) == truncated
        assert_same(state, ref)
        assert_same_obs(state, scenario, ref)
        if terminated or truncated:
            break
