"""Local observations: what one robot sees, as a fixed-size float32 vector.

Layout of the vector for sight radius ``r`` (window side ``S = 2r + 1``), in order:

* ``boxes``     [S*S]  weight of the box on each window cell, 0 if none
* ``robots``    [S*S]  capacity of the live teammate on each cell, 0 if none
                       (the robot's own, centre cell is 0)
* ``obstacles`` [S*S]  1 outside the grid or on a dead robot's cell, else 0
* ``self``      [3]    own row / (G-1), own col / (G-1), own capacity

Window cells are in row-major order, top-left first: entry ``dr * S + dc``
is the cell at offset ``(dr - r, dc - r)`` from the robot. A dead robot's
observation is all zeros. The robot never sees the global state.
"""

from __future__ import annotations

import numpy as np

from testbed.scenario import Scenario
from testbed.state import WorldState

CHANNELS = ("boxes", "robots", "obstacles")
SELF_FEATURES = ("row", "col", "capacity")


def observation_size(scenario: Scenario) -> int:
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
    return {
        "version": 1,
        "size": observation_size(scenario),
        "sight_radius": scenario.sight_radius,
        "grid_size": scenario.grid_size,
        "blocks": blocks,
    }


def observe(state: WorldState, scenario: Scenario) -> np.ndarray:
    """Observations of every robot of every world: float32 [B, N, observation_size]."""
    b, n, _ = state.robot_pos.shape
    g, r = scenario.grid_size, scenario.sight_radius
    side = 2 * r + 1
    padded = _empty_padded_grid(b, g, r)
    rows = np.arange(b)[:, None]
    pr, pc = state.robot_pos[..., 0] + r, state.robot_pos[..., 1] + r
    all_alive = bool(state.alive.all())
    if all_alive:
        padded[rows, pr, pc, 1] = state.capacity
    else:
        padded[rows, pr, pc, 1] = np.where(state.alive, state.capacity, 0.0)
        padded[rows, pr, pc, 2] = np.where(state.alive, 0.0, 1.0)
    bi, mi = np.nonzero(state.box_active)
    box_r, box_c = state.box_pos[bi, mi, 0] + r, state.box_pos[bi, mi, 1] + r
    padded[bi, box_r, box_c, 0] = state.box_weight[bi, mi]

    windows = np.lib.stride_tricks.sliding_window_view(padded, (side, side), axis=(1, 2))
    # windows: [B, G, G, C, S, S]; each robot's window -> [B, N, C, S, S]
    obs = np.empty((b, n, observation_size(scenario)), dtype=np.float32)
    seen = obs[..., :-3].reshape(b, n, len(CHANNELS), side, side)
    seen[...] = windows[rows, state.robot_pos[..., 0], state.robot_pos[..., 1]]
    seen[:, :, 1, r, r] = 0.0
    scale = max(g - 1, 1)
    obs[..., -3] = state.robot_pos[..., 0] / scale
    obs[..., -2] = state.robot_pos[..., 1] / scale
    obs[..., -1] = state.capacity
    if not all_alive:
        obs[~state.alive] = 0.0
    return obs


_PADDED_TEMPLATES: dict[tuple[int, int], np.ndarray] = {}


def _empty_padded_grid(b: int, g: int, r: int) -> np.ndarray:
    """A fresh [B, G+2r, G+2r, C] grid whose only non-zero entries mark the outside as obstacle."""
    template = _PADDED_TEMPLATES.get((g, r))
    if template is None:
        template = np.zeros((g + 2 * r, g + 2 * r, len(CHANNELS)), dtype=np.float32)
        template[..., 2] = 1.0
        template[r : r + g, r : r + g, 2] = 0.0
        _PADDED_TEMPLATES[(g, r)] = template
    return np.broadcast_to(template, (b, *template.shape)).copy()


def observe_one(state: WorldState, scenario: Scenario, world: int, robot: int) -> np.ndarray:
    """One robot's observation, ``observe(state, scenario)[world, robot]``, without the batch.

    The asynchronous runtime senses one robot at a time; building every robot's
    window for one answer would cost most of a decision. A test holds the two equal.
    """
    g, r = scenario.grid_size, scenario.sight_radius
    side = 2 * r + 1
    window = side * side
    obs = np.zeros(observation_size(scenario), dtype=np.float32)
    if not state.alive[world, robot]:
        return obs
    positions = state.robot_pos[world].tolist()
    pr, pc = positions[robot]
    obs[2 * window : 3 * window] = _wall_window(g, r, pr, pc)
    boxes = state.box_pos[world].tolist()
    weights = state.box_weight[world].tolist()
    for (br, bc), on, weight in zip(boxes, state.box_active[world].tolist(), weights, strict=True):
        dr, dc = br - pr + r, bc - pc + r
        if on and 0 <= dr < side and 0 <= dc < side:
            obs[dr * side + dc] = weight
    alive = state.alive[world].tolist()
    capacity = state.capacity[world].tolist()
    for other, (orow, ocol) in enumerate(positions):
        dr, dc = orow - pr + r, ocol - pc + r
        if other == robot or not (0 <= dr < side and 0 <= dc < side):
            continue
        if alive[other]:
            obs[window + dr * side + dc] = capacity[other]
        else:
            obs[2 * window + dr * side + dc] = 1.0
    scale = max(g - 1, 1)
    obs[-3] = pr / scale
    obs[-2] = pc / scale
    obs[-1] = capacity[robot]
    return obs


_WALLS: dict[tuple[int, int, int, int], np.ndarray] = {}


def _wall_window(g: int, r: int, pr: int, pc: int) -> np.ndarray:
    """The obstacle channel's outside-the-grid cells for a robot at (pr, pc), cached."""
    key = (g, r, pr, pc)
    walls = _WALLS.get(key)
    if walls is None:
        offsets = np.arange(-r, r + 1)
        rows, cols = pr + offsets, pc + offsets
        outside = ((rows < 0) | (rows >= g))[:, None] | ((cols < 0) | (cols >= g))[None, :]
        walls = outside.astype(np.float32).ravel()
        _WALLS[key] = walls
    return walls
