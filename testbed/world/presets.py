"""Named scenario presets: the worlds a user picks by name (``--scenario NAME``,
``[scenario] preset = "NAME"`` in a campaign file, ``testbed scenarios`` lists them).

A preset fixes the world (grid, sight, boxes, task size, horizon); the team is still
chosen by its paper number (``PAPER_TEAMS``: 1 = 6/0 ... 4 = 3/3 standard/disturbance
robots), and any field given beside the preset wins over it. A preset is a starting
point, not a kind of scenario: what is stored with results, checkpoints and keys is the
resulting :class:`Scenario`, so two ways of writing the same world are the same world.

* ``paper``, the default: the source paper's world, ``Scenario()``'s own defaults.
* ``scouts``: a world where a robot alone cannot do the task well and messages carry
  it (docs/scenarios.md gives the reasoning and the measurements). Standard robots
  (the lifters) see only the cells next to them; disturbance robots are scouts that see
  three cells in every direction and lift nothing alone; one box is on the grid at a
  time, and half of the boxes are heavy and need two lifters at once. Meant for teams 3
  (4 lifters, 2 scouts) and 4 (3/3).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from testbed.world.scenario import PAPER_TEAMS, Scenario

DEFAULT = "paper"


@dataclass(frozen=True)
class Preset:
    """A named world: ``fields`` are Scenario fields (dotted paths for nested ones)."""

    name: str
    summary: str  # one line, for ``testbed scenarios``
    fields: dict[str, Any] = field(default_factory=dict)
    teams: tuple[int, ...] = tuple(PAPER_TEAMS)  # the teams it is meant for

    def scenario(self, team: int | None = None, **changes: object) -> Scenario:
        """The preset's world with paper team ``team`` (None: the preset's first team) and
        ``changes`` (Scenario fields, dotted or with ``__``) on top."""
        number = self.teams[0] if team is None else team
        if number not in PAPER_TEAMS:
            raise ValueError(f"team must be one of {sorted(PAPER_TEAMS)}, got {number}")
        standard, disturbance = PAPER_TEAMS[number]
        counts = {"team.standard": standard, "team.disturbance": disturbance}
        return Scenario().with_(**{**self.fields, **counts, **changes})

    def matches(self, scenario: Scenario) -> bool:
        """Whether ``scenario`` is this preset's world, whatever its team, task size and
        horizon (what a checkpoint must agree on to be played in it)."""
        world = self.scenario(team=None).model_dump()
        given = scenario.model_dump()
        for part in (world, given):
            for name in ("task_size", "horizon"):
                part.pop(name)
            for name in ("standard", "disturbance"):
                part["team"].pop(name)
        return world == given


PRESETS: dict[str, Preset] = {
    preset.name: preset
    for preset in (
        Preset(
            "paper",
            "the source paper's world: 10x10, 6 robots, every robot sees 2 cells, "
            "light and heavy boxes (K = 20, horizon 500)",
        ),
        Preset(
            "scouts",
            "messages carry the task: lifters (standard) see 1 cell, scouts "
            "(disturbance) see 3 and cannot lift; one box on the grid at a time, heavy "
            "ones need two lifters (10x10, K = 10, horizon 300)",
            {
                "sight_radius": 3,
                "team.standard_sight": 1,
                "boxes.on_grid": 1,
                "task_size": 10,
                "horizon": 300,
            },
            teams=(3, 4),
        ),
    )
}


def preset(name: str) -> Preset:
    """The preset called ``name``, or a ValueError listing the presets."""
    if name not in PRESETS:
        raise ValueError(f"no scenario preset {name!r}; the presets are {', '.join(PRESETS)}")
    return PRESETS[name]


def world_of(scenario: Scenario) -> str | None:
    """The name of the preset whose world ``scenario`` is, or None for a world of its own."""
    return next((p.name for p in PRESETS.values() if p.matches(scenario)), None)


def scenario_fields(table: dict[str, Any]) -> dict[str, Any]:
    """A campaign's ``[scenario]`` table with its ``preset`` (if any) spelled out: the
    preset's fields under the table's own, as a nested dict ``Scenario`` validates."""
    if "preset" not in table:
        return table
    rest = {k: v for k, v in table.items() if k != "preset"}
    name = table["preset"]
    if not isinstance(name, str):
        raise ValueError(f"preset: a preset name (one of {', '.join(PRESETS)}), got {name!r}")
    base = preset(name).scenario(team=None).model_dump(mode="json")
    return merge_tables(base, rest)


def merge_tables(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` laid on ``base``, table by table: nested tables merge, any other value
    of ``over`` replaces ``base``'s (how a preset's or a base runtime's fields take the
    ones given beside them)."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge_tables(out[key], value)
        else:
            out[key] = value
    return out
