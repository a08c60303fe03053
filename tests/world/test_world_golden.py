"""Pinned trajectories: the batched world's every output, hashed, against digests taken
before the world's kernels were restructured for speed.

Stored policies and campaign results depend on the world replaying exactly, so these
digests cover everything a caller can read: observations (after auto-reset and the
finished episodes' final ones), rewards, flags, every info array and the state, over
scenarios with disturbance robots, deaths, held worlds and many auto-resets; and the
runtime's instant (``act``) and single-robot paths. A change of digest means a change
of behaviour (or of numpy's random streams, which numpy keeps stable for ``PCG64``).
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from testbed.world.batched import BatchedWorld
from testbed.world.observe import observe, observe_one
from testbed.world.rules import act, move_one
from testbed.world.scenario import Boxes, Rewards, Scenario, Team, paper_team

SCENARIOS = {
    "team1": paper_team(1, horizon=60),
    "team4-short": paper_team(4, task_size=3, horizon=17),
    "small": Scenario(
        grid_size=4,
        team=Team(standard=3, disturbance=2, disturbance_capacity=0.5),
        boxes=Boxes(on_grid=2, heavy_fraction=0.5),
        task_size=5,
        sight_radius=3,
        rewards=Rewards(failed_lift=0.05),
        horizon=9,
    ),
    "blind": paper_team(2, sight_radius=0, task_size=2, horizon=5),
    "crowded": Scenario(  # 8 of 9 cells taken: lifts succeed, episodes terminate
        grid_size=3,
        team=Team(standard=3, disturbance=2),
        boxes=Boxes(on_grid=3, light_weight=0.5, heavy_weight=1.5),
        task_size=4,
        sight_radius=1,
        horizon=30,
    ),
}


def _update(h: hashlib._Hash, *arrays: np.ndarray) -> None:
    for array in arrays:
        h.update(str(np.asarray(array).dtype).encode())
        h.update(np.ascontiguousarray(array).tobytes())


def batched_digest(scenario: Scenario, batch: int, steps: int, seed: int) -> str:
    """Hash of a run with random actions, occasional deaths and held worlds."""
    rng = np.random.default_rng(seed)
    world = BatchedWorld(scenario, batch)
    h = hashlib.sha256()
    _update(h, world.reset(seed))
    n = scenario.n_robots
    for _ in range(steps):
        if rng.random() < 0.1:
            world.kill(rng.random((batch, n)) < 0.2)
        hold = rng.random(batch) < 0.1 if rng.random() < 0.3 else None
        actions = rng.choice([0, 1, 2, 3, 4, 5, 5, 5], size=(batch, n))
        result = world.step(actions, hold=hold)
        _update(h, result.obs, result.rewards, result.terminated, result.truncated)
        for key in sorted(result.info):
            _update(h, result.info[key])
        for value in world.state.__dict__.values():
            _update(h, value)
        _update(h, world.episode_return, world.observe())
    return h.hexdigest()


def instant_digest(scenario: Scenario, steps: int, seed: int) -> str:
    """Hash of the runtime's paths: ``act`` at an instant, ``move_one`` and ``observe_one``."""
    rng = np.random.default_rng(seed)
    world = BatchedWorld(scenario, 1)
    world.reset(seed)
    state = world.state
    n = scenario.n_robots
    h = hashlib.sha256()
    for _ in range(steps):
        actions = rng.choice([0, 1, 2, 3, 4, 5, 5], size=(1, n))
        state, outcome = act(state, actions, scenario)
        for value in (*state.__dict__.values(), *outcome.__dict__.values()):
            _update(h, value)
        robot = int(rng.integers(n))
        state, blocked = move_one(state, 0, robot, int(rng.integers(5)), scenario)
        _update(h, state.robot_pos, np.array(blocked), observe(state, scenario))
        _update(h, observe_one(state, scenario, 0, robot))
        if int(state.lifted[0]) >= scenario.task_size:
            break
    return h.hexdigest()


BATCHED = {
    ("team1", 1): "eca7dd45b876fe6b",
    ("team1", 37): "322597e8d99a869d",
    ("team4-short", 5): "8a5faf2111984d36",
    ("small", 8): "9e391b40aae88d03",
    ("blind", 3): "8b01b181c6b14a10",
    ("crowded", 6): "79fff86cf3fe3671",
}

INSTANT = {
    "team1": "41b2afb5b25f681e",
    "team4-short": "cb873dd376d1f24f",
    "small": "436e229bd51d4e9d",
    "crowded": "9956502156d0ac54",
}


@pytest.mark.parametrize(("name", "batch"), sorted(BATCHED))
def test_batched_world_replays_the_pinned_trajectory(name: str, batch: int) -> None:
    assert batched_digest(SCENARIOS[name], batch, 130, seed=batch)[:16] == BATCHED[name, batch]


@pytest.mark.parametrize("name", sorted(INSTANT))
def test_runtime_paths_replay_the_pinned_trajectory(name: str) -> None:
    assert instant_digest(SCENARIOS[name], 80, seed=5)[:16] == INSTANT[name]
