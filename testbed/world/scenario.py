"""Scenario: the validated, frozen description of one box-lifting world.

Everything the rules need lives here as plain values, so a scenario can be
hashed, stored with results and rebuilt from a TOML campaign file. Robots are
listed standard first, then disturbance; robot ``i`` keeps its index for the
whole episode.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    model_serializer,
    model_validator,
)

RobotKind = Literal["standard", "disturbance"]


class Action(IntEnum):
    """The six actions; the move deltas below follow this order."""

    STAY = 0
    UP = 1
    DOWN = 2
    LEFT = 3
    RIGHT = 4
    LIFT = 5


N_ACTIONS = len(Action)

#: (row, col) delta of each action. UP decreases the row. LIFT and STAY do not move.
ACTION_DELTAS = np.array([(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1), (0, 0)], dtype=np.int64)

#: The order in which ``lift`` looks for a 4-adjacent box: up, down, left, right.
LIFT_SEARCH_ORDER = np.array([(-1, 0), (1, 0), (0, -1), (0, 1)], dtype=np.int64)


class Rewards(BaseModel):
    """Per-robot reward weights.

    A lifted box pays ``lift`` in total, split equally among the robots that
    lifted it. Every live robot pays ``step_cost`` per step, ``failed_lift``
    per lift that lifted nothing, and ``message_cost`` per message it sends.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    lift: float = Field(1.0, ge=0.0, le=1e3)
    step_cost: float = Field(0.01, ge=0.0, le=1e3)
    failed_lift: float = Field(0.0, ge=0.0, le=1e3)
    message_cost: float = Field(0.0, ge=0.0, le=1e3)


class Team(BaseModel):
    """How many robots of each kind, their load capacities and how far each kind sees.

    ``standard_sight`` and ``disturbance_sight`` (cells, Chebyshev) narrow one kind's
    sight inside the scenario's observation window; None, the default, is the window's
    radius (``Scenario.sight_radius``). A robot sees the cells of its window within its
    sight and reads 0 on every channel beyond it (``testbed.world.observe``).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    standard: int = Field(6, ge=0, le=64)
    disturbance: int = Field(0, ge=0, le=64)
    standard_capacity: float = Field(1.0, gt=0.0, le=100.0)
    disturbance_capacity: float = Field(0.25, ge=0.0, le=100.0)
    standard_sight: int | None = Field(None, ge=0, le=16)
    disturbance_sight: int | None = Field(None, ge=0, le=16)

    @model_validator(mode="after")
    def _at_least_one_robot(self) -> Team:
        if self.standard + self.disturbance < 1:
            raise ValueError("team: standard + disturbance must be at least 1")
        return self

    @model_serializer(mode="wrap")
    def _without_unset_sight(self, handler: SerializerFunctionWrapHandler) -> dict[str, object]:
        """The sight fields are left out at None, so a scenario that does not narrow any
        kind's sight dumps (and hashes into cell and policy keys) as before they existed."""
        dump: dict[str, object] = handler(self)
        for name in ("standard_sight", "disturbance_sight"):
            if dump.get(name) is None:
                dump.pop(name, None)
        return dump

    @property
    def size(self) -> int:
        return self.standard + self.disturbance

    @property
    def kinds(self) -> tuple[RobotKind, ...]:
        standard: list[RobotKind] = ["standard"]
        disturbance: list[RobotKind] = ["disturbance"]
        return tuple(standard * self.standard + disturbance * self.disturbance)

    def sights(self, window: int) -> np.ndarray:
        """Sight radius of each robot, standard robots first (int64, shape [N]); a kind
        without its own sight sees the whole ``window`` radius."""
        standard = window if self.standard_sight is None else self.standard_sight
        disturbance = window if self.disturbance_sight is None else self.disturbance_sight
        return np.array(
            [standard] * self.standard + [disturbance] * self.disturbance, dtype=np.int64
        )

    @property
    def capacities(self) -> np.ndarray:
        """Capacity of each robot, standard robots first (float64, shape [N])."""
        return np.array(
            [self.standard_capacity] * self.standard
            + [self.disturbance_capacity] * self.disturbance,
            dtype=np.float64,
        )


class Boxes(BaseModel):
    """The box weight mix.

    Each episode's ``task_size`` boxes are a shuffled list holding exactly
    ``round(heavy_fraction * task_size)`` heavy boxes, so every episode of a
    setting has the same amount of cooperative work.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    light_weight: float = Field(1.0, gt=0.0, le=100.0)
    heavy_weight: float = Field(2.0, gt=0.0, le=100.0)
    heavy_fraction: float = Field(0.5, ge=0.0, le=1.0)
    on_grid: int = Field(3, ge=1, le=64)


class Scenario(BaseModel):
    """One world: grid, team, boxes, task size, sight, rewards and horizon."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    grid_size: int = Field(10, ge=3, le=64)
    team: Team = Team()
    boxes: Boxes = Boxes()
    task_size: int = Field(20, ge=1, le=10_000)
    sight_radius: int = Field(2, ge=0, le=16)
    rewards: Rewards = Rewards()
    horizon: int = Field(500, ge=1, le=10_000_000)

    @model_validator(mode="after")
    def _fits_on_grid(self) -> Scenario:
        cells = self.grid_size**2
        needed = self.team.size + self.boxes_on_grid
        if needed > cells:
            raise ValueError(
                f"team.size + boxes.on_grid = {needed} must be at most grid_size**2 = {cells}"
            )
        for kind in ("standard", "disturbance"):
            sight = getattr(self.team, f"{kind}_sight")
            if sight is not None and sight > self.sight_radius:
                raise ValueError(
                    f"team.{kind}_sight = {sight} must be at most sight_radius = "
                    f"{self.sight_radius} (the observation window)"
                )
        return self

    @property
    def sights(self) -> np.ndarray:
        """Each robot's sight radius inside the observation window (int64 [N])."""
        return self.team.sights(self.sight_radius)

    @property
    def n_robots(self) -> int:
        return self.team.size

    @property
    def boxes_on_grid(self) -> int:
        """Box slots: at most ``boxes.on_grid`` and never more than the task size."""
        return min(self.boxes.on_grid, self.task_size)

    @property
    def n_heavy(self) -> int:
        return round(self.boxes.heavy_fraction * self.task_size)

    def with_(self, **changes: object) -> Scenario:
        """A validated copy with top-level or dotted-path fields changed."""
        data = self.model_dump()
        for dotted, value in changes.items():
            node = data
            *parents, leaf = dotted.replace("__", ".").split(".")
            for key in parents:
                node = node[key]
            node[leaf] = value
        return Scenario.model_validate(data)


def paper_team(team: int, **fields: object) -> Scenario:
    """The source paper's teams: 1 = 6/0, 2 = 5/1, 3 = 4/2, 4 = 3/3 standard/disturbance."""
    if team not in PAPER_TEAMS:
        raise ValueError(f"team must be one of {sorted(PAPER_TEAMS)}, got {team}")
    standard, disturbance = PAPER_TEAMS[team]
    base = Scenario(team=Team(standard=standard, disturbance=disturbance))
    return base.with_(**fields) if fields else base


PAPER_TEAMS: dict[int, tuple[int, int]] = {1: (6, 0), 2: (5, 1), 3: (4, 2), 4: (3, 3)}


def paper_team_of(standard: int, disturbance: int) -> int | None:
    """The paper team (1-4) with these standard / disturbance counts, or None."""
    return next((k for k, preset in PAPER_TEAMS.items() if preset == (standard, disturbance)), None)
