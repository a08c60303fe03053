"""A tiny policy-side memory appended to the network input (the world's observation is fixed).

Why: a robot sees a 5 x 5 window of a 10 x 10 grid. When no box is in
view, a memoryless greedy policy maps an observation (essentially its own
position) to one action, so a frozen policy can only repeat a fixed walk:
it falls into short move cycles (A -> B -> A ...) and never finds a box.
Training hides this (online updates and epsilon keep changing the walk);
greedy evaluation does not. ``bench/learning.py`` measured it: DQN on team 1
reaches 100 % success in training and ~0-2 % when evaluated greedily.

What: ``memory = "last_action"`` appends the robot's previous action as a
one-hot (6 floats, all 0 at the start of an episode);
``"last_action_visits"`` also appends how often the robot stood on its
current cell among its last ``memory_horizon`` positions, divided by the
horizon (1 float). The visit count grows while the robot cycles, so the
policy's input changes and a learned policy can break out; last-action
lets it keep a heading. Positions are read from the observation's own
``row, col`` entries, so nothing outside the policy's own observations and
choices is used.

``"search"`` adds what a searcher on a partially observed
grid needs beyond "where am I": *where have I not looked lately* and *where
did I last see a box*. Frozen independent DQN robots on team 4 each patrol
a fixed territory (a deterministic walk of their position) that leaves part
of the grid unvisited, so heavy boxes there, which need two robots, are
never found by two. The robot keeps, from its own observations only, the
step at which it last had each grid cell in view and the box weight it saw
there; it appends

* ``stale`` [4]: for up, down, left, right, the mean over the grid cells in
  that half-plane (rows above it, below it, columns left, right) of the
  steps since the robot last saw the cell, capped at ``STALE_CAP`` and
  divided by it (never-seen cells count as capped; an empty half-plane, at
  the border, is 0): a learned policy can head where it has looked least;
* ``box`` [3]: the nearest cell (Manhattan) where it last saw a box that it
  has not seen gone since: offset ``(dr, dc) / (G - 1)`` and weight divided
  by the heavy weight (all 0 when it remembers none), so it can return to a
  heavy box after a partner comes into view, or after giving up on it.

It is the default (``TrainConfig.memory``); measured on team 4 (DQN, seed 0,
200k steps, 100 episodes at epsilon 0.05) it lifts evaluated success from
5 % to 45 % alone and is the part of the issue-4 fix that the others need
(docs/experiments/defaults.md). The state is ``2 * G * G + 1`` numbers
per robot (200 cells' last-seen step and box weight, a clock).

Layout (stored in checkpoint metadata, see ``policies.memory_layout``), after
the observation: ``last_action`` [6], then ``visits`` [1] if enabled, then
(``"search"``) ``stale`` [4] and ``box`` [3].

State lives in :class:`Memory`, one row per acting robot: ``[B * N]`` rows
in the batched training loop (row ``w * N + i`` is robot ``i`` of world
``w``), and in the protocol's ``act`` row ``k * N + robot[k]`` for batch
row ``k`` (so at batch 1, in the SimPy runtime, the row is the robot
index). ``reset(rows)`` forgets rows at an episode start.
"""

from __future__ import annotations

import numpy as np

from policies.memory_kernels import PAIRWISE_BLOCK, features_kernel, push_kernel
from policies.memory_layout import STALE_CAP, memory_size
from testbed.world.observe import window_offsets
from testbed.world.scenario import N_ACTIONS, Scenario


