"""The network's compiled core (``faults.wire``): copies in flight as heap rows, per-link
draws from buffers refilled in blocks, payload slots freed with their last copy.

A link's buffer runs dry in the middle of a copy's draws (a Gilbert-Elliott loss and
transition, a delay, a duplication and the duplicate's delay: up to five numbers from two
buffers); the network refills it and judges the copy again from its first draw. Long
runs on one link, against the declarative reference of ``test_network_lazy`` (which pops
one number at a time from blocks of the same Generator), cross hundreds of such refills
and must agree copy for copy.
"""

from __future__ import annotations

from collections.abc import Generator

import numpy as np
import pytest
import simpy

from faults.network import _BUFFER, DelayModel, LossModel, Network, NetworkConfig
from tests.faults.test_network_lazy import Reference, canonical, fields

LAWS = {
    "bernoulli-exponential": NetworkConfig(
        delay=DelayModel(kind="exponential", mean=0.4),
        loss=LossModel(kind="bernoulli", p=0.3),
    ),
    "gilbert-uniform-duplicates": NetworkConfig(
        delay=DelayModel(kind="uniform", low=0.1, high=0.9, jitter=0.2),
        loss=LossModel(kind="gilbert_elliott", p_good_to_bad=0.2, p_bad_to_good=0.5, loss_bad=0.7),
        duplication=0.6,
    ),
    "gilbert-lognormal-duplicates": NetworkConfig(
        delay=DelayModel(kind="lognormal", mean=0.5, sigma=0.8, minimum=0.1),
        loss=LossModel(kind="gilbert_elliott", p_good_to_bad=0.3, p_bad_to_good=0.3, loss_bad=0.5),
        duplication=1.0,
    ),
}


@pytest.mark.parametrize("law", list(LAWS))
def test_refilled_buffers_give_the_reference_draws_copy_for_copy(law: str) -> None:
    config, n, sends = LAWS[law], 3, 900
    env = simpy.Environment()
    events: list[dict[str, object]] = []
    net = Network(env, n, config, np.random.SeedSequence(7), events.append)
    ref = Reference(n, config, np.random.SeedSequence(7))
    rng = np.random.default_rng(7)
    taken: list[tuple[object, ...]] = []
    expected: list[tuple[object, ...]] = []

    def drive() -> Generator[simpy.Event, object, None]:
        for k in range(sends):
            yield env.timeout(float(rng.exponential(0.2)))
            sender = k % 2  # two senders, so the third robot's inbox interleaves them
            payload = np.array([float(k)])
            positions = np.zeros((n, 2))
            assert net.broadcast(sender, payload, positions) == ref.broadcast(
                sender, payload, positions, env.now
            )
            if k % 7 == 0:
                taken.extend(fields(net.take(2)))
                expected.extend(fields(ref.take(2, env.now)))

    env.process(drive())
    env.run()
    taken.extend(fields(net.take(2)))
    expected.extend(fields(ref.take(2, env.now)))
    assert taken == expected
    assert canonical(events) == canonical(ref.trace(env.now))
    # every copy on a link draws at least one uniform: link 0 -> 2 crossed its blocks
    on_link = [e for e in events if e.get("sender") == 0 and e.get("receiver") == 2]
    assert len([e for e in on_link if not e["duplicate"]]) > _BUFFER


def test_payload_slots_are_reused_once_their_copies_are_settled() -> None:
    """The store holds the payloads in flight, not every payload ever sent."""
    env = simpy.Environment()
    config = NetworkConfig(delay=DelayModel(kind="exponential", mean=0.5))
    net = Network(env, 4, config, np.random.SeedSequence(0), keep_alive=False)
    sent, held = np.full((4, 4), -np.inf), np.zeros((4, 4, 2), dtype=np.float32)
    net.deliver_latest(sent, held)

    def robot(i: int) -> Generator[simpy.Event, object, None]:
        while True:
            yield env.timeout(1.0)
            net.settle()
            net.broadcast(i, np.array([i, env.now], dtype=np.float32))

    for i in range(4):
        env.process(robot(i))
    env.run(until=2000.0)
    assert net.stats.sent == 4 * 1999
    # about 4 departures per time unit, each in flight for at most a few time units
    assert len(net._refs) <= 64
    net.settle()
    assert held[1, 0].tolist() == [0.0, float(sent[1, 0])]  # robot 0's newest message


def test_deliver_latest_refuses_wrong_shapes_and_a_late_call() -> None:
    env = simpy.Environment()
    net = Network(env, 3, NetworkConfig(), np.random.SeedSequence(0))
    with pytest.raises(ValueError, match=r"need sent \[3, 3\] and payload \[3, 3, M\]"):
        net.deliver_latest(np.zeros((3, 2)), np.zeros((3, 3, 4), dtype=np.float32))
    net.broadcast(0, np.zeros(4))
    with pytest.raises(ValueError, match="before the first broadcast"):
        net.deliver_latest(np.zeros((3, 3)), np.zeros((3, 3, 4), dtype=np.float32))


def test_a_payload_of_another_width_than_the_held_rows_is_refused() -> None:
    env = simpy.Environment()
    net = Network(env, 3, NetworkConfig(), np.random.SeedSequence(0))
    held = np.zeros((3, 3, 4), dtype=np.float32)
    net.deliver_latest(np.full((3, 3), -np.inf), held)
    with pytest.raises(ValueError, match="receivers keep messages of 4 numbers, got shape"):
        net.broadcast(0, np.zeros(5))
    net.broadcast(0, np.arange(4))  # integers of the width, held as float32
    env.run(until=1.0)
    net.settle()
    assert held[1, 0].tolist() == [0.0, 1.0, 2.0, 3.0]


def test_a_queued_message_reaches_the_inboxes_read_only_and_as_sent() -> None:
    """Behind a bandwidth cap a message waits; its copies still share one read-only payload,
    and changing the sender's array meanwhile changes nothing."""
    env = simpy.Environment()
    net = Network(env, 3, NetworkConfig(bandwidth=1.0), np.random.SeedSequence(0))
    first, second = np.array([1.0, 2.0]), np.array([3.0, 4.0])
    net.broadcast(0, first)
    net.broadcast(0, second)  # waits a time unit in the send queue
    second[:] = 0.0
    env.run(until=2.0)
    copies = [m for r in (1, 2) for m in net.take(r) if m.seq == 1]
    assert [m.payload.tolist() for m in copies] == [[3.0, 4.0], [3.0, 4.0]]
    assert not any(m.payload.flags.writeable for m in copies)
    assert copies[0].payload is copies[1].payload
