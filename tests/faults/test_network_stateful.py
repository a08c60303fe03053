"""Stateful Hypothesis test of the network model's conservation and safety rules.

Rules broadcast from random robots (with random positions), advance time
(also to grid instants, so that constant delays make arrivals tie with looks
and toggles), toggle robots up and down, settle, take inboxes and change the
loss model, under random configs with every fault enabled. After every rule the invariants hold:
conservation of copies, no early delivery, nothing across an active partition,
nothing to or from a down robot, and the bandwidth cap.
"""

from __future__ import annotations

import numpy as np
import pytest
import simpy
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from faults import wire
from faults.network import (
    DelayModel,
    LossModel,
    Message,
    Network,
    NetworkConfig,
    Partition,
)

EPS = 1e-9


@st.composite
def delays(draw: st.DrawFn) -> DelayModel:
    kind = draw(st.sampled_from(["constant", "uniform", "exponential", "lognormal"]))
    low = draw(st.floats(0.0, 2.0))
    return DelayModel(
        kind=kind,
        mean=draw(st.floats(0.0, 3.0)),
        low=low,
        high=low + draw(st.floats(0.0, 2.0)),
        sigma=draw(st.floats(0.0, 1.5)),
        jitter=draw(st.sampled_from([0.0, 0.5])),
        minimum=draw(st.sampled_from([0.0, 0.25, 1.0])),
    )


@st.composite
def losses(draw: st.DrawFn) -> LossModel:
    kind = draw(st.sampled_from(["none", "bernoulli", "gilbert_elliott"]))
    prob = st.floats(0.0, 1.0)
    return LossModel(
        kind=kind,
        p=draw(prob),
        p_good_to_bad=draw(prob),
        p_bad_to_good=draw(prob),
        loss_good=draw(prob),
        loss_bad=draw(prob),
    )


@st.composite
def partitions(draw: st.DrawFn, n: int) -> Partition:
    start = draw(st.floats(0.0, 20.0))
    labels = draw(st.lists(st.integers(-1, 2), min_size=n, max_size=n))
    groups = [[r for r in range(n) if labels[r] == g] for g in range(3)]
    return Partition(start=start, end=start + draw(st.floats(0.0, 20.0)), groups=groups)


@st.composite
def configs(draw: st.DrawFn, n: int) -> NetworkConfig:
    return NetworkConfig(
        delay=draw(delays()),
        loss=draw(losses()),
        duplication=draw(st.sampled_from([0.0, 0.3, 1.0])),
        bandwidth=draw(st.sampled_from([None, 0.5, 2.0])),
        queue_limit=draw(st.integers(0, 5)),
        comm_range=draw(st.sampled_from([None, 1.0, 3.0])),
        partitions=draw(st.lists(partitions(n), max_size=2)),
    )


