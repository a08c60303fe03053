"""A planted vulnerability for the worst-case search: greedy, until robot 2 is seen down
during [50, 60], after which every robot stays put for good (the episode is lost).

The policy tells time by decisions: with period 1, phase zero and no jitter, robots decide
at t = 0, 1, 2, ... while up, so the most decisions any robot has made is the time (plus
one). Robot 2 counts as down at a teammate's decision at time t when its own last decision
was more than one period before (it missed one). So it stalls if and only if robot 2 is
down across some decision instant in [50, 60] for longer than a period: any outage of
robot 2 of at least 2 time units overlapping [50, 60] does it, and no other fault does.
"""

from __future__ import annotations

import numpy as np

from policies.baselines import GreedyPolicy
from testbed.world.protocol import Decision
from testbed.world.scenario import Action, Scenario

WATCHED, FROM, TO = 2, 50, 60


class Planted:
    name = "planted"
    communicates = False

    def __init__(self, scenario: Scenario) -> None:
        self.greedy = GreedyPolicy(scenario)
        self.reset()

    def reset(self) -> None:
        self.greedy.reset()
        self.decisions = np.zeros(64, dtype=np.int64)
        self.last_seen = np.zeros(64, dtype=np.int64)
        self.stalled = False

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        i = int(robot[0])
        self.decisions[i] += 1
        now = int(self.decisions.max())  # decisions so far of the robot least delayed
        self.last_seen[i] = now
        t = now - 1
        if i != WATCHED and FROM <= t <= TO and now - self.last_seen[WATCHED] >= 2:
            self.stalled = True
        if self.stalled:
            return Decision(actions=np.full(len(obs), int(Action.STAY), dtype=np.int64))
        return self.greedy.act(obs, robot, integrated, rng)
