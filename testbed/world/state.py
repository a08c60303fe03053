"""World state: plain numpy arrays with a leading batch axis, and how an episode starts.

All of an episode's world randomness is drawn once, at reset, from that
world's own ``numpy.random.Generator`` and stored in the state (``queue_u``,
``queue_weight``). The transition (:func:`testbed.world.rules.step`) is then a pure,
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

from testbed.world.scenario import Scenario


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


def stack_draws(
    draws: list[EpisodeDraws], scenario: Scenario
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``draws`` as arrays: robot placements [R, N], box placements and weights [R, K]."""
    r, n, k = len(draws), scenario.n_robots, scenario.task_size
    return (
        np.array([d.robot_u for d in draws], dtype=np.float64).reshape(r, n),
        np.array([d.box_u for d in draws], dtype=np.float64).reshape(r, k),
        np.array([d.box_weight for d in draws], dtype=np.float64).reshape(r, k),
    )


@njit(cache=True)
def start_episodes(
    worlds: np.ndarray,
    robot_u: np.ndarray,
    box_u: np.ndarray,
    box_weights: np.ndarray,
    capacities: np.ndarray,
    g: int,
    robot_pos: np.ndarray,
    alive: np.ndarray,
    capacity: np.ndarray,
    box_pos: np.ndarray,
    box_weight: np.ndarray,
    box_active: np.ndarray,
    spawned: np.ndarray,
    lifted: np.ndarray,
    t: np.ndarray,
    queue_weight: np.ndarray,
    queue_u: np.ndarray,
) -> bool:
    """Start, in place, the episode of draws ``k`` (row ``k`` of ``robot_u`` [R, N],
    ``box_u`` and ``box_weights`` [R, K]) in world ``worlds[k]`` of the state arrays: the
    one copy of an episode's start. Robots are placed first, then the first boxes; all
    robots live with the team's ``capacities``. False if a world runs out of free cells."""
    n, m = robot_pos.shape[1], box_pos.shape[1]
    occupied = np.empty(g * g, dtype=np.bool_)
    for k in range(worlds.shape[0]):
        w = worlds[k]
        occupied[:] = False
        free = g * g
        for i in range(n + m):
            cell = take_free_cell(occupied, robot_u[k, i] if i < n else box_u[k, i - n], free)
            if cell < 0:
                return False
            free -= 1
            pos = robot_pos[w, i] if i < n else box_pos[w, i - n]
            pos[0] = cell // g
            pos[1] = cell % g
        alive[w] = True
        capacity[w] = capacities
        box_weight[w] = box_weights[k, :m]
        box_active[w] = True
        spawned[w] = m
        lifted[w] = 0
        t[w] = 0
        queue_weight[w] = box_weights[k]
        queue_u[w] = box_u[k]
    return True


def initial_state(scenario: Scenario, draws: list[EpisodeDraws]) -> WorldState:
    """Fresh worlds, one per entry of ``draws``: robots placed first, then the first boxes."""
    b, n, m = len(draws), scenario.n_robots, scenario.boxes_on_grid
    robot_u, queue_u, queue_weight = stack_draws(draws, scenario)
    state = WorldState(
        robot_pos=np.empty((b, n, 2), dtype=np.int64),
        alive=np.empty((b, n), dtype=bool),
        capacity=np.empty((b, n)),
        box_pos=np.empty((b, m, 2), dtype=np.int64),
        box_weight=np.empty((b, m)),
        box_active=np.empty((b, m), dtype=bool),
        spawned=np.empty(b, dtype=np.int64),
        lifted=np.empty(b, dtype=np.int64),
        t=np.empty(b, dtype=np.int64),
        queue_weight=queue_weight,  # the draws' own arrays, as they are
        queue_u=queue_u,
    )
    if not start_episodes(
        np.arange(b),
        robot_u,
        queue_u,
        queue_weight,
        scenario.team.capacities,
        scenario.grid_size,
        state.robot_pos,
        state.alive,
        state.capacity,
        state.box_pos,
        state.box_weight,
        state.box_active,
        state.spawned,
        state.lifted,
        state.t,
        state.queue_weight,
        state.queue_u,
    ):
        raise ValueError("no free cell left to place on")
    return state


def replace_worlds(state: WorldState, index: np.ndarray, fresh: WorldState) -> WorldState:
    """A copy of ``state`` whose worlds at ``index`` are replaced by ``fresh``."""
    fields = {}
    for name, value in state.__dict__.items():
        new = value.copy()
        new[index] = getattr(fresh, name)
        fields[name] = new
    return WorldState(**fields)
