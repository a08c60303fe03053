"""The layout of a robot's observation vector: its channels and self features, its size,
and the JSON description stored with checkpoints (``testbed.world.observe`` computes the
vectors).

Apart from the compiled observation so that checkpoint checks and the command line read
it without loading numba.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from testbed.world.scenario import Scenario

CHANNELS = ("boxes", "robots", "obstacles")
SELF_FEATURES = ("row", "col", "capacity")


def observation_size(scenario: Scenario) -> int:
    """Floats in one robot's observation: each channel's window, then its self features."""
    side = 2 * scenario.sight_radius + 1
    return len(CHANNELS) * side * side + len(SELF_FEATURES)


def observation_layout(scenario: Scenario) -> dict[str, object]:
    """A JSON-ready description of the vector, stored with checkpoints and checked on load."""
    side = 2 * scenario.sight_radius + 1
    window = side * side
    blocks: list[dict[str, object]] = []
    start = 0
    for name in CHANNELS:
        blocks.append({"name": name, "start": start, "size": window, "shape": [side, side]})
        start += window
    blocks.append({"name": "self", "start": start, "size": 3, "features": list(SELF_FEATURES)})
    layout: dict[str, object] = {
        "version": 1,
        "size": observation_size(scenario),
        "sight_radius": scenario.sight_radius,
        "grid_size": scenario.grid_size,
        "blocks": blocks,
    }
    if any(s != scenario.sight_radius for s in scenario.sights):
        # what each robot sees of its window; left out where every robot sees all of it,
        # so layouts stored before per-kind sights still match
        layout["sights"] = [int(s) for s in scenario.sights]
    return layout
