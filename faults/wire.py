"""Copies in flight as rows of arrays, and the network model's per-copy work, compiled.

:class:`faults.network.Network` decides what happens to a message as a whole (who is
up, range, the send queue, the trace) and hands each departure's copies to
:func:`depart`, which judges every copy on its directed link: partition, loss, delay,
duplication, with the link's own buffered draws. The copies wait on a binary heap of
rows keyed by (arrival time, scheduling counter); :func:`settle` pops every copy due by
a look, judges it under its receiver's state (up or down) and, for a receiver that
keeps only each sender's newest message, writes it into the receiver's rows by the
communication model's rule (``testbed.world.comms.keep_newest``). Nothing here is a
Python object per copy, which is what a broadcast to every teammate at every decision
costs in the runtime.

A draw from a link whose buffer is empty cannot be refilled here (the link's
``numpy.random.Generator`` lives in Python): :func:`depart` stops *before* the copy that
needs it, having changed nothing for that copy, and says which buffer ran dry; the
network refills it and calls again from that copy. So every block is drawn at the
moment the first number of it is needed, exactly as a buffer popped one number at a
time would draw it, and the per-link streams do not depend on this module.

Compiled by numba with ``cache=True``; ``NUMBA_DISABLE_JIT=1`` runs the same code as
Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from testbed.world.comms import keep_newest

#: Columns of a heap row (float64; the integers are exact).
T, COUNTER, SENDER, RECEIVER, SEQ, SEND_TIME, DEPART, DUPLICATE, SLOT = range(9)
ROW = 9

#: Entries of the integer state vector: heap size, next scheduling counter, free slots.
HEAP_SIZE, NEXT_COUNTER, FREE_SLOTS = range(3)

#: Entries of the law vector (the delay and loss models and duplication, as numbers).
(
    DELAY_KIND,
    DELAY_MEAN,
    DELAY_LOW,
    DELAY_SPAN,
    DELAY_SIGMA,
    DELAY_MU,
    LOSS_KIND,
    LOSS_P,
    LOSS_GOOD,
    LOSS_BAD,
    GOOD_TO_BAD,
    BAD_TO_GOOD,
    DUPLICATION,
) = range(13)
LAW = 13

CONSTANT, UNIFORM, EXPONENTIAL, LOGNORMAL, ZERO = range(5)  # delay kinds
NO_LOSS, BERNOULLI, GILBERT = range(3)  # loss kinds

#: Entries of the counters vector (float64). The drop reasons judged here each have one.
(
    COPIES,
    DUPLICATED,
    DELIVERED,
    TOTAL_DELAY,
    IN_FLIGHT,
    DROP_PARTITION,
    DROP_LOSS,
    DROP_RECEIVER_DOWN,
) = range(8)
COUNTERS = 8

#: Columns of a link's integer row: the next uniform and the end of the buffered ones, the
#: same for normals, and the Gilbert-Elliott state (1: bad).
NEXT_UNIFORM, UNIFORM_END, NEXT_NORMAL, NORMAL_END, BAD = range(5)
LINK = 5

#: What :func:`depart` ran short of (its second result): nothing, a link's uniforms or
#: normals, or room (on the heap for the copies left, or a free payload slot).
ENOUGH, NEED_UNIFORM, NEED_NORMAL, NEED_ROOM = range(4)

#: A copy's fate at departure (``fates`` of :func:`depart`); at a look (``out`` of
#: :func:`settle`, column ``ROW``) 0 is delivered and 1 dropped as ``receiver_down``.
ON_THE_WIRE, PARTITIONED, LOST = range(3)


@njit(cache=True)
def _before(t: float, counter: float, other_t: float, other_counter: float) -> bool:
    """The heap's order: the earlier arrival first, at a tie the earlier scheduled."""
    return t < other_t or (t == other_t and counter < other_counter)


@njit(cache=True)
def _push(heap: np.ndarray, state: np.ndarray, row: np.ndarray) -> None:
    """Add ``row`` to the heap (sift up on (arrival time, counter))."""
    k = state[HEAP_SIZE]
    state[HEAP_SIZE] = k + 1
    t, c = row[T], row[COUNTER]
    while k > 0:
        parent = (k - 1) >> 1
        if _before(heap[parent, T], heap[parent, COUNTER], t, c):
            break
        heap[k] = heap[parent]
        k = parent
    heap[k] = row


@njit(cache=True)
def _pop(heap: np.ndarray, state: np.ndarray, row: np.ndarray) -> None:
    """Move the heap's first row into ``row`` and restore the heap (sift down)."""
    row[:] = heap[0]
    n = state[HEAP_SIZE] - 1
    state[HEAP_SIZE] = n
    if n == 0:
        return
    last = heap[n].copy()
    t, c = last[T], last[COUNTER]
    k = 0
    while True:
        child = 2 * k + 1
        if child >= n:
            break
        right = child + 1
        if right < n and _before(
            heap[right, T], heap[right, COUNTER], heap[child, T], heap[child, COUNTER]
        ):
            child = right
        if _before(t, c, heap[child, T], heap[child, COUNTER]):
            break
        heap[k] = heap[child]
        k = child
    heap[k] = last


