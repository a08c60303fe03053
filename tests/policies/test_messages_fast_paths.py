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

from policies.messages import encode_message, integrate, integrate_latest, message_size
from testbed.observe import observe
from testbed.scenario import Scenario
from testbed.state import draw_episode, initial_state
from tests.strategies import scenarios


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
@given(n=st.integers(1, 8), seed=st.integers(0, 2**32 - 1), now=st.floats(0.0, 1e4))
def test_integrate_latest_is_integrate_at_now(n: int, seed: int, now: float) -> None:
    """The runtime's one-call path: ages from send times, then ``integrate``; age totals."""
    rng = np.random.default_rng(seed)
    scenario = Scenario(team={"standard": n})
    latest = rng.random((n, message_size(scenario))).astype(np.float32)
    sent = np.where(rng.random(n) < 0.3, -np.inf, now - rng.exponential(3.0, n))
    receiver = np.array([int(rng.integers(0, n))])
    out, age_sum, known = integrate_latest(latest, sent, now, receiver)
    ages = now - sent
    expected = integrate(latest[None], ages[None], receiver, scenario)
    np.testing.assert_array_equal(out, expected)
    assert known == int(np.isfinite(sent).sum())
    assert age_sum == pytest.approx(float(ages[np.isfinite(ages)].sum()), rel=1e-12, abs=1e-9)
