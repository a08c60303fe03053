"""The policy protocol shared by training (batched world) and evaluation (SimPy runtime).

A policy acts on a flat batch of (observation, robot index) pairs, so the same
object serves ``BatchedWorld`` (reshape ``[B, N, D]`` to ``[B*N, D]``) and the
asynchronous runtime (one robot at a time, batch 1). Independent learners use
``robot`` to pick each robot's network; shared policies may ignore it.

Communicating policies (``communicates = True``) also take ``integrated``,
the fixed-size summary ``b_i`` of the latest teammate messages with their ages
(see ``policies.messages``), and return a send decision and the message to
broadcast.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Decision:
    """A batch of decisions: actions, and for communicating policies the gate and message."""

    actions: np.ndarray  # int64 [B] in 0..5
    send: np.ndarray | None = None  # bool [B]: the gate opened
    message: np.ndarray | None = None  # float32 [B, message_size]


@runtime_checkable
class Policy(Protocol):
    """Anything that maps robots' local observations to actions."""

    name: str
    communicates: bool

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        """Decide for a batch: ``obs`` float32 [B, D], ``robot`` int [B], ``integrated`` [B, I].

        ``rng`` is used only by stochastic policies (random baseline, epsilon-greedy
        exploration); greedy evaluation of a trained policy is deterministic.
        """
        ...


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

    def __init__(self, fn: Any) -> None:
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
        actions = np.asarray(out, dtype=np.int64)
        if np.any((actions < 0) | (actions > 5)):
            raise ValueError(f"policy {self.name!r} returned an action outside 0..5: {actions}")
        return Decision(actions=actions)


def wrap_callable(obj: Any, scenario: Any) -> Policy:
    """An outside policy as a Policy: an object with ``act`` is used as is; a class is built
    with the scenario (or without arguments); any other callable maps an observation to an action.
    """
    if isinstance(obj, type):
        try:
            obj = obj(scenario)
        except TypeError:
            obj = obj()
    if hasattr(obj, "act"):
        if not hasattr(obj, "communicates"):
            obj.communicates = False
        if not hasattr(obj, "name"):
            obj.name = type(obj).__name__
        return obj
    if callable(obj):
        return CallablePolicy(obj)
    raise TypeError(f"{obj!r} is neither a policy, a policy class nor a callable")
