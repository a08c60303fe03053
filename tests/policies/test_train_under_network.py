"""Training CE-DQN's messages under the evaluation network: the config, the key, the channel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from faults.network import DelayModel, LossModel, NetworkConfig
from policies.train.config import TrainConfig
from policies.train.mailbox import training_mailbox
from testbed.campaign.load import load_campaign
from testbed.campaign.schema import CampaignError
from testbed.campaign.sweep import expand
from testbed.campaign.training import train_config, training_key

CAMPAIGN = """
name = "under-network"
seeds = [0]
episodes = 1
[scenario]
task_size = 4
horizon = 50
[runtime]
period = 2.0
[runtime.network]
delay = {{ kind = "constant", mean = 3.0 }}
loss = {{ kind = "bernoulli", p = 0.0 }}
[sweep]
"runtime.network.loss.p" = [0.0, 0.4]
[[policies]]
name = "cedqn"
kind = "cedqn"
train = {{ total_steps = 100 }}
train_under_network = {flag}
"""


def cells(tmp_path: Path, flag: str) -> list:
    path = tmp_path / f"c_{flag}.toml"
    path.write_text(CAMPAIGN.format(flag=flag))
    return expand(load_campaign(path))


def test_training_follows_each_cells_network(tmp_path: Path) -> None:
    under = cells(tmp_path, "true")
    configs = [train_config(c.policy, c.runtime) for c in under]
    assert [c.network.loss.p for c in configs] == [0.0, 0.4]  # type: ignore[union-attr]
    assert all(c.network_period == 2.0 for c in configs)
    assert training_key(under[0]) != training_key(under[1])  # one policy per network
    plain = cells(tmp_path, "false")
    assert training_key(plain[0]) == training_key(plain[1])  # one policy for both


def test_train_under_network_needs_a_network(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    text = CAMPAIGN.format(flag="true").replace('"runtime.network.loss.p"', '"runtime.jitter"')
    text = text.replace("[0.0, 0.4]", "[0.0, 0.1]")
    text = text.split("[runtime.network]")[0] + "[sweep]" + text.split("[sweep]")[1]
    path.write_text(text)
    with pytest.raises(CampaignError, match="train_under_network: needs"):
        load_campaign(path)


def test_the_training_channel_draws_the_networks_loss_and_delay() -> None:
    """A constant delay of 3 time units at period 2 is 1.5 periods: a copy sent at tick 0
    is read from tick 2, with age 2. With loss 0.4, 40% of the copies never arrive
    (fixed seed, 3 standard errors)."""

    def network(p: float) -> TrainConfig:
        return TrainConfig(
            network=NetworkConfig(
                delay=DelayModel(kind="constant", mean=3.0),
                loss=LossModel(kind="bernoulli", p=p),
            ),
            network_period=2.0,
        )

    box = training_mailbox(network(0.0), 1, 2, 1, np.random.default_rng(0))
    ages = []
    for tick in range(4):
        box.deliver()
        ages.append(float(box.ages()[0, 1, 0]))
        box.send(np.array([[tick == 0, False]]), np.ones((1, 2, 1), np.float32))
    assert ages == [np.inf, np.inf, 2.0, 3.0]

    channel = training_mailbox(network(0.4), 1, 4, 1, np.random.default_rng(1)).channel
    ticks, got = 3000, 0
    for tick in range(ticks + 2):
        got += len(channel.arrivals(tick).world)
        if tick < ticks:
            channel.send(tick, np.array([[True, False, False, False]]), np.ones((1, 4, 1)))
    rate = 1 - got / (3 * ticks)
    assert abs(rate - 0.4) < 3 * np.sqrt(0.4 * 0.6 / (3 * ticks))


def test_train_under_network_is_for_cedqn_only() -> None:
    from pydantic import ValidationError

    from testbed.campaign.schema import PolicySpec

    with pytest.raises(ValidationError, match="only for kind 'cedqn'"):
        PolicySpec(name="dqn", kind="dqn", train={}, train_under_network=True)
