"""A tiny PettingZoo ``ParallelEnv`` whose dynamics are known: one counter per agent.

Action 1 increments the agent's counter and is rewarded 1; action 0 is the no-op. Each
agent observes its own counter (plus ``base``) as a ``Box(0, high, (1,))`` (``high``
defaults to ``base + max_steps``). The episode
is truncated after ``max_steps`` steps; with ``target``, it terminates (every agent) as
soon as every counter has reached ``target``. ``history`` keeps every agent's counter after
each step, so a test can read exactly when each increment happened.

For campaigns (``campaigns/counter_env.toml``): :func:`parallel_env` is the factory,
:func:`all_counted` the success predicate (every counter reached the target), and
:class:`CountTo` a scripted policy (increment until the observed counter reaches ``goal``).

Run it under the testbed's clocks and faults (``python -m examples.counter_env``)::

    from faults.schedule import FaultSchedule
    from testbed.foreign import EnvSpec, ForeignConfig, ForeignRunner
    from testbed.runtime.config import RuntimeConfig

    spec = EnvSpec(factory="examples.counter_env:CounterEnv", kwargs={"n_agents": 3})
    config = ForeignConfig(noop=0, horizon=20, clocks=RuntimeConfig(period=2, phase="zero"))
    faults = FaultSchedule.model_validate({"faults": [
        {"kind": "outage", "robots": {"ids": [0]}, "start": 4, "end": 10},
        {"kind": "actuator_slip", "robots": {"ids": [1]}, "p": 0.5},
    ]})
    runner = ForeignRunner(spec, lambda obs: 1, config)   # always increment
    record = runner.episode(seed=0, faults=faults)
    print(record.returns, record.decisions["a0"], record.fault_totals())
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class CounterEnv(ParallelEnv[str, np.ndarray, int]):
    """``n_agents`` counters named ``a0`` .. ``a{n-1}`` (see the module docstring)."""

    metadata: dict[str, Any] = {"name": "counter_v0", "render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        n_agents: int = 2,
        max_steps: int = 50,
        base: float = 0.0,
        high: float | None = None,
        target: int | None = None,
    ) -> None:
        high = base + max_steps if high is None else high  # a lower one: the counter may leave it
        self.possible_agents = [f"a{i}" for i in range(n_agents)]
        self.max_steps, self.base, self.target = max_steps, float(base), target
        self.observation_spaces = {
            a: spaces.Box(0.0, high, (1,), np.float32) for a in self.possible_agents
        }
        self.action_spaces = {a: spaces.Discrete(2) for a in self.possible_agents}
        self.agents: list[str] = []
        self.counters: dict[str, int] = {}
        self.history: list[dict[str, int]] = []
        self.steps = 0

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self.action_spaces[agent]

    def _obs(self, agent: str) -> np.ndarray:
        return np.array([self.base + self.counters[agent]], dtype=np.float32)

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        self.agents = list(self.possible_agents)
        self.counters = dict.fromkeys(self.agents, 0)
        self.history, self.steps = [], 0
        return {a: self._obs(a) for a in self.agents}, {a: {} for a in self.agents}

    def step(
        self, actions: dict[str, int]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        rewards = {}
        for agent in self.agents:
            moved = int(actions.get(agent, 0)) == 1
            self.counters[agent] += moved
            rewards[agent] = float(moved)
        self.steps += 1
        self.history.append(dict(self.counters))
        reached = self.target is not None and all(c >= self.target for c in self.counters.values())
        done = self.steps >= self.max_steps
        stepped = list(self.agents)
        if done or reached:
            self.agents = []
        return (
            {a: self._obs(a) for a in stepped},
            rewards,
            dict.fromkeys(stepped, reached),
            dict.fromkeys(stepped, done and not reached),
            {a: {"counter": self.counters[a]} for a in stepped},
        )


def parallel_env(**kwargs: Any) -> CounterEnv:
    """The counter env (PettingZoo's factory name): a campaign's ``[env] factory``."""
    return CounterEnv(**kwargs)


def all_counted(env: CounterEnv, infos: Mapping[str, Mapping[str, object]]) -> bool:
    """Success: every counter reached the env's target (none set: never)."""
    target = env.target
    return target is not None and all(c >= target for c in env.counters.values())


class CountTo:
    """A scripted policy: increment (1) while the observed counter is below ``goal``, then
    the no-op (0); observations are the counter plus the env's ``base`` (0 by default)."""

    def __init__(self, goal: int) -> None:
        self.goal = goal

    def __call__(self, obs: np.ndarray) -> int:
        return int(float(obs[0]) < self.goal)


def main() -> None:
    from faults.schedule import FaultSchedule
    from testbed.foreign import EnvSpec, ForeignConfig, ForeignRunner

    spec = EnvSpec(factory="examples.counter_env:CounterEnv", kwargs={"n_agents": 3})
    config = ForeignConfig.model_validate(
        {"noop": 0, "horizon": 20, "clocks": {"period": 2, "phase": "zero"}}
    )
    faults = FaultSchedule.model_validate(
        {
            "faults": [
                {"kind": "outage", "robots": {"ids": [0]}, "start": 4, "end": 10},
                {"kind": "actuator_slip", "robots": {"ids": [1]}, "p": 0.5},
            ]
        }
    )
    runner = ForeignRunner(spec, lambda obs: 1, config)  # always increment
    record = runner.episode(seed=0, faults=faults)
    print(record.returns, record.decisions["a0"], record.fault_totals())


if __name__ == "__main__":
    main()
