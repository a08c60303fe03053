"""A ring replay buffer of world steps: one row holds every robot's transition.

Rows are whole world steps ``[N, ...]`` rather than single-robot transitions,
so a sampled batch ``[batch, N, ...]`` transposes to ``[N, batch, ...]`` and
feeds the per-robot ensemble directly (robot ``i``'s network learns from robot
``i``'s transitions). Extra per-robot fields (CE-DQN's integrated messages)
are named arrays of the same layout. Sampling uses an explicit numpy
Generator.
"""

from __future__ import annotations

import numpy as np


class ReplayBuffer:
    """Fixed-capacity ring buffer; ``fields`` maps a name to its per-row shape and dtype."""

    def __init__(self, capacity: int, fields: dict[str, tuple[tuple[int, ...], type]]) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self.data: dict[str, np.ndarray] = {
            name: np.zeros((capacity, *shape), dtype=dtype)
            for name, (shape, dtype) in fields.items()
        }
        self.size = 0
        self._next = 0

    def __len__(self) -> int:
        return self.size

    def add(self, **rows: np.ndarray) -> None:
        """Append a batch of rows (leading axis = rows), overwriting the oldest when full."""
        if set(rows) != set(self.data):
            raise ValueError(f"expected fields {sorted(self.data)}, got {sorted(rows)}")
        count = len(next(iter(rows.values())))
        index = (self._next + np.arange(count)) % self.capacity
        for name, value in rows.items():
            self.data[name][index] = value
        self._next = int((self._next + count) % self.capacity)
        self.size = min(self.size + count, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``batch_size`` rows drawn uniformly with replacement."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty buffer")
        index = rng.integers(0, self.size, size=batch_size)
        return {name: value[index] for name, value in self.data.items()}
