"""The positive control of the network plumbing and the value-retained estimator.

A relay team: one scout that sees the whole grid and lifts nothing, one lifter that sees
only its own cell. The scout speaks once per episode (the box's cell); the lifter acts
only on what it is told (``SharingGreedyPolicy``: with no box known it walks at random and
never lifts). So an episode succeeds exactly when that one copy arrives: the value of
communication is the whole task, and under Bernoulli loss ``p`` the value retained is
``1 - p`` in expectation. Played in the asynchronous runtime through the network model,
on the same episodes in every arm (common random numbers), and measured with
``reports.stats.value``, this holds the whole path end to end: policy, messaging, network,
scoring, estimator.
"""

from __future__ import annotations

import numpy as np
import pytest

from faults.network import LossModel, NetworkConfig
from policies.base import Decision
from policies.sharing import SharingGreedyPolicy
from reports.stats.value import value_retained
from testbed.runtime import Runtime, RuntimeConfig
from testbed.world.scenario import Scenario

RELAY = Scenario(
    grid_size=5,
    sight_radius=4,  # the scout's window covers the grid from anywhere
    task_size=1,
    horizon=40,
    team={
        "standard": 1,
        "disturbance": 1,
        "standard_capacity": 1.0,
        "disturbance_capacity": 0.1,
        "standard_sight": 0,
    },
    boxes={"light_weight": 1.0, "heavy_weight": 1.0, "heavy_fraction": 0.0, "on_grid": 1},
)
EPISODES = 200


class RelayOncePolicy(SharingGreedyPolicy):
    """Sharing greedy whose scout sends only its first message of the episode, and whose
    lifter never sends: success hangs on exactly one copy."""

    def __init__(self, scenario: Scenario) -> None:
        super().__init__(scenario)
        self.spoken: set[int] = set()

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        decision = super().act(obs, robot, integrated, rng)
        assert decision.send is not None
        send = decision.send.copy()
        for k, i in enumerate(np.asarray(robot)):
            scout = int(i) in self.vantage
            send[k] &= scout and int(i) not in self.spoken
            if send[k]:
                self.spoken.add(int(i))
        return Decision(actions=decision.actions, send=send, message=decision.message)


def _success(loss: float) -> np.ndarray:
    network = NetworkConfig(loss=LossModel(kind="bernoulli", p=loss))
    config = RuntimeConfig(network=network)
    out = []
    for seed in range(EPISODES):
        record = Runtime(RELAY, RelayOncePolicy(RELAY), config, seed=seed).run()
        out.append(float(record.completed))
    return np.array(out)


def test_relay_retains_one_minus_p_of_its_value() -> None:
    """Perfect channel: every episode succeeds; no channel: none does. At p = 0.3 and 0.6
    the share retained is 1 - p: 200 episodes give a binomial standard error of at most
    0.035, and we allow 3 of them (0.1)."""
    perfect, none = _success(0.0), _success(1.0)
    assert perfect.mean() == 1.0
    assert none.mean() == 0.0
    strata = np.zeros(EPISODES)
    for p in (0.3, 0.6):
        r = value_retained(_success(p), perfect, none, strata, seed=0, resamples=500)
        assert r.defined and r.value == pytest.approx(1.0)
        assert r.point == pytest.approx(1.0 - p, abs=0.1)
        assert r.low <= 1.0 - p <= r.high
    gone = value_retained(none, perfect, none, strata, seed=0, resamples=200)
    assert gone.point == 0.0  # at loss 1.0 nothing is retained
