"""The world: scenario, rulebook, observations and the batched env.

Subpackages hold the layers above it: the runtime, campaigns and the CLI
(``docs/architecture.md``). The names below are imported on first use, so that a
command importing one submodule (the CLI's ``--help``, a worker) does not pay for the
world's compiled kernels.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from testbed.scenario import Action, Scenario, paper_team
    from testbed.world import BatchedWorld, world_seeds

__all__ = ["Action", "BatchedWorld", "Scenario", "paper_team", "world_seeds"]
__version__ = "0.1.0"
_HOME = {
    "Action": "testbed.scenario",
    "Scenario": "testbed.scenario",
    "paper_team": "testbed.scenario",
    "BatchedWorld": "testbed.world",
    "world_seeds": "testbed.world",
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
