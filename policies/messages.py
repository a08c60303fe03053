"""Messages CE-DQN robots broadcast, and how receivers integrate them (pure numpy).

A message is what a robot knows that a teammate cannot see, in absolute
terms so it stays meaningful wherever the receiver is:

* ``[alive, row, col, capacity]`` — the sender's state (rows/cols scaled by
  1/(G-1) as in the observation);
* for each of the first ``boxes_on_grid`` boxes in its window (row-major),
  ``[present, row, col, weight]`` with the box's absolute cell.

That is ``message_size = 4 + 4 * boxes_on_grid`` floats (16 by default).

A receiver keeps the latest message of each teammate and its age in steps.
``integrate`` turns that into a fixed-size ``b_i``: one slot per teammate, in
robot-index order skipping the receiver, each ``[present, 1/(1+age),
message...]`` (zeros when nothing was ever received). :class:`Mailbox` is the
batched training-time delivery with message dropout and delays.
"""

from __future__ import annotations

import numpy as np

from testbed.scenario import Scenario

STATE_FEATURES = 4  # alive, row, col, capacity
BOX_FEATURES = 4  # present, row, col, weight
SLOT_HEADER = 2  # present, 1 / (1 + age)


def message_size(scenario: Scenario) -> int:
    return STATE_FEATURES + BOX_FEATURES * scenario.boxes_on_grid


def integrated_size(scenario: Scenario) -> int:
    return (scenario.n_robots - 1) * (SLOT_HEADER + message_size(scenario))


def slot_size(scenario: Scenario) -> int:
    return SLOT_HEADER + message_size(scenario)


def slot_index(sender: int | np.ndarray, receiver: int | np.ndarray) -> np.ndarray:
    """Which of the receiver's N-1 teammate slots holds ``sender`` (sender != receiver)."""
    sender, receiver = np.asarray(sender), np.asarray(receiver)
    return sender - (sender > receiver)


