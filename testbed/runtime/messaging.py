"""The runtime's side of communication: the model of ``testbed.world.comms`` on the network.

Copies travel through the network model (``faults.network``), which writes each
delivered copy straight into its receiver's rows of the latest message of each
teammate (:class:`testbed.world.comms.LatestMessages`, ``Network.deliver_latest``: the
newest send time wins); at each decision the network is settled, and the policy integrates
them with their ages in the receiver's control periods through its own
``integrate`` (``testbed.world.protocol.Communicating``). The runtime never looks
inside a message; a byzantine robot's lie is the policy's ``encode`` of a
forged observation.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from faults.network import Network
from faults.robots import RobotCondition, byzantine_view
from testbed.runtime.scoring import Scoring
from testbed.world.comms import LatestMessages, ages_at
from testbed.world.protocol import Communicating, Decision


class Messaging:
    """Latest messages per receiver, integration through the policy, broadcasts."""

    def __init__(
        self,
        policy: Communicating,
        n_robots: int,
        network: Network | None,
        scoring: Scoring,
        periods: list[float],
        window: int,
        positions: Callable[[], np.ndarray],
    ) -> None:
        self.policy, self.network, self.scoring = policy, network, scoring
        self.latest = LatestMessages(1, n_robots, policy.message_size)
        self.periods, self.window, self.positions = periods, window, positions
        self._receiver = [np.array([i]) for i in range(n_robots)]
        self._ages = np.empty((1, n_robots))
        # per receiver, views into the held state (updated in place, never reallocated)
        self._sent = [self.latest.sent[0, i] for i in range(n_robots)]
        self._batch = [self.latest.payload[0:1, i] for i in range(n_robots)]
        self.age_sum, self.age_count = 0.0, 0  # ages of teammates' messages at use
        if network is not None:  # the network writes each receiver's newest messages
            network.deliver_latest(self.latest.sent[0], self.latest.payload[0])

    def heard(self, i: int, now: float) -> tuple[np.ndarray, np.ndarray]:
        """What robot ``i`` holds at its decision instant ``now``: the latest message of
        each teammate [1, N, M] and their ages [1, N] (views, valid until the next call)."""
        if self.network is not None:
            self.network.settle()  # copies due by now are in the held rows
        ages = self._ages
        total, known = ages_at(self._sent[i], now, self.periods[i], i, ages[0])
        self.age_sum += total
        self.age_count += known
        return self._batch[i], ages

    def integrated(self, i: int, now: float) -> np.ndarray:
        """Robot ``i``'s ``b_i`` [1, I] at its decision instant ``now``."""
        messages, ages = self.heard(i, now)
        return self.policy.integrate(messages, ages, self._receiver[i])

    def broadcast(
        self,
        i: int,
        obs: np.ndarray,
        decision: Decision,
        condition: RobotCondition,
    ) -> None:
        """Send robot ``i``'s message, if its gate opened (a byzantine robot lies)."""
        if self.network is None or decision.send is None or not decision.send[0]:
            return
        assert decision.message is not None
        payload = decision.message[0]
        if condition.byzantine:
            fake = byzantine_view(obs, self.window, condition.streams["byzantine"])
            payload = self.policy.encode(fake[None])[0]
        where = self.positions() if self.network.config.comm_range is not None else None
        if self.network.broadcast(i, payload, where) >= 0:
            self.scoring.message()

    def forget(self, i: int) -> None:
        """Robot ``i`` recovered from a crash: it holds nothing any more."""
        self.latest.forget(0, i)

    @property
    def mean_age(self) -> float | None:
        return self.age_sum / self.age_count if self.age_count else None
