"""Determinism: same seed, same trajectory; a batch equals its worlds run one by one."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from testbed.world.batched import BatchedWorld, world_seeds
from testbed.world.scenario import Scenario, paper_team


def run(world: BatchedWorld, seed: object, actions: np.ndarray) -> list[tuple[np.ndarray, ...]]:
    obs = world.reset(seed)  # type: ignore[arg-type]
    frames = [(obs,)]
    for a in actions:
        r = world.step(a)
        frames.append((r.obs, r.rewards, r.terminated, r.truncated, world.state.robot_pos.copy()))
    return frames


def digest(frames: list[tuple[np.ndarray, ...]]) -> str:
    h = hashlib.sha256()
    for frame in frames:
        for array in frame:
            h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()


SHORT = paper_team(3, task_size=4, horizon=25)


def random_actions(scenario: Scenario, batch: int, steps: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).choice(
        [0, 1, 2, 3, 4, 5, 5, 5], size=(steps, batch, scenario.n_robots)
    )


def test_same_seed_same_trajectory() -> None:
    actions = random_actions(SHORT, 8, 120, seed=1)
    a = digest(run(BatchedWorld(SHORT, 8), 7, actions))
    b = digest(run(BatchedWorld(SHORT, 8), 7, actions))
    c = digest(run(BatchedWorld(SHORT, 8), 8, actions))
    assert a == b
    assert a != c


@pytest.mark.parametrize("batch", [2, 5])
def test_batch_equals_single_world_runs(batch: int) -> None:
    steps = 120  # several auto-resets at horizon 25
    actions = random_actions(SHORT, batch, steps, seed=2)
    batched = run(BatchedWorld(SHORT, batch), 11, actions)
    for w, world_seed in enumerate(world_seeds(11, batch)):
        single = run(BatchedWorld(SHORT, 1), [world_seed], actions[:, w : w + 1])
        for frame_b, frame_s in zip(batched, single, strict=True):
            for array_b, array_s in zip(frame_b, frame_s, strict=True):
                np.testing.assert_array_equal(array_b[w : w + 1], array_s)


def test_auto_reset_reports_the_finished_episode() -> None:
    world = BatchedWorld(SHORT, 4)
    world.reset(3)
    actions = random_actions(SHORT, 4, 25, seed=3)
    for a in actions[:-1]:
        assert not world.step(a).info["done"].any()
    result = world.step(actions[-1])
    assert result.info["done"].all()
    assert np.all(result.info["t"] == 25)
    np.testing.assert_array_equal(world.state.t, 0)
    assert not np.array_equal(result.obs, result.info["final_obs"])
