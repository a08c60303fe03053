"""The compiled memory kernels compute the numpy reference's floats bit for bit, so a
policy acts exactly as it did (and as it was trained) with either."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from policies.memory import Memory
from policies.memory_layout import MEMORY_KINDS
from testbed.world.observe import observation_size
from testbed.world.scenario import Scenario


def _twins(kind: str, scenario: Scenario, rows: int) -> tuple[Memory, Memory]:
    compiled = Memory(kind, scenario, 16, rows)
    reference = Memory(kind, scenario, 16, rows)
    reference.compiled = False
    assert compiled.compiled
    return compiled, reference


def _observations(rng: np.random.Generator, scenario: Scenario, n: int) -> np.ndarray:
    """Observations with boxes in view and own positions on the grid, as the world writes
    them (row, col scaled by G - 1, float32)."""
    g, d = scenario.grid_size, observation_size(scenario)
    obs = np.zeros((n, d), dtype=np.float32)
    window = (2 * scenario.sight_radius + 1) ** 2
    boxes = rng.random((n, window)) < 0.15
    obs[:, :window] = np.where(boxes, rng.choice([1.0, 2.0], size=(n, window)), 0.0)
    obs[:, -3] = rng.integers(0, g, n) / np.float32(g - 1)
    obs[:, -2] = rng.integers(0, g, n) / np.float32(g - 1)
    obs[:, -1] = 1.0
    return obs


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    kind=st.sampled_from(MEMORY_KINDS[1:]),
    grid=st.sampled_from([5, 8, 10, 11]),
    steps=st.integers(1, 120),
    sight=st.sampled_from([None, 0, 1]),  # the standard robots' own sight (None: the window)
)
def test_kernels_equal_the_numpy_reference(
    seed: int, kind: str, grid: int, steps: int, sight: int | None
) -> None:
    rng = np.random.default_rng(seed)
    scenario = Scenario(grid_size=grid).with_(**{"team.standard_sight": sight})
    n = 6
    compiled, reference = _twins(kind, scenario, n)
    rows = np.arange(n)
    for _ in range(steps):
        obs = _observations(rng, scenario, n)
        act = rng.integers(0, 6, n)
        # a random subset of robots acts (as in the runtime, one at a time or several)
        picked = rows[rng.random(n) < 0.6] if rng.random() < 0.5 else rows[:1]
        a = compiled.features(obs[picked], picked)
        b = reference.features(obs[picked], picked)
        np.testing.assert_array_equal(a, b)
        compiled.push(obs[picked], act[picked], picked)
        reference.push(obs[picked], act[picked], picked)
    for name in ("last", "cells", "pos", "clock", "seen", "boxes"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(reference, name))


def test_large_grids_use_the_numpy_path() -> None:
    """Beyond 128 cells numpy sums in another order: the kernel is not used there."""
    assert not Memory("search", Scenario(grid_size=12), 16, 1).compiled