class NetworkMachine(RuleBasedStateMachine):
    """Drives one Network and checks it against a tiny model of who is up."""

    @initialize(data=st.data(), n=st.integers(2, 5), seed=st.integers(0, 2**32 - 1))
    def setup(self, data: st.DataObject, n: int, seed: int) -> None:
        self.n = n
        self.config = data.draw(configs(n))
        self.env = simpy.Environment()
        self.events: list[dict[str, object]] = []
        self.last_t = 0.0
        self.up = [True] * n
        self.net = Network(self.env, n, self.config, np.random.SeedSequence(seed), self.on_event)
        self.departures: dict[int, set[float]] = {r: set() for r in range(n)}

    def on_event(self, event: dict[str, object]) -> None:
        """Trace sink: checks rules that are about the instant of the event."""
        self.events.append(event)
        t = float(event["t"])  # type: ignore[arg-type]
        assert self.last_t <= t <= self.env.now, "trace out of time order, or from the future"
        self.last_t = t
        if event["event"] == "deliver":
            assert self.up[int(event["receiver"])], "delivered to a down robot"  # type: ignore[call-overload]
        if event["event"] == "send":
            assert self.up[int(event["sender"])], "a down robot sent"  # type: ignore[call-overload]

    @rule(data=st.data())
    def broadcast(self, data: st.DataObject) -> None:
        sender = data.draw(st.integers(0, self.n - 1))
        positions = np.array(
            data.draw(
                st.lists(
                    st.tuples(st.integers(0, 9), st.integers(0, 9)),
                    min_size=self.n,
                    max_size=self.n,
                )
            )
        )
        for _ in range(data.draw(st.integers(1, 3))):  # bursts fill the send queues
            sent = self.net.stats.sent
            seq = self.net.broadcast(sender, np.array([sender, 1.0]), positions)
            if self.up[sender]:
                assert seq >= 0 and self.net.stats.sent == sent + 1
            else:
                assert seq == -1 and self.net.stats.sent == sent

    @rule(dt=st.floats(0.01, 5.0))
    def advance(self, dt: float) -> None:
        self.env.run(until=self.env.now + dt)

    @rule(step=st.sampled_from([0.25, 0.5, 1.0]))
    def advance_to_grid(self, step: float) -> None:
        """Run to the next multiple of ``step``: constant delays then arrive
        exactly at instants where robots look or toggle (time ties)."""
        self.env.run(until=(self.env.now // step + 1.0) * step)

    @rule()
    def settle(self) -> None:
        self.net.settle()
        in_flight = self.net._heap[: self.net._state[wire.HEAP_SIZE], wire.T]
        assert (in_flight > self.env.now).all()

    @rule(data=st.data())
    def toggle(self, data: st.DataObject) -> None:
        robot = data.draw(st.integers(0, self.n - 1))
        # set_up settles the copies due by now under the old state first, so
        # the trace sink must still see the old state while it does.
        self.net.set_up(robot, not self.up[robot])
        self.up[robot] = not self.up[robot]
        if not self.up[robot]:
            assert self.net.inbox(robot) == [] and self.net.queue_length(robot) == 0

    @rule(data=st.data())
    def take(self, data: st.DataObject) -> None:
        robot = data.draw(st.integers(0, self.n - 1))
        taken = self.net.take(robot)
        for msg in taken:
            self.check_message(msg)
        assert self.net.inbox(robot) == []

    @rule(loss=losses())
    def set_loss(self, loss: LossModel) -> None:
        self.net.set_loss(loss)

    def check_message(self, msg: Message) -> None:
        """A delivered copy respects the floor, the partitions and the sender's cap."""
        assert msg.sender != msg.receiver
        assert msg.depart_time >= msg.send_time
        for part in self.config.partitions:
            if part.active(msg.depart_time):
                groups = part.group_of(self.n)
                gs, gr = groups[msg.sender], groups[msg.receiver]
                assert gs < 0 or gr < 0 or gs == gr, "crossed an active partition"
        self.departures[msg.sender].add(msg.depart_time)

    @invariant()
    def conservation(self) -> None:
        s = self.net.stats
        assert s.copies == s.delivered + s.dropped + s.in_flight
        assert s.dropped == sum(s.dropped_by_reason.values())
        assert 0 <= s.duplicated <= s.copies and s.in_flight >= 0
        kinds = [e["event"] for e in self.events]
        assert kinds.count("send") == s.sent
        assert kinds.count("deliver") == s.delivered
        assert kinds.count("drop") == s.dropped

    @invariant()
    def inboxes(self) -> None:
        for robot in range(self.n):
            box = self.net.inbox(robot)
            if not self.up[robot]:
                assert box == []
            for msg in box:
                assert msg.receiver == robot
                self.check_message(msg)

    @invariant()
    def no_early_delivery(self) -> None:
        floor = self.config.delay.minimum
        for e in self.events:
            if e["event"] == "deliver":
                assert float(e["t"]) >= float(e["send_time"]) + floor - EPS  # type: ignore[arg-type]

    @invariant()
    def bandwidth_cap(self) -> None:
        bw = self.config.bandwidth
        if bw is None:
            return
        for times in self.departures.values():
            ordered = sorted(times)
            gaps = np.diff(ordered)
            assert np.all(gaps >= 1.0 / bw - EPS), "departures closer than 1 / bandwidth"


NetworkMachine.TestCase.settings = settings(max_examples=200, stateful_step_count=50, deadline=None)
TestNetworkMachine = NetworkMachine.TestCase


class SlowNetworkMachine(NetworkMachine):
    """The same machine with many more and longer runs (``-m slow``)."""


SlowNetworkMachine.TestCase.settings = settings(
    max_examples=2000, stateful_step_count=100, deadline=None
)
TestSlowNetworkMachine = pytest.mark.slow(SlowNetworkMachine.TestCase)
