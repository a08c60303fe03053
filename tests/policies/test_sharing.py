"""The sharing heuristic: scouts cover the grid, lifters act on what they are told."""

from __future__ import annotations

import numpy as np

from policies.lockstep import lockstep_episodes
from policies.sharing import SharingGreedyPolicy, vantage_points
from testbed.world.presets import PRESETS


def _covered(g: int, points: list[tuple[int, int]], sight: int) -> int:
    seen = np.zeros((g, g), dtype=bool)
    for r, c in points:
        seen[max(r - sight, 0) : r + sight + 1, max(c - sight, 0) : c + sight + 1] = True
    return int(seen.sum())


def test_vantage_points_are_a_greedy_cover() -> None:
    """Each next point adds the most uncovered cells: on the scouts grid the first scout's
    window is whole (49 cells) and the two together see 82 of 100; no second point would
    add more than the one chosen."""
    points = vantage_points(10, [3, 3])
    assert _covered(10, points[:1], 3) == 49
    assert _covered(10, points, 3) == 82
    best_second = max(_covered(10, [points[0], (r, c)], 3) for r in range(10) for c in range(10))
    assert _covered(10, points, 3) == best_second


def test_messages_carry_the_scouts_task() -> None:
    """Lock-step, 40 episodes of the scouts preset, team 3: with a perfect channel the
    heuristic completes most episodes, with every message lost almost none (lifters see
    one cell and only plan on boxes they see or are told of). Fixed seeds; the margins are
    wide (measured about 0.9 and 0.0)."""
    scenario = PRESETS["scouts"].scenario(3)
    policy = SharingGreedyPolicy(scenario)
    talking = lockstep_episodes(policy, scenario, episodes=40, seed=3, message_dropout=0.0)
    silent = lockstep_episodes(policy, scenario, episodes=40, seed=3, message_dropout=1.0)
    assert talking["success"].mean() >= 0.75
    assert silent["success"].mean() <= 0.1
