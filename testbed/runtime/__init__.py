"""The asynchronous runtime on SimPy: robots on their own clocks, faults on a schedule.

The names below are imported on first use: reading a runtime config (a campaign's
plan, the CLI) does not load the world's compiled kernels.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from testbed.runtime.config import RuntimeConfig
    from testbed.runtime.kernel import Runtime, run_seeds
    from testbed.runtime.record import EpisodeRecord, Trace

__all__ = ["EpisodeRecord", "Runtime", "RuntimeConfig", "Trace", "run_seeds"]
_HOME = {
    "RuntimeConfig": "testbed.runtime.config",
    "Runtime": "testbed.runtime.kernel",
    "run_seeds": "testbed.runtime.kernel",
    "EpisodeRecord": "testbed.runtime.record",
    "Trace": "testbed.runtime.record",
}


def __getattr__(name: str) -> object:
    if name in _HOME:
        return getattr(importlib.import_module(_HOME[name]), name)
    raise AttributeError(f"module 'testbed.runtime' has no attribute {name!r}")
