"""Gymnasium views of the world for single-agent libraries.

:class:`BoxLiftingVectorEnv` is a ``gymnasium.vector.VectorEnv`` for
parameter-shared training: each robot of each of B worlds is one sub-env row,
so the env's ``num_envs`` is ``B * N`` and row ``b * N + i`` is robot ``i`` of world ``b``.
One policy acting on all rows is a shared policy over the whole team. It is a
thin shell over :class:`~testbed.world.batched.BatchedWorld`, so it steps all B
worlds in one vectorised call.

* Autoreset: ``AutoresetMode.NEXT_STEP`` by default (``metadata["autoreset_mode"]``),
  Gymnasium's own default, which its vector wrappers (``NormalizeObservation``, ...)
  require. When a world's episode ends, its N rows report ``terminated`` (K boxes
  lifted) or ``truncated`` (horizon) with the finished episode's last observation; the
  next step of those rows ignores their actions and returns the new episode's first
  observation, with reward 0 and neither flag (the world is not stepped:
  ``BatchedWorld.step(hold=...)``). ``autoreset_mode=AutoresetMode.SAME_STEP``: the
  ending step already carries the new episode's observation, the last one is in
  ``info["final_obs"]`` where ``info["_final_obs"]`` is true, and the next action of
  those rows acts in the new episode (no reset step is spent).
* Render: ``render_mode="rgb_array"`` or ``"ansi"``; ``render()`` returns one frame per
  world (rows of one world share its frame), as a tuple.
* Registration: importing this module registers ``"testbed/BoxLifting-v0"`` and its
  alias ``"BoxLifting-v0"``. Gymnasium 1.x has no plugin (entry-point) loading, so a
  fresh process names the module in the id, and Gymnasium imports it:
  ``gym.make("testbed.adapters.gym_vector:BoxLifting-v0", team=3)`` gives
  :class:`SingleRobotEnv` and ``gym.make_vec("testbed.adapters.gym_vector:BoxLifting-v0",
  num_envs=4, team=3)`` this vector env with ``num_envs`` *worlds*, so
  ``4 * N`` rows (any ``num_envs`` works on any team); keyword arguments are scenario
  fields as in ``parallel_env``.
* Dead robots: a robot that crashed (``crash_rate``: a per-step hazard, as in
  ``parallel_env``, drawn by :func:`testbed.world.hazard.crash_draws`; or
  :meth:`BoxLiftingVectorEnv.kill`) stays on its cell as an obstacle, and its
  row gets all-zero observations and zero rewards, with neither flag set,
  until its world's episode ends; its action is ignored. ``info["alive"]``
  marks the live rows, so a learner can drop dead rows from its batch.
* Seeding: ``reset(seed=s)`` gives world ``b`` the seed
  ``SeedSequence(s).spawn(B)[b]`` (exactly ``BatchedWorld.reset(seed=s)``) and
  the crash hazard child ``B``. ``reset()`` without a seed starts fresh
  episodes from a new root spawned off the previous one (so a seeded run stays
  reproducible); the very first unseeded reset takes OS entropy. A list of
  per-row seeds is refused: rows of one world share its randomness.

:class:`SingleRobotEnv` is a plain ``gymnasium.Env`` over one robot of one
world (the others follow a given policy); it exists so the world can also be
checked with ``gymnasium.utils.env_checker.check_env`` and used with tools
that take a single ``Env``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from testbed.adapters.pettingzoo import (
    RENDER_MODES,
    BoxLiftingParallelEnv,
    agent_name,
    frame_to_array,
    make_scenario,
)
from testbed.world.batched import BatchedWorld
from testbed.world.gym_spaces import action_space, observation_space
from testbed.world.hazard import crash_draws
from testbed.world.render import ascii_grid
from testbed.world.scenario import Scenario


class BoxLiftingVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """B worlds x N robots as ``B * N`` rows of a Gymnasium vector env (see module docstring)."""

    metadata: dict[str, Any] = {  # noqa: RUF012
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": list(RENDER_MODES),
    }

    def __init__(
        self,
        scenario: Scenario,
        num_worlds: int = 1,
        crash_rate: float = 0.0,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
    ) -> None:
        if not 0.0 <= crash_rate <= 1.0:
            raise ValueError(f"crash_rate must be in [0, 1], got {crash_rate}")
        if num_worlds < 1:
            raise ValueError(f"num_worlds (make_vec's num_envs) must be >= 1, got {num_worlds}")
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
            raise ValueError(f"autoreset_mode must be NextStep or SameStep, got {mode.value!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}"
            )
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.render_mode = render_mode
        self._pending = np.zeros(num_worlds, dtype=bool)  # NEXT_STEP: worlds to show reset
        self.scenario = scenario
        self.num_worlds = num_worlds
        self.n_robots = scenario.n_robots
        self.crash_rate = float(crash_rate)
        self.world = BatchedWorld(scenario, batch_size=num_worlds)
        self.num_envs = num_worlds * self.n_robots
        self.single_observation_space = observation_space(scenario)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._root: np.random.SeedSequence | None = None
        self._crash_rng: np.random.Generator | None = None

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if isinstance(seed, list):
            raise ValueError("per-row seeds are not supported: rows of one world share its seed")
        if seed is not None:
            self._root = np.random.SeedSequence(seed)
        elif self._root is None:
            self._root = np.random.SeedSequence()
        else:
            self._root = self._root.spawn(1)[0]
        if seed is not None:
            self.action_space.seed(seed)
        children = self._root.spawn(self.num_worlds + 1)
        self._crash_rng = np.random.default_rng(children[-1])
        obs = self.world.reset(children[: self.num_worlds])
        self._pending[:] = False
        return self._rows(obs), {"alive": self._alive()}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        joint = np.asarray(actions, dtype=np.int64).reshape(self.num_worlds, self.n_robots)
        next_step = self.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        held = self._pending.copy() if next_step else None
        alive_before = self.world.state.alive  # a finished episode's robots, for NEXT_STEP
        result = self.world.step(joint, hold=held)
        done = result.terminated | result.truncated
        obs = result.obs
        if self.crash_rate > 0.0:
            assert self._crash_rng is not None
            shape = (self.num_worlds, self.n_robots)
            crashed = crash_draws(self._crash_rng, shape, self.crash_rate)
            crashed &= ~done[:, None] & self.world.state.alive
            if held is not None:
                crashed &= ~held[:, None]
            if crashed.any():
                self.world.kill(crashed)
                obs = self.world.observe()
        per_row = np.repeat(done, self.n_robots)
        info: dict[str, Any] = {"alive": self._alive()}
        if next_step:  # the ending step shows the last observation; the next, the first
            obs = np.where(done[:, None, None], result.info["final_obs"], obs)
            info["alive"] = np.where(per_row, alive_before.reshape(-1), info["alive"])
            self._pending = done.copy()
        else:
            info["final_obs"] = self._rows(result.info["final_obs"])
            info["_final_obs"] = per_row
        info |= {
            "lifted_now": np.repeat(result.info["lifted_now"], self.n_robots),
            "completion_time": np.repeat(result.info["completion_time"], self.n_robots),
            "episode_return": result.info["episode_return"].reshape(-1),
            "_episode_return": per_row,
        }
        return (
            self._rows(obs),
            result.rewards.reshape(-1).astype(np.float64),
            np.repeat(result.terminated, self.n_robots),
            np.repeat(result.truncated, self.n_robots),
            info,
        )

    def render(self) -> tuple[Any, ...] | None:
        """One frame per world (``render_mode``: an ASCII grid or an RGB array)."""
        if self.render_mode is None:
            return None
        state = self.world.state
        if self.render_mode == "ansi":
            return tuple(ascii_grid(state.select(b), self.scenario) for b in range(self.num_worlds))
        return tuple(frame_to_array(state.select(b), self.scenario) for b in range(self.num_worlds))

    def kill(self, rows: np.ndarray) -> None:
        """Crash the robots of the rows marked true (bool [B * N]) for the rest of their episode."""
        mask = np.asarray(rows, dtype=bool).reshape(self.num_worlds, self.n_robots)
        self.world.kill(mask)

    def _rows(self, obs: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(obs.reshape(self.num_envs, -1), dtype=np.float32)

    def _alive(self) -> np.ndarray:
        return self.world.state.alive.reshape(-1).copy()


def vector_env(
    num_worlds: int = 1,
    crash_rate: float = 0.0,
    autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    render_mode: str | None = None,
    **scenario_fields: Any,
) -> BoxLiftingVectorEnv:
    """A :class:`BoxLiftingVectorEnv`; keyword fields build the scenario as in ``parallel_env``."""
    return BoxLiftingVectorEnv(
        make_scenario(**scenario_fields), num_worlds, crash_rate, autoreset_mode, render_mode
    )


Teammates = Callable[[np.ndarray, int], int]


class SingleRobotEnv(gym.Env[np.ndarray, np.int64]):
    """One robot of one world as a Gymnasium ``Env``; teammates follow ``teammates(obs, robot)``.

    Without ``teammates`` the other robots act uniformly at random from the
    env's own ``np_random`` generator (seeded by ``reset(seed=...)``). The
    episode ends when the world terminates or truncates or the robot crashes.
    """

    # render_fps: the playback rate video wrappers (RecordVideo) use; the world has no
    # real-time rate, and without one Gymnasium's checker warns on every render
    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 4}  # noqa: RUF012

    def __init__(
        self,
        scenario: Scenario,
        robot: int = 0,
        teammates: Teammates | None = None,
        crash_rate: float = 0.0,
        render_mode: str | None = None,
    ) -> None:
        self.inner = BoxLiftingParallelEnv(scenario, render_mode=render_mode, crash_rate=crash_rate)
        self.robot = robot
        self.agent = agent_name(robot)
        self.teammates = teammates
        self.render_mode = render_mode
        self.observation_space: spaces.Box = observation_space(scenario)
        self.action_space: spaces.Discrete = action_space()
        self._obs: dict[str, np.ndarray] = {}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._obs, infos = self.inner.reset(seed=seed)
        return self._obs[self.agent], infos[self.agent]

    def step(self, action: np.int64) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        actions = {self.agent: int(action)}
        for other in self.inner.agents:
            if other == self.agent:
                continue
            index = int(other.rsplit("_", 1)[1])
            if self.teammates is None:
                actions[other] = int(self.np_random.integers(0, 6))
            else:
                actions[other] = int(self.teammates(self._obs[other], index))
        obs, rewards, terms, truncs, infos = self.inner.step(actions)
        self._obs = obs
        return (
            obs[self.agent],
            rewards[self.agent],
            terms[self.agent],
            truncs[self.agent],
            infos[self.agent],
        )

    def render(self) -> str | np.ndarray | None:
        """The whole world (``render_mode``): the ASCII grid, or a uint8 RGB array [H, W, 3]."""
        return self.inner.render()


ENV_ID = "testbed/BoxLifting-v0"


def single_robot_env(
    robot: int = 0,
    teammates: Teammates | None = None,
    crash_rate: float = 0.0,
    render_mode: str | None = None,
    **scenario_fields: Any,
) -> SingleRobotEnv:
    """``gym.make(ENV_ID, ...)``: one robot of one world; keyword fields build the scenario."""
    scenario = make_scenario(**scenario_fields)
    return SingleRobotEnv(scenario, robot, teammates, crash_rate, render_mode)


def vector_entry_point(num_envs: int = 1, **kwargs: Any) -> BoxLiftingVectorEnv:
    """``gym.make_vec(ENV_ID, num_envs)``: the vector env over ``num_envs`` worlds, so
    ``num_envs * N`` rows. Worlds, not rows, so that any count works on any team: a row
    count would have to be a multiple of the team size (the rows of a world are its robots)."""
    env_keys = {"crash_rate", "autoreset_mode", "render_mode"}
    scenario = make_scenario(**{k: v for k, v in kwargs.items() if k not in env_keys})
    rest = {k: v for k, v in kwargs.items() if k in env_keys}
    return BoxLiftingVectorEnv(scenario, num_envs, **rest)


ENV_ALIAS = (
    "BoxLifting-v0"  # "testbed.adapters.gym_vector:BoxLifting-v0" reads best in a fresh process
)

for _id in (ENV_ID, ENV_ALIAS):
    if _id not in gym.registry:
        gym.register(
            _id,
            entry_point="testbed.adapters.gym_vector:single_robot_env",
            vector_entry_point="testbed.adapters.gym_vector:vector_entry_point",
        )