def encode_message(obs: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Messages of a batch of robots from their observations: float32 [B, D] -> [B, size]."""
    obs = np.asarray(obs, dtype=np.float32)
    if len(obs) == 1:
        return _encode_one(obs[0], scenario)[None]
    r, g = scenario.sight_radius, scenario.grid_size
    side = 2 * r + 1
    scale = max(g - 1, 1)
    m = scenario.boxes_on_grid
    b = len(obs)
    out = np.zeros((b, message_size(scenario)), dtype=np.float32)
    alive = (obs != 0).any(axis=1)
    out[:, 0] = alive
    out[:, 1:3] = obs[:, -3:-1]
    out[:, 3] = obs[:, -1]

    boxes = obs[:, : side * side]
    seen = boxes > 0
    first = np.argsort(~seen, axis=1, kind="stable")[:, :m]  # seen cells first, row-major
    rows = np.arange(b)[:, None]
    present = seen[rows, first]
    dr, dc = np.divmod(first, side)
    box = out[:, STATE_FEATURES:].reshape(b, m, BOX_FEATURES)
    box[..., 0] = present
    box[..., 1] = np.where(present, obs[:, -3:-2] + (dr - r) / scale, 0.0)
    box[..., 2] = np.where(present, obs[:, -2:-1] + (dc - r) / scale, 0.0)
    box[..., 3] = np.where(present, boxes[rows, first], 0.0)
    return out


def _encode_one(o: np.ndarray, scenario: Scenario) -> np.ndarray:
    """:func:`encode_message` for one robot (the runtime's batch of 1), with scalar code.

    Same arithmetic as the batched path (float64 sums rounded to float32), so the
    two agree exactly; a test holds them equal.
    """
    r, g = scenario.sight_radius, scenario.grid_size
    side = 2 * r + 1
    scale = max(g - 1, 1)
    out = np.zeros(message_size(scenario), dtype=np.float32)
    row, col = float(o[-3]), float(o[-2])
    out[:4] = (float(o.any()), row, col, o[-1])
    boxes = o[: side * side]
    for k, cell in enumerate(np.flatnonzero(boxes > 0)[: scenario.boxes_on_grid].tolist()):
        dr, dc = divmod(cell, side)
        base = STATE_FEATURES + BOX_FEATURES * k
        out[base : base + 4] = (1.0, row + (dr - r) / scale, col + (dc - r) / scale, boxes[cell])
    return out


def integrate(
    messages: np.ndarray, ages: np.ndarray, receiver: np.ndarray, scenario: Scenario
) -> np.ndarray:
    """``b_i`` from the latest messages [B, N, size] and ages [B, N] (inf: none) -> [B, I]."""
    messages = np.asarray(messages, dtype=np.float32)
    ages = np.asarray(ages, dtype=np.float64)
    receiver = np.asarray(receiver, dtype=np.int64)
    b, n, _ = messages.shape
    if b == 1:
        return _integrate_one(messages[0], ages[0], int(receiver[0]))[None]
    slots = np.arange(n - 1)[None, :]
    teammates = slots + (slots >= receiver[:, None])  # [B, N-1], skipping the receiver
    rows = np.arange(b)[:, None]
    age = ages[rows, teammates]
    present = np.isfinite(age)
    fresh = np.where(present, 1.0 / (1.0 + np.where(present, age, 0.0)), 0.0)
    body = np.where(present[..., None], messages[rows, teammates], 0.0)
    out = np.concatenate(
        [present[..., None].astype(np.float32), fresh[..., None].astype(np.float32), body], axis=-1
    )
    return out.reshape(b, -1).astype(np.float32)


def _integrate_one(messages: np.ndarray, ages: np.ndarray, receiver: int) -> np.ndarray:
    """:func:`integrate` for one receiver (the runtime's batch of 1); a test holds them equal."""
    n, size = messages.shape
    out = np.zeros((n - 1, SLOT_HEADER + size), dtype=np.float32)
    for slot, sender in enumerate(j for j in range(n) if j != receiver):
        age = float(ages[sender])
        if age != np.inf:
            out[slot, 0] = 1.0
            out[slot, 1] = 1.0 / (1.0 + age)
            out[slot, SLOT_HEADER:] = messages[sender]
    return out.reshape(-1)


class Mailbox:
    """Latest message and age per (receiver, sender) for B worlds of N robots.

    Each step: :meth:`tick` ages every held message by one, then
    :meth:`deliver` hands each sent message to every teammate independently
    with probability ``1 - dropout``, starting at age ``U{0..delay}``.
    """

    def __init__(self, batch: int, scenario: Scenario) -> None:
        self.scenario = scenario
        self.n = scenario.n_robots
        self.messages = np.zeros((batch, self.n, self.n, message_size(scenario)), np.float32)
        self.ages = np.full((batch, self.n, self.n), np.inf)
        self._receivers = np.tile(np.arange(self.n), batch)

    def clear(self, worlds: np.ndarray) -> None:
        """Forget everything in ``worlds`` (their episodes restarted)."""
        self.messages[worlds] = 0.0
        self.ages[worlds] = np.inf

    def tick(self) -> None:
        self.ages += 1.0

    def deliver(
        self,
        send: np.ndarray,
        messages: np.ndarray,
        rng: np.random.Generator,
        dropout: float = 0.0,
        delay: int = 0,
    ) -> None:
        """``send`` bool [B, N], ``messages`` [B, N, size] from each sender."""
        b, n = send.shape
        arrives = send[:, None, :] & ~np.eye(n, dtype=bool)[None]
        if dropout > 0.0:
            arrives &= rng.random((b, n, n)) >= dropout
        self.messages = np.where(arrives[..., None], messages[:, None, :, :], self.messages)
        start = rng.integers(0, delay + 1, size=(b, n, n)) if delay > 0 else 0.0
        self.ages = np.where(arrives, start, self.ages)

    def integrated(self) -> np.ndarray:
        """Every robot's ``b_i``: float32 [B, N, integrated_size]."""
        b = self.messages.shape[0]
        flat = integrate(
            self.messages.reshape(b * self.n, self.n, -1),
            self.ages.reshape(b * self.n, self.n),
            self._receivers,
            self.scenario,
        )
        return flat.reshape(b, self.n, -1)
