"""Saved Stable-Baselines3 models, loaded once per file version, for the testbed's two SB3
routes (``testbed.adapters.sb3`` on the box world, ``testbed.foreign.sb3`` on a foreign env).

Loading a model runs code: SB3's ``.zip`` holds pickled objects, so load only the models
you trust (the same note as for a ``kind = "import"`` policy). Only the SB3 modules import
this one; without Stable-Baselines3 it raises an ``ImportError`` of one line naming the
extra to install.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

MISSING = (
    "Stable-Baselines3 is not installed: install the sb3 extra "
    "(pip install 'robot-fault-testbed[sb3]', or scripts/setup.sh dev,sb3)"
)
try:
    from stable_baselines3 import A2C, DQN, PPO
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.vec_env import VecEnv
except ImportError:
    raise ImportError(MISSING) from None

Indices = None | int | Iterable[int]

__all__ = ["ALGORITHMS", "MISSING", "ActorCriticPolicy", "Indices", "RowsVecEnv", "load_model"]

# the algorithms whose saved models act on discrete actions, by name
ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"PPO": PPO, "A2C": A2C, "DQN": DQN}


@functools.lru_cache(maxsize=8)
def _load(path: str, algorithm: str, stamp: tuple[int, int]) -> BaseAlgorithm:
    """One read per file version (``stamp``: its mtime and size): a campaign builds a
    policy for every episode, and predicting leaves the model unchanged."""
    return ALGORITHMS[algorithm].load(path, device="cpu")


def load_model(path: str | Path, algorithm: str = "PPO") -> BaseAlgorithm:
    """The SB3 ``algorithm`` model saved at ``path``, or a one-line ValueError."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm: {algorithm!r} is not one of {sorted(ALGORITHMS)}")
    file = Path(path)
    if not file.is_file():
        raise ValueError(f"{file}: no such model file")
    stat = file.stat()
    try:
        return _load(str(file), algorithm, (stat.st_mtime_ns, stat.st_size))
    except Exception as err:  # a foreign or damaged zip: SB3 raises whatever it meets
        first = str(err).splitlines()[0] if str(err) else ""
        raise ValueError(
            f"{file}: not a Stable-Baselines3 {algorithm} model ({type(err).__name__}: {first})"
        ) from None


class RowsVecEnv(VecEnv):
    """What both SB3 routes' ``VecEnv``s share: an attribute is the vector env's own, one
    value for every row, and no row is wrapped."""

    def get_attr(self, attr_name: str, indices: Indices = None) -> list[Any]:
        return [getattr(self, attr_name, None)] * len(self._rows(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Indices = None) -> None:
        setattr(self, attr_name, value)

    def env_is_wrapped(self, wrapper_class: type, indices: Indices = None) -> list[bool]:
        return [False] * len(self._rows(indices))

    def _rows(self, indices: Indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else list(indices)
