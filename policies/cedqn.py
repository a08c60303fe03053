"""CE-DQN: DQN on ``s + b`` with a learned communication gate ``c = sigmoid(C(s))``.

Behaviour network ``Q(s + b)``: its input is the robot's observation
concatenated with ``b_i``, the integrated latest messages of its teammates
(``policies.messages``). It is trained exactly like DQN (``policies.dqn.QLearner``:
target network, replay, Double DQN, Huber), on transitions recorded with the
``b`` the robot really had, i.e. after message dropout and ageing.

Gate ``C(s)``: one logit per robot from its own observation; the robot
broadcasts ``encode_message(obs)`` when ``sigmoid(C(s)) > threshold``.

Gate objective (value of information against cost). For a sampled world
step, for every sender ``i`` and receiver ``j != i``, we build ``j``'s
integrated input twice: with ``i``'s slot holding ``i``'s current message
as fresh as it can arrive (age 1, one tick after sending; 0 with
``message_model = "legacy"``), and with that slot masked (no message from
``i``). With the online Q network, ``a+`` and ``a-`` are ``j``'s greedy actions in the two
cases, and the message's value to ``j`` is ``Q_j(s_j, b+, a+) - Q_j(s_j, b+,
a-) >= 0``: the return ``j`` gains by acting on the information, valued by
the better-informed estimate; it is zero when the message does not change
``j``'s decision. The label is ``sum_j value_j > message_cost`` (the cost
each sent message pays, charged to the sender's reward), and the gate is
trained with binary cross-entropy on it. So the gate opens exactly where a
message is expected to pay for itself, and its send rate falls as the cost
rises. Labels are recomputed from the current Q at every gate update, so they
follow Q as it learns.

With a memory (``TrainConfig.memory``, see ``policies.dqn``) the Q input
is ``s + memory + b``; the gate still sees only ``s``, and the value-of-
information labels use each receiver's memory as recorded in replay.

During training a robot sends when the gate opens, except that with the
current exploration probability epsilon the send decision is a coin flip,
so Q sees both messages and silences in every situation.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from policies.acting import CompiledActing, layers_of, message_geometry
from policies.base import Decision
from policies.checkpoint_files import gate_input_size, q_input_size
from policies.dqn import DQNPolicy, explore, one_hot_robots, with_memory, with_robot_id
from policies.memory import Memory
from policies.memory_layout import memory_rows, memory_size
from policies.messages import (
    SLOT_HEADER,
    MessageFormat,
    age_feature,
    encode_message,
    slot_index,
    slot_size,
    to_receiver_frame,
)
from policies.nets import EnsembleMLP
from policies.train.config import TrainConfig
from testbed.world.observe import observation_size, observed_alive_batch
from testbed.world.scenario import N_ACTIONS, Scenario


class CEDQNPolicy(MessageFormat):
    """Acting with ``Q(s + b)`` and the gate; ``communicates = True``: it implements
    ``testbed.world.protocol.Communicating`` with the message format of ``policies.messages``."""

    name = "cedqn"
    communicates = True

    def __init__(self, scenario: Scenario, config: TrainConfig, generator: torch.Generator):
        super().__init__(scenario)
        self.config = config
        self.n_robots = scenario.n_robots
        self.shared = config.shared
        self.obs_size = observation_size(scenario)
        self.b_size = self.integrated_size
        self.receiver_frame = config.message_frame == "receiver"
        # the age a message has when its receiver first can use it: one tick after sending
        # in the communication model (testbed.world.comms), 0 in the legacy convention
        # (with clocks out of phase, "async", the mean of the freshest ages, 0 to 1)
        self.fresh_age = {"legacy": 0.0, "async": 0.5}.get(config.message_model, 1.0)
        self.mem_size = memory_size(config.memory)
        self.threshold = config.gate_threshold
        self.epsilon = config.eval_epsilon
        self.memory = Memory(config.memory, scenario, config.memory_horizon)
        members = 1 if self.shared else self.n_robots
        q_in = q_input_size("cedqn", scenario, config)
        self.q = EnsembleMLP(members, q_in, config.hidden, N_ACTIONS, generator)
        gate_in = gate_input_size(scenario, config)
        self.gate = EnsembleMLP(members, gate_in, config.gate_hidden, 1, generator)
        self._compiled: CompiledActing | None = None  # built at the first batch-one act
        self._frame, self._encoding = message_geometry(scenario)

    def heard(self, obs: np.ndarray, integrated: np.ndarray) -> np.ndarray:
        """``b`` as Q reads it (``TrainConfig.message_frame``): as integrated, or with its
        cells relative to the receiver whose observation is ``obs`` (leading dims agree)."""
        if not self.receiver_frame:
            return integrated
        return to_receiver_frame(integrated, obs, self.scenario)

    def _with_id(self, x: np.ndarray) -> np.ndarray:
        if not self.shared:
            return x
        return np.concatenate([x, one_hot_robots(self.n_robots, x.shape[1])], axis=-1)

    def features(
        self,
        obs: np.ndarray,
        integrated: np.ndarray | None = None,
        mem: np.ndarray | None = None,
    ) -> np.ndarray:
        """Q input for a world batch: obs [B, N, D], mem [B, N, M], integrated [B, N, I].

        Returns [N, B, F] with F = D + M + I (+ N robot one-hot when shared).
        """
        if integrated is None:
            integrated = np.zeros((*obs.shape[:2], self.b_size), dtype=np.float32)
        heard = self.heard(obs, integrated)
        x = np.concatenate([with_memory(obs, mem, self.mem_size), heard], axis=-1)
        x = x.transpose(1, 0, 2)
        return self._with_id(np.ascontiguousarray(x, dtype=np.float32))

    def gate_features(self, obs: np.ndarray) -> np.ndarray:
        """Gate input for a world batch: obs [B, N, D] -> [N, B, F_gate]."""
        return self._with_id(np.ascontiguousarray(obs.transpose(1, 0, 2), dtype=np.float32))

    def send_probability(self, obs: np.ndarray) -> np.ndarray:
        """``sigmoid(C(s))`` for a world batch: obs [B, N, D] -> [B, N]."""
        logit = self.gate.numpy_forward(self.gate_features(obs))[..., 0].T
        return 1.0 / (1.0 + np.exp(-logit))

    def _flat(self, x: np.ndarray, robot: np.ndarray) -> np.ndarray:
        return with_robot_id(x, robot, self.n_robots, self.shared)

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
        if integrated is None:
            integrated = np.zeros((len(obs), self.b_size), dtype=np.float32)
        if CompiledActing.applies(self.memory, obs):
            return self._act_compiled(obs, int(robot[0]), integrated, rng)
        member = np.zeros_like(robot) if self.shared else robot
        rows, mem = self.memory.recall(obs, robot, self.n_robots)
        own = with_memory(obs, mem, self.mem_size)
        heard = self.heard(obs, integrated.astype(np.float32))
        x = self._flat(np.concatenate([own, heard], axis=-1), robot)
        q = self.q.numpy_forward_members(x, member)
        logit = self.gate.numpy_forward_members(self._flat(obs, robot), member)[:, 0]
        alive = observed_alive_batch(obs)
        send = (1.0 / (1.0 + np.exp(-logit)) > self.threshold) & alive
        actions = explore(q.argmax(axis=-1), self.epsilon, rng)
        self.memory.push(obs, actions, rows)
        return Decision(
            actions=actions,
            send=send,
            message=encode_message(obs, self.scenario),
        )

    def act_heard(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        messages: np.ndarray,
        ages: np.ndarray,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        """:meth:`act` on the latest messages and their ages (``protocol.Hearing``): at
        batch one the integration is part of the compiled decision."""
        obs = np.asarray(obs, dtype=np.float32)
        if (
            CompiledActing.applies(self.memory, obs)
            and messages.dtype == np.float32
            and ages.dtype == np.float64
        ):
            return self._act_compiled(obs, int(robot[0]), None, rng, (messages, ages))
        receiver = np.asarray(robot, dtype=np.int64)
        return self.act(obs, receiver, self.integrate(messages, ages, receiver), rng)

    def _act_compiled(
        self,
        obs: np.ndarray,
        robot: int,
        integrated: np.ndarray | None,
        rng: np.random.Generator | None,
        heard: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Decision:
        """:meth:`act` at batch one in one compiled call (``policies.acting``); with
        ``heard`` (messages, ages) in place of ``integrated``."""
        if self._compiled is None:
            gate = layers_of(self.gate)
            self._compiled = CompiledActing(layers_of(self.q), self.memory, gate, self.message_size)
        return self._compiled.cedqn(
            obs, robot, integrated, self.shared, self.threshold, self.receiver_frame,
            self._frame, self._encoding, self.epsilon, rng, heard,
        )  # fmt: skip


def initialise_from_dqn(policy: CEDQNPolicy, dqn: DQNPolicy) -> None:
    """Copy a trained DQN's Q network into CE-DQN's ``Q(s + b)`` (``TrainConfig.warm_start``).

    The Q input is ``[s, memory, b]`` (plus the robot one-hot when shared) against DQN's
    ``[s, memory]``: the rows of the first layer that read ``b`` get zero weights and every
    other weight is DQN's, so the copy acts exactly as the DQN until fine-tuning teaches
    it to read messages. The two must agree on everything but ``b``.
    """
    if (dqn.shared, dqn.obs_size, dqn.mem_size, dqn.q.hidden, dqn.q.members) != (
        policy.shared,
        policy.obs_size,
        policy.mem_size,
        policy.q.hidden,
        policy.q.members,
    ):
        raise ValueError("warm start: the DQN's layout (shared, sizes, hidden) differs")
    own = policy.obs_size + policy.mem_size
    with torch.no_grad():
        first = policy.q.weights[0]
        first.zero_()
        first[:, :own] = dqn.q.weights[0][:, :own]
        if policy.shared:  # the robot one-hot block follows b
            first[:, own + policy.b_size :] = dqn.q.weights[0][:, own:]
        for mine, theirs in zip(policy.q.biases, dqn.q.biases, strict=True):
            mine.copy_(theirs)
        for mine, theirs in zip(list(policy.q.weights)[1:], list(dqn.q.weights)[1:], strict=True):
            mine.copy_(theirs)


def message_values(
    policy: CEDQNPolicy,
    obs: np.ndarray,
    integrated: np.ndarray,
    mem: np.ndarray | None = None,
) -> np.ndarray:
    """Value of each robot's current message to its receivers (module docstring): [B, N].

    ``obs`` [B, N, D], ``integrated`` [B, N, I] and (with a memory) ``mem``
    [B, N, M] are one world step per row.
    """
    b, n, _ = obs.shape
    size = slot_size(policy.scenario)
    msg = encode_message(obs.reshape(b * n, -1), policy.scenario).reshape(b, n, -1)
    # [receiver, sender, B, I]: receiver j's b, once per candidate sender i
    with_b = np.repeat(integrated.transpose(1, 0, 2)[:, None], n, axis=1).copy()
    without_b = with_b.copy()
    for j in range(n):
        for i in range(n):
            if i == j:
                continue
            s = int(slot_index(i, j)) * size
            with_b[j, i, :, s] = 1.0
            with_b[j, i, :, s + 1] = age_feature(policy.fresh_age)
            with_b[j, i, :, s + SLOT_HEADER : s + size] = msg[:, i]
            without_b[j, i, :, s : s + size] = 0.0
    own_x = with_memory(obs, mem, policy.mem_size).transpose(1, 0, 2)
    own = np.broadcast_to(own_x[:, None], (n, n, b, own_x.shape[-1]))

    receivers = np.broadcast_to(obs.transpose(1, 0, 2)[:, None], (n, n, b, obs.shape[-1]))

    def q_of(bb: np.ndarray) -> np.ndarray:
        x = np.concatenate([own, policy.heard(receivers, bb)], axis=-1).reshape(n, n * b, -1)
        if policy.shared:
            x = np.concatenate([x, one_hot_robots(n, n * b)], axis=-1)
        return policy.q.numpy_forward(x).reshape(n, n, b, N_ACTIONS)

    q_with, q_without = q_of(with_b), q_of(without_b)
    a_with = q_with.argmax(axis=-1)[..., None]
    a_without = q_without.argmax(axis=-1)[..., None]
    gain = (np.take_along_axis(q_with, a_with, -1) - np.take_along_axis(q_with, a_without, -1))[
        ..., 0
    ]
    gain[np.arange(n), np.arange(n)] = 0.0  # nobody messages itself
    receiver_alive = observed_alive_batch(obs).T  # [N, B]
    gain *= receiver_alive[:, None, :]
    return gain.sum(axis=0).T  # sum over receivers -> [B, N] per sender


class GateLearner:
    """Trains the gate by binary cross-entropy on value-of-information labels."""

    def __init__(self, policy: CEDQNPolicy, config: TrainConfig, message_cost: float) -> None:
        self.policy, self.config, self.cost = policy, config, message_cost
        self.optimizer = torch.optim.Adam(policy.gate.parameters(), lr=config.gate_lr)

    def labels(
        self, obs: np.ndarray, integrated: np.ndarray, mem: np.ndarray | None = None
    ) -> np.ndarray:
        """1 where a robot's message is worth more than its cost: float32 [B, N]."""
        values = message_values(self.policy, obs, integrated, mem)
        return (values > self.cost).astype(np.float32)

    def update(
        self,
        obs: np.ndarray,
        integrated: np.ndarray,
        alive: np.ndarray,
        mem: np.ndarray | None = None,
    ) -> float:
        """One BCE step on rows ``obs`` [B, N, D], ``integrated`` [B, N, I], ``alive`` [B, N]."""
        target = torch.from_numpy(self.labels(obs, integrated, mem).T.copy())
        x = torch.from_numpy(self.policy.gate_features(obs))
        logit = self.policy.gate(x)[..., 0]
        mask = torch.from_numpy(alive.T.astype(np.float32))
        per = F.binary_cross_entropy_with_logits(logit, target, reduction="none")
        loss = (per * mask).sum() / mask.sum().clamp(min=1.0)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return float(loss.detach())
