"""The named random streams of one run, split from its root seed: one tree for the box
runtime and for a foreign environment (``testbed.foreign``), so every policy and fault
level of a root seed draws the same episode (common random numbers). Light on purpose:
numpy only, so a foreign run does not load the box world to split its seeds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RunSeeds:
    """The named streams of one run: who draws from which."""

    world: np.random.SeedSequence  # the episode's layout and box queue, drawn at reset
    clocks: list[np.random.SeedSequence]  # robot i's phase and clock jitter
    policies: list[np.random.SeedSequence]  # robot i's policy draws (exploration, random walks)
    network: np.random.SeedSequence  # split per directed link by the network
    faults: np.random.SeedSequence  # split per fault, then per targeted robot

    @property
    def reset_seed(self) -> int:
        """A seed for an environment's ``reset`` drawn from the world stream: 32 bits (some
        envs seed a legacy ``RandomState``, which takes no more)."""
        return int(self.world.generate_state(1, dtype=np.uint32)[0])


def run_seeds(seed: int, n_robots: int) -> RunSeeds:
    """The independent streams of one run, split from its root seed.

    ``SeedSequence(seed).spawn(4)`` gives world, robots, network and faults; each
    robot's child splits again into its clock and its policy stream. Spawned
    children depend only on their index, so adding a stream never moves another.
    """
    world, robots, network, faults = np.random.SeedSequence(seed).spawn(4)
    per_robot = [robot.spawn(2) for robot in robots.spawn(n_robots)]
    return RunSeeds(
        world=world,
        clocks=[clock for clock, _ in per_robot],
        policies=[policy for _, policy in per_robot],
        network=network,
        faults=faults,
    )
