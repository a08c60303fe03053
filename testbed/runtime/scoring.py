"""What an episode scores, in continuous time: the batched world's rewards, charged once each.

* Every decision a live robot carries out costs ``rewards.step_cost``: in
  lock-step mode one decision per live robot per tick, exactly the batched
  world's per-step cost (there the rulebook's ``step`` charges it, so the
  return equals the batched world's; a Hypothesis test holds that).
* A lifted box pays ``rewards.lift``, split among its lifters.
* A grip that ends without a lift is one failed lift, charged
  ``rewards.failed_lift`` once, when it ends.
* Each broadcast costs ``rewards.message_cost`` (``testbed.world.rules.message_costs``).
"""

from __future__ import annotations

import numpy as np

from testbed.runtime.record import EpisodeRecord
from testbed.world.rules import Outcome, message_costs
from testbed.world.scenario import Rewards


class Scoring:
    """Charges an episode's events to its record."""

    def __init__(self, record: EpisodeRecord, rewards: Rewards) -> None:
        self.record = record
        self.step_cost = float(rewards.step_cost)
        self.failed_lift_cost = float(rewards.failed_lift)
        self.message_cost = float(message_costs(np.ones(1), rewards)[0])

    def decision(self) -> None:
        """A live robot carried out a decision (continuous time)."""
        self.record.decisions += 1
        self.record.team_return -= self.step_cost

    def lifted(self, shares: float) -> None:
        """Lifters were paid ``shares`` (their summed lift rewards) at one instant."""
        self.record.team_return += shares

    def failed_lift(self) -> None:
        """A grip ended without lifting anything."""
        self.record.failed_lifts += 1
        self.record.team_return -= self.failed_lift_cost

    def collision(self) -> None:
        self.record.collisions += 1

    def message(self) -> None:
        """A broadcast left its sender."""
        self.record.messages_sent += 1
        self.record.team_return -= self.message_cost

    def tick(self, outcome: Outcome, deciders: int) -> None:
        """One lock-step tick resolved by the rulebook's ``step`` (which charges the step
        cost and failed lifts itself)."""
        self.record.decisions += deciders
        self.record.team_return += float(outcome.rewards.sum())
        self.record.collisions += int(outcome.collided.sum())
        self.record.failed_lifts += int(outcome.lift_failed.sum())
