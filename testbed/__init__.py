"""The world: scenario, rulebook, observations and the batched env.

Subpackages hold the layers above it: the runtime, campaigns and the CLI
(``docs/architecture.md``).
"""

from testbed.scenario import Action, Scenario, paper_team
from testbed.world import BatchedWorld, world_seeds

__all__ = ["Action", "BatchedWorld", "Scenario", "paper_team", "world_seeds"]
__version__ = "0.1.0"