@njit(cache=True)
def _first(heap: np.ndarray, state: np.ndarray) -> float:
    """The earliest arrival in flight (``inf`` with nothing in flight)."""
    return heap[0, T] if state[HEAP_SIZE] > 0 else np.inf


@njit(cache=True)
def _delay(
    law: np.ndarray, offset: float, uniforms: np.ndarray, normals: np.ndarray, link: np.ndarray
) -> tuple[float, int]:
    """One delay draw on a link (``link``: the link's integer row), and what ran short."""
    kind = int(law[DELAY_KIND])
    if kind == CONSTANT:
        return offset + law[DELAY_MEAN], ENOUGH
    if kind == ZERO:
        return offset, ENOUGH
    if kind == LOGNORMAL:
        k = link[NEXT_NORMAL]
        if k >= link[NORMAL_END]:
            return 0.0, NEED_NORMAL
        link[NEXT_NORMAL] = k + 1
        return offset + np.exp(law[DELAY_MU] + law[DELAY_SIGMA] * normals[k]), ENOUGH
    k = link[NEXT_UNIFORM]
    if k >= link[UNIFORM_END]:
        return 0.0, NEED_UNIFORM
    link[NEXT_UNIFORM] = k + 1
    if kind == UNIFORM:
        return offset + law[DELAY_LOW] + law[DELAY_SPAN] * uniforms[k], ENOUGH
    return offset - law[DELAY_MEAN] * np.log1p(-uniforms[k]), ENOUGH


@njit(cache=True)
def _uniform(uniforms: np.ndarray, link: np.ndarray) -> float:
    """The link's next uniform, or -1.0 when its buffer is empty."""
    k = link[NEXT_UNIFORM]
    if k >= link[UNIFORM_END]:
        return -1.0
    link[NEXT_UNIFORM] = k + 1
    return uniforms[k]


