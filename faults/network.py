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

import heapq
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    model_serializer,
    model_validator,
)

from testbed.world.comms import keep_newest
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


class DelayModel(BaseModel):
    """Delay of one copy on a link: ``minimum + jitter offset + base draw``.

    - ``constant``: the base is ``mean``.
    - ``uniform``: the base is uniform on ``[low, high]``; ``mean`` is ignored.
    - ``exponential``: the base is exponential with mean ``mean``.
    - ``lognormal``: the base is lognormal with mean ``mean`` (the lognormal's
      own mean, not the underlying normal's) and shape ``sigma`` (the standard
      deviation of the underlying normal).

    ``jitter`` gives every directed link a constant offset, drawn once per link
    uniformly in ``[0, jitter]`` (the link keeps its draw, in units of
    ``jitter``, across :meth:`Network.set_delay`). ``minimum`` is a floor added
    to every delay, so no copy is delivered before ``send_time + minimum``.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    kind: Literal["constant", "uniform", "exponential", "lognormal"] = "constant"
    mean: float = Field(0.0, ge=0.0)
    low: float = Field(0.0, ge=0.0)
    high: float = Field(0.0, ge=0.0)
    sigma: float = Field(0.5, ge=0.0, le=10.0)
    jitter: float = Field(0.0, ge=0.0)
    minimum: float = Field(0.0, ge=0.0)

    @model_validator(mode="after")
    def _bounds(self) -> DelayModel:
        if self.high < self.low:
            raise ValueError(f"high: must be >= low ({self.low}), got {self.high}")
        return self

    def base_mean(self) -> float:
        """Analytic mean of the base draw (without floor and jitter)."""
        if self.kind == "uniform":
            return 0.5 * (self.low + self.high)
        return self.mean

    def expected(self) -> float:
        """Analytic mean delay over copies and links: floor + base + jitter / 2."""
        return self.minimum + self.base_mean() + 0.5 * self.jitter

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Independent delays of ``shape`` copies, vectorised (the law the network draws
        per link, for the trainer's channel). One difference: the network gives each
        link one jitter offset for the whole run, here every copy draws its own."""
        if self.kind == "constant":
            base = np.full(shape, self.mean)
        elif self.kind == "uniform":
            base = rng.uniform(self.low, self.high, size=shape)
        elif self.kind == "exponential":
            base = rng.exponential(self.mean, size=shape) if self.mean > 0 else np.zeros(shape)
        else:
            mu = math.log(self.mean) - 0.5 * self.sigma**2 if self.mean > 0 else -math.inf
            base = np.exp(mu + self.sigma * rng.standard_normal(shape))
        offset = rng.uniform(0.0, self.jitter, size=shape) if self.jitter else 0.0
        return self.minimum + offset + base


