"""Simple policies and adapters: random, scripted, a plain function, an outside object.

The protocol itself (``Policy``, ``Decision``, ``Communicating``) lives in
``testbed.world.protocol``, which the trainer and the runtime share; it is
re-exported here for convenience.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import cast

import numpy as np

from testbed.world.protocol import Decision, Policy, checked_action
from testbed.world.scenario import Scenario

__all__ = [
    "CallablePolicy",
    "Decision",
    "Policy",
    "RandomPolicy",
    "ScriptedPolicy",
    "wrap_callable",
]


class RandomPolicy:
    """Uniformly random actions; never communicates. The floor every policy must beat."""

    name = "random"
    communicates = False

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        if rng is None:
            raise ValueError("RandomPolicy needs an explicit rng")
        return Decision(actions=rng.integers(0, 6, size=len(obs)))


class ScriptedPolicy:
    """Plays a fixed action table ``actions[k, robot]``: robot ``i``'s k-th decision is row k.

    Rows run out to ``stay``. Used to drive the runtime and the batched world
    with the same action sequences.
    """

    name = "scripted"
    communicates = False

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = np.asarray(actions, dtype=np.int64)
        self._calls = np.zeros(self.actions.shape[1], dtype=np.int64)

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        out = np.zeros(len(robot), dtype=np.int64)
        for j, r in enumerate(robot):
            k = self._calls[r]
            out[j] = self.actions[k, r] if k < len(self.actions) else 0
            self._calls[r] += 1
        return Decision(actions=out)


class CallablePolicy:
    """A plain function from one robot's observation (float32 [D]) to an action, as a Policy.

    ``fn(obs)`` or ``fn(obs, robot)``; called once per robot in the batch.
    """

    communicates = False

    def __init__(self, fn: Callable[..., int]) -> None:
        self.fn = fn
        self.name = getattr(fn, "__name__", "callable")
        try:
            self._with_robot = len(inspect.signature(fn).parameters) >= 2
        except (TypeError, ValueError):
            self._with_robot = False

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        if self._with_robot:
            out = [self.fn(o, int(r)) for o, r in zip(obs, robot, strict=True)]
        else:
            out = [self.fn(o) for o in obs]
        actions = [checked_action(v, self.name, int(r)) for v, r in zip(out, robot, strict=True)]
        return Decision(actions=np.asarray(actions, dtype=np.int64))


def wrap_callable(obj: object, scenario: Scenario) -> Policy:
    """An outside policy as a Policy: an object with ``act`` is used as is; a class is built
    with the scenario (or without arguments); any other callable maps an observation to an action.
    """
    if isinstance(obj, type):
        cls = obj
        try:
            obj = cls(scenario)
        except TypeError:
            obj = cls()
    if hasattr(obj, "act"):
        if not hasattr(obj, "communicates"):
            obj.communicates = False  # type: ignore[attr-defined]
        if not hasattr(obj, "name"):
            obj.name = type(obj).__name__  # type: ignore[attr-defined]
        return cast(Policy, obj)
    if callable(obj):
        return CallablePolicy(obj)
    raise TypeError(f"{obj!r} is neither a policy, a policy class nor a callable")
