"""A policy's episodes on the batched world in lock-step: the quick check a trainer makes.

Every robot decides at every tick through the policy protocol's ``act`` (batched over
robots and worlds), the worlds step together, and a communicating policy's messages
travel an independent channel (``testbed.world.comms``: lost with ``message_dropout``,
otherwise read at the next tick). The asynchronous runtime (``testbed.runtime``) is
where campaigns play; this is the learning benches' evaluation (``bench/learning.py``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from policies.cedqn import CEDQNPolicy
from policies.dqn import DQNPolicy
from testbed.world.batched import BatchedWorld
from testbed.world.comms import IidChannel, Mailbox
from testbed.world.protocol import Policy, communicating
from testbed.world.rules import message_costs
from testbed.world.scenario import Scenario


def lockstep_episodes(
    policy: Policy,
    scenario: Scenario,
    episodes: int = 100,
    seed: int = 0,
    n_worlds: int | None = None,
    message_dropout: float = 0.0,
) -> pd.DataFrame:
    """Run ``episodes`` full episodes through the protocol's ``act``; one row per episode.

    Worlds are batched; each finished world is replaced until ``episodes``
    have ended. Communicating policies get a ``testbed.world.comms.Mailbox`` whose
    copies are lost with ``message_dropout`` and otherwise arrive at the next
    tick. Columns: success, completion_time (NaN when censored), length,
    return, messages_per_step.
    """
    worlds = min(episodes, n_worlds or 50)
    n = scenario.n_robots
    world_seed, act_seed, message_seed = np.random.SeedSequence(seed).spawn(3)
    rng = np.random.default_rng(act_seed)
    world = BatchedWorld(scenario, worlds)
    obs = world.reset(world_seed.spawn(worlds))
    robots = np.tile(np.arange(n), worlds)
    talker = communicating(policy)
    mailbox = None
    if talker is not None:
        channel_rng = np.random.default_rng(message_seed)
        channel = IidChannel(worlds, n, talker.message_size, channel_rng, loss=message_dropout)
        mailbox = Mailbox(worlds, n, talker.message_size, channel)
    reset_fn = getattr(policy, "reset", None)
    if callable(reset_fn):
        reset_fn()
    ep_return, ep_sent = np.zeros(worlds), np.zeros(worlds)
    started = worlds
    active = np.ones(worlds, dtype=bool)
    rows: list[dict[str, float]] = []
    while active.any():
        integrated = None
        if mailbox is not None and talker is not None:
            mailbox.deliver()
            integrated = mailbox.integrated(talker).reshape(worlds * n, -1)
        decision = policy.act(obs.reshape(worlds * n, -1), robots, integrated, rng)
        result = world.step(decision.actions.reshape(worlds, n))
        sent = np.zeros((worlds, n))
        if mailbox is not None and talker is not None:  # every tick, so the clock advances
            send = np.zeros((worlds, n), dtype=bool)
            message = np.zeros((worlds, n, talker.message_size), dtype=np.float32)
            if decision.send is not None and decision.message is not None:
                send, message = (
                    decision.send.reshape(worlds, n),
                    decision.message.reshape(worlds, n, -1),
                )
            sent = send.astype(float)
            mailbox.send(send, message)
        ep_return += result.rewards.sum(axis=1) - message_costs(sent, scenario.rewards).sum(1)
        ep_sent += sent.sum(axis=1)
        done = result.info["done"] & active
        for w in np.nonzero(done)[0]:
            length = int(result.info["t"][w])
            rows.append(
                {
                    "success": float(result.terminated[w]),
                    "completion_time": float(length) if result.terminated[w] else np.nan,
                    "length": float(length),
                    "return": float(ep_return[w]),
                    "messages_per_step": float(ep_sent[w] / max(length, 1)),
                }
            )
            if started < episodes:
                started += 1
            else:
                active[w] = False
        ep_return[done], ep_sent[done] = 0.0, 0.0
        ended = np.nonzero(result.info["done"])[0]
        if mailbox is not None:
            mailbox.clear(ended)
        if len(ended) and isinstance(policy, DQNPolicy | CEDQNPolicy):
            # a new episode starts in these worlds: forget their robots' memory
            policy.reset((ended[:, None] * n + np.arange(n)).ravel())
        obs = result.obs
    return pd.DataFrame(rows[:episodes])