class LossModel(BaseModel):
    """Loss of one copy on a link.

    - ``none``: nothing is lost.
    - ``bernoulli``: each copy is lost with probability ``p``.
    - ``gilbert_elliott``: each directed link is a two-state Markov chain,
      starting in the good state. Per copy on the link, the copy is lost with
      probability ``loss_good`` or ``loss_bad`` of the current state, then the
      state moves good -> bad with ``p_good_to_bad`` and bad -> good with
      ``p_bad_to_good``. Only copies that reach the loss check (not already
      dropped for range, queue, partition) step the chain.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    kind: Literal["none", "bernoulli", "gilbert_elliott"] = "none"
    p: float = Field(0.0, ge=0.0, le=1.0)
    p_good_to_bad: float = Field(0.0, ge=0.0, le=1.0)
    p_bad_to_good: float = Field(1.0, ge=0.0, le=1.0)
    loss_good: float = Field(0.0, ge=0.0, le=1.0)
    loss_bad: float = Field(1.0, ge=0.0, le=1.0)

    def stationary_loss(self) -> float:
        """Analytic long-run loss rate: ``pi_bad * loss_bad + pi_good * loss_good``.

        With both transition probabilities 0 the chain never leaves its good
        starting state, so the rate is ``loss_good``.
        """
        if self.kind == "none":
            return 0.0
        if self.kind == "bernoulli":
            return self.p
        total = self.p_good_to_bad + self.p_bad_to_good
        pi_bad = self.p_good_to_bad / total if total > 0 else 0.0
        return pi_bad * self.loss_bad + (1.0 - pi_bad) * self.loss_good


class Partition(BaseModel):
    """During ``[start, end)``, robots in different ``groups`` cannot talk.

    With ``every``, the window repeats: it holds during ``[start + k * every, end + k *
    every)`` for every ``k >= 0``, so the team is split ``(end - start) / every`` of the
    time from ``start`` on (a robustness campaign's "fraction of time split").

    Robots listed in no group are unaffected: they talk to everyone. The check
    is made when a copy is put on the wire (its departure, which is the send
    time unless a bandwidth queue delayed it); copies already in flight when a
    partition starts are still delivered.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    start: float = Field(ge=0.0)
    end: float
    groups: list[list[int]]
    every: float | None = Field(None, gt=0.0)

    @model_validator(mode="after")
    def _check(self) -> Partition:
        if self.end < self.start:
            raise ValueError(f"end: must be >= start ({self.start}), got {self.end}")
        if self.every is not None and self.every < self.end - self.start:
            raise ValueError(
                f"every: must be >= the window's length ({self.end - self.start}), got {self.every}"
            )
        seen: set[int] = set()
        for group in self.groups:
            for robot in group:
                if robot < 0:
                    raise ValueError(f"groups: robot ids must be >= 0, got {robot}")
                if robot in seen:
                    raise ValueError(f"groups: robot {robot} is in more than one group")
                seen.add(robot)
        return self

    def active(self, t: float) -> bool:
        """Whether the partition holds at time ``t``."""
        if self.every is None:
            return self.start <= t < self.end
        return t >= self.start and (t - self.start) % self.every < self.end - self.start

    @model_serializer(mode="wrap")
    def _without_every(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """``every`` is left out at None: settings stored before it existed keep their keys."""
        dump: dict[str, Any] = handler(self)
        if dump.get("every") is None:
            dump.pop("every", None)
        return dump

    def group_of(self, n_robots: int) -> list[int]:
        """Group index of every robot, -1 for robots listed in no group."""
        out = [-1] * n_robots
        for g, group in enumerate(self.groups):
            for robot in group:
                out[robot] = g
        return out


class NetworkConfig(BaseModel):
    """Everything the network model needs, as plain validated data.

    ``duplication``: probability that a copy surviving loss is duplicated (the
    duplicate gets its own delay and is not subject to loss again).
    ``bandwidth``: messages per time unit a sender can put on the wire; excess
    messages wait in a FIFO send queue of ``queue_limit`` messages, and a
    message arriving at a full queue is dropped (each of its copies counts as
    ``queue_full``). ``None`` means no cap and no queue. ``comm_range``:
    Chebyshev distance in cells within which a broadcast reaches (``None`` =
    unlimited). ``partitions``: time windows of split groups.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    delay: DelayModel = DelayModel()
    loss: LossModel = LossModel()
    duplication: float = Field(0.0, ge=0.0, le=1.0)
    bandwidth: float | None = Field(None, gt=0.0)
    queue_limit: int = Field(16, ge=0)
    comm_range: float | None = Field(None, ge=0.0)
    partitions: list[Partition] = []

    def check_robots(self, n_robots: int) -> None:
        """Raise ``ValueError`` naming the field if a partition lists a robot >= n_robots."""
        for k, part in enumerate(self.partitions):
            for group in part.groups:
                for robot in group:
                    if robot >= n_robots:
                        raise ValueError(
                            f"partitions[{k}].groups: robot id {robot} out of range "
                            f"0..{n_robots - 1}"
                        )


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


# The hot path builds each copy without the named tuple's keyword-parsing __new__.
_new_tuple = tuple.__new__
#: A departure whose copies all arrive at one instant, as one row on the heap: sender,
#: seq, send time, payload, departure time, receivers (no object per copy until an inbox
#: needs one).
Departure = tuple[int, int, float, np.ndarray, float, Sequence[int]]

_CONSTANT, _UNIFORM, _EXPONENTIAL, _LOGNORMAL, _ZERO = range(5)
_NO_LOSS, _BERNOULLI, _GILBERT = range(3)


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
        self.n = n_robots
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
            for k in range(n_robots * n_robots)
        ]
        # The first draw of every link is its jitter offset, in units of `jitter`.
        self._jitter_u = [float(rng.random()) for rng in self._rngs]
        self._ubuf: list[list[float]] = [[] for _ in self._rngs]
        self._nbuf: list[list[float]] = [[] for _ in self._rngs]
        self._ge_bad = [False] * (n_robots * n_robots)
        self._up = [True] * n_robots
        self._seq = [0] * n_robots
        self._others = [[j for j in range(n_robots) if j != i] for i in range(n_robots)]
        self._inbox: list[list[Message]] = [[] for _ in range(n_robots)]
        # receivers that keep only the newest message of each sender (deliver_latest)
        self._sinks: list[tuple[np.ndarray, np.ndarray] | None] = [None] * n_robots
        self._queue: list[deque[_Queued]] = [deque() for _ in range(n_robots)]
        self._next_free = [0.0] * n_robots  # earliest next departure per sender
        self._serving = [False] * n_robots  # a departure timer is pending
        self._gen = [0] * n_robots  # bumped when a sender goes down: stale timers ignore
        # Copies in flight: (arrival time, scheduling counter, copy). The
        # counter is unique, so copies themselves are never compared.
        self._heap: list[tuple[float, int, Message | Departure]] = []
        self._flying = 0  # copies in flight (an entry of the heap may hold several)
        self._counter = 0
        self._latest = -math.inf  # latest arrival time ever put on the heap
        self._waking = False  # the keep-alive timer is pending
        self._keep_alive = keep_alive
        self._wake_cb = self._wake
        self._apply(config)

    # ----------------------------------------------------------------- config

    def _apply(self, config: NetworkConfig) -> None:
        """Install a config and precompute what the hot path reads."""
        config.check_robots(self.n)
        self.config = config
        self._groups = [(p, p.group_of(self.n)) for p in config.partitions]
        d = config.delay
        # Per-link offset `minimum + jitter * u_link`, the same float as before.
        self._offset = [d.minimum + d.jitter * u for u in self._jitter_u]
        if d.kind == "constant":
            self._dkind = _CONSTANT
        elif d.kind == "uniform":
            self._dkind = _UNIFORM
        elif d.mean <= 0.0:
            self._dkind = _ZERO
        elif d.kind == "exponential":
            self._dkind = _EXPONENTIAL
        else:
            self._dkind = _LOGNORMAL
        self._dmean = d.mean
        self._dlow = d.low
        self._dspan = d.high - d.low
        self._dsigma = d.sigma
        self._dmu = math.log(d.mean) - 0.5 * d.sigma * d.sigma if d.mean > 0.0 else 0.0
        loss = config.loss
        self._lkind = {"none": _NO_LOSS, "bernoulli": _BERNOULLI}.get(loss.kind, _GILBERT)
        # every copy of a departure arrives at the same instant and draws nothing: one entry
        # of the heap holds them all (constant delay, no jitter, no loss, no duplication)
        self._grouped = (
            self._dkind == _CONSTANT
            and d.jitter == 0.0
            and self._lkind == _NO_LOSS
            and config.duplication == 0.0
        )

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
        self._stats.in_flight = self._flying
        return self._stats

    def settle(self) -> None:
        """Deliver (or drop as ``receiver_down``) every copy due by ``env.now``.

        Copies are settled in (arrival time, scheduling order); each one's fate
        depends on whether its receiver is up now, which is its state at the
        arrival time since every state change settles first. Trace events are
        stamped with the copy's arrival time.
        """
        heap = self._heap
        if heap and heap[0][0] <= self.env.now + TIME_TOLERANCE:
            self._settle(self.env.now)

    def _settle(self, now: float) -> None:
        heap = self._heap
        pop = heapq.heappop
        up = self._up
        inbox = self._inbox
        sinks = self._sinks
        stats = self._stats
        trace = self._trace
        delivered = 0
        while heap and heap[0][0] <= now + TIME_TOLERANCE:
            t, _, entry = pop(heap)
            t = min(t, now)  # due within the tolerance of this look: it arrives at the look
            # one copy (a Message), or a departure's copies that share their arrival: one
            # row (sender, seq, send time, payload, departure, receivers), delivered in
            # receiver order, the order their own entries would have had
            if isinstance(entry, Message):
                sender, _, seq, send_time, data, duplicate, depart = entry
                receivers: Sequence[int] = (entry.receiver,)
            else:
                sender, seq, send_time, data, depart, receivers = entry
                duplicate = False
            for r in receivers:
                self._flying -= 1
                if not up[r]:
                    self._drop(sender, r, seq, "receiver_down", duplicate, t)
                    continue
                delivered += 1
                stats.total_delay += t - send_time  # summed copy by copy, in arrival order
                sink = sinks[r]
                if sink is None:  # an inbox holds Messages: a row's copy becomes one here
                    copy = (
                        entry
                        if isinstance(entry, Message)
                        else _new_tuple(Message, (sender, r, seq, send_time, data, False, depart))
                    )
                    inbox[r].append(copy)
                else:
                    keep_newest(sink[0], sink[1], sender, send_time, data)
                if trace is not None:
                    trace(
                        {
                            "t": t,
                            "event": "deliver",
                            "sender": sender,
                            "receiver": r,
                            "seq": seq,
                            "duplicate": duplicate,
                            "send_time": send_time,
                        }
                    )
        stats.delivered += delivered

    def _wake(self, _ev: simpy.Event) -> None:
        """The keep-alive timer: settle, and re-arm at the latest arrival left."""
        self.settle()
        if self._heap:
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
                self._stats.copies += 1
                self._drop(robot, j, item.seq, "sender_down", False, self.env.now)

    def deliver_latest(self, robot: int, sent: np.ndarray, payload: np.ndarray) -> None:
        """From now on ``robot`` keeps, of each sender, only its newest delivered message:
        the send time in ``sent`` [N] and the payload in ``payload`` [N, M], written at
        delivery by the communication model's rule (``testbed.world.comms.keep_newest``),
        instead of queueing copies in its inbox. The arrays are the caller's, in place."""
        self._check_robot(robot)
        self._sinks[robot] = (sent, payload)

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
        self._check_robot(sender)
        if not self._up[sender]:
            return -1
        now = self.env.now
        self.settle()  # keeps the network's own trace in time order
        seq = self._seq[sender]
        self._seq[sender] = seq + 1
        stats = self._stats
        stats.sent += 1
        if self._trace is not None:
            self._trace({"t": now, "event": "send", "sender": sender, "receiver": -1, "seq": seq})
        data = np.array(payload, copy=True)
        data.flags.writeable = False
        config = self.config
        if config.comm_range is None:
            receivers = self._others[sender]
        else:
            if positions is None:
                raise ValueError("positions: required when comm_range is set")
            pos = np.asarray(positions)
            dist = np.abs(pos - pos[sender]).max(axis=1)
            in_range = (dist <= config.comm_range).tolist()
            receivers = []
            for j in range(self.n):
                if j == sender:
                    continue
                if in_range[j]:
                    receivers.append(j)
                else:
                    stats.copies += 1
                    self._drop(sender, j, seq, "out_of_range", False, now)
        if config.bandwidth is None:
            self._depart(sender, seq, now, data, receivers)
            return seq
        queue = self._queue[sender]
        if not queue and not self._serving[sender] and now >= self._next_free[sender]:
            self._next_free[sender] = now + 1.0 / config.bandwidth
            self._depart(sender, seq, now, data, receivers)
        elif len(queue) >= config.queue_limit:
            for j in receivers:
                stats.copies += 1
                self._drop(sender, j, seq, "queue_full", False, now)
        else:
            queue.append(_Queued(seq, now, data, receivers))
            if not self._serving[sender]:
                self._serve_later(sender)
        return seq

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
        self._depart(sender, item.seq, item.send_time, item.payload, item.receivers)
        if queue:
            self._serve_later(sender)

    def _duplicate(self, proto: tuple[Any, ...], receiver: int, link: int) -> float:
        """Put a duplicate copy on the wire (its own delay draw); return that delay."""
        stats = self._stats
        stats.copies += 1
        stats.duplicated += 1
        delay = self._delay(link)
        sender, _, seq, send_time, data, _, depart = proto
        msg = _new_tuple(Message, (sender, receiver, seq, send_time, data, True, depart))
        heapq.heappush(self._heap, (self.env.now + delay, self._counter, msg))
        self._flying += 1
        self._counter += 1
        return delay

    def _depart(
        self, sender: int, seq: int, send_time: float, data: np.ndarray, receivers: list[int]
    ) -> None:
        """Put one copy per receiver on the wire: partition, loss, delay, duplication.

        Per link the draws are, in order: the loss draw(s) (one Bernoulli
        uniform, or the Gilbert-Elliott loss and transition uniforms), the
        delay draw (a uniform, or a normal for the lognormal, none for a
        constant delay), the duplication uniform (only with ``duplication >
        0``) and the duplicate's delay draw.
        """
        now = self.env.now
        cfg = self.config
        stats = self._stats
        stats.copies += len(receivers)
        loss = cfg.loss
        lkind = self._lkind
        p_loss = loss.p
        dup = cfg.duplication
        dkind = self._dkind
        dmean = self._dmean
        log1p = math.log1p
        offsets = self._offset
        ubufs = self._ubuf
        refill = self._refill
        heap = self._heap
        push = heapq.heappush
        count = self._counter
        latest = -math.inf  # latest delay put on the wire by this departure
        active = [g for (p, g) in self._groups if p.active(now)] if self._groups else None
        base = sender * self.n
        proto = (sender, -1, seq, send_time, data, False, now)
        if self._grouped and not active and receivers:
            delay = offsets[base + receivers[0]] + dmean
            push(heap, (now + delay, count, (sender, seq, send_time, data, now, receivers)))
            self._counter = count + 1
            self._flying += len(receivers)
            self._arm(delay)
            return
        for j in receivers:
            link = base + j
            if active and any(g[sender] >= 0 and g[j] >= 0 and g[sender] != g[j] for g in active):
                self._drop(sender, j, seq, "partition", False, now)
                continue
            if lkind == _BERNOULLI:
                buf = ubufs[link]
                if (buf.pop() if buf else refill(link)) < p_loss:
                    self._drop(sender, j, seq, "loss", False, now)
                    continue
            elif lkind == _GILBERT:
                bad = self._ge_bad[link]
                lost = self._uniform(link) < (loss.loss_bad if bad else loss.loss_good)
                u = self._uniform(link)
                self._ge_bad[link] = (u >= loss.p_bad_to_good) if bad else (u < loss.p_good_to_bad)
                if lost:
                    self._drop(sender, j, seq, "loss", False, now)
                    continue
            # the copy's delay (see _delay, inlined for the common kinds)
            if dkind == _EXPONENTIAL:
                buf = ubufs[link]
                delay = offsets[link] - dmean * log1p(-(buf.pop() if buf else refill(link)))
            elif dkind == _CONSTANT:
                delay = offsets[link] + dmean
            else:
                delay = self._delay(link)
            msg = _new_tuple(Message, (sender, j, seq, send_time, data, False, now))
            push(heap, (now + delay, count, msg))
            self._flying += 1
            count += 1
            if delay > latest:
                latest = delay
            if dup > 0.0 and self._uniform(link) < dup:
                self._counter = count
                latest = max(latest, self._duplicate(proto, j, link))
                count = self._counter
        self._counter = count
        if latest == -math.inf:
            return
        self._arm(latest)

    def _arm(self, latest: float) -> None:
        """A departure put copies on the wire, the last arriving ``latest`` from now: keep
        the keep-alive timer armed for it."""
        arrival = self.env.now + latest
        if arrival > self._latest:
            self._latest = arrival
        if self._keep_alive and not self._waking:
            # timeout(latest) fires at exactly now + latest, the same float
            self._waking = True
            self.env.timeout(latest).callbacks.append(self._wake_cb)

    def _drop(
        self, sender: int, receiver: int, seq: int, reason: str, duplicate: bool, t: float
    ) -> None:
        stats = self._stats
        stats.dropped += 1
        stats.dropped_by_reason[reason] += 1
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

    # ------------------------------------------------------------- randomness

    def _refill(self, link: int) -> float:
        """Refill a link's empty uniform buffer and return its next uniform."""
        buf = self._ubuf[link]
        buf.extend(self._rngs[link].random(_BUFFER)[::-1].tolist())
        return buf.pop()

    def _uniform(self, link: int) -> float:
        """Next uniform [0, 1) of a link, from a buffered block of its Generator."""
        buf = self._ubuf[link]
        return buf.pop() if buf else self._refill(link)

    def _normal(self, link: int) -> float:
        """Next standard normal of a link, from a buffered block of its Generator."""
        buf = self._nbuf[link]
        if not buf:
            buf.extend(self._rngs[link].standard_normal(_BUFFER)[::-1].tolist())
        return buf.pop()

    def _delay(self, link: int) -> float:
        """One delay draw on a link under the current delay model."""
        out = self._offset[link]
        kind = self._dkind
        if kind == _CONSTANT:
            return out + self._dmean
        if kind == _UNIFORM:
            return out + self._dlow + self._dspan * self._uniform(link)
        if kind == _ZERO:
            return out
        if kind == _EXPONENTIAL:
            return out - self._dmean * math.log1p(-self._uniform(link))
        return out + math.exp(self._dmu + self._dsigma * self._normal(link))
