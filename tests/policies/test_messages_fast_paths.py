"""The compiled message encoder and integrator equal a literal reference, at any batch size.

The reference is written straight from the layout in ``policies.messages``'
docstring with plain Python loops; the runtime calls the compiled paths at
batch 1 every decision and training at batch B * N, so both sizes are checked.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policies.messages import (
    decode_integrated,
    encode_message,
    integrate,
    message_size,
    to_receiver_frame,
)
from testbed.world.comms import ages_at
from testbed.world.observe import observe
from testbed.world.scenario import Scenario
from testbed.world.state import draw_episode, initial_state
from tests.support.strategies import scenarios


def reference_message(o: list[float], scenario: Scenario) -> list[float]:
    """``[alive, row, col, capacity]`` then ``[present, row, col, weight]`` per seen box."""
    r, g, m = scenario.sight_radius, scenario.grid_size, scenario.boxes_on_grid
    side, scale = 2 * r + 1, max(g - 1, 1)
    row, col = o[-3], o[-2]
    message = [1.0 if any(x != 0 for x in o) else 0.0, row, col, o[-1]]
    boxes = [(cell, w) for cell, w in enumerate(o[: side * side]) if w > 0][:m]
    for cell, weight in boxes:
        dr, dc = divmod(cell, side)
        message += [1.0, row + (dr - r) / scale, col + (dc - r) / scale, weight]
    return message + [0.0] * (4 * (m - len(boxes)))


def reference_integrated(messages: np.ndarray, ages: np.ndarray, receiver: int) -> list[float]:
    """One ``[present, 1/(1+age), message...]`` slot per teammate, skipping the receiver."""
    out: list[float] = []
    for sender in range(len(ages)):
        if sender == receiver:
            continue
        age = float(ages[sender])
        if math.isfinite(age):
            out += [1.0, 1.0 / (1.0 + age), *messages[sender].tolist()]
        else:
            out += [0.0] * (2 + messages.shape[1])
    return out


@settings(max_examples=80, deadline=None)
@given(scenario=scenarios(), seed=st.integers(0, 2**32 - 1))
def test_message_paths_match_reference(scenario: Scenario, seed: int) -> None:
    rng = np.random.default_rng(seed)
    states = initial_state(scenario, [draw_episode(rng, scenario) for _ in range(3)])
    obs = observe(states, scenario).reshape(-1, observe(states, scenario).shape[-1])
    if len(obs) > 1:
        obs[1] = 0.0  # a dead robot's observation
    batched = encode_message(obs, scenario)
    for k in range(len(obs)):
        expected = np.array(reference_message(obs[k].tolist(), scenario), dtype=np.float32)
        np.testing.assert_array_equal(batched[k], expected)
        np.testing.assert_array_equal(encode_message(obs[k : k + 1], scenario)[0], expected)

    n = scenario.n_robots
    messages = rng.random((4, n, message_size(scenario))).astype(np.float32)
    ages = np.where(rng.random((4, n)) < 0.3, np.inf, rng.exponential(3.0, (4, n)))
    receiver = rng.integers(0, n, size=4)
    together = integrate(messages, ages, receiver, scenario)
    for k in range(4):
        expected = np.array(
            reference_integrated(messages[k], ages[k], int(receiver[k])), dtype=np.float32
        )
        np.testing.assert_array_equal(together[k], expected)
        one = integrate(messages[k : k + 1], ages[k : k + 1], receiver[k : k + 1], scenario)
        np.testing.assert_array_equal(one[0], expected)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 8),
    seed=st.integers(0, 2**32 - 1),
    now=st.floats(0.0, 1e4),
    period=st.sampled_from([0.5, 1.0, 2.0]),
)
def test_runtime_ages_are_the_literal_formula(n: int, seed: int, now: float, period: float) -> None:
    """The runtime's compiled ages (``testbed.world.comms.ages_at``): ``(now - sent) / period``,
    inf where nothing is held, and the sum and count over the receiver's teammates."""
    rng = np.random.default_rng(seed)
    sent = np.where(rng.random(n) < 0.3, -np.inf, now - rng.exponential(3.0, n))
    receiver = int(rng.integers(0, n))
    sent[receiver] = -np.inf if rng.random() < 0.5 else sent[receiver]  # own slot ignored
    out = np.empty(n)
    total, known = ages_at(sent, now, period, receiver, out)
    expected = (now - sent) / period
    np.testing.assert_array_equal(out, expected)
    mates = np.isfinite(sent) & (np.arange(n) != receiver)
    assert known == int(mates.sum())
    assert total == pytest.approx(float(expected[mates].sum()), rel=1e-12, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(scenario=scenarios(), seed=st.integers(0, 2**32 - 1))
def test_receiver_frame_reports_each_cell_as_an_offset(scenario: Scenario, seed: int) -> None:
    """``to_receiver_frame``: every cell a live teammate's message reports (its own, each
    box) reads as that cell minus the receiver's; absent slots and boxes stay zeros, and
    the rest of ``b`` is untouched. Messages come from real observations."""
    rng = np.random.default_rng(seed)
    states = initial_state(scenario, [draw_episode(rng, scenario)])
    obs = observe(states, scenario)[0]  # [N, D]
    n = scenario.n_robots
    if n > 2:
        obs[1] = 0.0  # a dead teammate: its slot says "not alive" and carries no cells
    messages = encode_message(obs, scenario)[None]
    ages = np.where(rng.random((1, n)) < 0.3, np.inf, 1.0)
    receiver = int(rng.integers(0, n))
    b = integrate(messages, ages, np.array([receiver]), scenario)[0]
    moved = to_receiver_frame(b, obs[receiver], scenario)
    here = np.array([obs[receiver, -3], obs[receiver, -2]])
    absolute = decode_integrated(b, receiver, scenario)
    relative = decode_integrated(moved + _shift(b, here, scenario), receiver, scenario)
    assert relative == absolute  # adding the receiver's cell back recovers every report
    changed = np.nonzero(moved != b)[0]
    assert set(changed) <= set(_cell_columns(b, scenario)), "only reported cells move"
    if here.any() and _cell_columns(b, scenario):
        assert len(changed) > 0


def _cell_columns(b: np.ndarray, scenario: Scenario) -> list[int]:
    """Columns of ``b`` that hold a reported row or column (present slot and item)."""
    width = 2 + message_size(scenario)
    out: list[int] = []
    for base in range(0, len(b), width):
        if b[base] <= 0 or b[base + 2] <= 0:  # nothing heard, or the sender was dead
            continue
        flags = [2] + [2 + 4 + 4 * k for k in range(scenario.boxes_on_grid)]
        out += [base + f + d for f in flags if b[base + f] > 0 for d in (1, 2)]
    return out


def _shift(b: np.ndarray, here: np.ndarray, scenario: Scenario) -> np.ndarray:
    """What adds the receiver's cell back to every reported row and column of ``b``."""
    shift = np.zeros_like(b)
    for column in _cell_columns(b, scenario):
        shift[column] = here[int((column % (2 + message_size(scenario))) % 2 == 0)]  # row, col
    return shift
