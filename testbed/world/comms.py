"""The communication model: what a receiver holds when it decides. One model, two clocks.

Training (ticks of the batched world) and evaluation (the SimPy runtime's
continuous time) implement the same semantics:

* A message is an opaque float vector a policy built (``testbed.world.protocol``).
  A broadcast makes one copy per teammate; each copy is lost or arrives after
  its delay, decided by a *channel* (the runtime's network model, or in
  training a vectorised channel drawing the same laws, see
  :class:`IidChannel`).
* At its decision instant a receiver holds, for each teammate, the **latest
  message that has arrived by then**: the one with the newest send time among
  the copies arrived (a reordered, older copy never overwrites a newer one).
  A copy arriving exactly at the decision instant counts as arrived; a copy
  sent at that same instant (after the receiver sensed) does not.
* Its **age** is ``(decision time - send time) / period``, in the *receiver's*
  control periods. In lock-step (and in training, where a tick is one period)
  a message sent at tick ``k`` that arrives in time for tick ``t`` has age
  ``t - k >= 1``: a message sent at tick ``k`` with delay ``d`` periods is
  available from the first tick ``t > k`` with ``t >= k + d``.
* A robot that crashes and recovers restarts with nothing held; copies
  addressed to a robot that is down are dropped (the network's rule).

:class:`LatestMessages` is that state for a batch of worlds (one world in the
runtime); :class:`Mailbox` adds the tick clock and a channel for training.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numba import njit

from testbed.world.protocol import Communicating

#: Ages within this of a whole number of periods are that number (times are float sums).
AGE_TOLERANCE = 1e-9
_NEVER = np.iinfo(np.int64).max  # the arrival tick of an empty in-flight slot


@njit(cache=True)
def age_in_periods(now: float, sent: float, period: float) -> float:
    """The age of a message sent at ``sent`` when read at ``now``, in periods of ``period``
    (``inf`` when nothing was sent, ``sent = -inf``): the one formula of the model."""
    age = (now - sent) / period
    whole = np.round(age)
    return whole if abs(age - whole) < AGE_TOLERANCE else age


@njit(cache=True)
def _ages_kernel(sent: np.ndarray, now: float, period: float, out: np.ndarray) -> None:
    for k in range(sent.shape[0]):
        out[k] = age_in_periods(now, sent[k], period)


class Copy(Protocol):
    """One arrived copy of a message, as the network delivers it."""

    @property
    def sender(self) -> int: ...

    @property
    def send_time(self) -> float: ...

    @property
    def payload(self) -> np.ndarray: ...


class LatestMessages:
    """The latest arrived message of each (receiver, sender) in B worlds of N robots.

    ``payload`` float32 [B, N, N, M] (world, receiver, sender, message) and
    ``sent`` float64 [B, N, N], the send time of the held message (``-inf``: none).
    Times are in whatever unit the owner counts (ticks in training, time units in
    the runtime); :meth:`ages` divides by the receiver's period.
    """

    def __init__(self, batch: int, n_robots: int, message_size: int) -> None:
        self.n_robots = n_robots
        self.payload = np.zeros((batch, n_robots, n_robots, message_size), dtype=np.float32)
        self.sent = np.full((batch, n_robots, n_robots), -np.inf)

    def accept(self, world: int, receiver: int, copies: Iterable[Copy]) -> None:
        """Copies that arrived for one receiver, in arrival order, each by
        :func:`keep_newest`."""
        held, payload = self.sent[world, receiver], self.payload[world, receiver]
        for copy in copies:
            keep_newest(held, payload, copy.sender, copy.send_time, copy.payload)

    def accept_many(
        self,
        world: np.ndarray,
        receiver: np.ndarray,
        sender: np.ndarray,
        send_time: np.ndarray,
        payload: np.ndarray,
    ) -> None:
        """Arrived copies, vectorised (the trainer's ticks): the rule of :meth:`accept` for
        each (world, receiver, sender)."""
        if len(world) == 0:
            return
        order = np.argsort(send_time, kind="stable")  # later writes win: newest last
        w, r, s = world[order], receiver[order], sender[order]
        t, p = send_time[order], payload[order]
        newer = t >= self.sent[w, r, s]
        w, r, s, t, p = w[newer], r[newer], s[newer], t[newer], p[newer]
        self.sent[w, r, s] = t
        self.payload[w, r, s] = p

    def clear(self, worlds: np.ndarray | slice | int) -> None:
        """Forget everything in ``worlds`` (their episodes restarted)."""
        self.payload[worlds] = 0.0
        self.sent[worlds] = -np.inf

    def forget(self, world: int, receiver: int) -> None:
        """A receiver restarts with nothing held (it crashed and recovered)."""
        self.payload[world, receiver] = 0.0
        self.sent[world, receiver] = -np.inf

    def ages(self, now: float, period: float = 1.0) -> np.ndarray:
        """Ages [B, N, N] at time ``now`` in periods of ``period`` (``inf``: nothing held)."""
        out = np.empty(self.sent.size)
        _ages_kernel(self.sent.reshape(-1), float(now), float(period), out)
        return out.reshape(self.sent.shape)


@njit(cache=True)
def keep_newest(
    held: np.ndarray, payload: np.ndarray, sender: int, send_time: float, data: np.ndarray
) -> None:
    """The model's rule for one arrived copy, on one receiver's rows (``held`` [N] send
    times, ``payload`` [N, M]): the newest message of each sender wins, against what is
    held (a tie: the later arrival). The runtime's network applies it at delivery
    (``faults.network.Network.deliver_latest``, compiled in ``faults.wire.settle``); the
    trainer's ticks, vectorised, in :meth:`LatestMessages.accept_many`."""
    if send_time >= held[sender]:
        held[sender] = send_time
        payload[sender, :] = data


@njit(cache=True)
def ages_at(
    sent: np.ndarray, now: float, period: float, receiver: int, out: np.ndarray
) -> tuple[float, int]:
    """One receiver's ages (``out`` [N], in its periods) at ``now`` from the send times
    ``sent`` [N] of what it holds, and the sum and count of its teammates' finite ages
    (compiled: the runtime calls it at every decision)."""
    total, known = 0.0, 0
    for j in range(sent.shape[0]):
        out[j] = age_in_periods(now, sent[j], period)
        if j != receiver and sent[j] > -np.inf:
            total += out[j]
            known += 1
    return total, known


@dataclass(frozen=True)
class Arrivals:
    """Copies that arrive at one tick: flat arrays, one entry per copy."""

    world: np.ndarray
    receiver: np.ndarray
    sender: np.ndarray
    send_tick: np.ndarray
    payload: np.ndarray


class Channel(Protocol):
    """Which copies of a tick's broadcasts are lost, and at which tick the others arrive."""

    def send(self, tick: int, send: np.ndarray, payload: np.ndarray) -> None:
        """Broadcasts of tick ``tick``: ``send`` bool [B, N], ``payload`` [B, N, M]."""
        ...

    def arrivals(self, tick: int) -> Arrivals:
        """Every copy available by tick ``tick`` and not handed out before."""
        ...

    def clear(self, worlds: np.ndarray) -> None:
        """Forget copies in flight in ``worlds`` (their episodes restarted)."""
        ...


def arrival_tick(send_tick: np.ndarray, delay: np.ndarray) -> np.ndarray:
    """The first tick ``t > send_tick`` with ``t >= send_tick + delay`` (delays in periods)."""
    return np.maximum(send_tick + 1, np.ceil(send_tick + delay - 1e-9)).astype(np.int64)


class IidChannel:
    """A vectorised channel for training: every copy is lost with probability ``loss``
    and otherwise delayed by ``delay(rng, shape)`` periods, independently. ``loss`` is
    one probability, or one per world (an array [B] read at every send, so its owner may
    change it between sends: training under faults draws one per episode).

    In-flight copies wait in ``slots`` places per link; a copy that arrives after a
    newer one on its link would never be read (the receiver keeps the newest), so it
    is discarded when the newer one is sent, which bounds what is in flight. If a
    link still has more than ``slots`` copies in flight (delays of many periods), the
    oldest is dropped.
    """

    def __init__(
        self,
        batch: int,
        n_robots: int,
        message_size: int,
        rng: np.random.Generator,
        loss: float | np.ndarray = 0.0,
        delay: DelayDraw | None = None,
        slots: int = 8,
    ) -> None:
        self.rng, self.loss, self.delay = rng, loss, delay
        shape = (batch, n_robots, n_robots, slots)
        self.arrive = np.full(shape, _NEVER, dtype=np.int64)
        self.sent = np.full(shape, -1, dtype=np.int64)
        self.payload = np.zeros((*shape, message_size), dtype=np.float32)
        self._others = ~np.eye(n_robots, dtype=bool)

    def send(self, tick: int, send: np.ndarray, payload: np.ndarray) -> None:
        b, n = send.shape
        copies = send[:, :, None] & self._others[None]  # [B, sender, receiver]
        if np.any(self.loss > 0.0):
            copies &= self.rng.random((b, n, n)) >= np.reshape(self.loss, (-1, 1, 1))
        delay = self.delay(self.rng, (b, n, n)) if self.delay is not None else np.zeros((b, n, n))
        arrive = arrival_tick(np.full((b, n, n), tick), delay)
        ws, ss, rs = np.nonzero(copies)
        if len(ws) == 0:
            return
        new_arrive = arrive[ws, ss, rs]
        held = self.arrive[ws, rs, ss]  # [copies, slots]
        held[held >= new_arrive[:, None]] = _NEVER  # dominated: never read
        empty = held == _NEVER
        free = np.argmax(empty, axis=1)
        full = ~empty.any(axis=1)
        free[full] = np.argmin(self.sent[ws, rs, ss][full], axis=1)  # drop the oldest
        held[np.arange(len(ws)), free] = new_arrive
        self.arrive[ws, rs, ss] = held
        self.sent[ws, rs, ss, free] = tick
        self.payload[ws, rs, ss, free] = payload[ws, ss]

    def arrivals(self, tick: int) -> Arrivals:
        due = self.arrive <= tick
        w, r, s, k = np.nonzero(due)
        out = Arrivals(w, r, s, self.sent[w, r, s, k].astype(float), self.payload[w, r, s, k])
        self.arrive[due] = _NEVER
        return out

    def clear(self, worlds: np.ndarray) -> None:
        self.arrive[worlds] = _NEVER


def phase_offsets(phases: np.ndarray) -> np.ndarray:
    """What the asynchronous runtime adds to a lock-step age: [B, N] clock phases (in
    periods, [0, 1)) -> [B, receiver, sender] offsets ``((phase_r - phase_s) mod 1) - 1``.

    Lock-step, a message sent at tick k is used at tick k + 1, aged 1. With clocks out of
    phase, the receiver's decision falls ``(phase_r - phase_s) mod 1`` of a period after the
    sender's last one, so the freshest message it can hold is that old: between 0 and 1
    period, never the 1 lock-step training sees."""
    diff = phases[:, :, None] - phases[:, None, :]
    return np.mod(diff, 1.0) - 1.0


class DelayDraw(Protocol):
    """Delays in periods for a batch of copies: ``draw(rng, shape) -> float array``."""

    def __call__(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray: ...


class Mailbox:
    """Training's side of the model: :class:`LatestMessages` on a tick clock, fed by a
    :class:`Channel`. Each tick: :meth:`deliver` hands over what has arrived (before
    the robots decide), the robots read :meth:`ages` and the payloads, then
    :meth:`send` puts their broadcasts on the channel.
    """

    def __init__(
        self,
        batch: int,
        n_robots: int,
        message_size: int,
        channel: Channel,
        age_offset: float = 0.0,
        phase_rng: np.random.Generator | None = None,
    ) -> None:
        self.latest = LatestMessages(batch, n_robots, message_size)
        self.channel = channel
        self.tick = 0
        self.age_offset = age_offset  # -1: the legacy convention (age 0 one tick after sending)
        self._receivers = np.tile(np.arange(n_robots), batch)
        # with ``phase_rng``: each world's robots keep a clock phase per episode, as in the
        # asynchronous runtime, and a message's age at use is shifted by where the receiver's
        # decisions fall between the sender's (phase_offsets)
        self.phase_rng = phase_rng
        self.phase_offset = np.zeros((batch, n_robots, n_robots))
        if phase_rng is not None:
            self.phase_offset = phase_offsets(phase_rng.random((batch, n_robots)))

    def deliver(self) -> None:
        """Accept every copy that has arrived by the current tick."""
        a = self.channel.arrivals(self.tick)
        self.latest.accept_many(a.world, a.receiver, a.sender, a.send_tick, a.payload)

    def send(self, send: np.ndarray, payload: np.ndarray) -> None:
        """This tick's broadcasts, then the clock moves to the next tick."""
        self.channel.send(self.tick, send, payload)
        self.tick += 1

    def ages(self) -> np.ndarray:
        """Ages [B, N, N] at the current tick, in periods (``inf``: nothing held)."""
        return self.latest.ages(float(self.tick)) + self.age_offset + self.phase_offset

    def integrated(self, policy: Communicating) -> np.ndarray:
        """Every robot's ``b_i`` through the policy's own integration: [B, N, I]."""
        b, n = self.latest.sent.shape[:2]
        flat = policy.integrate(
            self.latest.payload.reshape(b * n, n, -1),
            self.ages().reshape(b * n, n),
            self._receivers,
        )
        return flat.reshape(b, n, -1)

    def clear(self, worlds: np.ndarray) -> None:
        """Forget everything in ``worlds``: held messages and copies in flight."""
        self.latest.clear(worlds)
        self.channel.clear(worlds)
        if self.phase_rng is not None and len(worlds):
            phases = self.phase_rng.random((len(worlds), self.phase_offset.shape[1]))
            self.phase_offset[worlds] = phase_offsets(phases)
