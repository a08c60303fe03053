"""Local observations: what one robot sees, as a fixed-size float32 vector.

Layout of the vector for sight radius ``r`` (window side ``S = 2r + 1``), in order:

* ``boxes``     [S*S]  weight of the box on each window cell, 0 if none
* ``robots``    [S*S]  capacity of the live teammate on each cell, 0 if none
                       (the robot's own, centre cell is 0)
* ``obstacles`` [S*S]  1 outside the grid or on a dead robot's cell, else 0
* ``self``      [3]    own row / (G-1), own col / (G-1), own capacity

Window cells are in row-major order, top-left first: entry ``dr * S + dc``
is the cell at offset ``(dr - r, dc - r)`` from the robot. A dead robot's
observation is all zeros, and that is all a policy knows of being dead:
:func:`observed_alive` is the one place that reads it. (One live robot also
sees all zeros: at cell (0, 0) with sight radius 0 and capacity 0, which no
paper scenario has.) The robot never sees the global state.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit

from testbed.world.observation_layout import observation_size
from testbed.world.scenario import Scenario
from testbed.world.state import WorldState


@njit(cache=True)
def observed_alive(obs: np.ndarray) -> bool:
    """Whether the robot that sees ``obs`` (one observation, float32 [D]) is alive."""
    for x in range(obs.shape[0]):  # noqa: SIM110 - a compiled loop, not a generator
        if obs[x] != 0.0:
            return True
    return False


def observed_alive_batch(obs: np.ndarray) -> np.ndarray:
    """:func:`observed_alive` over the last axis of ``obs`` [..., D] -> bool [...]."""
    return np.asarray(np.any(obs != 0, axis=-1), dtype=bool)


def window_offsets(radius: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column offsets from the robot of each entry of a window of ``radius``,
    row-major as the observation's channels lay them out: int [W], int [W]."""
    side = 2 * radius + 1
    offsets = np.arange(side) - radius
    return np.repeat(offsets, side), np.tile(offsets, side)


def observe(state: WorldState, scenario: Scenario) -> np.ndarray:
    """Observations of every robot of every world: float32 [B, N, observation_size]."""
    b, n, _ = state.robot_pos.shape
    obs = np.empty((b, n, observation_size(scenario)), np.float32)
    Sensor(scenario)._into(obs, state, -1, -1)  # world and robot -1: every one
    return obs


def observe_one(state: WorldState, scenario: Scenario, world: int, robot: int) -> np.ndarray:
    """One robot's observation, ``observe(state, scenario)[world, robot]``, without the batch.

    The asynchronous runtime senses one robot at a time; building every robot's
    window for one answer would cost most of a decision. A test holds the two equal.
    """
    return Sensor(scenario).one(state, world, robot)


class Sensor:
    """:func:`observe_one` for one scenario, its tables looked up once: the runtime senses
    at every decision, and looking them up by the scenario (a pydantic model) hashed and
    compared the whole model each time."""

    def __init__(self, scenario: Scenario) -> None:
        self.size = observation_size(scenario)
        self.radius = scenario.sight_radius
        self.walls = _walls(scenario.grid_size, scenario.sight_radius)
        self.sights = sights(scenario)

    def one(self, state: WorldState, world: int, robot: int) -> np.ndarray:
        """Robot ``robot``'s observation in world ``world``: float32 [observation_size]."""
        obs = np.empty((1, 1, self.size), dtype=np.float32)
        self._into(obs, state, world, robot)
        return obs[0, 0]

    def _into(self, obs: np.ndarray, state: WorldState, world: int, robot: int) -> None:
        _observe_kernel(
            obs,
            state.robot_pos,
            state.alive,
            state.capacity,
            state.box_pos,
            state.box_weight,
            state.box_active,
            self.walls,
            self.radius,
            self.sights,
            world,
            robot,
        )


@functools.cache
def _sights(scenario: Scenario) -> np.ndarray:
    array = scenario.sights
    array.flags.writeable = False
    return array


def sights(scenario: Scenario) -> np.ndarray:
    """Each robot's sight radius (int64 [N], read-only, one array per scenario): the
    window's radius unless the robot's kind sees less (``Team.standard_sight``)."""
    return _sights(scenario)


@functools.cache
def _walls(g: int, r: int) -> np.ndarray:
    """float32 [G, G, S*S]: the obstacle channel's outside-the-grid cells for each robot cell
    (read-only: one array per grid size and radius, shared by every call)."""
    offsets = np.arange(-r, r + 1)
    rows = np.arange(g)[:, None] + offsets  # [G, S]
    outside = (rows < 0) | (rows >= g)
    walls = (outside[:, None, :, None] | outside[None, :, None, :]).astype(np.float32)
    walls = walls.reshape(g, g, (2 * r + 1) ** 2)
    walls.flags.writeable = False
    return walls


