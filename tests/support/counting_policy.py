"""A greedy-like scripted policy that counts its constructions, for the executor tests.

Campaigns build a fresh policy for every episode, so the lines appended to the file named
by ``TESTBED_COUNT_FILE`` (when set) count the episodes actually computed, on whichever
process computed them: a cell recomputed after a worker loss shows up as extra lines.
"""

from __future__ import annotations

import os

import numpy as np

from testbed.world.protocol import Decision
from testbed.world.scenario import Scenario


class Counting:
    def __init__(self, scenario: Scenario) -> None:
        path = os.environ.get("TESTBED_COUNT_FILE")
        if path:
            with open(path, "a") as handle:
                handle.write(f"{os.getpid()}\n")

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        assert rng is not None
        return Decision(actions=rng.integers(0, 6, size=len(obs)))
