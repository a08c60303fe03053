"""The sizes of CE-DQN's messages and of their integration ``b_i`` (``policies.messages``
holds the format's kernels).

Apart from the kernels so that checkpoint checks, configs and the command line compute
network widths without loading numba.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from testbed.world.scenario import Scenario

STATE_FEATURES = 4  # alive, row, col, capacity
BOX_FEATURES = 4  # present, row, col, weight
SLOT_HEADER = 2  # present, 1 / (1 + age)


def message_size(scenario: Scenario) -> int:
    """Floats in one robot's message."""
    return message_width(scenario.boxes_on_grid)


def integrated_size(scenario: Scenario) -> int:
    """Floats in a receiver's ``b_i``: one slot per teammate."""
    return integrated_width(scenario.n_robots, message_size(scenario))


def message_width(boxes_on_grid: int) -> int:
    """The sender's state, then each of the first ``boxes_on_grid`` boxes it sees."""
    return STATE_FEATURES + BOX_FEATURES * boxes_on_grid


def integrated_width(n_robots: int, width: int) -> int:
    """``b_i``'s floats for ``n_robots`` robots and messages of ``width`` floats."""
    return (n_robots - 1) * (SLOT_HEADER + width)


def slot_size(scenario: Scenario) -> int:
    """Floats in one teammate's slot of ``b_i``: its header and its message."""
    return SLOT_HEADER + message_size(scenario)
