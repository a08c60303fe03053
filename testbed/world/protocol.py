"""The policy protocol: what the trainer, the runtime and campaigns expect of a policy.

Neutral ground: the batched world's trainer (``policies``) and the SimPy
runtime (``testbed.runtime``) both depend on this module and on nothing of
each other, so the runtime runs any policy, communicating ones included,
without knowing how its messages look.

A policy acts on a flat batch of (observation, robot index) pairs, so one
object serves ``BatchedWorld`` (reshape ``[B, N, D]`` to ``[B*N, D]``) and
the runtime (one robot at a time, batch 1). Independent learners use
``robot`` to pick each robot's network; shared policies may ignore it.

A *communicating* policy (``communicates = True``) owns its messages: the
runtime and the trainer deliver whatever ``act`` put in ``Decision.message``
as an opaque float vector of ``message_size`` values, keep the latest one of
each teammate with its age (``testbed.world.comms``), and hand them back through
``integrate`` to build the policy's ``b_i``. A byzantine robot's lie goes
through ``encode`` too: the runtime encodes a forged observation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from testbed.world.scenario import N_ACTIONS


@dataclass(frozen=True)
class Decision:
    """A batch of decisions: actions, and for communicating policies the gate and message."""

    actions: np.ndarray  # int64 [B] in 0..5
    send: np.ndarray | None = None  # bool [B]: the gate opened
    message: np.ndarray | None = None  # float32 [B, message_size]


class PolicyError(ValueError):
    """A policy broke the protocol (raised in ``act``, or returned a bad action): a user
    error when the policy is the user's, reported in one line naming policy, robot and value."""


def checked_action(value: object, policy: str, robot: int) -> int:
    """``value`` as an action, or a :class:`PolicyError` naming the policy, the robot and
    the value: an action is an integer (not a bool) from 0 to ``N_ACTIONS - 1``."""
    if (
        isinstance(value, int | np.integer)
        and not isinstance(value, bool)
        and 0 <= value < N_ACTIONS
    ):
        return int(value)
    raise PolicyError(
        f"policy {policy!r}: bad action {_show(value)} for robot {robot}; "
        f"an action is an integer from 0 to {N_ACTIONS - 1}, one per robot"
    )


def one_action(decision: object, policy: str, robot: int) -> int:
    """The single action of a batch-1 decision, checked by :func:`checked_action`.

    The fast path is one ``tolist`` and a few compares (the runtime calls it once per decision);
    anything else is looked at closely.
    """
    actions = getattr(decision, "actions", None)
    if type(actions) is np.ndarray:
        values = actions.tolist()  # Python ints for an integer array: cheap to compare
        if len(values) == 1 and type(values[0]) is int and 0 <= values[0] < N_ACTIONS:
            return values[0]
    if not isinstance(decision, Decision):
        raise PolicyError(
            f"policy {policy!r}: act returned {decision!r} for robot {robot}, not a Decision"
        )
    if not isinstance(actions, np.ndarray) or actions.shape != (1,):
        return checked_action(actions, policy, robot)  # refused: not one action
    return checked_action(actions[0], policy, robot)


def _show(value: object) -> str:
    text = repr(value.tolist() if isinstance(value, np.ndarray | np.generic) else value)
    return text if len(text) < 80 else text[:77] + "..."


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


@runtime_checkable
class Resettable(Protocol):
    """A policy with per-robot memory, forgotten when an episode (re)starts."""

    def reset(self, batch_rows: np.ndarray | None = None) -> None:
        """Forget the memory of protocol batch rows ``batch_rows`` (all when None)."""
        ...


@runtime_checkable
class Communicating(Protocol):
    """What a communicating policy adds: its own message format and integration.

    ``integrate(messages, ages, receiver)``: ``messages`` float32 [B, N, M] holds the
    latest message received from each robot (row ``receiver`` is ignored), ``ages``
    float64 [B, N] their ages in the receiver's control periods (``inf``: nothing
    received), ``receiver`` int [B]; returns ``b_i`` float32 [B, integrated_size]. The
    inputs are valid during the call only (the runtime reuses their buffers).
    """

    message_size: int
    integrated_size: int

    def encode(self, obs: np.ndarray) -> np.ndarray:
        """The message a robot with observation ``obs`` [B, D] broadcasts: [B, M]."""
        ...

    def integrate(
        self, messages: np.ndarray, ages: np.ndarray, receiver: np.ndarray
    ) -> np.ndarray: ...


@runtime_checkable
class Hearing(Protocol):
    """A communicating policy that integrates what it heard and decides in one step.

    ``act_heard(obs, robot, messages, ages, rng)`` must equal ``act(obs, robot,
    integrate(messages, ages, robot), rng)`` (same decision, same draws from ``rng``); the
    runtime calls it in place of the two where a policy has it, so a compiled policy's
    integration shares its forward pass. Inputs as :class:`Communicating`'s ``integrate``.
    """

    def act_heard(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        messages: np.ndarray,
        ages: np.ndarray,
        rng: np.random.Generator | None = None,
    ) -> Decision: ...


def hearing(policy: Policy) -> Hearing | None:
    """``policy`` as a :class:`Hearing` one if the class whose ``act`` it uses gives
    ``act_heard`` beside it, else None: a subclass that overrides ``act`` (or a wrapper
    that forwards other attributes) keeps its own ``act`` asked."""
    for cls in type(policy).__mro__:
        if "act" in cls.__dict__:
            return policy if "act_heard" in cls.__dict__ and isinstance(policy, Hearing) else None
    return None


def communicating(policy: Policy) -> Communicating | None:
    """``policy`` as a :class:`Communicating` one if it talks (it says so and implements
    the protocol), else None; a policy that says so without the protocol is an error."""
    if not policy.communicates:
        return None
    if not isinstance(policy, Communicating):
        raise TypeError(
            f"policy {policy.name!r} sets communicates = True but lacks the Communicating "
            "protocol (message_size, integrated_size, encode, integrate)"
        )
    return policy


def reset(policy: Policy) -> None:
    """Forget every robot's memory, for policies that keep one."""
    if isinstance(policy, Resettable):
        policy.reset()
