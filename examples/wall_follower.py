"""A hand-written policy from outside the testbed: lift what is adjacent, chase what is seen,
otherwise follow the walls clockwise.

It shows the two shapes an outside policy can take:

* ``policy(obs) -> action``: a plain function from one robot's observation
  (float32 [D], the layout of ``testbed.world.observe``) to an action in 0..5. A
  campaign references it as ``target = "examples.wall_follower:policy"``; the
  testbed wraps it with ``policies.base.CallablePolicy``.
* ``WallFollower``: a class with the policy protocol (batched ``act``); a
  campaign may name the class (``"examples.wall_follower:WallFollower"``),
  which is built with the scenario.

The function needs nothing but the observation: the sight radius follows
from its length (``D = 3 * S * S + 3``). It keeps no memory and uses no
randomness, so it is deterministic; it can stall when blocked, which is part
of what an evaluation under faults shows.
"""

from __future__ import annotations

import math

import numpy as np

from policies.base import Decision
from testbed.world.scenario import Action, Scenario

#: (row, col) offset of each move, in the order the policy tries them.
MOVES = {Action.UP: (-1, 0), Action.DOWN: (1, 0), Action.LEFT: (0, -1), Action.RIGHT: (0, 1)}


def window_side(obs: np.ndarray) -> int:
    """The side S of the sight window encoded in an observation of length 3 * S * S + 3."""
    side = math.isqrt((len(obs) - 3) // 3)
    if 3 * side * side + 3 != len(obs):
        raise ValueError(f"an observation of length {len(obs)} does not match the layout")
    return side


def policy(obs: np.ndarray) -> int:
    """One robot's action from its own observation only."""
    obs = np.asarray(obs)
    side = window_side(obs)
    r = side // 2
    cells = side * side
    boxes = obs[:cells].reshape(side, side)
    blocked = (obs[cells : 2 * cells] > 0) | (obs[2 * cells : 3 * cells] > 0)
    blocked = blocked.reshape(side, side) | (boxes > 0)

    def free(dr: int, dc: int) -> bool:
        return 0 <= r + dr < side and 0 <= r + dc < side and not blocked[r + dr, r + dc]

    # 1. A box next to me: grip it (heavy boxes wait for a helper).
    for dr, dc in MOVES.values():
        if 0 <= r + dr < side and 0 <= r + dc < side and boxes[r + dr, r + dc] > 0:
            return int(Action.LIFT)
    # 2. The nearest box in sight: step towards it along the longer axis first.
    seen = np.argwhere(boxes > 0)
    if len(seen):
        target = min(seen.tolist(), key=lambda cell: abs(cell[0] - r) + abs(cell[1] - r))
        dr, dc = target[0] - r, target[1] - r
        options = []
        if dr:
            options.append(Action.DOWN if dr > 0 else Action.UP)
        if dc:
            options.append(Action.RIGHT if dc > 0 else Action.LEFT)
        if abs(dc) > abs(dr):
            options.reverse()
        for action in options:
            if free(*MOVES[action]):
                return int(action)
    # 3. Nothing in sight: go clockwise along the walls (to the top wall first).
    row, col = float(obs[-3]), float(obs[-2])
    if row <= 0.0 and col < 1.0:
        preferred = [Action.RIGHT, Action.DOWN]
    elif col >= 1.0 and row < 1.0:
        preferred = [Action.DOWN, Action.LEFT]
    elif row >= 1.0 and col > 0.0:
        preferred = [Action.LEFT, Action.UP]
    elif col <= 0.0:
        preferred = [Action.UP, Action.RIGHT]
    else:
        preferred = [Action.UP, Action.RIGHT, Action.LEFT]
    for action in preferred:
        if free(*MOVES[action]):
            return int(action)
    return int(Action.STAY)


class WallFollower:
    """The same policy with the batched policy protocol (``act(obs [B, D], robot [B], ...)``)."""

    name = "wall_follower"
    communicates = False

    def __init__(self, scenario: Scenario | None = None) -> None:
        self.scenario = scenario

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        return Decision(actions=np.array([policy(o) for o in obs], dtype=np.int64))


#: A ready protocol object: the third shape (``target = "examples.wall_follower:follower"``).
follower = WallFollower()
