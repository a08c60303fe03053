"""Lazy delivery of the network model, against an independent declarative model.

The network keeps copies in flight on its own heap and settles them only when
somebody looks. :class:`Reference` knows nothing of heaps or settling: it
records every copy with its arrival time and answers each question from the
definitions (a copy reaches an inbox if its receiver was up at its arrival and
it arrived after the receiver's last take or crash; inbox order is (arrival
time, scheduling order)). It draws from the same per-link streams in the
documented order, so the two must agree exactly on every answer and on the
trace. Operation times come from a continuous distribution, so no arrival
ties with an operation; the tie rules have their own deterministic tests below.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass, field

import numpy as np
import pytest
import simpy

from faults.network import (
    _BUFFER,
    DROP_REASONS,
    DelayModel,
    LossModel,
    Message,
    Network,
    NetworkConfig,
    Partition,
)


class Stream:
    """One link's Generator: the jitter draw, then uniforms and normals in blocks."""

    def __init__(self, seed: np.random.SeedSequence, link: int) -> None:
        child = np.random.SeedSequence(
            seed.entropy, spawn_key=(*seed.spawn_key, link), pool_size=seed.pool_size
        )
        self.rng = np.random.Generator(np.random.PCG64(child))
        self.jitter = float(self.rng.random())
        self.u: list[float] = []
        self.z: list[float] = []

    def uniform(self) -> float:
        if not self.u:
            self.u = self.rng.random(_BUFFER).tolist()
        return self.u.pop(0)

    def normal(self) -> float:
        if not self.z:
            self.z = self.rng.standard_normal(_BUFFER).tolist()
        return self.z.pop(0)


@dataclass
class Copy:
    arrival: float
    order: int
    message: Message


