"""Saved Stable-Baselines3 models, loaded once per file version, for the testbed's two SB3
routes (``testbed.sb3`` on the box world, ``testbed.foreign.sb3`` on a foreign env).

Loading a model runs code: SB3's ``.zip`` holds pickled objects, so load only the models
you trust (the same note as for a ``kind = "import"`` policy). Only the SB3 modules import
this one; without Stable-Baselines3 it raises an ``ImportError`` of one line naming the
extra to install.
"""

from __future__ import annotations

import functools
from pathlib import Path

MISSING = (
    "Stable-Baselines3 is not installed: install the sb3 extra "
    "(pip install 'robot-fault-testbed[sb3]', or scripts/setup.sh dev,sb3)"
)
try:
    from stable_baselines3 import A2C, DQN, PPO
    from stable_baselines3.common.base_class import BaseAlgorithm
except ImportError:
    raise ImportError(MISSING) from None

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
