"""Baseline team policies for a foreign env: what a campaign's ``kind = "random"`` plays.

:class:`UniformRandom` draws each agent's action uniformly from its action space, from
that agent's own policy stream (``reset``: common random numbers), never from the
space's own generator (``space.sample()`` would draw from a stream the testbed does not
seed, and the same across agents).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from gymnasium import spaces

from testbed.foreign.runner import Action


class UniformRandom:
    """Each deciding agent's action uniform over its space (``Discrete``, ``MultiDiscrete``,
    ``MultiBinary``, or a ``Box`` with finite bounds), drawn from its policy stream."""

    def __init__(self) -> None:
        self.spaces: dict[str, spaces.Space[object]] = {}
        self.rngs: dict[str, np.random.Generator] = {}

    def bind(self, action_spaces: Mapping[str, spaces.Space[object]]) -> None:
        for agent, space in action_spaces.items():
            problem = _unsupported(space)
            if problem is not None:
                raise ValueError(f"policy random: agent {agent!r}: {problem}")
        self.spaces = dict(action_spaces)

    def reset(self, rngs: Mapping[str, np.random.Generator]) -> None:
        self.rngs = dict(rngs)

    def act(self, observations: Mapping[str, np.ndarray]) -> Mapping[str, Action]:
        return {agent: _draw(self.spaces[agent], self.rngs[agent]) for agent in observations}


def _unsupported(space: spaces.Space[object]) -> str | None:
    if isinstance(space, spaces.Discrete | spaces.MultiDiscrete | spaces.MultiBinary):
        return None
    if isinstance(space, spaces.Box):
        bounded = np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
        return None if bounded else f"a uniform action needs finite Box bounds, got {space}"
    return f"no uniform draw for the action space {space}"


def _draw(space: spaces.Space[object], rng: np.random.Generator) -> Action:
    if isinstance(space, spaces.Discrete):
        return int(space.start) + int(rng.integers(int(space.n)))
    if isinstance(space, spaces.MultiDiscrete):
        return (space.start + rng.integers(space.nvec)).astype(space.dtype)
    if isinstance(space, spaces.MultiBinary):
        return rng.integers(0, 2, size=space.shape).astype(space.dtype)
    assert isinstance(space, spaces.Box)  # bind refused the rest
    if np.issubdtype(space.dtype, np.integer):
        whole = rng.integers(space.low, space.high, endpoint=True)
        return np.asarray(whole, dtype=space.dtype).reshape(space.shape)
    drawn = rng.uniform(space.low, space.high)
    return np.clip(drawn, space.low, space.high).astype(space.dtype).reshape(space.shape)
