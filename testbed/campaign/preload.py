"""What a campaign worker would otherwise load on its first job, loaded once per run.

The forkserver that forks every worker (process pool and local Dask cluster,
:func:`testbed.campaign.executors._worker_context`) imports this module before it
forks anything, so each worker starts with it in memory:

- the policy and training modules, torch among them (a second or more per
  process, since the sources are compiled again where no bytecode is written);
- numba's compiled kernels (world, observation, search memory, messages, the
  learned policies' compiled decisions), read from numba's on-disk cache on
  their first call, which first imports numba's own registries (1-3 s per
  process).

Without it every new worker paid this on its first cell, so a pool's first
round of cells ran seconds late on every worker and each new pool (training,
then episodes) paid it again. Nothing here runs a torch operation: one would
start torch's thread pools in the server, and a process forked from a parent
with OpenMP threads can hang.
"""

from __future__ import annotations

import logging

import numpy as np

from faults.network_config import NetworkConfig
from policies.acting import CompiledActing, message_geometry, zero_layers
from policies.base import Decision
from policies.checkpoint_files import gate_input_size, q_input_size
from policies.memory import Memory
from policies.memory_layout import memory_rows
from policies.messages import MessageFormat, integrated_size, message_size
from policies.train.config import TrainConfig
from testbed.runtime import Runtime, RuntimeConfig
from testbed.world.batched import BatchedWorld
from testbed.world.comms import LatestMessages
from testbed.world.observe import observation_size, observed_alive_batch
from testbed.world.scenario import N_ACTIONS, Scenario

logger = logging.getLogger(__name__)

try:  # the modules behind learned policies, torch among them
    import policies.baselines
    import policies.cedqn
    import policies.checkpoint
    import policies.train.loop  # noqa: F401  (imported for the workers, see above)
except Exception as err:  # never stop the server (a campaign of baselines needs none)
    logger.warning("worker warm-up: %s; workers import the policy modules lazily", err)


class WarmUpMessenger(MessageFormat):
    """Random actions, a message from every live robot at every decision and the learned
    policies' search memory: the numpy and numba path of a communicating cell
    (:class:`policies.cedqn.CEDQNPolicy`'s) without its networks."""

    name = "warm-up"
    communicates = True

    def __init__(self, scenario: Scenario) -> None:
        super().__init__(scenario)
        config = TrainConfig()
        self.n_robots = scenario.n_robots
        self.memory = Memory(config.memory, scenario, config.memory_horizon)

    def reset(self, batch_rows: np.ndarray | None = None) -> None:
        self.memory.reset(memory_rows(batch_rows, self.n_robots))

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        obs = np.asarray(obs, dtype=np.float32)
        robot = np.asarray(robot, dtype=np.int64)
        rows, _ = self.memory.recall(obs, robot, self.n_robots)
        rng = rng if rng is not None else np.random.default_rng(0)
        actions = rng.integers(N_ACTIONS, size=len(obs))
        self.memory.push(obs, actions, rows)
        return Decision(actions=actions, send=observed_alive_batch(obs), message=self.encode(obs))


def warm_up() -> None:
    """A few steps of the batched training world, the trainer's batched message ages and
    integration, and one short runtime episode with messages on: every kernel training
    and evaluation call is loaded from numba's cache."""
    scenario = Scenario(grid_size=4, task_size=2, horizon=8)
    n, batch = scenario.n_robots, 2
    world = BatchedWorld(scenario, batch_size=batch)
    world.reset(0)
    for _ in range(3):
        world.step(np.zeros((batch, n), dtype=np.int64))
    messenger = WarmUpMessenger(scenario)
    latest = LatestMessages(batch, n, messenger.message_size)
    rows = latest.payload.reshape(batch * n, n, messenger.message_size)
    messenger.integrate(rows, latest.ages(0.0).reshape(batch * n, n), np.tile(np.arange(n), batch))
    config = RuntimeConfig(network=NetworkConfig())
    Runtime(scenario, messenger, config, seed=0).run()
    warm_acting(scenario)


def warm_acting(scenario: Scenario) -> None:
    """One compiled DQN and CE-DQN decision (``policies.acting``) of the default layers,
    with zero weights (no network is built: no torch operation runs here)."""
    config = TrainConfig()
    memory = Memory(config.memory, scenario, config.memory_horizon)
    obs = np.zeros((1, observation_size(scenario)), dtype=np.float32)
    rng = np.random.default_rng(0)
    dqn = zero_layers([q_input_size("dqn", scenario, config), *config.hidden, N_ACTIONS])
    CompiledActing(dqn, memory).dqn(obs, 0, config.shared, config.eval_epsilon, rng)
    q = zero_layers([q_input_size("cedqn", scenario, config), *config.hidden, N_ACTIONS])
    gate = zero_layers([gate_input_size(scenario, config), *config.gate_hidden, 1])
    cedqn = CompiledActing(q, memory, gate, message_size(scenario))
    heard = np.zeros((1, integrated_size(scenario)), dtype=np.float32)
    frame, encoding = message_geometry(scenario)
    cedqn.cedqn(obs, 0, heard, config.shared, 0.5, True, frame, encoding, 0.05, rng)


try:
    warm_up()
except Exception as err:  # never stop a campaign: the worker loads lazily instead
    logger.warning("worker warm-up failed (%s); workers load lazily", err)
