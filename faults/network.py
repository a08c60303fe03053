"""Network model: broadcast messages over faulty directed links, on SimPy.

Every broadcast makes one *copy* per intended receiver. A copy's fate is
decided on its directed link ``(sender, receiver)``: it may be dropped (out of
range, queue full, partition, loss, receiver down), delayed (constant,
uniform, exponential or lognormal, plus a per-link jitter offset and a floor)
and duplicated (the duplicate gets its own delay). Reordering is not a model
of its own: it follows from random delays.

Lazy delivery. A copy in flight is not a SimPy event: the network keeps its
own heap of copies keyed by (arrival time, scheduling counter) and *settles*
it, moving every copy whose arrival time is ``<= env.now`` into its
receiver's inbox (or dropping it as ``receiver_down`` if the receiver is
down), whenever somebody looks: :meth:`Network.take`, :meth:`Network.inbox`,
:attr:`Network.stats`, :meth:`Network.settle`, and before every state change
or send (:meth:`Network.set_up`, :meth:`Network.broadcast`, the ``set_*``
methods, a bandwidth departure). Settled copies reach an inbox in
(arrival time, scheduling order), which is what one timeout per copy gave.
So that ``env.run()`` without ``until`` still runs until the last copy has
arrived, one keep-alive timer is pending at a time, at the latest arrival in
flight (when it fires it settles, and re-arms at the new latest arrival if
copies are left): about one SimPy event per largest delay, not one per copy. An
owner that runs the clock to an end of its own and looks before it reads (the
runtime) passes ``keep_alive=False``: no SimPy event at all for copies in flight.

Time ties are resolved one way, never by SimPy's event order:

- a copy whose arrival time equals the instant somebody looks (a robot
  senses: ``take`` / ``inbox``) is always delivered to that look, provided it
  was sent before the look;
- a copy arriving at the instant its receiver goes down or comes up is judged
  under the receiver's state *before* the change (``set_up`` settles first):
  it is delivered (and then cleared with the inbox) when the receiver goes
  down, and dropped as ``receiver_down`` when it comes up.

Trace events of arrivals (``deliver``, and ``drop`` with reason
``receiver_down``) are emitted when their copy is settled, stamped with its
arrival time ``t``. The network's own events (send, drops, deliveries) stay
in time order, since it settles before it emits anything else. Whoever else
writes into the same trace must call :meth:`Network.settle` first to keep the
whole trace in time order; ``testbed.runtime`` does (see docs/runtime.md, network
section).

With a bandwidth cap, each sender has a FIFO send queue served by timeouts at
``bandwidth`` messages per time unit (one SimPy event per departure, not per
copy).

Determinism: every directed link owns an independent numpy ``Generator``,
spawned from the constructor's ``SeedSequence`` in the fixed order
``i * n_robots + j``, so what happens on one link never depends on the order
in which messages are sent on others. Same seed and same call sequence give
the same trace.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from faults import wire
from faults.network_config import DelayModel, LossModel, NetworkConfig, Partition
from testbed.world.events import Tracer

if TYPE_CHECKING:
    import simpy

#: Every reason a copy can be dropped for, in the order they are checked.
DROP_REASONS = (
    "out_of_range",
    "queue_full",
    "sender_down",
    "partition",
    "loss",
    "receiver_down",
)

_BUFFER = 256  # random numbers drawn per refill of a link's buffer

#: A copy due within this many time units after a look counts as arrived at it (and is
#: stamped with the look's time, so the trace never runs ahead of the clock): send times
#: and delays are float sums (a period of 0.1 plus a delay of 0.2 is not exactly three
#: periods), and a copy due "at" a decision instant must not slip to the next.
TIME_TOLERANCE = 1e-9

Trace = Tracer  # what takes the network's events (``testbed.world.events``)


class Message(NamedTuple):
    """One delivered copy. ``send_time`` is the broadcast call's time, so a
    receiver can compute the message's age; ``depart_time`` is when it left the
    sender's queue (equal to ``send_time`` without a bandwidth cap). The payload
    is a read-only array shared by all copies of one broadcast. A named tuple: the
    hot path builds one per copy, and a tuple is the cheapest object to build."""

    sender: int
    receiver: int
    seq: int
    send_time: float
    payload: np.ndarray
    duplicate: bool = False
    depart_time: float = math.nan


@dataclass
class NetworkStats:
    """Counters. Conservation: ``copies == delivered + dropped + in_flight``.

    ``sent`` counts broadcast calls that were not no-ops; ``copies`` counts
    every copy created, duplicates included (they are also in ``duplicated``);
    ``total_delay`` sums delivery delays (arrival time minus send time) of
    delivered copies. :attr:`Network.stats` settles the network before it
    returns this object, so the counters are current at the time of that read
    (a reference kept while the clock moves on is updated by the next read).
    """

    sent: int = 0
    copies: int = 0
    duplicated: int = 0
    delivered: int = 0
    dropped: int = 0
    dropped_by_reason: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(DROP_REASONS, 0)
    )
    in_flight: int = 0
    total_delay: float = 0.0

    @property
    def mean_delay(self) -> float:
        """Mean delivery delay, NaN before any delivery."""
        return self.total_delay / self.delivered if self.delivered else math.nan


@dataclass
class _Queued:
    """A message waiting in its sender's send queue."""

    seq: int
    send_time: float
    payload: np.ndarray
    receivers: list[int]


