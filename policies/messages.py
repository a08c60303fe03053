"""Messages CE-DQN robots broadcast, and how receivers integrate them.

A message is what a robot knows that a teammate cannot see, in absolute
terms so it stays meaningful wherever the receiver is:

* ``[alive, row, col, capacity]`` — the sender's state (rows/cols scaled by
  1/(G-1) as in the observation);
* for each of the first ``boxes_on_grid`` boxes in its window (row-major),
  ``[present, row, col, weight]`` with the box's absolute cell.

That is ``message_size = 4 + 4 * boxes_on_grid`` floats (16 by default).

A receiver keeps the latest message of each teammate and its age in its own
control periods (the communication model of ``testbed.world.comms``, shared by the
trainer and the runtime). ``integrate`` turns that into a fixed-size ``b_i``:
one slot per teammate, in robot-index order skipping the receiver, each
``[present, 1/(1+age), message...]`` (zeros when nothing was ever received).
:class:`MessageFormat` packages both as the communicating protocol's half
(``testbed.world.protocol.Communicating``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from policies.message_layout import (
    BOX_FEATURES,
    SLOT_HEADER,
    STATE_FEATURES,
    integrated_size,
    integrated_width,
    message_size,
    message_width,
    slot_size,
)
from testbed.world.observe import observed_alive
from testbed.world.scenario import Scenario


def slot_index(sender: int | np.ndarray, receiver: int | np.ndarray) -> np.ndarray:
    """Which of the receiver's N-1 teammate slots holds ``sender`` (sender != receiver)."""
    sender, receiver = np.asarray(sender), np.asarray(receiver)
    return sender - (sender > receiver)


