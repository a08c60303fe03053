"""The asynchronous runtime on SimPy: robots on their own clocks, faults on a schedule."""

from testbed.runtime.config import RuntimeConfig
from testbed.runtime.kernel import Runtime, run_seeds
from testbed.runtime.record import EpisodeRecord, Trace

__all__ = ["EpisodeRecord", "Runtime", "RuntimeConfig", "Trace", "run_seeds"]
