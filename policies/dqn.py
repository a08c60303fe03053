"""DQN for the box-lifting team: independent learners or one shared network.

* Independent learners (``shared = False``, the paper's setting): robot ``i``
  has its own Q network, stored as member ``i`` of an :class:`EnsembleMLP`,
  and learns only from its own transitions. Its input is its observation.
* Parameter sharing (``shared = True``): one network for every robot; the
  input is the observation plus a one-hot robot id (capacity is already the
  last observation entry), so robots can still specialise.

The TD update (:func:`td_loss`) is plain DQN with two documented options,
both on by default: Double DQN (the online network picks the next action,
the target network values it) and the Huber loss. Truncation at the horizon
bootstraps; only termination (task done) cuts the return. Acting uses the
numpy forward pass of the same weights.

Memory and evaluation epsilon (``TrainConfig.memory``, ``eval_epsilon``).
The network input is the observation followed by a small policy-side memory
block (``policies.memory``: by default ``"search"``, the previous action
one-hot, a visit count of the current cell, how long ago the robot looked in
each direction and the nearest box it remembers), because a frozen greedy
policy without it falls into move cycles or fixed patrols on this partially
observed grid. The policy keeps that
memory per acting robot (row ``k * N + robot[k]`` of a protocol batch, so
the robot index at batch 1) and forgets it on :meth:`DQNPolicy.reset`; the
training loop builds the same features for the batched worlds and stores
them in replay. ``epsilon`` starts at ``config.eval_epsilon`` (0.05, the
evaluation setting of Mnih et al. 2015); docs/policies.md gives the measurements
behind both defaults.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch.nn import functional as F

from policies.acting import CompiledActing, exploration_draws, layers_of
from policies.base import Decision
from policies.checkpoint_files import q_input_size
from policies.memory import Memory
from policies.memory_layout import memory_rows, memory_size
from policies.nets import EnsembleMLP
from policies.train.config import TrainConfig
from testbed.world.observe import observation_size
from testbed.world.scenario import N_ACTIONS, Scenario


def one_hot_robots(n_robots: int, batch: int) -> np.ndarray:
    """Robot ids as one-hot rows, laid out like the ensemble input: float32 [N, batch, N]."""
    eye = np.eye(n_robots, dtype=np.float32)
    return np.broadcast_to(eye[:, None, :], (n_robots, batch, n_robots))


class DQNPolicy:
    """Greedy (or epsilon-greedy) acting with a trained Q ensemble; never communicates."""

    name = "dqn"
    communicates = False

    def __init__(self, scenario: Scenario, config: TrainConfig, generator: torch.Generator):
        self.scenario, self.config = scenario, config
        self.n_robots = scenario.n_robots
        self.shared = config.shared
        self.obs_size = observation_size(scenario)
        self.mem_size = memory_size(config.memory)
        # exploration when acting through the protocol; 0 = greedy
        self.epsilon = config.eval_epsilon
        self.memory = Memory(config.memory, scenario, config.memory_horizon)
        self.q = EnsembleMLP(
            1 if self.shared else self.n_robots,
            self.input_size(),
            config.hidden,
            N_ACTIONS,
            generator,
        )
        self._compiled: CompiledActing | None = None  # built at the first batch-one act

    def input_size(self) -> int:
        return q_input_size("dqn", self.scenario, self.config)

    def features(
        self,
        obs: np.ndarray,
        integrated: np.ndarray | None = None,
        mem: np.ndarray | None = None,
    ) -> np.ndarray:
        """Network input for a world batch: obs [B, N, D], mem [B, N, M] -> [N, B, F]."""
        x = with_memory(obs, mem, self.mem_size)
        x = np.ascontiguousarray(x.transpose(1, 0, 2), dtype=np.float32)
        if self.shared:
            x = np.concatenate([x, one_hot_robots(self.n_robots, x.shape[1])], axis=-1)
        return x

    def flat_features(
        self, obs: np.ndarray, robot: np.ndarray, mem: np.ndarray | None = None
    ) -> np.ndarray:
        """Network input for a flat batch: obs [B, D], robot [B], mem [B, M] -> [B, F]."""
        x = with_memory(np.asarray(obs, dtype=np.float32), mem, self.mem_size)
        return with_robot_id(x, robot, self.n_robots, self.shared)

    def member(self, robot: np.ndarray) -> np.ndarray:
        return np.zeros_like(robot) if self.shared else robot

    def reset(self, batch_rows: np.ndarray | None = None) -> None:
        """Forget the memory of protocol batch rows ``batch_rows`` (all when None)."""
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
        if CompiledActing.applies(self.memory, obs):
            return self._act_compiled(obs, int(robot[0]), rng)
        rows, mem = self.memory.recall(obs, robot, self.n_robots)
        q = self.q.numpy_forward_members(self.flat_features(obs, robot, mem), self.member(robot))
        actions = explore(q.argmax(axis=-1), self.epsilon, rng)
        self.memory.push(obs, actions, rows)
        return Decision(actions=actions)

    def _act_compiled(
        self, obs: np.ndarray, robot: int, rng: np.random.Generator | None
    ) -> Decision:
        """:meth:`act` at batch one in one compiled call (``policies.acting``)."""
        if self._compiled is None:
            self._compiled = CompiledActing(layers_of(self.q), self.memory)
        return self._compiled.dqn(obs, robot, self.shared, self.epsilon, rng)


def with_memory(obs: np.ndarray, mem: np.ndarray | None, size: int) -> np.ndarray:
    """Observation with the memory block appended (zeros when ``mem`` is None): [..., D + M]."""
    if size == 0:
        return obs
    if mem is None:
        mem = np.zeros((*obs.shape[:-1], size), dtype=np.float32)
    return np.concatenate([obs, mem.astype(np.float32)], axis=-1)


def with_robot_id(x: np.ndarray, robot: np.ndarray, n_robots: int, shared: bool) -> np.ndarray:
    """A shared network's flat input carries the robot's one-hot id: [B, F] -> [B, F + N]."""
    if not shared:
        return x
    return np.concatenate([x, np.eye(n_robots, dtype=np.float32)[robot]], axis=-1)


def explore(greedy: np.ndarray, epsilon: float, rng: np.random.Generator | None) -> np.ndarray:
    """Epsilon-greedy: each entry replaced by a uniform action with probability ``epsilon``."""
    if epsilon <= 0.0:
        return greedy.astype(np.int64)
    if rng is None:
        raise ValueError("epsilon-greedy acting needs an explicit rng")
    if greedy.size == 1:  # the runtime's batch of one: scalar draws, the same stream
        random_one, coin = exploration_draws(epsilon, rng)
        return np.full(greedy.shape, random_one if coin < epsilon else greedy.flat[0], np.int64)
    random = rng.integers(0, N_ACTIONS, size=greedy.shape)
    return np.where(rng.random(greedy.shape) < epsilon, random, greedy).astype(np.int64)


def td_loss(
    q: EnsembleMLP,
    target: EnsembleMLP,
    x: torch.Tensor,
    actions: torch.Tensor,
    rewards: torch.Tensor,
    next_x: torch.Tensor,
    done: torch.Tensor,
    mask: torch.Tensor,
    gamma: float,
    double: bool = True,
    huber: bool = True,
) -> torch.Tensor:
    """Masked mean TD loss; every tensor is laid out [E, B, ...] (E = robots or 1).

    ``done`` is 1 where the episode terminated (no bootstrap); ``mask`` is 0 for
    transitions that must not train (dead robots).
    """
    q_taken = q(x).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    with torch.no_grad():
        next_target = target(next_x)
        if double:
            best = q(next_x).argmax(dim=-1, keepdim=True)
        else:
            best = next_target.argmax(dim=-1, keepdim=True)
        next_value = next_target.gather(-1, best).squeeze(-1)
        y = rewards + gamma * (1.0 - done) * next_value
    per = F.smooth_l1_loss(q_taken, y, reduction="none") if huber else 0.5 * (q_taken - y) ** 2
    return (per * mask).sum() / mask.sum().clamp(min=1.0)


class QLearner:
    """Owns the target network and optimizer of one Q ensemble and runs TD updates."""

    def __init__(self, q: EnsembleMLP, config: TrainConfig) -> None:
        self.q, self.config = q, config
        self.target = copy.deepcopy(q)
        self.target._numpy = None
        self.optimizer = torch.optim.Adam(q.parameters(), lr=config.lr)
        self.updates = 0

    def update(
        self,
        x: torch.Tensor,
        actions: torch.Tensor,
        rewards: torch.Tensor,
        next_x: torch.Tensor,
        done: torch.Tensor,
        mask: torch.Tensor,
    ) -> float:
        """One gradient step; copies the online weights to the target every ``target_update``."""
        c = self.config
        loss = td_loss(
            self.q, self.target, x, actions, rewards, next_x, done, mask, c.gamma, c.double, c.huber
        )
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.q.parameters(), c.grad_clip)
        self.optimizer.step()
        self.updates += 1
        if self.updates % c.target_update == 0:
            self.target.copy_from(self.q)
        return float(loss.detach())
