"""The testbed: the world (scenario, rulebook, observations, the batched env) and the
few calls a researcher needs to evaluate a policy under faults (``testbed.api``).

Subpackages hold the layers above the world: the runtime, campaigns and the CLI
(``docs/architecture.md``). Every name below is imported on first use, so that importing
``testbed`` (or a command importing one submodule: the CLI's ``--help``, a worker)
imports nothing, neither the world's compiled kernels nor the layers above it:
``from testbed import evaluate`` loads ``testbed.api`` then.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from faults.schedule import FaultSchedule
    from testbed.api import (
        PolicyCheckError,
        check_policy,
        evaluate,
        evaluate_episodes,
        fault_schedule,
    )
    from testbed.world.batched import BatchedWorld, world_seeds
    from testbed.world.scenario import Action, Scenario, paper_team

__all__ = [
    "Action",
    "BatchedWorld",
    "FaultSchedule",
    "PolicyCheckError",
    "Scenario",
    "check_policy",
    "evaluate",
    "evaluate_episodes",
    "fault_schedule",
    "paper_team",
    "world_seeds",
]
__version__ = "0.1.0"
_HOME = {
    "Action": "testbed.world.scenario",
    "Scenario": "testbed.world.scenario",
    "paper_team": "testbed.world.scenario",
    "BatchedWorld": "testbed.world.batched",
    "world_seeds": "testbed.world.batched",
    # the public API: resolved on first use, never by importing the package
    "FaultSchedule": "faults.schedule",
    "PolicyCheckError": "testbed.api",
    "check_policy": "testbed.api",
    "evaluate": "testbed.api",
    "evaluate_episodes": "testbed.api",
    "fault_schedule": "testbed.api",
}


def lazy_names(package: str, home: dict[str, str]) -> Callable[[str], object]:
    """A package's module ``__getattr__`` importing each name of ``home`` (name -> the
    module that defines it) on first use, so importing the package costs nothing."""

    def attribute(name: str) -> object:
        if name in home:
            return getattr(importlib.import_module(home[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return attribute


__getattr__ = lazy_names("testbed", _HOME)
