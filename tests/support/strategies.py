"""Hypothesis strategies shared by the tests: small random scenarios and action sequences."""

from __future__ import annotations

from hypothesis import assume
from hypothesis import strategies as st

from testbed.world.scenario import Boxes, Rewards, Scenario, Team

# Dyadic values keep capacity sums exact in floating point, so ">= weight" has one answer.
CAPACITIES = st.sampled_from([0.25, 0.5, 1.0, 1.5])
WEIGHTS = st.sampled_from([0.5, 1.0, 2.0, 3.0])


@st.composite
def scenarios(draw: st.DrawFn, max_grid: int = 7, max_robots: int = 6) -> Scenario:
    """A small valid scenario with random team, box mix, sight, rewards and horizon."""
    grid = draw(st.integers(3, max_grid))
    standard = draw(st.integers(0, max_robots))
    disturbance = draw(st.integers(0, max_robots - standard))
    assume(standard + disturbance >= 1)
    on_grid = draw(st.integers(1, 4))
    assume(standard + disturbance + on_grid <= grid * grid)
    radius = draw(st.integers(0, 3))
    # each kind sees its whole window (None) or less of it
    kind_sight = st.one_of(st.none(), st.integers(0, radius))
    return Scenario(
        grid_size=grid,
        team=Team(
            standard=standard,
            disturbance=disturbance,
            standard_capacity=draw(CAPACITIES),
            disturbance_capacity=draw(CAPACITIES),
            standard_sight=draw(kind_sight),
            disturbance_sight=draw(kind_sight),
        ),
        boxes=Boxes(
            light_weight=draw(WEIGHTS),
            heavy_weight=draw(WEIGHTS),
            heavy_fraction=draw(st.sampled_from([0.0, 0.5, 1.0])),
            on_grid=on_grid,
        ),
        task_size=draw(st.integers(1, 8)),
        sight_radius=radius,
        rewards=Rewards(
            lift=draw(st.sampled_from([1.0, 2.0])),
            step_cost=draw(st.sampled_from([0.0, 0.01])),
            failed_lift=draw(st.sampled_from([0.0, 0.05])),
        ),
        horizon=draw(st.integers(1, 40)),
    )


def lift_heavy_actions(n_robots: int) -> st.SearchStrategy[list[int]]:
    """One step of actions, biased towards lifts so boxes actually get lifted."""
    return st.lists(st.sampled_from([0, 1, 2, 3, 4, 5, 5, 5]), min_size=n_robots, max_size=n_robots)