@dataclass
class Reference:
    """The network's rules without bandwidth queues, answered from definitions."""

    n: int
    config: NetworkConfig
    seed: np.random.SeedSequence
    copies: list[Copy] = field(default_factory=list)
    events: list[dict[str, object]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.links = [Stream(self.seed, k) for k in range(self.n * self.n)]
        self.bad = [False] * (self.n * self.n)
        self.seq = [0] * self.n
        self.history: list[list[tuple[float, bool]]] = [[(-math.inf, True)] for _ in range(self.n)]
        self.emptied = [-math.inf] * self.n  # last take or crash of each robot
        self.sent = 0
        self.early_drops: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)

    def up_at(self, robot: int, t: float) -> bool:
        return [up for (when, up) in self.history[robot] if when < t][-1]

    def set_up(self, robot: int, up: bool, now: float) -> None:
        if up != self.history[robot][-1][1]:
            self.history[robot].append((now, up))
            if not up:
                self.emptied[robot] = now

    def drop(self, now: float, sender: int, receiver: int, seq: int, reason: str) -> None:
        self.early_drops[reason] += 1
        self.events.append(
            {
                "t": now,
                "event": "drop",
                "sender": sender,
                "receiver": receiver,
                "seq": seq,
                "reason": reason,
                "duplicate": False,
            }
        )

    def delay(self, link: int) -> float:
        d = self.config.delay
        out = d.minimum + d.jitter * self.links[link].jitter
        if d.kind == "constant":
            return out + d.mean
        if d.kind == "uniform":
            return out + d.low + (d.high - d.low) * self.links[link].uniform()
        if d.mean <= 0.0:
            return out
        if d.kind == "exponential":
            return out - d.mean * math.log1p(-self.links[link].uniform())
        mu = math.log(d.mean) - 0.5 * d.sigma**2
        return out + math.exp(mu + d.sigma * self.links[link].normal())

    def put(self, now: float, delay: float, message: Message) -> None:
        self.copies.append(Copy(now + delay, len(self.copies), message))

    def broadcast(self, sender: int, payload: np.ndarray, positions: np.ndarray, now: float) -> int:
        if not self.up_at(sender, math.inf):
            return -1
        seq = self.seq[sender]
        self.seq[sender] += 1
        self.sent += 1
        self.events.append(
            {"t": now, "event": "send", "sender": sender, "receiver": -1, "seq": seq}
        )
        cfg = self.config
        loss = cfg.loss
        for j in range(self.n):
            if j == sender:
                continue
            link = sender * self.n + j
            reach = cfg.comm_range
            if reach is not None and np.abs(positions[j] - positions[sender]).max() > reach:
                self.drop(now, sender, j, seq, "out_of_range")
                continue
            split = False
            for part in cfg.partitions:
                g = part.group_of(self.n)
                split |= part.active(now) and min(g[sender], g[j]) >= 0 and g[sender] != g[j]
            if split:
                self.drop(now, sender, j, seq, "partition")
                continue
            if loss.kind == "bernoulli" and self.links[link].uniform() < loss.p:
                self.drop(now, sender, j, seq, "loss")
                continue
            if loss.kind == "gilbert_elliott":
                bad = self.bad[link]
                lost = self.links[link].uniform() < (loss.loss_bad if bad else loss.loss_good)
                u = self.links[link].uniform()
                self.bad[link] = u >= loss.p_bad_to_good if bad else u < loss.p_good_to_bad
                if lost:
                    self.drop(now, sender, j, seq, "loss")
                    continue
            message = Message(sender, j, seq, now, payload, False, now)
            self.put(now, self.delay(link), message)
            if cfg.duplication > 0.0 and self.links[link].uniform() < cfg.duplication:
                duplicate = Message(sender, j, seq, now, payload, True, now)
                self.put(now, self.delay(link), duplicate)
        return seq

    def arrived(self, now: float) -> list[Copy]:
        """Copies arrived by ``now`` in (arrival time, scheduling order)."""
        return sorted(
            (c for c in self.copies if c.arrival <= now), key=lambda c: (c.arrival, c.order)
        )

    def inbox(self, robot: int, now: float) -> list[Message]:
        return [
            c.message
            for c in self.arrived(now)
            if c.message.receiver == robot
            and c.arrival > self.emptied[robot]
            and self.up_at(robot, c.arrival)
        ]

    def take(self, robot: int, now: float) -> list[Message]:
        out = self.inbox(robot, now)
        self.emptied[robot] = now
        return out

    def stats(self, now: float) -> dict[str, object]:
        arrived = self.arrived(now)
        ok = [c for c in arrived if self.up_at(c.message.receiver, c.arrival)]
        by_reason = dict(self.early_drops)
        by_reason["receiver_down"] = len(arrived) - len(ok)
        return {
            "sent": self.sent,
            "copies": len(self.copies) + sum(self.early_drops.values()),
            "duplicated": sum(c.message.duplicate for c in self.copies),
            "delivered": len(ok),
            "dropped": sum(by_reason.values()),
            "dropped_by_reason": by_reason,
            "in_flight": len(self.copies) - len(arrived),
            "total_delay": sum(c.arrival - c.message.send_time for c in ok),
        }

    def trace(self, now: float) -> list[dict[str, object]]:
        """Every event by ``now``: the early ones, then one per arrived copy."""
        out = list(self.events)
        for c in self.arrived(now):
            m = c.message
            if self.up_at(m.receiver, c.arrival):
                out.append(
                    {
                        "t": c.arrival,
                        "event": "deliver",
                        "sender": m.sender,
                        "receiver": m.receiver,
                        "seq": m.seq,
                        "duplicate": m.duplicate,
                        "send_time": m.send_time,
                    }
                )
            else:
                out.append(
                    {
                        "t": c.arrival,
                        "event": "drop",
                        "sender": m.sender,
                        "receiver": m.receiver,
                        "seq": m.seq,
                        "reason": "receiver_down",
                        "duplicate": m.duplicate,
                    }
                )
        return out


