"""The asynchronous runtime on SimPy: robots on their own clocks, faults on a schedule.

The names below are imported on first use: reading a runtime config (a campaign's
plan, the CLI) does not load the world's compiled kernels.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from testbed import lazy_names

if TYPE_CHECKING:
    from testbed.runtime.config import RuntimeConfig
    from testbed.runtime.kernel import Runtime
    from testbed.runtime.record import EpisodeRecord, Trace
    from testbed.runtime.seeds import run_seeds

__all__ = ["EpisodeRecord", "Runtime", "RuntimeConfig", "Trace", "run_seeds"]
_HOME = {
    "RuntimeConfig": "testbed.runtime.config",
    "Runtime": "testbed.runtime.kernel",
    "run_seeds": "testbed.runtime.seeds",
    "EpisodeRecord": "testbed.runtime.record",
    "Trace": "testbed.runtime.record",
}


__getattr__ = lazy_names("testbed.runtime", _HOME)
