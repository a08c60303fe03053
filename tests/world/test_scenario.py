"""Scenario validation: bad values name the field and the allowed range; presets are the paper's."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from testbed.world.scenario import PAPER_TEAMS, Scenario, Team, paper_team


@pytest.mark.parametrize(
    ("changes", "field", "bound"),
    [
        ({"grid_size": 2}, "grid_size", "greater than or equal to 3"),
        ({"sight_radius": -1}, "sight_radius", "greater than or equal to 0"),
        ({"task_size": 0}, "task_size", "greater than or equal to 1"),
        ({"boxes.heavy_fraction": 1.5}, "heavy_fraction", "less than or equal to 1"),
        ({"team.standard_capacity": 0}, "standard_capacity", "greater than 0"),
        ({"rewards.step_cost": -0.1}, "step_cost", "greater than or equal to 0"),
    ],
)
def test_bad_values_name_field_and_range(
    changes: dict[str, object], field: str, bound: str
) -> None:
    with pytest.raises(ValidationError) as err:
        Scenario().with_(**changes)
    assert field in str(err.value)
    assert bound in str(err.value)


def test_unknown_field_is_refused() -> None:
    with pytest.raises(ValidationError, match="grid_sise"):
        Scenario(grid_sise=10)  # type: ignore[call-arg]


def test_team_must_fit_on_grid() -> None:
    with pytest.raises(ValidationError, match="at most grid_size"):
        Scenario(grid_size=3, team=Team(standard=8))


def test_scenario_is_frozen() -> None:
    with pytest.raises(ValidationError):
        Scenario().grid_size = 5  # type: ignore[misc]


@pytest.mark.parametrize("team", sorted(PAPER_TEAMS))
def test_paper_presets(team: int) -> None:
    scenario = paper_team(team)
    standard, disturbance = PAPER_TEAMS[team]
    assert scenario.n_robots == 6
    assert scenario.team.kinds.count("disturbance") == disturbance
    caps = scenario.team.capacities
    assert np.all(caps[:standard] == 1.0)
    assert np.all(caps[standard:] == 0.25)
    # the disturbance robots of a paper team cannot lift even a light box together
    assert caps[standard:].sum() < scenario.boxes.light_weight


def test_unknown_paper_team() -> None:
    with pytest.raises(ValueError, match="team must be one of"):
        paper_team(5)
