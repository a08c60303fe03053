"""What a campaign worker would otherwise load on its first job, loaded once per run.

The forkserver that forks every worker (process pool and local Dask cluster,
:func:`testbed.campaign.runner._worker_context`) imports this module before it
forks anything, so each worker starts with it in memory:

- the policy and training modules, torch among them (a second or more per
  process, since the sources are compiled again where no bytecode is written);
- numba's compiled world kernels, read from numba's on-disk cache on their first
  call, which first imports numba's own registries (1-3 s per process).

Without it every new worker paid this on its first cell, so a pool's first
round of cells ran seconds late on every worker and each new pool (training,
then episodes) paid it again.
"""

from __future__ import annotations

import logging

import policies.baselines
import policies.cedqn
import policies.checkpoint
import policies.train  # noqa: F401  (imported for the workers, see above)
from policies.base import RandomPolicy
from testbed.runtime import Runtime, RuntimeConfig
from testbed.scenario import Scenario


def warm_up() -> None:
    """One short episode of a tiny world with messages on: every world, observation and
    message kernel the runtime calls is loaded from numba's cache."""
    scenario = Scenario(grid_size=4, task_size=2, horizon=8)
    Runtime(scenario, RandomPolicy(), RuntimeConfig(), seed=0).run()


try:
    warm_up()
except Exception as err:  # never stop a campaign: the worker loads lazily instead
    logging.getLogger(__name__).warning("worker warm-up failed (%s); workers load lazily", err)
