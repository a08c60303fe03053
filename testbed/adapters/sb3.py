"""Stable-Baselines3 on the testbed: the ``VecEnv`` view to train on, and a trained model
as a testbed policy (the ``sb3`` extra: ``pip install 'robot-fault-testbed[sb3]'``).

Training is parameter-shared: :func:`make_vec_env` is an SB3 ``VecEnv`` over the
testbed's own vector env (``testbed.adapters.gym_vector.BoxLiftingVectorEnv``: row ``b * N + i``
is robot ``i`` of world ``b``), so one network acts for every robot. It is not
SuperSuit's conversion of the PettingZoo env, whose route drops ``reset(seed=...)``,
merges truncation into ``done`` and never ends an episode once a robot crashed; here:

* SB3's ``env.seed(s)`` reaches the next reset as one root seed for all worlds;
* the horizon is a truncation: a truncated row reports ``info["TimeLimit.truncated"]``
  with its ``terminal_observation``, so PPO bootstraps through it;
* crashed robots' rows get zero observations and rewards until their world ends.

Evaluation: :class:`SB3Policy` acts with the saved model (``model.zip``) for every robot
of a batch, deterministically. A campaign names it as ``kind = "sb3", path = "model.zip"``.

Stable-Baselines3 is imported by ``policies.sb3_models`` alone; without it, importing this
module raises an ``ImportError`` of one line saying which extra to install.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from policies.base import Decision
from policies.sb3_models import Indices, RowsVecEnv, load_model
from testbed.adapters.gym_vector import BoxLiftingVectorEnv, vector_env
from testbed.world.gym_spaces import action_space, observation_space
from testbed.world.scenario import Scenario


class TestbedVecEnv(RowsVecEnv):
    """SB3's ``VecEnv`` API over a :class:`BoxLiftingVectorEnv` (SAME_STEP autoreset, as
    SB3 expects: a finished row already holds the new episode's observation)."""

    def __init__(self, env: BoxLiftingVectorEnv) -> None:
        self.env = env
        self.render_mode = None
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seed = self._seeds[0]  # one root seed for the whole batch (rows share worlds)
        obs, info = self.env.reset(seed=seed)
        self._seeds = [None] * self.num_envs
        self.reset_infos = [{"alive": bool(a)} for a in info["alive"]]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        assert self._actions is not None
        obs, rewards, terminated, truncated, info = self.env.step(self._actions)
        done = terminated | truncated
        infos: list[dict[str, Any]] = []
        for row in range(self.num_envs):
            entry: dict[str, Any] = {"alive": bool(info["alive"][row])}
            if done[row]:
                entry["terminal_observation"] = info["final_obs"][row]
                entry["TimeLimit.truncated"] = bool(truncated[row] and not terminated[row])
                entry["episode"] = {"r": float(info["episode_return"][row]), "l": 0}
            infos.append(entry)
        return obs, rewards.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    def env_method(
        self, method_name: str, *args: Any, indices: Indices = None, **kwargs: Any
    ) -> list[Any]:
        return [getattr(self.env, method_name)(*args, **kwargs)] * len(self._rows(indices))


def make_vec_env(
    num_worlds: int = 16, crash_rate: float = 0.0, **scenario: int | float | str
) -> TestbedVecEnv:
    """The SB3 vector env of ``num_worlds`` worlds (``scenario`` fields as in
    ``parallel_env``: ``team=3, task_size=20``...); seed it with ``env.seed(s)``."""
    return TestbedVecEnv(vector_env(num_worlds, crash_rate, "SameStep", None, **scenario))


class SB3Policy:
    """A saved SB3 model as a testbed policy: the one (parameter-shared) network acts for
    every robot of a batch, deterministically, so an episode is a function of its seed.
    ``scenario``'s observation and action spaces must be the model's (checked here)."""

    communicates = False

    def __init__(self, scenario: Scenario | None, path: str | Path, algorithm: str = "PPO"):
        self.model = load_model(path, algorithm)
        self.name = Path(path).stem
        if scenario is not None:
            shape = observation_space(scenario).shape
            if self.model.observation_space.shape != shape:
                raise ValueError(
                    f"{path}: the model observes {self.model.observation_space.shape}, this "
                    f"scenario's robots {shape} (another sight radius or team layout)"
                )
            if getattr(self.model.action_space, "n", None) != action_space().n:
                raise ValueError(f"{path}: the model's actions are not the testbed's 0..5")

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        actions, _ = self.model.predict(np.asarray(obs, dtype=np.float32), deterministic=True)
        return Decision(actions=np.asarray(actions, dtype=np.int64).reshape(-1))