def random_config(rng: np.random.Generator, n: int) -> NetworkConfig:
    kind = str(rng.choice(["constant", "uniform", "exponential", "lognormal"]))
    low = float(rng.uniform(0.0, 1.0))
    labels = rng.integers(-1, 3, n)
    start = float(rng.uniform(0.0, 10.0))
    return NetworkConfig(
        delay=DelayModel(
            kind=kind,
            mean=float(rng.choice([0.0, rng.uniform(0.0, 2.0)])),
            low=low,
            high=low + float(rng.uniform(0.0, 2.0)),
            sigma=float(rng.uniform(0.0, 1.5)),
            jitter=float(rng.choice([0.0, 0.5])),
            minimum=float(rng.choice([0.0, 0.25])),
        ),
        loss=LossModel(
            kind=str(rng.choice(["none", "bernoulli", "gilbert_elliott"])),
            p=float(rng.uniform(0.0, 0.5)),
            p_good_to_bad=float(rng.uniform()),
            p_bad_to_good=float(rng.uniform()),
            loss_good=float(rng.uniform(0.0, 0.3)),
            loss_bad=float(rng.uniform()),
        ),
        duplication=float(rng.choice([0.0, 0.3, 1.0])),
        comm_range=[None, 3.0][int(rng.integers(2))],
        partitions=[
            Partition(
                start=start,
                end=start + float(rng.uniform(0.0, 10.0)),
                groups=[[r for r in range(n) if labels[r] == g] for g in range(3)],
            )
        ]
        * int(rng.integers(2)),
    )


def fields(messages: list[Message]) -> list[tuple[object, ...]]:
    return [
        (m.sender, m.receiver, m.seq, m.send_time, m.duplicate, m.depart_time, *m.payload.tolist())
        for m in messages
    ]


def canonical(events: list[dict[str, object]]) -> list[tuple[tuple[str, object], ...]]:
    return sorted(tuple(sorted(e.items())) for e in events)


@pytest.mark.parametrize("seed", range(40))
def test_lazy_network_matches_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 2 + seed % 4
    config = random_config(rng, n)
    env = simpy.Environment()
    events: list[dict[str, object]] = []
    net = Network(env, n, config, np.random.SeedSequence(seed), events.append)
    ref = Reference(n, config, np.random.SeedSequence(seed))
    up = [True] * n
    checked = {"take": 0, "stats": 0}

    def drive() -> Generator[simpy.Event, object, None]:
        for _ in range(150):
            yield env.timeout(float(rng.exponential(0.3)))
            now = env.now
            op = rng.choice(["send", "send", "send", "toggle", "take", "stats"])
            robot = int(rng.integers(n))
            if op == "send":
                positions = rng.integers(0, 6, (n, 2))
                payload = np.array([float(robot), now])
                assert net.broadcast(robot, payload, positions) == ref.broadcast(
                    robot, payload, positions, now
                )
            elif op == "toggle":
                up[robot] = not up[robot]
                net.set_up(robot, up[robot])
                ref.set_up(robot, up[robot], now)
            elif op == "take":
                assert fields(net.inbox(robot)) == fields(ref.inbox(robot, now))
                assert fields(net.take(robot)) == fields(ref.take(robot, now))
                checked["take"] += 1
            else:
                s, want = net.stats, ref.stats(now)
                for key, value in want.items():
                    got = getattr(s, key)
                    assert got == pytest.approx(value, abs=1e-9), (key, got, value)
                checked["stats"] += 1

    env.process(drive())
    env.run()  # runs until the last copy has arrived, not just the last operation
    end = max([env.now, *(c.arrival for c in ref.copies)])
    assert env.now == end
    assert net.stats.in_flight == 0
    assert canonical(events) == canonical(ref.trace(end))
    times = [float(e["t"]) for e in events]  # type: ignore[arg-type]
    assert times == sorted(times), "the network's own trace is in time order"
    assert checked["take"] > 5 and checked["stats"] > 5


def test_copy_arriving_at_the_sense_instant_is_delivered() -> None:
    """The receiver's wake-up at t = 1 is scheduled before the copy is sent: one
    timeout per copy would deliver after the robot sensed; settling does not."""
    env = simpy.Environment()
    net = Network(env, 2, NetworkConfig(delay=DelayModel(mean=1.0)), np.random.SeedSequence(0))
    seen: list[list[Message]] = []

    def receiver() -> Generator[simpy.Event, object, None]:
        yield env.timeout(1.0)
        seen.append(net.take(1))

    def sender() -> Generator[simpy.Event, object, None]:
        net.broadcast(0, np.array([7.0]))
        yield env.timeout(0.0)

    env.process(receiver())
    env.process(sender())
    env.run()
    assert len(seen[0]) == 1 and seen[0][0].send_time == 0.0


