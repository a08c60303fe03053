"""Compiled acting at batch one: a learned policy's whole decision in one numba call.

Why: the asynchronous runtime asks a policy for one robot's action at a time, and at
batch one the cost of a decision is Python and numpy dispatch (building the input, three
small matmuls and their adds, the argmax, exploration, the memory update), not
arithmetic. Here the memory block, the member's forward pass, CE-DQN's gate and message,
the argmax and the epsilon-greedy choice are one compiled function over the policy's
arrays; torch stays the training engine and the weights are the same arrays (numpy views
of the torch parameters, so a loaded checkpoint or a training step is seen at once).

The floats are the reference's: each layer is ``np.dot`` (numba calls the BLAS the numpy
path calls), then the bias add and ReLU in float32, so the Q-values, the greedy action
(the first maximum, as ``argmax``) and the memory are those of ``EnsembleMLP``'s numpy
forward and ``policies.memory``; exploration takes the same two draws from the robot's
stream as ``policies.dqn.explore`` (a uniform action, then the coin), whatever the greedy
action. ``tests/policies/test_acting.py`` holds the compiled decisions to the numpy path
and to torch over long hashed runs of every zoo entry.

Used where the memory's kernels apply (``Memory.compiled``) and the batch has one row;
other batches take the numpy path.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from policies.checkpoint_files import layer_shapes
from policies.memory import Memory
from policies.memory_kernels import features_kernel, push_kernel
from policies.memory_layout import STALE_CAP
from policies.messages import (
    encode_kernel,
    integrate_row,
    integrated_width,
    receiver_frame_row,
)
from policies.nets import EnsembleMLP
from testbed.world.observe import observed_alive
from testbed.world.protocol import Decision
from testbed.world.scenario import N_ACTIONS, Scenario

Layers = tuple[np.ndarray, ...]


@njit(cache=True)
def forward_member(x: np.ndarray, weights: Layers, biases: Layers, member: int) -> np.ndarray:
    """``x`` [in] through member ``member`` of an ensemble (weights [E, in, out], biases
    [E, 1, out] per layer, ReLU between): float32 [out], the floats of the numpy forward."""
    h = x
    last = len(weights) - 1
    for layer in range(len(weights)):
        h = np.dot(h, weights[layer][member]) + biases[layer][member, 0]
        if layer < last:
            h = np.maximum(h, np.float32(0.0))
    return h


@njit(cache=True)
def _choose(q: np.ndarray, epsilon: float, random_action: int, coin: float) -> int:
    """The greedy action (first maximum), replaced by ``random_action`` when the coin
    falls under ``epsilon`` (``policies.dqn.explore`` at batch one)."""
    greedy = int(np.argmax(q))
    if epsilon > 0.0 and coin < epsilon:
        return random_action
    return greedy


# The memory's state arrays (last, cells, pos, clock, seen, boxes: ``Memory``'s) and its
# fixed tables (grid, window offsets dr and dc, sights, visits, search, heavy weight).
MemoryState = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
MemoryTables = tuple[int, np.ndarray, np.ndarray, np.ndarray, bool, bool, np.float32]


@njit(cache=True)
def _remember(
    obs: np.ndarray, row: np.ndarray, out: np.ndarray, state: MemoryState, tables: MemoryTables
) -> None:
    """The memory block of ``row`` observing ``obs`` [1, D] into ``out`` [1, M]."""
    last, cells, _, clock, seen, boxes = state
    grid, dr, dc, sight, visits, search, heavy = tables
    out[:] = 0.0
    features_kernel(
        out, obs, row, last, cells, clock, seen, boxes, grid, dr, dc, sight, N_ACTIONS, visits,
        search, STALE_CAP, heavy,
    )  # fmt: skip


@njit(cache=True)
def _push(
    obs: np.ndarray, action: np.ndarray, row: np.ndarray, state: MemoryState, tables: MemoryTables
) -> None:
    """The memory update of ``row`` that chose ``action`` observing ``obs``."""
    last, cells, pos, clock, seen, boxes = state
    grid, dr, dc, sight, visits, search, _ = tables
    push_kernel(
        obs, action, row, last, cells, pos, clock, seen, boxes, grid, dr, dc, sight, visits, search
    )


@njit(cache=True)
def dqn_decide(
    obs: np.ndarray,
    row: np.ndarray,
    action: np.ndarray,
    mem: np.ndarray,
    x: np.ndarray,
    weights: Layers,
    biases: Layers,
    member: int,
    one_hot: int,
    epsilon: float,
    random_action: int,
    coin: float,
    state: MemoryState,
    tables: MemoryTables,
) -> int:
    """One DQN decision for memory row ``row[0]`` observing ``obs`` [1, D]: the input
    ``[obs, memory, (robot one-hot: entry one_hot is 1 when one_hot >= 0)]`` in ``x``,
    the Q-values, the epsilon-greedy action (also written to ``action[0]``), and the
    memory update."""
    d, m = obs.shape[1], mem.shape[1]
    _remember(obs, row, mem, state, tables)
    x[:] = 0.0
    x[:d] = obs[0]
    x[d : d + m] = mem[0]
    if one_hot >= 0:
        x[d + m + one_hot] = 1.0
    q = forward_member(x, weights, biases, member)
    action[0] = _choose(q, epsilon, random_action, coin)
    _push(obs, action, row, state, tables)
    return action[0]


@njit(cache=True)
def cedqn_decide(
    obs: np.ndarray,
    messages: np.ndarray,
    ages: np.ndarray,
    receiver: int,
    integrate: bool,
    heard: np.ndarray,
    row: np.ndarray,
    action: np.ndarray,
    mem: np.ndarray,
    x: np.ndarray,
    gate_x: np.ndarray,
    weights: Layers,
    biases: Layers,
    gate_weights: Layers,
    gate_biases: Layers,
    member: int,
    one_hot: int,
    threshold: float,
    receiver_frame: bool,
    message: np.ndarray,
    encoding: tuple[int, int, int],
    epsilon: float,
    random_action: int,
    coin: float,
    state: MemoryState,
    tables: MemoryTables,
    frame: tuple[int, int],
) -> bool:
    """One CE-DQN decision: as :func:`dqn_decide` on ``[obs, memory, b, (one-hot)]``, with
    ``b`` = ``heard`` [1, I] (read in the receiver's frame when ``receiver_frame``: ``frame`` is
    (slots, boxes per message) of ``policies.messages.receiver_frame_row``),
    the gate on ``[obs, (one-hot)]``, and the robot's message into ``message`` [1, size]
    (``encoding`` = sight radius, grid size, boxes per message): returns whether it sends.
    With ``integrate``, ``b`` is first integrated into ``heard`` from the latest
    ``messages`` [1, N, size] and their ``ages`` [1, N] that robot ``receiver`` holds, by
    the message format's own row kernel (``policies.messages.integrate_row``)."""
    if integrate:
        integrate_row(messages[0], ages[0], receiver, heard[0])
    d, m, b = obs.shape[1], mem.shape[1], heard.shape[1]
    _remember(obs, row, mem, state, tables)
    x[:] = 0.0
    x[:d] = obs[0]
    x[d : d + m] = mem[0]
    x[d + m : d + m + b] = heard[0]
    if receiver_frame:
        receiver_frame_row(x[d + m : d + m + b], obs[0], frame[0], frame[1])
    gate_x[:] = 0.0
    gate_x[:d] = obs[0]
    if one_hot >= 0:
        x[d + m + b + one_hot] = 1.0
        gate_x[d + one_hot] = 1.0
    q = forward_member(x, weights, biases, member)
    logit = forward_member(gate_x, gate_weights, gate_biases, member)[0]
    one = np.float32(1.0)
    send = one / (one + np.exp(-logit)) > threshold and observed_alive(obs[0])
    action[0] = _choose(q, epsilon, random_action, coin)
    _push(obs, action, row, state, tables)
    encode_kernel(obs, encoding[0], encoding[1], encoding[2], message)
    return send


