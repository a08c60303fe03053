"""Messages in training: the trainer's mailbox, and CE-DQN's side of the loop as a hook.

The loop asks its message hook four things each step: what robots hear (``heard``, the
integrated messages the Q input reads), who sends (``decide``), what arrives after the
step (``exchange``), and, after the TD updates, one gate update (``learn``); and it
tells the hook which worlds start a new episode (``new_episodes``). :class:`NoMessages`
is DQN's hook, which hears and sends nothing; :class:`Messages` is CE-DQN's.
"""

from __future__ import annotations

import numpy as np

from policies.cedqn import CEDQNPolicy, GateLearner
from policies.replay_buffer import ReplayBuffer
from policies.train.config import TrainConfig
from policies.train.faults import EpisodeFaults, NoFaults
from testbed.world.comms import DelayDraw, IidChannel, Mailbox


def training_mailbox(
    config: TrainConfig,
    batch: int,
    n_robots: int,
    message_size: int,
    rng: np.random.Generator,
    faults: EpisodeFaults | None = None,
) -> Mailbox:
    """The trainer's mailbox: the shared communication model on an independent channel.

    By default a copy sent at tick ``k`` is lost with ``message_dropout`` and otherwise
    arrives at ``k + 1 + U{0..message_delay}``; with ``config.network`` the channel draws
    that network's long-run loss rate and its delay law (in periods of
    ``network_period``) instead; with ``faults`` (training under faults) each world's
    episode loss and delay levels.
    """
    delay: DelayDraw | None = None
    network, period, extra = config.network, config.network_period, config.message_delay

    def network_delay(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        assert network is not None
        return network.delay.draw(rng, shape) / period

    def late(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return 1.0 + rng.integers(0, extra + 1, size=shape)

    loss: float | np.ndarray
    if faults is not None:
        loss, delay = faults.levels["message_loss"], faults.message_delay
    elif network is not None:
        loss, delay = network.loss.stationary_loss(), network_delay
    else:
        loss, delay = config.message_dropout, (late if extra else None)

    channel = IidChannel(batch, n_robots, message_size, rng, loss=loss, delay=delay)
    offset = -1.0 if config.message_model == "legacy" else 0.0
    phases = rng.spawn(1)[0] if config.message_model == "async" else None
    return Mailbox(batch, n_robots, message_size, channel, age_offset=offset, phase_rng=phases)


class NoMessages:
    """A policy without messages (DQN): it hears nothing, sends nothing, learns no gate."""

    heard: np.ndarray | None = None  # [B, N, I] integrated messages, or None

    def decide(
        self, obs: np.ndarray, alive: np.ndarray, eps: float, rng: np.random.Generator
    ) -> np.ndarray:
        """Who sends this step: bool [B, N]."""
        return np.zeros(alive.shape, dtype=bool)

    def exchange(self, obs: np.ndarray, send: np.ndarray) -> np.ndarray | None:
        """Send this step's messages, deliver what is due: what robots hear next."""
        return None

    def new_episodes(self, finished: np.ndarray) -> None:
        """Worlds ``finished`` start a new episode: their robots hold nothing."""

    def learn(self, buffer: ReplayBuffer, rng: np.random.Generator) -> None:
        """One update of what decides sending, on rows drawn from ``buffer``."""


class Messages(NoMessages):
    """CE-DQN's messages: its gate decides (epsilon-greedy, a fair coin when exploring),
    its encoder speaks, the mailbox carries copies under the training channel, and its
    gate learns from replay by value-of-information labels."""

    def __init__(
        self,
        policy: CEDQNPolicy,
        config: TrainConfig,
        worlds: int,
        message_cost: float,
        rng: np.random.Generator,
        faults: EpisodeFaults | NoFaults,
    ) -> None:
        self.policy, self.batch = policy, config.gate_batch
        self.gate = GateLearner(policy, config, message_cost)
        self.worlds, self.n = worlds, policy.n_robots
        episode_faults = faults if isinstance(faults, EpisodeFaults) else None
        size = policy.message_size
        self.mailbox = training_mailbox(config, worlds, self.n, size, rng, episode_faults)
        self.heard = self.mailbox.integrated(policy)

    def decide(
        self, obs: np.ndarray, alive: np.ndarray, eps: float, rng: np.random.Generator
    ) -> np.ndarray:
        send = self.policy.send_probability(obs) > self.policy.threshold
        coin = rng.random(alive.shape) < eps
        return np.where(coin, rng.random(alive.shape) < 0.5, send) & alive

    def exchange(self, obs: np.ndarray, send: np.ndarray) -> np.ndarray:
        rows = self.worlds * self.n
        message = self.policy.encode(obs.reshape(rows, -1)).reshape(self.worlds, self.n, -1)
        self.mailbox.send(send, message)
        self.mailbox.deliver()
        return self.mailbox.integrated(self.policy)

    def new_episodes(self, finished: np.ndarray) -> None:
        self.mailbox.clear(finished)
        self.heard = self.mailbox.integrated(self.policy)

    def learn(self, buffer: ReplayBuffer, rng: np.random.Generator) -> None:
        rows = buffer.sample(self.batch, rng)
        self.gate.update(rows["obs"], rows["b"], rows["alive"], rows.get("mem"))