def test_arrivals_while_down_are_dropped_even_if_nobody_looked() -> None:
    env = simpy.Environment()
    events: list[dict[str, object]] = []
    net = Network(env, 3, NetworkConfig(), np.random.SeedSequence(0), events.append)
    net.set_delay(DelayModel(mean=10.0))
    net.broadcast(2, np.zeros(1))  # the keep-alive timer now waits for t = 10
    net.set_delay(DelayModel(mean=1.0))
    net.broadcast(0, np.ones(1))  # arrives at t = 1, when nobody looks
    env.run(until=0.5)
    net.set_up(1, False)
    env.run(until=1.5)
    before = len(events)
    net.set_up(1, True)  # settles first, with robot 1 still down
    assert events[before:] == [  # both copies of t = 1, in scheduling order
        {
            "t": 1.0,
            "event": "drop",
            "sender": 0,
            "receiver": 1,
            "seq": 0,
            "reason": "receiver_down",
            "duplicate": False,
        },
        {
            "t": 1.0,
            "event": "deliver",
            "sender": 0,
            "receiver": 2,
            "seq": 0,
            "duplicate": False,
            "send_time": 0.0,
        },
    ]
    assert net.take(1) == []  # a recovered robot starts with an empty inbox
    assert [m.sender for m in net.take(2)] == [0]
    env.run()
    assert [m.sender for m in net.take(1)] == [2]  # the t = 10 copy, after recovery
    s = net.stats
    assert (s.delivered, s.dropped_by_reason["receiver_down"], s.in_flight) == (3, 1, 0)


def test_arrival_at_the_instant_of_a_crash_or_recovery_sees_the_old_state() -> None:
    env = simpy.Environment()
    net = Network(env, 2, NetworkConfig(delay=DelayModel(mean=1.0)), np.random.SeedSequence(0))
    net.broadcast(0, np.zeros(1))
    env.run(until=1.0)
    net.set_up(1, False)  # the copy arrives as robot 1 goes down: delivered, then cleared
    assert net.stats.delivered == 1 and net.inbox(1) == []
    net.broadcast(0, np.zeros(1))
    env.run(until=2.0)
    net.set_up(1, True)  # the copy arrives as robot 1 comes up: it was down
    assert net.stats.dropped_by_reason["receiver_down"] == 1 and net.inbox(1) == []


def test_inbox_order_is_arrival_time_then_scheduling_order() -> None:
    env = simpy.Environment()
    net = Network(env, 4, NetworkConfig(duplication=1.0), np.random.SeedSequence(0))

    def at(t: float, sender: int, delay: float) -> Generator[simpy.Event, object, None]:
        yield env.timeout(t)
        net.set_delay(DelayModel(mean=delay))
        net.broadcast(sender, np.array([float(sender)]))

    env.process(at(0.0, 2, 2.0))  # arrives at 2.0, scheduled first
    env.process(at(0.5, 3, 0.5))  # arrives at 1.0
    env.process(at(1.0, 0, 1.0))  # arrives at 2.0, scheduled last
    env.run(until=3.0)
    box = net.take(1)
    assert [(m.sender, m.duplicate) for m in box] == [
        (3, False),
        (3, True),
        (2, False),
        (2, True),
        (0, False),
        (0, True),
    ]


def test_no_simpy_event_per_copy_and_stats_settle() -> None:
    env = simpy.Environment()
    config = NetworkConfig(delay=DelayModel(kind="exponential", mean=1.0))
    net = Network(env, 8, config, np.random.SeedSequence(0))
    for sender in range(8):
        net.broadcast(sender, np.zeros(1))
    assert len(env._queue) == 1  # one keep-alive timer for 56 copies in flight
    env.run(until=0.5)
    s = net.stats  # nobody took anything: reading the stats settles
    assert 0 < s.delivered < 56 and s.delivered + s.in_flight == 56
    env.run()
    assert net.stats.in_flight == 0 and net.stats.delivered == 56
    arrivals = [m.depart_time for r in range(8) for m in net.take(r)]
    assert len(arrivals) == 56