class Memory:
    """Per-robot memory for ``rows`` robots; grows on demand.

    Last action and recent cells always; with ``kind = "search"`` also a clock
    and, per grid cell, the step it was last seen and the box weight seen there.
    """

    def __init__(self, kind: str, scenario: Scenario, horizon: int, rows: int = 0) -> None:
        self.kind, self.size = kind, memory_size(kind)
        self.grid = g = scenario.grid_size
        self.horizon = max(1, horizon)
        self.visits = kind in ("last_action_visits", "search")
        self.search = kind == "search"
        self.heavy = max(scenario.boxes.heavy_weight, scenario.boxes.light_weight)
        self.last = np.full(rows, -1, dtype=np.int64)  # -1: no action yet this episode
        self.cells = np.full((rows, self.horizon), -1, dtype=np.int64)  # ring of recent cells
        self.pos = np.zeros(rows, dtype=np.int64)  # next ring slot per row
        self.clock = np.zeros(rows, dtype=np.int64)  # pushes this episode
        self.seen = np.full((rows, g * g), -STALE_CAP, dtype=np.int64)  # step last in view
        self.boxes = np.zeros((rows, g * g), dtype=np.float32)  # weight last seen per cell
        r = scenario.sight_radius
        side = 2 * r + 1
        self.side, self.radius = side, r
        self._dr, self._dc = window_offsets(r)  # window entry -> row, column offset
        # what each robot sees of the window (its kind's sight): memory row m holds robot
        # m % N, in the trainer's rows (world * N + robot) and the protocol's alike
        self.sight = np.asarray(scenario.sights, dtype=np.int64)
        self._reach = np.maximum(np.abs(self._dr), np.abs(self._dc))
        self._row = np.repeat(np.arange(g), g)  # grid cell -> row, col
        self._col = np.tile(np.arange(g), g)
        # the compiled kernels (policies.memory_kernels) sum in numpy's order up to 128 cells
        self.compiled = g * g <= PAIRWISE_BLOCK

    def ensure(self, rows: int) -> None:
        """Make room for at least ``rows`` rows (new rows start empty)."""
        extra = rows - len(self.last)
        if extra > 0:
            self.last = np.concatenate([self.last, np.full(extra, -1, dtype=np.int64)])
            self.cells = np.concatenate(
                [self.cells, np.full((extra, self.horizon), -1, dtype=np.int64)]
            )
            self.pos = np.concatenate([self.pos, np.zeros(extra, dtype=np.int64)])
            self.clock = np.concatenate([self.clock, np.zeros(extra, dtype=np.int64)])
            cells = self.grid * self.grid
            self.seen = np.concatenate(
                [self.seen, np.full((extra, cells), -STALE_CAP, dtype=np.int64)]
            )
            self.boxes = np.concatenate([self.boxes, np.zeros((extra, cells), np.float32)])

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Forget ``rows`` (all when None): an episode starts for them."""
        index: slice | np.ndarray = slice(None)
        if rows is not None:
            index = np.asarray(rows, dtype=np.int64)
            if len(index):
                self.ensure(int(index.max()) + 1)
        self.last[index] = -1
        self.cells[index] = -1
        self.pos[index] = 0
        self.clock[index] = 0
        self.seen[index] = -STALE_CAP
        self.boxes[index] = 0.0

    def row_col(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Own grid row and column of each observation: obs [R, D] -> int [R], int [R]."""
        scale = max(self.grid - 1, 1)
        r = np.rint(obs[:, -3] * scale).astype(np.int64)
        c = np.rint(obs[:, -2] * scale).astype(np.int64)
        return r, c

    def cell(self, obs: np.ndarray) -> np.ndarray:
        """Grid cell index of each observation's own position: obs [R, D] -> int [R]."""
        r, c = self.row_col(obs)
        return r * self.grid + c

    def search_features(self, obs: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """The ``stale`` [4] and ``box`` [3] blocks for ``rows`` at ``obs``: float32 [R, 7]."""
        r, c = self.row_col(obs)
        k, entry, cell = self._view(obs, rows)
        seen, weights = self.seen[rows], self.boxes[rows]  # copies: the current view overrides
        seen[k, cell] = self.clock[rows[k]]
        weights[k, cell] = obs[k, entry]
        age = np.minimum(self.clock[rows, None] - seen, STALE_CAP) / STALE_CAP
        out = np.zeros((len(obs), 7), dtype=np.float32)
        halves = (
            self._row[None] < r[:, None],
            self._row[None] > r[:, None],
            self._col[None] < c[:, None],
            self._col[None] > c[:, None],
        )
        for direction, half in enumerate(halves):
            count = half.sum(axis=1)
            mean_age = (age * half).sum(axis=1) / np.maximum(count, 1)
            out[:, direction] = np.where(count > 0, mean_age, 0.0)
        dr, dc = self._row[None] - r[:, None], self._col[None] - c[:, None]
        dist = np.where(weights > 0, np.abs(dr) + np.abs(dc), np.iinfo(np.int64).max)
        best = dist.argmin(axis=1)
        has = weights[np.arange(len(rows)), best] > 0
        k = np.nonzero(has)[0]
        scale = max(self.grid - 1, 1)
        out[k, 4] = dr[k, best[k]] / scale
        out[k, 5] = dc[k, best[k]] / scale
        out[k, 6] = weights[k, best[k]] / self.heavy
        return out

    def _view(self, obs: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The in-grid cells each observation's robot sees: (obs row, window entry, cell)."""
        r, c = self.row_col(obs)
        vr, vc = r[:, None] + self._dr[None], c[:, None] + self._dc[None]
        inside = (vr >= 0) & (vr < self.grid) & (vc >= 0) & (vc < self.grid)
        inside &= self._reach[None] <= self.sight[np.asarray(rows) % len(self.sight)][:, None]
        k, entry = np.nonzero(inside)
        return k, entry, vr[k, entry] * self.grid + vc[k, entry]

    def _look(self, obs: np.ndarray, rows: np.ndarray) -> None:
        """Record the cells in view of ``obs`` as seen now, with the boxes on them."""
        k, entry, cell = self._view(obs, rows)
        self.seen[rows[k], cell] = self.clock[rows[k]]
        self.boxes[rows[k], cell] = obs[k, entry]  # the boxes channel comes first

    def features(self, obs: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Memory block for ``rows`` observing ``obs`` [R, D] now: float32 [R, size]."""
        out = np.zeros((len(obs), self.size), dtype=np.float32)
        if self.size == 0:
            return out
        if self.compiled:
            features_kernel(
                out,
                np.ascontiguousarray(obs, dtype=np.float32),
                np.asarray(rows, dtype=np.int64),
                self.last,
                self.cells,
                self.clock,
                self.seen,
                self.boxes,
                self.grid,
                self._dr,
                self._dc,
                self.sight,
                N_ACTIONS,
                self.visits,
                self.search,
                STALE_CAP,
                np.float32(self.heavy),
            )
            return out
        return self.features_numpy(obs, rows, out)

    def features_numpy(self, obs: np.ndarray, rows: np.ndarray, out: np.ndarray) -> np.ndarray:
        """:meth:`features` with numpy (the reference the compiled kernel is held to)."""
        last = self.last[rows]
        has = last >= 0
        out[np.nonzero(has)[0], last[has]] = 1.0
        if self.visits:
            here = self.cell(obs)
            out[:, N_ACTIONS] = (self.cells[rows] == here[:, None]).sum(axis=1) / self.horizon
        if self.search:
            out[:, N_ACTIONS + 1 :] = self.search_features(obs, rows)
        return out

    def recall(
        self, obs: np.ndarray, robot: np.ndarray, n_robots: int
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """For a protocol batch (row ``k`` acting for robot ``robot[k]``): the memory rows
        ``k * N + robot[k]`` and their memory block (None without memory)."""
        rows = np.arange(len(robot)) * n_robots + robot
        if self.size == 0:
            return rows, None
        self.ensure(int(rows.max()) + 1)
        return rows, self.features(obs, rows)

    def push(self, obs: np.ndarray, actions: np.ndarray, rows: np.ndarray) -> None:
        """Record that ``rows`` chose ``actions`` [R] while observing ``obs`` [R, D]."""
        if self.size == 0:
            return
        if self.compiled:
            push_kernel(
                np.ascontiguousarray(obs, dtype=np.float32),
                np.asarray(actions, dtype=np.int64),
                np.asarray(rows, dtype=np.int64),
                self.last,
                self.cells,
                self.pos,
                self.clock,
                self.seen,
                self.boxes,
                self.grid,
                self._dr,
                self._dc,
                self.sight,
                self.visits,
                self.search,
            )
            return
        self.last[rows] = actions
        if self.visits:
            self.cells[rows, self.pos[rows]] = self.cell(obs)
            self.pos[rows] = (self.pos[rows] + 1) % self.horizon
        if self.search:
            self._look(obs, rows)
            self.clock[rows] += 1
