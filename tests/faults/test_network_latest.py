"""A receiver that keeps only each sender's newest message (``Network.deliver_latest``)
holds what taking its inbox and accepting the copies would hold.

Two networks on the same seeds play the same traffic: random broadcasts, robots going
down and up, looks at random instants; one queues copies in inboxes that a look takes
and accepts copy by copy (``testbed.world.comms.keep_newest``), the other writes each
delivered copy into the receiver's rows at delivery. At every look the held send times and payloads
agree, and so do the counters and the trace, with or without the network's keep-alive
timer (the runtime, which looks before it reads, arms none).
"""

from __future__ import annotations

from collections.abc import Generator

import numpy as np
import simpy
from hypothesis import example, given, settings
from hypothesis import strategies as st

from faults.network import DelayModel, LossModel, Network, NetworkConfig
from testbed.world.comms import keep_newest

N, M = 4, 3


def _play(
    config: NetworkConfig, seed: int, latest: bool, keep_alive: bool = True
) -> tuple[list[bytes], dict, list]:
    env = simpy.Environment()
    trace: list[dict] = []
    net = Network(env, N, config, np.random.SeedSequence(seed), trace.append, keep_alive)  # type: ignore[arg-type]
    sent = np.full((N, N), -np.inf)
    payload = np.zeros((N, N, M), dtype=np.float32)
    if latest:
        net.deliver_latest(sent, payload)
    rng = np.random.default_rng(seed)
    looks: list[bytes] = []

    def robot(i: int) -> Generator[simpy.Event, object, None]:
        while True:
            yield env.timeout(float(rng.exponential(0.7)))
            if rng.random() < 0.05:  # down for a while: it holds nothing when back
                net.set_up(i, False)
                yield env.timeout(float(rng.exponential(2.0)))
                net.set_up(i, True)
                sent[i], payload[i] = -np.inf, 0.0
                continue
            if latest:
                net.settle()
            else:
                copies = net.take(i)
                fields = [(m.sender, m.receiver, m.seq, m.send_time, m.duplicate) for m in copies]
                looks.append(repr(fields).encode() + b"".join(m.payload.tobytes() for m in copies))
                for m in copies:
                    keep_newest(sent[i], payload[i], m.sender, m.send_time, m.payload)
            looks.append(sent[i].tobytes() + payload[i].tobytes())
            net.broadcast(i, rng.random(M).astype(np.float32))

    for i in range(N):
        env.process(robot(i))
    env.run(until=60.0)
    stats = net.stats
    counters = {"sent": stats.sent, "delivered": stats.delivered, "dropped": stats.dropped}
    return looks, counters, trace


def _config(delay: str, loss: float, duplication: float) -> NetworkConfig:
    return NetworkConfig(
        delay=DelayModel(kind=delay, mean=0.8),  # type: ignore[arg-type]
        loss=LossModel(kind="bernoulli", p=loss) if loss else LossModel(kind="none"),
        duplication=duplication,
    )


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    delay=st.sampled_from(["exponential", "uniform", "constant"]),
    loss=st.one_of(st.just(0.0), st.floats(0.0, 0.5)),
    duplication=st.one_of(st.just(0.0), st.floats(0.0, 0.5)),
)
@example(seed=3, delay="constant", loss=0.0, duplication=0.0)  # copies arriving together
# the keep-alive timer, re-armed, fired an ulp before an arrival and stamped it early
@example(seed=5130, delay="exponential", loss=0.0, duplication=0.5)
def test_writing_the_newest_at_delivery_holds_what_accepting_the_inbox_holds(
    seed: int, delay: str, loss: float, duplication: float
) -> None:
    config = _config(delay, loss, duplication)
    inbox = _play(config, seed, latest=False)
    latest = _play(config, seed, latest=True)
    assert len(latest[0]) > 50  # looks enough to matter
    held = inbox[0][1::2]  # the inbox run's looks alternate its copies and its held rows
    assert (latest[0], latest[1], latest[2]) == (held, inbox[1], inbox[2])
    # without the keep-alive timer (the runtime's choice) copies wait for the next look
    assert _play(config, seed, latest=True, keep_alive=False) == latest


def test_without_keep_alive_copies_in_flight_make_no_simpy_event() -> None:
    env = simpy.Environment()
    net = Network(env, 2, _config("constant", 0.0, 0.0), np.random.SeedSequence(0), None, False)
    net.broadcast(0, np.zeros(M, dtype=np.float32))
    env.run()  # nothing is scheduled: the run ends at once, the copy still in flight
    assert env.now == 0.0 and net.stats.in_flight == 1
    env.run(until=1.0)
    assert net.stats.delivered == 1 and net.stats.in_flight == 0