def encode_message(obs: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Messages of a batch of robots from their observations: float32 [B, D] -> [B, size]."""
    obs = np.ascontiguousarray(obs, dtype=np.float32)
    m = scenario.boxes_on_grid
    out = np.empty((len(obs), message_width(m)), dtype=np.float32)
    encode_kernel(obs, scenario.sight_radius, scenario.grid_size, m, out)
    return out


def integrate(
    messages: np.ndarray, ages: np.ndarray, receiver: np.ndarray, scenario: Scenario
) -> np.ndarray:
    """``b_i`` from the latest messages [B, N, size] and ages [B, N] (inf: none) -> [B, I]."""
    if len(messages) == 1 and messages.dtype == np.float32 and ages.dtype == np.float64:
        # the runtime's batch of one, at every decision: straight to the compiled row
        b, n, size = messages.shape
        row = np.empty((1, integrated_width(n, size)), dtype=np.float32)
        integrate_row(messages[0], ages[0], int(receiver[0]), row[0])
        return row
    messages = np.ascontiguousarray(messages, dtype=np.float32)
    ages = np.ascontiguousarray(ages, dtype=np.float64)
    receiver = np.ascontiguousarray(receiver, dtype=np.int64)
    b, n, size = messages.shape
    out = np.empty((b, integrated_width(n, size)), dtype=np.float32)
    _integrate_kernel(messages, ages, receiver, out)
    return out


# Compiled by numba (``NUMBA_DISABLE_JIT=1`` runs the same code as Python): the
# runtime calls these at batch 1 every decision, training at B * N rows.
# tests/policies/test_messages_fast_paths.py holds them to a literal reference.


@njit(cache=True)
def encode_kernel(obs: np.ndarray, r: int, g: int, m: int, out: np.ndarray) -> None:
    side = 2 * r + 1
    window = side * side
    scale = max(g - 1, 1)
    d = obs.shape[1]
    for k in range(obs.shape[0]):
        o = obs[k]
        msg = out[k]
        msg[:] = 0.0
        alive = observed_alive(o)
        row, col = o[d - 3], o[d - 2]
        msg[0] = 1.0 if alive else 0.0
        msg[1] = row
        msg[2] = col
        msg[3] = o[d - 1]
        found = 0
        for cell in range(window):  # the first m boxes of the window, row-major
            if found == m:
                break
            if o[cell] > 0.0:
                base = STATE_FEATURES + BOX_FEATURES * found
                msg[base] = 1.0
                msg[base + 1] = row + (cell // side - r) / scale
                msg[base + 2] = col + (cell % side - r) / scale
                msg[base + 3] = o[cell]
                found += 1


@njit(cache=True)
def age_feature(age: float) -> float:
    """What ``b_i`` says of a message's age: ``1 / (1 + age)`` (1 when fresh, -> 0 when old)."""
    return 1.0 / (1.0 + age)


@njit(cache=True)
def integrate_row(messages: np.ndarray, ages: np.ndarray, receiver: int, out: np.ndarray) -> None:
    """One receiver: ``messages`` [N, size], ``ages`` [N] (inf: none) -> ``out`` [I]."""
    n, size = messages.shape
    width = SLOT_HEADER + size
    slot = 0
    for sender in range(n):
        if sender == receiver:
            continue
        base = slot * width
        age = ages[sender]
        if np.isfinite(age):
            out[base] = 1.0
            out[base + 1] = age_feature(age)
            for x in range(size):
                out[base + SLOT_HEADER + x] = messages[sender, x]
        else:
            for x in range(width):
                out[base + x] = 0.0
        slot += 1


@njit(cache=True)
def _integrate_kernel(
    messages: np.ndarray, ages: np.ndarray, receiver: np.ndarray, out: np.ndarray
) -> None:
    for k in range(messages.shape[0]):
        integrate_row(messages[k], ages[k], receiver[k], out[k])


class MessageFormat:
    """CE-DQN's message format as the communicating protocol's half
    (``testbed.world.protocol.Communicating``): any policy that talks this way inherits it."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.message_size = message_size(scenario)
        self.integrated_size = integrated_size(scenario)

    def encode(self, obs: np.ndarray) -> np.ndarray:
        """The message of each robot of a batch: obs [B, D] -> [B, message_size]."""
        return encode_message(obs, self.scenario)

    def integrate(self, messages: np.ndarray, ages: np.ndarray, receiver: np.ndarray) -> np.ndarray:
        """``b_i`` [B, I] from the latest messages [B, N, M] and their ages [B, N]."""
        return integrate(messages, ages, receiver, self.scenario)


def to_receiver_frame(integrated: np.ndarray, obs: np.ndarray, scenario: Scenario) -> np.ndarray:
    """``b_i`` with every cell it reports (each teammate's, each box's) as an offset from
    the receiver's own cell, which its observation gives: integrated [..., I] and obs
    [..., D] -> [..., I]. Rows and columns stay scaled by 1/(G-1); a slot or box that is
    not present stays all zeros, so "nothing heard" reads the same in both frames."""
    integrated = np.asarray(integrated, dtype=np.float32)
    obs = np.asarray(obs, dtype=np.float32)
    if scenario.n_robots == 1:  # no teammates, nothing reported
        return integrated.copy()
    slots = integrated.reshape(*integrated.shape[:-1], scenario.n_robots - 1, -1).copy()
    here = np.stack([obs[..., -3], obs[..., -2]], axis=-1)[..., None, :]  # [..., 1, 2]
    # (flag, row) column pairs: the sender's state, then each box of its message
    flags = [SLOT_HEADER] + [
        SLOT_HEADER + STATE_FEATURES + BOX_FEATURES * k for k in range(scenario.boxes_on_grid)
    ]
    for flag in flags:
        present = (slots[..., flag] > 0.0) & (slots[..., 0] > 0.0)
        cell = slots[..., flag + 1 : flag + 3]
        slots[..., flag + 1 : flag + 3] = np.where(present[..., None], cell - here, cell)
    return slots.reshape(integrated.shape)


@njit(cache=True)
def receiver_frame_row(row: np.ndarray, obs: np.ndarray, slots: int, boxes_on_grid: int) -> None:
    """:func:`to_receiver_frame` of one receiver's ``b_i`` in place: ``row`` [I] holds
    ``slots`` teammate slots of ``boxes_on_grid`` boxes each, ``obs`` [D] is the receiver's
    observation (the compiled acting path; ``tests/policies/test_acting.py`` holds the two
    equal)."""
    if slots == 0:
        return
    width = row.shape[0] // slots
    d = obs.shape[0]
    here_row, here_col = obs[d - 3], obs[d - 2]
    for slot in range(slots):
        base = slot * width
        if not row[base] > 0.0:
            continue
        for k in range(boxes_on_grid + 1):  # the sender's state, then each box
            flag = base + SLOT_HEADER + (0 if k == 0 else STATE_FEATURES + BOX_FEATURES * (k - 1))
            if row[flag] > 0.0:
                row[flag + 1] -= here_row
                row[flag + 2] -= here_col


@dataclass(frozen=True)
class Heard:
    """What a receiver's ``b_i`` says, decoded to cells: each teammate heard from, and the
    boxes their latest messages report (a box reported twice is listed once, at the
    freshest report's weight)."""

    teammates: dict[int, tuple[float, tuple[int, int], float]]  # sender -> (age, cell, capacity)
    boxes: dict[tuple[int, int], float]  # cell -> weight


def decode_integrated(row: np.ndarray, receiver: int, scenario: Scenario) -> Heard:
    """Read one receiver's integrated messages (float32 [integrated_size], as
    :func:`integrate` lays them out) back into teammates and box cells."""
    scale = max(scenario.grid_size - 1, 1)
    width = slot_size(scenario)
    teammates: dict[int, tuple[float, tuple[int, int], float]] = {}
    boxes: dict[tuple[int, int], tuple[float, float]] = {}
    senders = [j for j in range(scenario.n_robots) if j != receiver]
    for slot, sender in enumerate(senders):
        base = slot * width
        if row[base] <= 0.0:
            continue
        age = 1.0 / float(row[base + 1]) - 1.0
        msg = row[base + SLOT_HEADER : base + width]
        if msg[0] > 0.0:  # the sender was alive when it spoke
            cell = (round(float(msg[1]) * scale), round(float(msg[2]) * scale))
            teammates[sender] = (age, cell, float(msg[3]))
        for k in range(scenario.boxes_on_grid):
            box = msg[STATE_FEATURES + BOX_FEATURES * k :][:BOX_FEATURES]
            if box[0] > 0.0:
                cell = (round(float(box[1]) * scale), round(float(box[2]) * scale))
                if cell not in boxes or age < boxes[cell][0]:
                    boxes[cell] = (age, float(box[3]))
    return Heard(teammates, {cell: weight for cell, (_, weight) in boxes.items()})
