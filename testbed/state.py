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

from dataclasses import dataclass, replace

import numpy as np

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
    k = scenario.task_size
    robot_u = rng.random(scenario.n_robots)
    box_u = rng.random(k)
    weights = np.full(k, scenario.boxes.light_weight)
    weights[: scenario.n_heavy] = scenario.boxes.heavy_weight
    return EpisodeDraws(robot_u=robot_u, box_u=box_u, box_weight=rng.permutation(weights))


def nth_free_cell(free: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Flat index of the ``floor(u * n_free)``-th free cell of each row of ``free`` [R, cells]."""
    n_free = free.sum(axis=1)
    if np.any(n_free == 0):
        raise ValueError("no free cell left to place on")
    rank = np.minimum((u * n_free).astype(np.int64), n_free - 1)
    cumulative = np.cumsum(free, axis=1)
    return np.argmax(cumulative > rank[:, None], axis=1)


def initial_state(scenario: Scenario, draws: list[EpisodeDraws]) -> WorldState:
    """Fresh worlds, one per entry of ``draws``: robots placed first, then the first boxes."""
    b, n, m = len(draws), scenario.n_robots, scenario.boxes_on_grid
    g = scenario.grid_size
    robot_u = np.stack([d.robot_u for d in draws])
    queue_u = np.stack([d.box_u for d in draws])
    queue_weight = np.stack([d.box_weight for d in draws])
    occupied = np.zeros((b, g * g), dtype=bool)
    rows = np.arange(b)
    robot_flat = np.empty((b, n), dtype=np.int64)
    for i in range(n):
        cell = nth_free_cell(~occupied, robot_u[:, i])
        robot_flat[:, i] = cell
        occupied[rows, cell] = True
    box_flat = np.empty((b, m), dtype=np.int64)
    for j in range(m):
        cell = nth_free_cell(~occupied, queue_u[:, j])
        box_flat[:, j] = cell
        occupied[rows, cell] = True
    return WorldState(
        robot_pos=np.stack(np.divmod(robot_flat, g), axis=-1),
        alive=np.ones((b, n), dtype=bool),
        capacity=np.broadcast_to(scenario.team.capacities, (b, n)).copy(),
        box_pos=np.stack(np.divmod(box_flat, g), axis=-1),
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
    fields = {}
    for name, value in state.__dict__.items():
        new = value.copy()
        new[index] = getattr(fresh, name)
        fields[name] = new
    return WorldState(**fields)