class CompiledActing:
    """One policy's compiled decisions: the arrays they read (its layers' weights, for a
    trained policy views of the torch parameters; the memory's fixed tables) and the
    per-call buffers, and the one call each kind of decision makes."""

    def __init__(
        self,
        q: tuple[Layers, Layers],
        memory: Memory,
        gate: tuple[Layers, Layers] | None = None,
        message_size: int = 0,
    ) -> None:
        self.weights, self.biases = q
        self.gate_weights, self.gate_biases = gate if gate is not None else q
        self.memory = memory
        self.tables: MemoryTables = (
            memory.grid,
            memory._dr,
            memory._dc,
            memory.sight,
            memory.visits,
            memory.search,
            np.float32(memory.heavy),
        )
        self.x = np.zeros(self.weights[0].shape[1], dtype=np.float32)
        self.gate_x = np.zeros(self.gate_weights[0].shape[1], dtype=np.float32)
        self.mem = np.zeros((1, memory.size), dtype=np.float32)
        self.message = np.zeros((1, message_size), dtype=np.float32)
        # CE-DQN's b when it integrates in the decision (sized at first use); placeholders
        # for the messages when b is given
        self.heard: np.ndarray | None = None
        self._no_messages = np.zeros((1, 1, 1), dtype=np.float32)
        self._no_ages = np.zeros((1, 1))
        self.row = np.zeros(1, dtype=np.int64)
        self.action = np.zeros(1, dtype=np.int64)

    @staticmethod
    def applies(memory: Memory, obs: np.ndarray) -> bool:
        """Whether a protocol batch ``obs`` takes the compiled path: one row, float32, and a
        memory whose kernels apply (``Memory.compiled``, a memory at all)."""
        return (
            obs.shape[0] == 1
            and obs.dtype == np.float32
            and memory.compiled
            and memory.size > 0
            and obs.flags.c_contiguous
        )

    def dqn(
        self,
        obs: np.ndarray,
        robot: int,
        shared: bool,
        epsilon: float,
        rng: np.random.Generator | None,
    ) -> Decision:
        """DQN's decision for ``robot`` observing ``obs`` [1, D] (``DQNPolicy.act``)."""
        mem = self.memory
        mem.ensure(robot + 1)  # batch row 0 acting for ``robot``: memory row ``robot``
        self.row[0] = robot
        random_action, coin = exploration_draws(epsilon, rng)
        dqn_decide(
            obs, self.row, self.action, self.mem, self.x, self.weights, self.biases,
            0 if shared else robot, robot if shared else -1, epsilon, random_action, coin,
            (mem.last, mem.cells, mem.pos, mem.clock, mem.seen, mem.boxes), self.tables,
        )  # fmt: skip
        return Decision(actions=self.action.copy())

    def cedqn(
        self,
        obs: np.ndarray,
        robot: int,
        integrated: np.ndarray | None,
        shared: bool,
        threshold: float,
        receiver_frame: bool,
        frame: tuple[int, int],
        encoding: tuple[int, int, int],
        epsilon: float,
        rng: np.random.Generator | None,
        heard: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Decision:
        """CE-DQN's decision for ``robot`` observing ``obs`` [1, D] having heard
        ``integrated`` [1, I] (``CEDQNPolicy.act``): the action, the gate and the message.
        With ``heard`` (the latest messages [1, N, size] float32 and their ages [1, N]
        float64, ``CEDQNPolicy.act_heard``), ``b`` is integrated in the same call and
        ``integrated`` is not read."""
        mem = self.memory
        mem.ensure(robot + 1)
        self.row[0] = robot
        random_action, coin = exploration_draws(epsilon, rng)
        if heard is not None:
            messages, ages = heard
            if self.heard is None:
                self.heard = np.zeros((1, integrated_width(*messages.shape[1:])), np.float32)
            b = self.heard
        else:
            assert integrated is not None
            messages, ages = self._no_messages, self._no_ages
            b = integrated if integrated.dtype == np.float32 else integrated.astype(np.float32)
        send = cedqn_decide(
            obs, messages, ages, robot, heard is not None, b, self.row, self.action, self.mem,
            self.x, self.gate_x,
            self.weights, self.biases, self.gate_weights, self.gate_biases,
            0 if shared else robot, robot if shared else -1, float(threshold), receiver_frame,
            self.message, encoding, epsilon, random_action, coin,
            (mem.last, mem.cells, mem.pos, mem.clock, mem.seen, mem.boxes), self.tables, frame,
        )  # fmt: skip
        return Decision(
            actions=self.action.copy(), send=np.array([send]), message=self.message.copy()
        )


def message_geometry(scenario: Scenario) -> tuple[tuple[int, int], tuple[int, int, int]]:
    """What :meth:`CompiledActing.cedqn` needs of the scenario's messages: ``frame``
    (teammate slots of ``b``, boxes per message) and ``encoding`` (sight radius, grid
    size, boxes per message)."""
    boxes = scenario.boxes_on_grid
    return (scenario.n_robots - 1, boxes), (scenario.sight_radius, scenario.grid_size, boxes)


def layers_of(net: EnsembleMLP) -> tuple[Layers, Layers]:
    """A network's weights and biases per layer, as numpy views of its torch parameters."""
    params = net.numpy_params()
    return tuple(w for w, _ in params), tuple(b for _, b in params)


def zero_layers(sizes: Sequence[int], members: int = 1) -> tuple[Layers, Layers]:
    """All-zero layers ``sizes[0] -> ... -> sizes[-1]`` laid out as :func:`layers_of`'s
    (for loading the kernels without a network: the workers' warm-up)."""
    shapes = layer_shapes(members, list(sizes))
    weights = tuple(np.zeros(weight, dtype=np.float32) for weight, _ in shapes)
    return weights, tuple(np.zeros(bias, dtype=np.float32) for _, bias in shapes)


def exploration_draws(epsilon: float, rng: np.random.Generator | None) -> tuple[int, float]:
    """The two draws of ``policies.dqn.explore`` at batch one (none when greedy)."""
    if epsilon <= 0.0:
        return 0, 1.0
    if rng is None:
        raise ValueError("epsilon-greedy acting needs an explicit rng")
    return int(rng.integers(0, N_ACTIONS)), float(rng.random())
