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

Layout (stored in checkpoint metadata, see :func:`memory_layout`), after
the observation: ``last_action`` [6], then ``visits`` [1] if enabled.

State lives in :class:`Memory`, one row per acting robot: ``[B * N]`` rows
in the batched training loop (row ``w * N + i`` is robot ``i`` of world
``w``), and in the protocol's ``act`` row ``k * N + robot[k]`` for batch
row ``k`` (so at batch 1, in the SimPy runtime, the row is the robot
index). ``reset(rows)`` forgets rows at an episode start.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from testbed.scenario import N_ACTIONS, Scenario

MemoryKind = Literal["none", "last_action", "last_action_visits"]
MEMORY_KINDS: tuple[MemoryKind, ...] = ("none", "last_action", "last_action_visits")


def memory_size(kind: str) -> int:
    """Number of floats the memory appends to the observation."""
    if kind == "none":
        return 0
    if kind == "last_action":
        return N_ACTIONS
    if kind == "last_action_visits":
        return N_ACTIONS + 1
    raise ValueError(f"memory must be one of {MEMORY_KINDS}, got {kind!r}")


def memory_layout(kind: str, horizon: int) -> dict[str, object]:
    """JSON-ready description of the memory block (stored with checkpoints)."""
    blocks: list[dict[str, object]] = []
    if kind != "none":
        blocks.append({"name": "last_action", "size": N_ACTIONS})
    if kind == "last_action_visits":
        blocks.append({"name": "visits", "size": 1, "horizon": horizon})
    return {"kind": kind, "size": memory_size(kind), "blocks": blocks}


class Memory:
    """Per-robot last action and recent cells for ``rows`` robots; grows on demand."""

    def __init__(self, kind: str, scenario: Scenario, horizon: int, rows: int = 0) -> None:
        self.kind, self.size = kind, memory_size(kind)
        self.grid = scenario.grid_size
        self.horizon = max(1, horizon)
        self.last = np.full(rows, -1, dtype=np.int64)  # -1: no action yet this episode
        self.cells = np.full((rows, self.horizon), -1, dtype=np.int64)  # ring of recent cells
        self.pos = np.zeros(rows, dtype=np.int64)  # next ring slot per row

    def ensure(self, rows: int) -> None:
        """Make room for at least ``rows`` rows (new rows start empty)."""
        extra = rows - len(self.last)
        if extra > 0:
            self.last = np.concatenate([self.last, np.full(extra, -1, dtype=np.int64)])
            self.cells = np.concatenate(
                [self.cells, np.full((extra, self.horizon), -1, dtype=np.int64)]
            )
            self.pos = np.concatenate([self.pos, np.zeros(extra, dtype=np.int64)])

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

    def cell(self, obs: np.ndarray) -> np.ndarray:
        """Grid cell index of each observation's own position: obs [R, D] -> int [R]."""
        scale = max(self.grid - 1, 1)
        r = np.rint(obs[:, -3] * scale).astype(np.int64)
        c = np.rint(obs[:, -2] * scale).astype(np.int64)
        return r * self.grid + c

    def features(self, obs: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Memory block for ``rows`` observing ``obs`` [R, D] now: float32 [R, size]."""
        out = np.zeros((len(obs), self.size), dtype=np.float32)
        if self.size == 0:
            return out
        last = self.last[rows]
        has = last >= 0
        out[np.nonzero(has)[0], last[has]] = 1.0
        if self.kind == "last_action_visits":
            here = self.cell(obs)
            out[:, N_ACTIONS] = (self.cells[rows] == here[:, None]).sum(axis=1) / self.horizon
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
        self.last[rows] = actions
        if self.kind == "last_action_visits":
            self.cells[rows, self.pos[rows]] = self.cell(obs)
            self.pos[rows] = (self.pos[rows] + 1) % self.horizon
