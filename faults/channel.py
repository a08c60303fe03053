"""The network model as a tick channel: the runtime's exact copy fates for one batched world.

``testbed.world.comms.Mailbox`` is fed by a channel. For training, a vectorised
``IidChannel`` draws losses and delays independently; this one runs the real
:class:`faults.network.Network` on a SimPy clock of its own, one tick every
``period`` time units, so a batched world sees exactly the losses, delays,
duplicates and reorderings the runtime's network would produce from the same
seed. That is what makes the lock-step runtime and the batched world agree
message for message (``tests/policies/test_lockstep_messages.py``). One world,
one episode: it is an evaluation tool, not a training one.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import simpy

from faults.network import Network, NetworkConfig
from testbed.world.comms import Arrivals


class NetworkChannel:
    """A ``testbed.world.comms.Channel`` for a batch of one world, through the network model."""

    def __init__(
        self,
        config: NetworkConfig,
        seed: np.random.SeedSequence,
        n_robots: int,
        message_size: int,
        period: float = 1.0,
        positions: Callable[[], np.ndarray] | None = None,
    ) -> None:
        self.env = simpy.Environment()
        self.network = Network(self.env, n_robots, config, seed)
        self.n_robots, self.message_size, self.period = n_robots, message_size, period
        self.positions = positions

    def _advance(self, tick: int) -> None:
        until = tick * self.period
        if until > self.env.now:
            self.env.run(until=until)

    def send(self, tick: int, send: np.ndarray, payload: np.ndarray) -> None:
        if send.shape[0] != 1:
            raise ValueError(f"NetworkChannel serves one world, got a batch of {send.shape[0]}")
        self._advance(tick)
        where = self.positions() if self.positions is not None else None
        for sender in np.nonzero(send[0])[0]:
            self.network.broadcast(int(sender), payload[0, sender], where)

    def arrivals(self, tick: int) -> Arrivals:
        self._advance(tick)
        receivers, senders, sent, payloads = [], [], [], []
        for receiver in range(self.n_robots):
            for message in self.network.take(receiver):
                receivers.append(receiver)
                senders.append(message.sender)
                sent.append(message.send_time / self.period)
                payloads.append(message.payload)
        count = len(receivers)
        payload = (
            np.asarray(payloads, dtype=np.float32)
            if count
            else np.zeros((0, self.message_size), dtype=np.float32)
        )
        return Arrivals(
            world=np.zeros(count, dtype=np.int64),
            receiver=np.asarray(receivers, dtype=np.int64),
            sender=np.asarray(senders, dtype=np.int64),
            send_tick=np.asarray(sent, dtype=float),
            payload=payload,
        )

    def clear(self, worlds: np.ndarray) -> None:
        if len(worlds):
            raise ValueError("NetworkChannel runs one episode; build a new one for the next")
