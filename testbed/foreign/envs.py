"""Three real environments from the package index as PettingZoo ``ParallelEnv`` factories,
for ``[env]`` campaigns (``factory = "testbed.foreign.envs:lbforaging"``...).

* **Level-Based Foraging** (``lbforaging``, the ``lbf`` extra) and the **multi-robot
  warehouse** (``rware``, the ``rware`` extra) are Gymnasium envs with one ``Tuple`` of
  per-agent spaces and lists of actions, observations and rewards ("ma-gym" style);
  :class:`TupleAgentsEnv` shows them as a ``ParallelEnv`` with agents ``agent_0`` ..
  ``agent_{n-1}``. Both end every agent at once with one ``done``; the wrapper splits it
  into a termination (LBF: every food eaten) or a truncation (the step limit, which is
  all RWARE has), so that a learner bootstraps through a time limit.
* **MPE's simple_spread** (``mpe2``, the ``mpe`` extra) is a ``ParallelEnv`` already:
  ``mpe2.simple_spread_v4:parallel_env`` needs no wrapper; :func:`spread_covered` is its
  success predicate.

Each package is imported only when its factory is called, so this module costs nothing
without the extras.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

#: ``terminal(env)``: whether an env's ``done`` is a termination (else a truncation)
Terminal = Callable[[Any], bool]
#: a ParallelEnv step: observations, rewards, terminations, truncations, infos
Step = tuple[
    dict[str, np.ndarray],
    dict[str, float],
    dict[str, bool],
    dict[str, bool],
    dict[str, dict[str, Any]],
]


def _import(module: str, extra: str) -> object:
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(
            f"{module} is not installed: install the {extra} extra "
            f"(pip install 'robot-fault-testbed[{extra}]')"
        ) from None


class TupleAgentsEnv(ParallelEnv[str, np.ndarray, int]):
    """A ``ParallelEnv`` over a Gymnasium env whose spaces are ``Tuple``\\s of per-agent
    spaces and whose step takes and returns per-agent sequences (LBF, RWARE).

    ``terminal(inner)`` says whether a ``done`` is a termination; otherwise it is a
    truncation. Agents leave together, as the inner env ends them.
    """

    metadata = {"name": "tuple_agents", "render_modes": []}  # noqa: RUF012 (PettingZoo's API)

    def __init__(self, inner: Any, name: str, terminal: Terminal) -> None:
        self.inner = inner
        self.terminal = terminal
        self.metadata = {"name": name, "render_modes": []}
        observation, action = inner.observation_space, inner.action_space
        if not (isinstance(observation, spaces.Tuple) and isinstance(action, spaces.Tuple)):
            raise ValueError(f"{name}: spaces are not Tuples of per-agent spaces")
        self.possible_agents = [f"agent_{i}" for i in range(len(action.spaces))]
        self.observation_spaces = dict(zip(self.possible_agents, observation.spaces, strict=True))
        self.action_spaces = dict(zip(self.possible_agents, action.spaces, strict=True))
        self.agents: list[str] = []

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self.action_spaces[agent]

    def _by_agent(self, values: Any) -> dict[str, Any]:
        return dict(zip(self.possible_agents, values, strict=True))

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        observations, _ = self.inner.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return self._by_agent(observations), {a: {} for a in self.agents}

    def step(
        self, actions: Mapping[str, int]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        ordered = [int(actions[a]) for a in self.possible_agents]
        observations, rewards, done, truncated, _ = self.inner.step(ordered)
        ended = bool(done) or bool(truncated)
        terminated = ended and bool(done) and self.terminal(self.inner)
        cut = ended and not terminated
        agents = self.possible_agents
        result: Step = (
            self._by_agent(observations),
            {a: float(r) for a, r in zip(agents, rewards, strict=True)},
            dict.fromkeys(agents, terminated),
            dict.fromkeys(agents, cut),
            {a: {} for a in agents},
        )
        if ended:
            self.agents = []
        return result

    def render(self) -> None:
        return None

    def close(self) -> None:
        self.inner.close()


def _all_eaten(inner: Any) -> bool:
    return bool(inner.field.sum() == 0)


def _never(inner: Any) -> bool:
    return False


def lbforaging(**kwargs: Any) -> TupleAgentsEnv:
    """Level-Based Foraging (``lbforaging.foraging.ForagingEnv``, its keyword arguments:
    ``players``, ``field_size``, ``max_num_food``, ``sight``, ``force_coop``,
    ``max_episode_steps``...; by default those of the registered
    ``Foraging-8x8-2p-2f-v3``), as a ``ParallelEnv``; eating every food terminates."""
    module = _import("lbforaging.foraging", "lbf")
    settings: dict[str, Any] = {  # the registry's Foraging-8x8-2p-2f-v3 unless given
        "players": 2,
        "field_size": (8, 8),
        "max_num_food": 2,
        "sight": 8,
        "max_episode_steps": 50,
        "force_coop": False,
        "min_player_level": 1,
        "max_player_level": 2,
        "min_food_level": 1,
        "max_food_level": None,
        "grid_observation": False,
        "penalty": 0.0,
        **kwargs,
    }
    if "field_size" in settings:
        settings["field_size"] = tuple(settings["field_size"])
    inner = module.ForagingEnv(**settings)  # type: ignore[attr-defined]
    return TupleAgentsEnv(inner, "lbforaging", _all_eaten)


def lbf_all_eaten(env: ParallelEnv, infos: Mapping[str, Mapping[str, object]]) -> bool:
    """Success predicate of :func:`lbforaging`: every food was eaten."""
    inner = env.inner if isinstance(env, TupleAgentsEnv) else env
    return _all_eaten(getattr(inner, "unwrapped", inner))


def rware(**kwargs: Any) -> TupleAgentsEnv:
    """The multi-robot warehouse (``rware.warehouse.Warehouse``; ``size`` = ``tiny``,
    ``small``, ``medium`` or ``large`` stands for its shelf rows and columns, as in the
    registered ids; the other keywords are the Warehouse's), as a ``ParallelEnv``. It has no
    terminal state: its step limit is a truncation."""
    module: Any = _import("rware.warehouse", "rware")
    shelves = {"tiny": (1, 3), "small": (2, 3), "medium": (2, 5), "large": (3, 5)}
    size = kwargs.pop("size", "tiny")
    if size not in shelves:
        raise ValueError(f"rware: size {size!r} is not one of {sorted(shelves)}")
    n_agents = int(kwargs.get("n_agents", 2))
    settings: dict[str, Any] = {
        "column_height": 8,
        "shelf_rows": shelves[size][0],
        "shelf_columns": shelves[size][1],
        "n_agents": n_agents,
        "msg_bits": 0,
        "sensor_range": 1,
        "request_queue_size": n_agents,
        "max_inactivity_steps": None,
        "max_steps": 500,
        "reward_type": module.RewardType.INDIVIDUAL,
        **kwargs,
    }
    if isinstance(settings["reward_type"], str):
        settings["reward_type"] = module.RewardType[settings["reward_type"].upper()]
    return TupleAgentsEnv(module.Warehouse(**settings), "rware", _never)


def spread_covered(env: ParallelEnv, infos: Mapping[str, Mapping[str, object]]) -> bool:
    """Success predicate of MPE's simple_spread: at the end, every landmark has an agent
    within 0.1 of it, the distance under which the env's own benchmark counts a landmark
    occupied."""
    world = env.unwrapped.world
    agents = np.array([a.state.p_pos for a in world.agents])
    for landmark in world.landmarks:
        nearest = float(np.min(np.linalg.norm(agents - landmark.state.p_pos, axis=1)))
        if nearest >= 0.1:
            return False
    return True
