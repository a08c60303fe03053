"""Imported policies that misbehave, for the bad-input corpus (tests/cli/test_bad_input_corpus.py).

Each is named in a campaign as ``target = "tests.support.hostile_policies:<name>"``; the
campaign must end with exit 2 and one line naming the policy (and, for a bad action,
the robot and the value), never with a traceback.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from testbed.world.protocol import Decision
from testbed.world.scenario import Scenario


def _constant(value: Any) -> Any:
    """A callable obs -> action that always answers ``value``."""

    def policy(obs: np.ndarray) -> Any:
        return value

    return policy


action_99 = _constant(99)
action_minus_1 = _constant(-1)
action_up = _constant("up")
action_none = _constant(None)
action_float = _constant(2.7)
action_17 = _constant(17)
action_list = _constant([1, 2])
action_nan = _constant(float("nan"))


def raises_in_act(obs: np.ndarray) -> int:
    raise RuntimeError("the policy broke mid-episode")


class RaisesInConstructor:
    def __init__(self, scenario: Scenario) -> None:
        raise RuntimeError("no constructor for you")


class RaisesLater:
    """Acts fine for a few decisions, then raises."""

    def __init__(self, scenario: Scenario) -> None:
        self.calls = 0

    def act(
        self, obs: np.ndarray, robot: np.ndarray, integrated: Any = None, rng: Any = None
    ) -> Decision:
        self.calls += 1
        if self.calls > 5:
            raise ValueError("out of ideas")
        return Decision(actions=np.zeros(len(obs), dtype=np.int64))


class WrongShape:
    """Returns two actions for one robot."""

    def __init__(self, scenario: Scenario) -> None:
        pass

    def act(
        self, obs: np.ndarray, robot: np.ndarray, integrated: Any = None, rng: Any = None
    ) -> Decision:
        return Decision(actions=np.zeros(len(obs) + 1, dtype=np.int64))


not_callable = 42


class KillsItsProcess:
    """Kills the process that runs it at its first decision (a worker-killing cell)."""

    def __init__(self, scenario: Scenario) -> None:
        pass

    def act(
        self, obs: np.ndarray, robot: np.ndarray, integrated: Any = None, rng: Any = None
    ) -> Decision:
        import os

        os._exit(1)
