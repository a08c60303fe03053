"""Messages between a foreign env's agents, through the testbed's network model.

A foreign env knows nothing of messages; a policy that talks does it through the testbed,
so that the testbed's network faults act on what it says. A :class:`CommunicatingPolicy`
answers once per tick for the deciding agents: each one's action and, for those that
speak, a payload (a numeric array) that the agent broadcasts to every other agent through
``faults.network.Network``, with the run's ``clocks.network`` (delay, loss, duplication,
bandwidth, partitions) and the schedule's ``message_loss`` and ``message_delay`` windows.

Semantics (ticks are time units, as everywhere in ``testbed.foreign``):

* A deciding agent's inbox holds the copies delivered to it since its last decision
  (``faults.network.Message``: ``sender`` is the index in ``possible_agents``,
  ``send_time`` the tick it was sent at, ``payload`` read-only). Copies wait in the
  inbox while the agent does not decide.
* A message decided at tick ``k`` leaves at ``k + 1/2``, between this tick's decisions
  and the next; with a delay of ``d`` it is in the inbox of a decision at tick ``t``
  exactly when ``t >= k + 1/2 + d`` (for a whole number of ticks, ``t > k + d``): a
  zero-delay message is read at the next tick, as in a lock-step world. A sender down
  by ``k + 1/2`` sends nothing.
* A down agent (crashed, in an outage) sends nothing, and copies arriving at it are
  dropped; its inbox is emptied when it goes down (the network's ``set_up``).
* ``byzantine``: while the fault holds, the agent's payloads are forged before they
  leave: by the policy's ``forge(agent, payload, rng)`` when it has one, else by a
  standard normal draw of the payload's shape, from the fault's own stream.
* ``comm_range`` needs positions, which a foreign env does not declare: refused.

Every copy's loss, delay and duplication is drawn from the run's network stream, split
per directed link (``faults.network``), so a network fault's level never moves the env,
the clocks, the agents' policy streams or the other faults' draws; what is sent, and so
how much of that stream is used, is the policy's. On one link, though, loss and delay
draw from the same stream, and a lost copy draws no delay: a loss level moves the random
delays of that link's later copies (not a constant delay's, which draws nothing).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Protocol, TypeAlias, runtime_checkable

import numpy as np

from faults.network import Message

if TYPE_CHECKING:
    from testbed.foreign.config import Action

    #: What a communicating policy answers: each deciding agent's action, and the
    #: payloads of those that speak.
    Answer: TypeAlias = tuple[Mapping[str, Action], Mapping[str, np.ndarray]]


@runtime_checkable
class CommunicatingPolicy(Protocol):
    """A team policy that talks (see the module docstring)."""

    def act_and_send(
        self,
        observations: Mapping[str, np.ndarray],
        inboxes: Mapping[str, Sequence[Message]],
    ) -> Answer: ...


@runtime_checkable
class Forger(Protocol):
    """A communicating policy that says how a byzantine agent lies."""

    def forge(self, agent: str, payload: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


def forged(policy: object, agent: str, payload: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """What a byzantine ``agent`` sends instead of ``payload``: the policy's forgery, or
    a standard normal draw of the payload's shape (in float64)."""
    if isinstance(policy, Forger):
        return np.asarray(policy.forge(agent, payload, rng))
    return rng.standard_normal(np.shape(payload))


def payload_problem(value: object) -> str | None:
    """Why ``value`` cannot be sent (None: it can): a finite numeric array of at most
    4096 elements."""
    try:
        array = np.asarray(value)
    except Exception as err:  # whatever the policy returned
        return f"is not an array ({type(err).__name__})"
    if array.dtype.kind not in "biuf":
        return f"has dtype {array.dtype}, not a number type"
    if array.size > 4096:
        return f"has {array.size} elements (at most 4096)"
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        return "holds NaN or infinity"
    return None
