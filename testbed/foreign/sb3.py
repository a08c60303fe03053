"""Stable-Baselines3 on any PettingZoo ``ParallelEnv``: a parameter-shared ``VecEnv`` to
train on, and a saved model as a foreign team policy (the ``sb3`` extra).

:class:`ParallelVecEnv` runs ``copies`` instances of the env side by side; row
``c * n + i`` is agent ``i`` of copy ``c``, so one network acts for every agent (its
agents must share one observation and one action space). A copy whose episode ends is
reset at once (SB3's convention): its rows report ``done`` with the
``terminal_observation``, and ``TimeLimit.truncated`` when the end was a truncation, so
that PPO bootstraps through a time limit. Agents must leave an episode together (as in
LBF, RWARE and MPE); an env that removes one agent before the others is refused in one
line, since a fixed-width ``VecEnv`` has no row for "gone".

Seeding: ``env.seed(s)`` (SB3's) makes the next reset of copy ``c`` use seed ``s + c``;
after that, each copy's resets draw their seeds from a generator seeded with ``s``.

:class:`SB3TeamPolicy` acts with a saved model for every deciding agent at once, by
argmax or by sampling from each agent's own stream, so a campaign's episode is a function
of its seed either way. A campaign names it
as ``kind = "sb3", path = "model.zip"`` (``kwargs = { algorithm = "PPO" }``). Loading a
model runs pickled code: load only models you trust.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from policies.sb3_models import ActorCriticPolicy, Indices, RowsVecEnv, load_model


def shared_spaces(env: ParallelEnv) -> tuple[spaces.Space[Any], spaces.Space[Any]]:
    """The one observation space and one action space every agent of ``env`` has, or a
    one-line ValueError (parameter sharing needs them equal)."""
    agents = list(env.possible_agents)
    observation, action = env.observation_space(agents[0]), env.action_space(agents[0])
    for agent in agents[1:]:
        if env.observation_space(agent) != observation or env.action_space(agent) != action:
            raise ValueError(
                f"agents {agents[0]!r} and {agent!r} have different spaces: a parameter-"
                "shared policy needs one observation and one action space for all"
            )
    return observation, action


class ParallelVecEnv(RowsVecEnv):
    """SB3's ``VecEnv`` over ``copies`` instances of a ``ParallelEnv`` (see the module
    docstring): ``copies * n_agents`` rows, one per agent of each copy."""

    def __init__(self, make: Callable[[], ParallelEnv], copies: int = 8) -> None:
        if copies < 1:
            raise ValueError(f"copies: at least 1, got {copies}")
        self.envs = [make() for _ in range(copies)]
        self.agents = list(self.envs[0].possible_agents)
        observation, action = shared_spaces(self.envs[0])
        self.render_mode = None
        super().__init__(copies * len(self.agents), observation, action)
        self._actions: np.ndarray | None = None
        self._draw = np.random.default_rng()
        self._returns = np.zeros(self.num_envs)  # this episode's return per row
        self._lengths = np.zeros(copies, dtype=np.int64)

    def _reset_copy(self, copy: int, seed: int | None) -> list[np.ndarray]:
        if seed is None:
            seed = int(self._draw.integers(2**31))
        observations, _ = self.envs[copy].reset(seed=seed)
        return [np.asarray(observations[a], dtype=np.float32) for a in self.agents]

    def reset(self) -> np.ndarray:
        first = self._seeds[0]  # SB3's seed(s) set s + row; one seed per copy: s + copy
        if first is not None:
            self._draw = np.random.default_rng(first)
        rows: list[np.ndarray] = []
        for copy in range(len(self.envs)):
            rows.extend(self._reset_copy(copy, None if first is None else first + copy))
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self._seeds = [None] * self.num_envs
        return np.stack(rows)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        assert self._actions is not None
        n = len(self.agents)
        rows: list[np.ndarray] = []
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for copy, env in enumerate(self.envs):
            chosen = self._actions[copy * n : (copy + 1) * n]
            acting = {a: _action(chosen[i]) for i, a in enumerate(self.agents)}
            observations, reward, terminated, truncated, _ = env.step(acting)
            ended = {a for a in self.agents if terminated.get(a) or truncated.get(a)}
            if ended and len(ended) != n:
                raise ValueError(
                    f"agents {sorted(ended)} left the episode before the others: a parameter-"
                    "shared VecEnv needs every agent to end together"
                )
            copy_rows = [np.asarray(observations[a], dtype=np.float32) for a in self.agents]
            for i, agent in enumerate(self.agents):
                rewards[copy * n + i] = float(reward[agent])
            self._returns[copy * n : (copy + 1) * n] += rewards[copy * n : (copy + 1) * n]
            self._lengths[copy] += 1
            if ended:
                for i, agent in enumerate(self.agents):
                    row = copy * n + i
                    dones[row] = True
                    infos[row]["terminal_observation"] = copy_rows[i]
                    cut = bool(truncated.get(agent)) and not bool(terminated.get(agent))
                    infos[row]["TimeLimit.truncated"] = cut
                    # SB3's episode statistics (ep_rew_mean): the agent's own return
                    length = int(self._lengths[copy])
                    infos[row]["episode"] = {"r": float(self._returns[row]), "l": length}
                self._returns[copy * n : (copy + 1) * n] = 0.0
                self._lengths[copy] = 0
                copy_rows = self._reset_copy(copy, None)
            rows.extend(copy_rows)
        return np.stack(rows), rewards, dones, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def env_method(
        self, method_name: str, *args: Any, indices: Indices = None, **kwargs: Any
    ) -> list[Any]:
        rows = self._rows(indices)
        n = len(self.agents)
        return [getattr(self.envs[row // n], method_name)(*args, **kwargs) for row in rows]


def _action(value: np.ndarray) -> int | np.ndarray:
    return int(value) if np.ndim(value) == 0 else np.asarray(value)


class SB3TeamPolicy:
    """A saved SB3 model as a foreign team policy: once per tick, the deciding agents'
    observations in one batch through the model.

    ``deterministic`` (the default): each agent takes the model's most likely action
    (``predict(deterministic=True)``). Otherwise (PPO and A2C, whose policies are
    distributions over ``Discrete`` actions) each agent samples its action from the
    model's probabilities with a uniform draw from its own policy stream (``reset``), by
    the inverse CDF, so that the samples, too, are common random numbers: SB3's own
    sampling would draw from torch's global generator, which the testbed does not seed.
    """

    def __init__(self, path: str | Path, algorithm: str = "PPO", deterministic: bool = True):
        self.model = load_model(path, algorithm)
        self.path = str(path)
        self.deterministic = deterministic
        self.rngs: dict[str, np.random.Generator] = {}
        if not deterministic and not isinstance(self.model.action_space, spaces.Discrete):
            raise ValueError(f"{self.path}: sampling needs Discrete actions")
        if not deterministic and not isinstance(self.model.policy, ActorCriticPolicy):
            raise ValueError(f"{self.path}: a {algorithm} model has no action distribution")

    def bind(self, action_spaces: Mapping[str, spaces.Space[object]]) -> None:
        for agent, space in action_spaces.items():
            if space != self.model.action_space:
                raise ValueError(
                    f"{self.path}: the model acts in {self.model.action_space}, agent "
                    f"{agent!r} in {space}"
                )

    def reset(self, rngs: Mapping[str, np.random.Generator]) -> None:
        self.rngs = dict(rngs)

    def act(self, observations: Mapping[str, np.ndarray]) -> Mapping[str, int | np.ndarray]:
        agents = list(observations)
        batch = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        expected = self.model.observation_space.shape
        if batch.shape[1:] != expected:
            raise ValueError(
                f"{self.path}: the model observes {expected}, the env gives {batch.shape[1:]}"
            )
        if self.deterministic:
            actions, _ = self.model.predict(batch, deterministic=True)
            return {a: _action(actions[i]) for i, a in enumerate(agents)}
        return dict(zip(agents, sample(self.probabilities(batch), agents, self.rngs), strict=True))

    def probabilities(self, batch: np.ndarray) -> np.ndarray:
        """The model's action probabilities for each row of ``batch``, ``(n, n_actions)``."""
        import torch

        policy = self.model.policy
        assert isinstance(policy, ActorCriticPolicy)  # __init__ refused the rest
        with torch.no_grad():
            tensor, _ = policy.obs_to_tensor(batch)
            distribution = policy.get_distribution(tensor)
        probs = getattr(distribution.distribution, "probs", None)
        if not isinstance(probs, torch.Tensor):
            raise ValueError(f"{self.path}: the model's actions are not categorical")
        return np.asarray(probs.cpu().numpy(), dtype=np.float64)


def sample(
    probabilities: np.ndarray, agents: Sequence[str], rngs: Mapping[str, np.random.Generator]
) -> list[int]:
    """One action per row, by the inverse CDF of the row at one uniform draw from its
    agent's stream (the lowest action whose cumulative probability exceeds the draw)."""
    if not rngs:
        raise ValueError("a sampling policy needs its agents' streams: reset was not called")
    chosen = []
    for row, agent in zip(probabilities, agents, strict=True):
        cumulative = np.cumsum(row)
        u = rngs[agent].random() * cumulative[-1]
        chosen.append(int(min(np.searchsorted(cumulative, u, side="right"), len(row) - 1)))
    return chosen
