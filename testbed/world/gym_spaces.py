"""Gymnasium spaces of the world, shared by the PettingZoo env and the vector view.

The observation ``Box`` takes its bounds from the documented layout
(:mod:`testbed.world.observe`): box weights lie in ``[0, heaviest box]``, teammate
capacities and the robot's own capacity in ``[0, largest capacity]``, the
obstacle channel in ``{0, 1}`` and the normalised row / column in ``[0, 1]``.
Tight bounds let ``Box.contains`` catch an observation that breaks the layout.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from testbed.world.observation_layout import observation_layout, observation_size
from testbed.world.scenario import N_ACTIONS, Scenario


def observation_bounds(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 vectors of one robot's observation, block by block."""
    size = observation_size(scenario)
    low = np.zeros(size, dtype=np.float32)
    high = np.zeros(size, dtype=np.float32)
    heaviest = max(scenario.boxes.light_weight, scenario.boxes.heavy_weight)
    strongest = float(scenario.team.capacities.max())
    per_block = {"boxes": heaviest, "robots": strongest, "obstacles": 1.0}
    blocks = observation_layout(scenario)["blocks"]
    assert isinstance(blocks, list)
    for block in blocks:
        start, width = int(block["start"]), int(block["size"])
        if block["name"] == "self":
            high[start : start + width] = (1.0, 1.0, strongest)
        else:
            high[start : start + width] = per_block[block["name"]]
    return low, high


def observation_space(scenario: Scenario) -> spaces.Box:
    """One robot's observation space: a float32 ``Box`` of ``observation_size(scenario)``."""
    low, high = observation_bounds(scenario)
    return spaces.Box(low=low, high=high, dtype=np.float32)


def action_space() -> spaces.Discrete:
    """The six actions of :class:`testbed.world.scenario.Action`: stay, four moves, lift."""
    return spaces.Discrete(N_ACTIONS)