# Compiled by numba (``NUMBA_DISABLE_JIT=1`` runs the same code as Python).
# ``tests/world/test_rules_reference.py`` holds it equal to a literal reference.
# Boxes and teammates outside the window are written to a dump entry instead of
# being skipped (branch-free, twice as fast as a branch): the first self feature,
# which is written after them. So each robot's vector is written once, in place.


@njit(cache=True)
def _observe_kernel(
    obs: np.ndarray,
    robot_pos: np.ndarray,
    alive: np.ndarray,
    capacity: np.ndarray,
    box_pos: np.ndarray,
    box_weight: np.ndarray,
    box_active: np.ndarray,
    walls: np.ndarray,
    r: int,
    sight: np.ndarray,
    world: int,
    robot: int,
) -> None:
    """Write observations into ``obs`` (float32 [B, N, D]) of every robot of every world,
    or, with ``world >= 0``, only that world's ``robot`` into ``obs[0, 0]``. Robot ``i``
    sees the window cells within ``sight[i]`` (Chebyshev) of its own; the rest read 0."""
    g = walls.shape[0]
    n, m = alive.shape[1], box_active.shape[1]
    side = 2 * r + 1
    window = side * side
    dump = 3 * window  # the row feature, written last: unseen boxes and teammates land here
    scale = max(g - 1, 1)
    b_lo, b_hi = (0, alive.shape[0]) if world < 0 else (world, world + 1)
    i_lo, i_hi = (0, n) if world < 0 else (robot, robot + 1)
    # With more teammates than window cells, each robot scans its window on a grid of who
    # stands where (robots hold distinct cells), O(window) instead of O(N) per robot.
    by_cell = world < 0 and n > window
    occupant = np.full(g * g if by_cell else 1, -1, dtype=np.int64)
    for b in range(b_lo, b_hi):
        if by_cell:
            for j in range(n):
                occupant[robot_pos[b, j, 0] * g + robot_pos[b, j, 1]] = j
        for i in range(i_lo, i_hi):
            out = obs[b - b_lo, i - i_lo]
            if not alive[b, i]:
                out[:] = 0.0  # a dead robot sees nothing
                continue
            pr = robot_pos[b, i, 0]
            pc = robot_pos[b, i, 1]
            # the window rows and cols this robot sees: lo..hi (all of them unless its
            # kind sees less than the window)
            lo = max(r - sight[i], 0)
            hi = side - 1 - lo
            for x in range(2 * window):
                out[x] = 0.0
            wall = walls[pr, pc]  # obstacles: cells outside the grid
            if lo == 0:
                for x in range(window):
                    out[2 * window + x] = wall[x]
            else:
                for x in range(window):
                    inside = lo <= x // side <= hi and lo <= x % side <= hi
                    out[2 * window + x] = wall[x] if inside else 0.0
            for slot in range(m):  # boxes: their weights
                dr = box_pos[b, slot, 0] - pr + r
                dc = box_pos[b, slot, 1] - pc + r
                seen = box_active[b, slot] & (dr >= lo) & (dr <= hi) & (dc >= lo) & (dc <= hi)
                out[dr * side + dc if seen else dump] = box_weight[b, slot]
            if by_cell:
                _teammates_by_cell(out, occupant, alive, capacity, b, i, pr, pc, r, lo, g)
            else:
                for j in range(n):  # teammates: live capacity, or a dead robot's obstacle
                    dr = robot_pos[b, j, 0] - pr + r
                    dc = robot_pos[b, j, 1] - pc + r
                    seen = (j != i) & (dr >= lo) & (dr <= hi) & (dc >= lo) & (dc <= hi)
                    live = alive[b, j]
                    channel = window if live else 2 * window
                    out[channel + dr * side + dc if seen else dump] = (
                        capacity[b, j] if live else 1.0
                    )
            out[dump] = pr / scale
            out[dump + 1] = pc / scale
            out[dump + 2] = capacity[b, i]
        if by_cell:
            for j in range(n):
                occupant[robot_pos[b, j, 0] * g + robot_pos[b, j, 1]] = -1


@njit(cache=True)
def _teammates_by_cell(
    out: np.ndarray,
    occupant: np.ndarray,
    alive: np.ndarray,
    capacity: np.ndarray,
    b: int,
    i: int,
    pr: int,
    pc: int,
    r: int,
    lo: int,
    g: int,
) -> None:
    """Robot ``i``'s teammates in the part of its window it sees (rows and cols ``lo`` to
    ``side - 1 - lo``), read off ``occupant`` (cell -> robot or -1): what the per-teammate
    loop of :func:`_observe_kernel` writes, cell by cell."""
    side = 2 * r + 1
    window = side * side
    for dr in range(lo, side - lo):
        row = pr - r + dr
        if row < 0 or row >= g:
            continue
        for dc in range(lo, side - lo):
            col = pc - r + dc
            if col < 0 or col >= g:
                continue
            j = occupant[row * g + col]
            if j < 0 or j == i:
                continue
            if alive[b, j]:
                out[window + dr * side + dc] = capacity[b, j]
            else:
                out[2 * window + dr * side + dc] = 1.0