@njit(cache=True)
def depart(
    heap: np.ndarray,
    state: np.ndarray,
    uniforms: np.ndarray,
    normals: np.ndarray,
    links: np.ndarray,
    offsets: np.ndarray,
    law: np.ndarray,
    counters: np.ndarray,
    groups: np.ndarray,
    receivers: np.ndarray,
    fates: np.ndarray,
    store: np.ndarray,
    refs: np.ndarray,
    free: np.ndarray,
    payload: np.ndarray,
    sender: int,
    seq: int,
    send_time: float,
    now: float,
    slot: int,
    start: int,
) -> tuple[int, int, float, float, int]:
    """Put the copies of one departure, from ``receivers[start]`` on, on the wire.

    Per link the draws are, in order: the loss draw(s) (one Bernoulli uniform, or the
    Gilbert-Elliott loss and transition uniforms), the delay draw (a uniform, or a
    normal for the lognormal, none for a constant delay), the duplication uniform (only
    with duplication > 0) and the duplicate's delay draw. ``groups`` [P, N] holds the
    group of every robot under each partition active now (-1: in no group);
    ``fates[k]`` says what became of receiver k's copy. With ``slot < 0`` the payload
    takes a free slot of ``store`` (none free: the call returns asking for room);
    ``refs[slot]`` counts
    its copies in flight, and a slot none of whose copies went is freed at once.

    Returns (the receiver reached, what ran short, the latest delay put on the wire, the
    earliest arrival in flight, the payload's slot). The receiver reached is
    ``len(receivers)`` when every copy went; otherwise it is the copy that needs a
    refill of the buffer named by the second result (or more room), for which nothing
    was drawn or changed: call again from it with the slot returned.
    """
    n = groups.shape[1]  # one column per robot, with or without a partition in force
    if state[HEAP_SIZE] + 2 * (receivers.shape[0] - start) > heap.shape[0] or (
        slot < 0 and state[FREE_SLOTS] == 0
    ):
        return start, NEED_ROOM, -np.inf, _first(heap, state), slot
    if slot < 0:
        state[FREE_SLOTS] -= 1
        slot = free[state[FREE_SLOTS]]
        store[slot, :] = payload
    row = np.empty(ROW)
    latest = -np.inf
    lkind = int(law[LOSS_KIND])
    dup = law[DUPLICATION]
    for k in range(start, receivers.shape[0]):
        j = receivers[k]
        split = False
        for g in range(groups.shape[0]):
            a, b = groups[g, sender], groups[g, j]
            if a >= 0 and b >= 0 and a != b:
                split = True
        if split:
            counters[COPIES] += 1
            counters[DROP_PARTITION] += 1
            fates[k] = PARTITIONED
            continue
        li = sender * n + j
        link = links[li]
        u_buf, n_buf = uniforms[li], normals[li]
        saved_u, saved_n = link[NEXT_UNIFORM], link[NEXT_NORMAL]
        # the draws first, any of which may run short; the effects after
        lost = False
        bad = link[BAD]
        if lkind == BERNOULLI:
            u = _uniform(u_buf, link)
            if u < 0.0:
                return k, NEED_UNIFORM, latest, _first(heap, state), slot
            lost = u < law[LOSS_P]
        elif lkind == GILBERT:
            u = _uniform(u_buf, link)
            v = _uniform(u_buf, link)
            if u < 0.0 or v < 0.0:
                link[NEXT_UNIFORM] = saved_u
                return k, NEED_UNIFORM, latest, _first(heap, state), slot
            lost = u < (law[LOSS_BAD] if bad == 1 else law[LOSS_GOOD])
            if bad == 1:
                bad = 1 if v >= law[BAD_TO_GOOD] else 0
            else:
                bad = 1 if v < law[GOOD_TO_BAD] else 0
        delay, dup_delay, twice = 0.0, 0.0, False
        if not lost:
            delay, short = _delay(law, offsets[li], u_buf, n_buf, link)
            if short == ENOUGH and dup > 0.0:
                u = _uniform(u_buf, link)
                if u < 0.0:
                    short = NEED_UNIFORM
                elif u < dup:
                    twice = True
                    dup_delay, short = _delay(law, offsets[li], u_buf, n_buf, link)
            if short != ENOUGH:
                link[NEXT_UNIFORM], link[NEXT_NORMAL] = saved_u, saved_n
                return k, short, latest, _first(heap, state), slot
        link[BAD] = bad
        counters[COPIES] += 1
        if lost:
            counters[DROP_LOSS] += 1
            fates[k] = LOST
            continue
        fates[k] = ON_THE_WIRE
        row[SENDER], row[RECEIVER], row[SEQ] = sender, j, seq
        row[SEND_TIME], row[DEPART], row[SLOT] = send_time, now, slot
        for copy in range(2 if twice else 1):
            d = dup_delay if copy else delay
            row[T] = now + d
            row[COUNTER] = state[NEXT_COUNTER]
            row[DUPLICATE] = copy
            state[NEXT_COUNTER] += 1
            _push(heap, state, row)
            refs[slot] += 1
            counters[IN_FLIGHT] += 1
            if d > latest:
                latest = d
        if twice:
            counters[COPIES] += 1
            counters[DUPLICATED] += 1
    if refs[slot] == 0:
        free[state[FREE_SLOTS]] = slot
        state[FREE_SLOTS] += 1
    return receivers.shape[0], ENOUGH, latest, _first(heap, state), slot


@njit(cache=True)
def settle(
    heap: np.ndarray,
    state: np.ndarray,
    counters: np.ndarray,
    up: np.ndarray,
    held_sent: np.ndarray,
    held_payload: np.ndarray,
    store: np.ndarray,
    refs: np.ndarray,
    free: np.ndarray,
    out: np.ndarray,
    now: float,
    tolerance: float,
    newest: bool,
    record: bool,
) -> tuple[int, float]:
    """Deliver (or drop as ``receiver_down``) every copy due by ``now + tolerance``, in
    (arrival time, scheduling order), each stamped ``min(arrival, now)``.

    With ``newest`` every receiver keeps only each sender's newest message, written into
    its rows of ``held_sent`` [N, N] and ``held_payload`` [N, N, M] from the payload
    store; a payload's slot is freed with its last copy. With ``record`` every settled
    copy is written, in order, as a heap row plus its fate into ``out``, for the
    network's trace and inboxes. Returns (rows written, the earliest arrival left).
    """
    row = np.empty(ROW)
    written = 0
    while state[HEAP_SIZE] > 0 and heap[0, T] <= now + tolerance:
        _pop(heap, state, row)
        t = min(row[T], now)
        sender, receiver, slot = int(row[SENDER]), int(row[RECEIVER]), int(row[SLOT])
        counters[IN_FLIGHT] -= 1
        fate = 0
        if not up[receiver]:
            counters[DROP_RECEIVER_DOWN] += 1
            fate = 1
        else:
            counters[DELIVERED] += 1
            counters[TOTAL_DELAY] += t - row[SEND_TIME]  # summed copy by copy, in order
            if newest:
                keep_newest(
                    held_sent[receiver], held_payload[receiver], sender, row[SEND_TIME], store[slot]
                )
        if record:
            out[written, :ROW] = row
            out[written, T] = t
            out[written, ROW] = fate
            written += 1
        refs[slot] -= 1
        if refs[slot] == 0:
            free[state[FREE_SLOTS]] = slot
            state[FREE_SLOTS] += 1
    return written, _first(heap, state)