# an inbox's copy is built without the named tuple's keyword-parsing __new__
_new_message = tuple.__new__
_SPARE = 8  # room for the few numbers of one copy left in a buffer when it is refilled


class Network:
    """Broadcast network over ``n_robots`` robots with the faults of ``config``."""

    def __init__(
        self,
        env: simpy.Environment,
        n_robots: int,
        config: NetworkConfig,
        seed: np.random.SeedSequence,
        trace: Trace | None = None,
        keep_alive: bool = True,
    ) -> None:
        """``keep_alive = False`` for an owner that runs its clock to an end of its own and
        settles before it reads (the runtime): no keep-alive timer is armed, so no SimPy
        event is made for copies in flight; they are delivered at the next look, as they
        would have been by the timer."""
        if n_robots < 1:
            raise ValueError(f"n_robots: must be >= 1, got {n_robots}")
        config.check_robots(n_robots)
        self.env = env
        self.n = n = n_robots
        self._trace = trace
        self._stats = NetworkStats()
        # Link k = i * n + j. Children are built explicitly (the same keys as
        # seed.spawn() on a fresh sequence) so that `seed` is not mutated and
        # the same seed object always gives the same streams.
        self._rngs = [
            np.random.Generator(
                np.random.PCG64(
                    np.random.SeedSequence(
                        seed.entropy, spawn_key=(*seed.spawn_key, k), pool_size=seed.pool_size
                    )
                )
            )
            for k in range(n * n)
        ]
        # The first draw of every link is its jitter offset, in units of `jitter`.
        self._jitter_u = [float(rng.random()) for rng in self._rngs]
        # Each link's buffered draws (faults.wire): uniforms and normals, refilled in blocks
        # of _BUFFER from its Generator when a draw finds its buffer empty.
        self._uniforms = np.zeros((n * n, _BUFFER + _SPARE))
        self._normals = np.zeros((n * n, _BUFFER + _SPARE))
        self._links = np.zeros((n * n, wire.LINK), dtype=np.int64)
        self._up = np.ones(n, dtype=np.bool_)  # which robots are up (read by faults.wire)
        self._seq = [0] * n
        self._others = [[j for j in range(n) if j != i] for i in range(n)]
        self._receivers = [np.array(others, dtype=np.int64) for others in self._others]
        self._fates = np.zeros(n, dtype=np.int64)
        self._no_groups = np.zeros((0, n), dtype=np.int64)
        self._inbox: list[list[Message]] = [[] for _ in range(n)]
        self._queue: list[deque[_Queued]] = [deque() for _ in range(n)]
        self._next_free = [0.0] * n  # earliest next departure per sender
        self._serving = [False] * n  # a departure timer is pending
        self._gen = [0] * n  # bumped when a sender goes down: stale timers ignore
        # Copies in flight (faults.wire): heap rows keyed by (arrival time, counter), and
        # each departure's payload in a slot of the store, freed with its last copy.
        self._state = np.zeros(3, dtype=np.int64)
        self._counters = np.zeros(wire.COUNTERS)
        self._heap = np.zeros((64, wire.ROW))
        self._out = np.zeros((64, wire.ROW + 1))
        self._first = math.inf  # the earliest arrival in flight
        self._newest = False  # every receiver keeps only each sender's newest message
        self._row_dtype: np.dtype | None = None  # the held rows' type and shape (newest)
        self._row_shape: tuple[int, ...] | None = None
        self._held_sent = np.zeros((n, n))
        self._held_payload = np.zeros((n, n, 0), dtype=np.float32)
        self._store = np.zeros((0, 0), dtype=np.float32)
        self._refs = np.zeros(0, dtype=np.int64)
        self._free = np.zeros(0, dtype=np.int64)
        self._payloads: list[np.ndarray | None] = []  # what an inbox's copies carry
        self._no_payload = np.zeros(0, dtype=np.float32)
        self._add_slots(16)
        # counted here rather than in faults.wire: broadcasts, and copies dropped before
        # they reach the wire
        self._sent = 0
        self._early_copies = 0
        self._early_drops = dict.fromkeys(("out_of_range", "queue_full", "sender_down"), 0)
        self._latest = -math.inf  # latest arrival time ever put on the wire
        self._waking = False  # the keep-alive timer is pending
        self._keep_alive = keep_alive
        self._wake_cb = self._wake
        self._apply(config)

    # ----------------------------------------------------------------- config

    def _apply(self, config: NetworkConfig) -> None:
        """Install a config: the laws as numbers, each link's offset, the partitions."""
        config.check_robots(self.n)
        self.config = config
        self._groups = [
            (p, np.array(p.group_of(self.n), dtype=np.int64)) for p in config.partitions
        ]
        d, loss = config.delay, config.loss
        # Per-link offset `minimum + jitter * u_link`.
        self._offsets = np.array([d.minimum + d.jitter * u for u in self._jitter_u])
        if d.kind == "constant":
            kind = wire.CONSTANT
        elif d.kind == "uniform":
            kind = wire.UNIFORM
        elif d.mean <= 0.0:
            kind = wire.ZERO
        elif d.kind == "exponential":
            kind = wire.EXPONENTIAL
        else:
            kind = wire.LOGNORMAL
        law = np.zeros(wire.LAW)
        law[wire.DELAY_KIND] = kind
        law[wire.DELAY_MEAN] = d.mean
        law[wire.DELAY_LOW] = d.low
        law[wire.DELAY_SPAN] = d.high - d.low
        law[wire.DELAY_SIGMA] = d.sigma
        law[wire.DELAY_MU] = math.log(d.mean) - 0.5 * d.sigma * d.sigma if d.mean > 0.0 else 0.0
        law[wire.LOSS_KIND] = {"none": wire.NO_LOSS, "bernoulli": wire.BERNOULLI}.get(
            loss.kind, wire.GILBERT
        )
        law[wire.LOSS_P] = loss.p
        law[wire.LOSS_GOOD] = loss.loss_good
        law[wire.LOSS_BAD] = loss.loss_bad
        law[wire.GOOD_TO_BAD] = loss.p_good_to_bad
        law[wire.BAD_TO_GOOD] = loss.p_bad_to_good
        law[wire.DUPLICATION] = config.duplication
        self._law = law

    def set_delay(self, delay: DelayModel) -> None:
        """Change the delay model from now on (copies in flight keep their delay)."""
        self.settle()
        self._apply(self.config.model_copy(update={"delay": delay}))

    def set_loss(self, loss: LossModel) -> None:
        """Change the loss model from now on; Gilbert-Elliott link states carry over."""
        self.settle()
        self._apply(self.config.model_copy(update={"loss": loss}))

    def set_duplication(self, duplication: float) -> None:
        """Change the duplication probability from now on."""
        config = NetworkConfig.model_validate(
            {**self.config.model_dump(), "duplication": duplication}
        )
        self.settle()
        self._apply(config)

    def add_partition(self, partition: Partition) -> None:
        """Add a partition window (validated against the robot count).

        Partitions are judged at a copy's departure, so copies already in
        flight are not affected by a partition added later.
        """
        update = {"partitions": [*self.config.partitions, partition]}
        config = self.config.model_copy(update=update)
        config.check_robots(self.n)
        self.settle()
        self._apply(config)

    # ------------------------------------------------------------- settling

    @property
    def stats(self) -> NetworkStats:
        """The counters, settled up to ``env.now`` (``in_flight`` included)."""
        self.settle()
        c, stats = self._counters, self._stats
        reasons = stats.dropped_by_reason
        reasons.update(self._early_drops)
        reasons["partition"] = int(c[wire.DROP_PARTITION])
        reasons["loss"] = int(c[wire.DROP_LOSS])
        reasons["receiver_down"] = int(c[wire.DROP_RECEIVER_DOWN])
        stats.sent = self._sent
        stats.copies = self._early_copies + int(c[wire.COPIES])
        stats.duplicated = int(c[wire.DUPLICATED])
        stats.delivered = int(c[wire.DELIVERED])
        stats.dropped = sum(reasons.values())
        stats.in_flight = int(c[wire.IN_FLIGHT])
        stats.total_delay = float(c[wire.TOTAL_DELAY])
        return stats

    def settle(self) -> None:
        """Deliver (or drop as ``receiver_down``) every copy due by ``env.now``.

        Copies are settled in (arrival time, scheduling order); each one's fate
        depends on whether its receiver is up now, which is its state at the
        arrival time since every state change settles first. Trace events are
        stamped with the copy's arrival time.
        """
        now = self.env.now
        if self._first <= now + TIME_TOLERANCE:
            self._settle(now)

    def _settle(self, now: float, tolerance: float = TIME_TOLERANCE) -> None:
        record = self._trace is not None or not self._newest
        written, self._first = wire.settle(
            self._heap,
            self._state,
            self._counters,
            self._up,
            self._held_sent,
            self._held_payload,
            self._store,
            self._refs,
            self._free,
            self._out,
            now,
            tolerance,
            self._newest,
            record,
        )
        if not written:
            return
        trace, inbox, payloads, newest = self._trace, self._inbox, self._payloads, self._newest
        for row in self._out[:written].tolist():
            # the columns of faults.wire's rows, in order, and the fate
            t, _, sender, receiver, seq, send_time, depart, duplicate, slot, down = row
            sender, receiver, seq, duplicate = int(sender), int(receiver), int(seq), duplicate == 1
            if down:  # its receiver was down
                if trace is not None:
                    self._trace_drop(sender, receiver, seq, "receiver_down", duplicate, t)
                continue
            if not newest:
                payload = payloads[int(slot)]
                assert payload is not None
                fields = (sender, receiver, seq, send_time, payload, duplicate, depart)
                inbox[receiver].append(_new_message(Message, fields))
            if trace is not None:
                trace(
                    {
                        "t": t,
                        "event": "deliver",
                        "sender": sender,
                        "receiver": receiver,
                        "seq": seq,
                        "duplicate": duplicate,
                        "send_time": send_time,
                    }
                )

    def _wake(self, _ev: simpy.Event) -> None:
        """The keep-alive timer: settle what has arrived, and re-arm at the latest arrival
        left. The timer is no look: it takes no copy due within the tolerance after it
        (a re-armed timer can fire an ulp before the arrival it was armed for, and would
        stamp that copy an ulp early), so copies are stamped as a later look stamps them."""
        now = self.env.now
        if self._first <= now:
            self._settle(now, 0.0)
        if self._state[wire.HEAP_SIZE]:
            self.env.timeout(max(0.0, self._latest - self.env.now)).callbacks.append(self._wake_cb)
        else:
            self._waking = False

    # ----------------------------------------------------------------- robots

    def set_up(self, robot: int, up: bool) -> None:
        """Bring a robot up or down. Going down clears its inbox and send queue
        (queued messages' copies are dropped as ``sender_down``); while down it
        sends nothing and copies arriving at it are dropped (``receiver_down``).

        The network is settled first, under the old state: a copy arriving at
        this very instant is judged as if it arrived just before the change.
        """
        self._check_robot(robot)
        if up == self._up[robot]:
            return
        self.settle()
        self._up[robot] = up
        if up:
            return
        self._inbox[robot] = []
        self._gen[robot] += 1
        self._serving[robot] = False
        queue = self._queue[robot]
        while queue:
            item = queue.popleft()
            for j in item.receivers:
                self._drop(robot, j, item.seq, "sender_down", self.env.now)

    def deliver_latest(self, sent: np.ndarray, payload: np.ndarray) -> None:
        """From now on every receiver keeps, of each sender, only its newest delivered
        message: receiver r's send times in ``sent[r]`` [N] and payloads in ``payload[r]``
        [N, M], written at delivery by the communication model's rule
        (``testbed.world.comms.keep_newest``), instead of queueing copies in inboxes. The
        arrays are the caller's, written in place. Call it before the first broadcast."""
        n = self.n
        if sent.shape != (n, n) or payload.ndim != 3 or payload.shape[:2] != (n, n):
            raise ValueError(
                f"deliver_latest: need sent [{n}, {n}] and payload [{n}, {n}, M], got "
                f"{list(sent.shape)} and {list(payload.shape)}"
            )
        if self._sent:
            raise ValueError("deliver_latest: must be called before the first broadcast")
        self._newest = True
        self._held_sent, self._held_payload = sent, payload
        self._row_dtype, self._row_shape = payload.dtype, (payload.shape[2],)
        self._store = np.zeros((len(self._refs), payload.shape[2]), dtype=payload.dtype)

    def inbox(self, robot: int) -> list[Message]:
        """Delivered messages not yet taken, in delivery order (a copy of the list).

        Settles first: a copy arriving exactly now is in it.
        """
        self.settle()
        return list(self._inbox[robot])

    def take(self, robot: int) -> list[Message]:
        """Return and clear ``robot``'s inbox (settled first, like :meth:`inbox`)."""
        self.settle()
        out = self._inbox[robot]
        self._inbox[robot] = []
        return out

    def queue_length(self, robot: int) -> int:
        """Messages waiting in ``robot``'s send queue."""
        return len(self._queue[robot])

    def _check_robot(self, robot: int) -> None:
        if not 0 <= robot < self.n:
            raise ValueError(f"robot: id {robot} out of range 0..{self.n - 1}")

    # ------------------------------------------------------------------- send

    def broadcast(
        self, sender: int, payload: np.ndarray, positions: np.ndarray | None = None
    ) -> int:
        """Send one copy to every other robot and return the message's seq.

        With ``comm_range`` set, ``positions`` ([N, 2] cells, at send time) is
        required and robots farther than ``comm_range`` (Chebyshev) get their
        copy dropped as ``out_of_range``. A down sender sends nothing: the call
        is a no-op returning -1. Seqs count per sender from 0.
        """
        if not 0 <= sender < self.n:
            self._check_robot(sender)
        if not self._up[sender]:
            return -1
        now = self.env.now
        self.settle()  # keeps the network's own trace in time order
        seq = self._seq[sender]
        self._seq[sender] = seq + 1
        self._sent += 1
        if self._trace is not None:
            self._trace({"t": now, "event": "send", "sender": sender, "receiver": -1, "seq": seq})
        if (  # the runtime's case: a row of the held type and width
            type(payload) is np.ndarray
            and payload.dtype == self._row_dtype
            and payload.shape == self._row_shape
        ):
            data = payload
        else:
            data = self._payload_row(payload)
        config = self.config
        receivers: list[int]
        if config.comm_range is None:
            receivers = self._others[sender]
            wired = self._receivers[sender]
        else:
            if positions is None:
                raise ValueError("positions: required when comm_range is set")
            pos = np.asarray(positions)
            in_range = (np.abs(pos - pos[sender]).max(axis=1) <= config.comm_range).tolist()
            receivers = []
            for j in range(self.n):
                if j == sender:
                    continue
                if in_range[j]:
                    receivers.append(j)
                else:
                    self._drop(sender, j, seq, "out_of_range", now)
            wired = np.array(receivers, dtype=np.int64)
        if config.bandwidth is None:
            self._depart(sender, seq, now, data, wired)
            return seq
        queue = self._queue[sender]
        if not queue and not self._serving[sender] and now >= self._next_free[sender]:
            self._next_free[sender] = now + 1.0 / config.bandwidth
            self._depart(sender, seq, now, data, wired)
        elif len(queue) >= config.queue_limit:
            for j in receivers:
                self._drop(sender, j, seq, "queue_full", now)
        else:
            # an inbox's payload is already the message's own read-only copy; a newest-message
            # row may be the caller's array, which can change before the message departs
            queue.append(_Queued(seq, now, data.copy() if self._newest else data, receivers))
            if not self._serving[sender]:
                self._serve_later(sender)
        return seq

    def _payload_row(self, payload: np.ndarray) -> np.ndarray:
        """The payload as every copy carries it: a read-only copy for inboxes, or one row
        of the newest-message store's width and type for receivers that keep the newest."""
        if not self._newest:
            data = np.array(payload, copy=True)
            data.flags.writeable = False
            return data
        width, dtype = self._store.shape[1], self._store.dtype
        data = np.asarray(payload, dtype=dtype)
        if data.size != width:
            raise ValueError(
                f"payload: receivers keep messages of {width} numbers, got shape {list(data.shape)}"
            )
        return data.reshape(width)

    def _serve_later(self, sender: int) -> None:
        """Schedule the next departure from ``sender``'s queue."""
        self._serving[sender] = True
        gen = self._gen[sender]
        wait = max(0.0, self._next_free[sender] - self.env.now)
        ev = self.env.timeout(wait)
        ev.callbacks.append(lambda _ev: self._serve(sender, gen))

    def _serve(self, sender: int, gen: int) -> None:
        """A departure slot opened: send the head of the queue."""
        if gen != self._gen[sender]:
            return  # the sender went down since; its queue was cleared
        self._serving[sender] = False
        queue = self._queue[sender]
        if not queue:
            return
        self.settle()
        item = queue.popleft()
        now = self.env.now
        bandwidth = self.config.bandwidth
        self._next_free[sender] = now + (1.0 / bandwidth if bandwidth else 0.0)
        wired = np.array(item.receivers, dtype=np.int64)
        self._depart(sender, item.seq, item.send_time, item.payload, wired)
        if queue:
            self._serve_later(sender)

    def _depart(
        self, sender: int, seq: int, send_time: float, data: np.ndarray, receivers: np.ndarray
    ) -> None:
        """Put one copy per receiver on the wire (``faults.wire.depart``: partition, loss,
        delay, duplication), refilling a link's buffer whenever a draw finds it empty."""
        now = self.env.now
        groups = self._no_groups
        if self._groups:
            active = [g for (p, g) in self._groups if p.active(now)]
            if active:
                groups = np.stack(active)
        row = data if self._newest else self._no_payload
        start, slot, latest = 0, -1, -math.inf
        while True:
            start, short, far, self._first, slot = wire.depart(
                self._heap,
                self._state,
                self._uniforms,
                self._normals,
                self._links,
                self._offsets,
                self._law,
                self._counters,
                groups,
                receivers,
                self._fates,
                self._store,
                self._refs,
                self._free,
                row,
                sender,
                seq,
                send_time,
                now,
                slot,
                start,
            )
            if far > latest:
                latest = far
            if short == wire.ENOUGH:
                break
            if short == wire.NEED_ROOM:
                self._grow(2 * (len(receivers) - start))
            else:
                self._refill(sender * self.n + int(receivers[start]), short)
        if not self._newest:
            self._payloads[slot] = data
        if self._trace is not None:
            for k, fate in enumerate(self._fates[: len(receivers)].tolist()):
                if fate != wire.ON_THE_WIRE:
                    reason = "partition" if fate == wire.PARTITIONED else "loss"
                    self._trace_drop(sender, int(receivers[k]), seq, reason, False, now)
        if latest == -math.inf:
            return
        # copies went on the wire, the last arriving `latest` from now: keep the keep-alive
        # timer armed for it
        if now + latest > self._latest:
            self._latest = now + latest
        if self._keep_alive and not self._waking:
            # timeout(latest) fires at exactly now + latest, the same float
            self._waking = True
            self.env.timeout(latest).callbacks.append(self._wake_cb)

    def _drop(self, sender: int, receiver: int, seq: int, reason: str, t: float) -> None:
        """A copy dropped before it reached the wire (range, queue, sender down)."""
        self._early_copies += 1
        self._early_drops[reason] += 1
        self._trace_drop(sender, receiver, seq, reason, False, t)

    def _trace_drop(
        self, sender: int, receiver: int, seq: int, reason: str, duplicate: bool, t: float
    ) -> None:
        if self._trace is not None:
            self._trace(
                {
                    "t": t,
                    "event": "drop",
                    "sender": sender,
                    "receiver": receiver,
                    "seq": seq,
                    "reason": reason,
                    "duplicate": duplicate,
                }
            )

    # ----------------------------------------------------------------- arrays

    def _grow(self, copies: int) -> None:
        """Room on the heap for ``copies`` more copies, and a free payload slot."""
        size = int(self._state[wire.HEAP_SIZE])
        if size + copies > len(self._heap):
            rows = max(2 * len(self._heap), size + copies)
            heap = np.zeros((rows, wire.ROW))
            heap[:size] = self._heap[:size]
            self._heap = heap
            self._out = np.zeros((rows, wire.ROW + 1))
        if self._state[wire.FREE_SLOTS] == 0:
            self._add_slots(len(self._refs))

    def _add_slots(self, count: int) -> None:
        """``count`` more payload slots, all free."""
        old = len(self._refs)
        store = np.zeros((old + count, self._store.shape[1]), dtype=self._store.dtype)
        store[:old] = self._store
        self._store = store
        self._refs = np.concatenate([self._refs, np.zeros(count, dtype=np.int64)])
        free = np.zeros(old + count, dtype=np.int64)
        n_free = int(self._state[wire.FREE_SLOTS])
        free[:n_free] = self._free[:n_free]
        free[n_free : n_free + count] = np.arange(old + count - 1, old - 1, -1)
        self._free = free
        self._state[wire.FREE_SLOTS] = n_free + count
        self._payloads.extend([None] * count)

    def _refill(self, link: int, short: int) -> None:
        """A draw found link ``link``'s buffer empty: append its Generator's next block to
        the numbers left (those the copy had drawn and gave back)."""
        row = self._links[link]
        if short == wire.NEED_UNIFORM:
            buf, nxt, end = self._uniforms[link], wire.NEXT_UNIFORM, wire.UNIFORM_END
            block = self._rngs[link].random(_BUFFER)
        else:
            buf, nxt, end = self._normals[link], wire.NEXT_NORMAL, wire.NORMAL_END
            block = self._rngs[link].standard_normal(_BUFFER)
        left = buf[row[nxt] : row[end]].copy()
        buf[: len(left)] = left
        buf[len(left) : len(left) + _BUFFER] = block
        row[nxt], row[end] = 0, len(left) + _BUFFER
