"""The memory block's kinds, sizes and layout (``policies.memory`` holds its state).

Apart from the state so that configs, checkpoint metadata and the CLI's help read
them without loading the memory's compiled kernels.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from testbed.world.scenario import N_ACTIONS

MemoryKind = Literal["none", "last_action", "last_action_visits", "search"]
MEMORY_KINDS: tuple[MemoryKind, ...] = ("none", "last_action", "last_action_visits", "search")
STALE_CAP = 50  # steps since a cell was last in view at which its staleness saturates at 1


def memory_size(kind: str) -> int:
    """Number of floats the memory appends to the observation."""
    if kind == "none":
        return 0
    if kind == "last_action":
        return N_ACTIONS
    if kind == "last_action_visits":
        return N_ACTIONS + 1
    if kind == "search":
        return N_ACTIONS + 1 + 4 + 3
    raise ValueError(f"memory must be one of {MEMORY_KINDS}, got {kind!r}")


def memory_layout(kind: str, horizon: int) -> dict[str, object]:
    """JSON-ready description of the memory block (stored with checkpoints)."""
    blocks: list[dict[str, object]] = []
    if kind != "none":
        blocks.append({"name": "last_action", "size": N_ACTIONS})
    if kind in ("last_action_visits", "search"):
        blocks.append({"name": "visits", "size": 1, "horizon": horizon})
    if kind == "search":
        blocks.append({"name": "stale", "size": 4, "cap": STALE_CAP})
        blocks.append({"name": "box", "size": 3})
    return {"kind": kind, "size": memory_size(kind), "blocks": blocks}


def memory_rows(batch_rows: np.ndarray | None, n_robots: int) -> np.ndarray | None:
    """Memory rows of protocol batch rows: row ``k`` acting for robot ``i`` is ``k * N + i``."""
    if batch_rows is None:
        return None
    k = np.asarray(batch_rows, dtype=np.int64)
    return (k[:, None] * n_robots + np.arange(n_robots)).ravel()
