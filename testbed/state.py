"""World state: plain numpy arrays with a leading batch axis, and how an episode starts.

All of an episode's world randomness is drawn once, at reset, from that
world's own ``numpy.random.Generator`` and stored in the state (``queue_u``,
``queue_weight``). The transition (:func:`testbed.rules.step`) is then a pure,
deterministic function of state and actions, which is what lets the batched
env, the SimPy runtime and the reference implementation agree exactly.

Placement rule, used for robots at reset and for every box spawn: with ``n``
free cells, a draw ``u`` in [0, 1) picks the ``floor(u * n)``-th free cell in
row-major order. This is a uniform choice among free cells.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from testbed.scenario import Scenario


@dataclass(frozen=True)
class WorldState:
    """B worlds of one scenario. Shapes use B worlds, N robots, M box slots, K task size."""

    robot_pos: np.ndarray  # int64 [B, N, 2] (row, col)
    alive: np.ndarray  # bool [B, N]; dead robots stay on their cell as obstacles
    capacity: np.ndarray  # float64 [B, N]
    box_pos: np.ndarray  # int64 [B, M, 2]; (-1, -1) where the slot is empty
    box_weight: np.ndarray  # float64 [B, M]; 0 where the slot is empty
    box_active: np.ndarray  # bool [B, M]
    spawned: np.ndarray  # int64 [B]; boxes placed on the grid so far
    lifted: np.ndarray  # int64 [B]; boxes lifted so far
    t: np.ndarray  # int64 [B]; steps taken
    queue_weight: np.ndarray  # float64 [B, K]; weight of the k-th box to spawn
    queue_u: np.ndarray  # float64 [B, K]; placement draw of the k-th box

    @property
    def batch_size(self) -> int:
        return int(self.robot_pos.shape[0])

    def select(self, index: np.ndarray | slice | int) -> WorldState:
        """The worlds at ``index`` (a copy), keeping the batch axis."""
        if isinstance(index, int):
            index = slice(index, index + 1)
        return WorldState(**{k: np.array(v[index]) for k, v in self.__dict__.items()})

    def copy(self) -> WorldState:
        return WorldState(**{k: v.copy() for k, v in self.__dict__.items()})

    def with_robot_pos(self, robot_pos: np.ndarray) -> WorldState:
        """The same worlds with new robot positions, sharing every other array.

        ``dataclasses.replace`` would do, at ~3 us; the runtime applies one move per
        decision, so this builds the frozen instance directly (~0.3 us).
        """
        new = object.__new__(WorldState)
        new.__dict__.update(self.__dict__, robot_pos=robot_pos)
        return new

    def with_alive(self, alive: np.ndarray) -> WorldState:
        """The same worlds with a new live-robot mask (used by fault models)."""
        return replace(self, alive=np.asarray(alive, dtype=bool).copy())


@dataclass(frozen=True)
class EpisodeDraws:
    """The random numbers one episode consumes, in the order they are drawn."""

    robot_u: np.ndarray  # float64 [N]
    box_u: np.ndarray  # float64 [K]
    box_weight: np.ndarray  # float64 [K]


def draw_episode(rng: np.random.Generator, scenario: Scenario) -> EpisodeDraws:
    """Draw one episode's randomness: robot placements, box placements, box order."""
    n, k, boxes = scenario.n_robots, scenario.task_size, scenario.boxes
    u = rng.random(n + k)  # the very doubles of rng.random(n) then rng.random(k), in one call
    weights = _box_weights(k, scenario.n_heavy, boxes.light_weight, boxes.heavy_weight)
    return EpisodeDraws(robot_u=u[:n], box_u=u[n:], box_weight=rng.permutation(weights))


@functools.lru_cache(maxsize=256)
def _box_weights(k: int, heavy: int, light_weight: float, heavy_weight: float) -> np.ndarray:
    """An episode's box weights before shuffling: ``heavy`` heavy ones first (read-only:
    one array per setting, which ``permutation`` copies)."""
    weights = np.full(k, light_weight)
    weights[:heavy] = heavy_weight
    weights.flags.writeable = False
    return weights


@njit(cache=True)
def take_free_cell(occupied: np.ndarray, u: float, free: int) -> int:
    """The placement rule, the one copy of it: the ``floor(u * free)``-th cell of
    ``occupied`` (bool [cells], row-major) that is not occupied, marked occupied; -1 if
    ``free``, the number of free cells, is 0. The rules' box spawns use it too."""
    if free <= 0:
        return -1
    rank = min(int(u * free), free - 1)
    cell = -1
    while rank >= 0:
        cell += 1
        if not occupied[cell]:
            rank -= 1
    occupied[cell] = True
    return cell


@njit(cache=True)
def _place_kernel(
    robot_u: np.ndarray, queue_u: np.ndarray, g: int, robot_pos: np.ndarray, box_pos: np.ndarray
) -> bool:
    """Place each world's robots, then its first boxes, into ``robot_pos`` [B, N, 2] and
    ``box_pos`` [B, M, 2]; False if a world runs out of free cells."""
    n, m = robot_pos.shape[1], box_pos.shape[1]
    occupied = np.empty(g * g, dtype=np.bool_)
    for b in range(robot_pos.shape[0]):
        occupied[:] = False
        free = g * g
        for i in range(n + m):
            cell = take_free_cell(occupied, robot_u[b, i] if i < n else queue_u[b, i - n], free)
            if cell < 0:
                return False
            free -= 1
            pos = robot_pos[b, i] if i < n else box_pos[b, i - n]
            pos[0] = cell // g
            pos[1] = cell % g
    return True


def initial_state(scenario: Scenario, draws: list[EpisodeDraws]) -> WorldState:
    """Fresh worlds, one per entry of ``draws``: robots placed first, then the first boxes."""
    b, n, m = len(draws), scenario.n_robots, scenario.boxes_on_grid
    robot_u = np.array([d.robot_u for d in draws], dtype=np.float64).reshape(b, n)
    k = scenario.task_size
    queue_u = np.array([d.box_u for d in draws], dtype=np.float64).reshape(b, k)
    queue_weight = np.array([d.box_weight for d in draws], dtype=np.float64).reshape(b, k)
    robot_pos = np.empty((b, n, 2), dtype=np.int64)
    box_pos = np.empty((b, m, 2), dtype=np.int64)
    if not _place_kernel(robot_u, queue_u, scenario.grid_size, robot_pos, box_pos):
        raise ValueError("no free cell left to place on")
    capacity = np.empty((b, n))
    capacity[:] = scenario.team.capacities
    return WorldState(
        robot_pos=robot_pos,
        alive=np.ones((b, n), dtype=bool),
        capacity=capacity,
        box_pos=box_pos,
        box_weight=queue_weight[:, :m].copy(),
        box_active=np.ones((b, m), dtype=bool),
        spawned=np.full(b, m, dtype=np.int64),
        lifted=np.zeros(b, dtype=np.int64),
        t=np.zeros(b, dtype=np.int64),
        queue_weight=queue_weight,
        queue_u=queue_u,
    )


def replace_worlds(state: WorldState, index: np.ndarray, fresh: WorldState) -> WorldState:
    """A copy of ``state`` whose worlds at ``index`` are replaced by ``fresh``."""
    new = state.copy()
    write_worlds(new, index, fresh)
    return new


def write_worlds(state: WorldState, index: np.ndarray, fresh: WorldState) -> None:
    """Overwrite, in place, the worlds of ``state`` at ``index`` with ``fresh``: for a
    state its caller owns (``BatchedWorld.rollout``'s working copy), not a shared one."""
    for name, value in state.__dict__.items():
        value[index] = getattr(fresh, name)
