"""Shared pieces of the foreign-runner tests: schedules from dicts, logging policies."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from faults.schedule import FaultSchedule
from testbed.foreign import Action, ForeignConfig
from testbed.runtime.config import RuntimeConfig


def schedule(*faults: dict[str, Any]) -> FaultSchedule:
    return FaultSchedule.model_validate({"faults": list(faults)})


def config(horizon: int, **fields: Any) -> ForeignConfig:
    """A counter-env config: no-op 0, lock-step clocks unless ``clocks`` says otherwise."""
    clocks = fields.pop("clocks", {"phase": "zero"})
    return ForeignConfig(
        noop=fields.pop("noop", 0),
        horizon=horizon,
        clocks=RuntimeConfig.model_validate(clocks),
        **fields,
    )


class Logging:
    """A team policy that records what each agent saw, in order, and answers with ``choose``
    (``choose(agent, n)``: the action for the agent's n-th decision, from 0)."""

    def __init__(self, choose: Callable[[str, int], Action] = lambda agent, n: 1) -> None:
        self.choose = choose
        self.seen: dict[str, list[np.ndarray]] = {}

    def act(self, observations: Mapping[str, np.ndarray]) -> Mapping[str, Action]:
        out = {}
        for agent, obs in observations.items():
            log = self.seen.setdefault(agent, [])
            out[agent] = self.choose(agent, len(log))
            log.append(np.array(obs, copy=True))
        return out


def increments(history: list[dict[str, int]], agent: str) -> list[int]:
    """The ticks at which ``agent``'s counter went up (the counter env's history)."""
    counts = [0] + [h[agent] for h in history]
    return [k for k in range(len(history)) if counts[k + 1] > counts[k]]
