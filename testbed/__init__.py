"""The world and how it runs: scenario, rulebook, observations, batched env, rendering, CLI."""

from testbed.scenario import Action, Scenario, paper_team
from testbed.world import BatchedWorld, world_seeds

__all__ = ["Action", "BatchedWorld", "Scenario", "paper_team", "world_seeds"]
__version__ = "0.1.0"
