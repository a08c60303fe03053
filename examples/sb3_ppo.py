"""Stable-Baselines3 on the testbed: parameter-shared PPO over every robot of B worlds.

The route is an SB3 ``VecEnv`` over the testbed's own Gymnasium vector env
(``testbed.gym_vector.BoxLiftingVectorEnv``: row ``b * N + i`` is robot ``i`` of world
``b``), not SuperSuit's conversion of the PettingZoo env. SuperSuit 3.11's route gets
three things wrong that this one gets right by construction:

* ``reset(seed=...)`` seeds the run (SuperSuit's concatenated vector env drops it):
  SB3's ``env.seed(s)`` reaches the next reset as one root seed for all worlds;
* the horizon is a truncation, not an end: a truncated row reports
  ``info["TimeLimit.truncated"] = True`` with its ``terminal_observation``, so PPO
  bootstraps through it (SuperSuit's SB3 wrapper merges truncation into ``done``);
* crashed robots never stall an episode: their rows get zero observations and rewards
  until their world's episode ends, and then every row of the world ends with it
  (SuperSuit's ``black_death_v3`` never ends an episode once a robot has crashed).

Train, then evaluate the trained network like any outside policy, under faults:

    python -m examples.sb3_ppo --steps 200000 --out runs/ppo.zip
    # a campaign file with: kind = "import", target = "examples.sb3_ppo:PPOPolicy"
    # and TESTBED_PPO=runs/ppo.zip in the environment

Stable-Baselines3 is not a dependency of the package: ``pip install '.[sb3]'``.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from policies.base import Decision
from testbed.gym_vector import BoxLiftingVectorEnv, vector_env
from testbed.scenario import Scenario


class TestbedVecEnv(VecEnv):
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

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name, None)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kw: Any) -> list[Any]:
        return [getattr(self.env, method_name)(*args, **kw)] * len(self._indices(indices))

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def _indices(self, indices: Any) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else list(indices)


def make_vec_env(num_worlds: int = 16, crash_rate: float = 0.0, **scenario: Any) -> TestbedVecEnv:
    """The SB3 vector env of ``num_worlds`` worlds (``scenario`` fields as in
    ``parallel_env``: ``team=3, task_size=20``...)."""
    envs = vector_env(num_worlds, crash_rate, autoreset_mode="SameStep", **scenario)
    return TestbedVecEnv(envs)


def train(
    steps: int, seed: int = 0, num_worlds: int = 16, crash_rate: float = 0.0, **scenario: Any
) -> PPO:
    """Parameter-shared PPO: one network acting for every robot row."""
    env = make_vec_env(num_worlds, crash_rate, **scenario)
    env.seed(seed)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=256, seed=seed, verbose=0, device="cpu")
    return model.learn(total_timesteps=steps)


class PPOPolicy:
    """A trained PPO network as a campaign policy (``kind = "import"``): the checkpoint
    named by ``TESTBED_PPO``, acting deterministically for every robot."""

    communicates = False
    name = "ppo"

    def __init__(self, scenario: Scenario, path: str | None = None) -> None:
        where = path or os.environ.get("TESTBED_PPO")
        if not where:
            raise ValueError("PPOPolicy: set TESTBED_PPO to the trained model's .zip")
        self.model = PPO.load(where, device="cpu")

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        actions, _ = self.model.predict(np.asarray(obs, dtype=np.float32), deterministic=True)
        return Decision(actions=np.asarray(actions, dtype=np.int64).reshape(-1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200_000, help="row-steps to train for")
    parser.add_argument("--team", type=int, default=1)
    parser.add_argument("--task-size", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/ppo.zip"))
    args = parser.parse_args()
    model = train(args.steps, args.seed, team=args.team, task_size=args.task_size)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
