"""A communicating policy on a foreign env (``testbed.foreign.messages``): its messages go
through the testbed's network model, and every network fault acts on them with the
semantics the module states. On the counter env with lock-step clocks (period 1, zero
phase) each agent decides at every tick; the talking policy below sends, at each of its
decisions, the tick it decided at, and logs every copy it reads, so each test can read off
exactly when each message arrived."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pytest

from examples.counter_env import CounterEnv
from faults.network import Message
from testbed.foreign import ForeignConfig, ForeignPolicyError, ForeignRunner
from testbed.runtime.config import RuntimeConfig
from tests.foreign.helpers import schedule


class Talker:
    """Every deciding agent increments (action 1) and broadcasts ``[tick]``; ``heard[a]``
    is the list of (tick read, sender, tick sent, payload) of every copy ``a`` read."""

    def __init__(self, silent: Sequence[str] = ()) -> None:
        self.silent = set(silent)
        self.ticks: dict[str, int] = {}
        self.heard: dict[str, list[tuple[int, int, float, float]]] = {}

    def act_and_send(
        self, observations: Mapping[str, np.ndarray], inboxes: Mapping[str, Sequence[Message]]
    ) -> tuple[dict[str, int], dict[str, np.ndarray]]:
        said = {}
        for agent in observations:
            tick = self.ticks.get(agent, -1) + 1
            self.ticks[agent] = tick
            for m in inboxes[agent]:
                self.heard.setdefault(agent, []).append(
                    (tick, m.sender, m.send_time, float(m.payload[0]))
                )
            if agent not in self.silent:
                said[agent] = np.array([float(tick)])
        return dict.fromkeys(observations, 1), said


class Liar(Talker):
    """A talker whose byzantine agents send the negation of the truth."""

    def forge(self, agent: str, payload: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return -payload


def play(
    policy: Any, faults: Any = None, network: dict[str, Any] | None = None, ticks: int = 12
) -> Any:
    clocks: dict[str, Any] = {"phase": "zero"}
    if network is not None:
        clocks["network"] = network
    config = ForeignConfig(noop=0, horizon=ticks, clocks=RuntimeConfig.model_validate(clocks))
    env = CounterEnv(n_agents=3, max_steps=ticks)
    return ForeignRunner(lambda: env, policy, config).episode(0, faults)


def test_an_ideal_channel_delivers_each_message_at_the_next_tick() -> None:
    talker = Talker()
    record = play(talker)  # no network given: a talking policy gets a perfect one
    for agent, heard in talker.heard.items():
        me = int(agent[1:])
        assert {s for _, s, _, _ in heard} == {0, 1, 2} - {me}
        for read, _, sent, payload in heard:
            assert read == payload + 1 and sent == payload + 0.5  # left at k + 1/2
    assert len(talker.heard["a0"]) == 2 * 11  # two senders, ticks 0..10 read at 1..11
    assert record.network.sent == 3 * 12 and record.network.dropped == 0
    row = record.record(12)
    # every copy is delivered, the last tick's at 11.5, after the last decision
    assert row.messages_sent == 36 and row.messages_delivered == 72
    assert row.mean_delivery_delay == 0.0


@pytest.mark.parametrize("delay", [1.0, 2.0, 3.5])
def test_a_delay_d_is_read_at_the_first_tick_from_k_plus_half_plus_d(delay: float) -> None:
    talker = Talker()
    play(talker, network={"delay": {"kind": "constant", "mean": delay}})
    expected = int(np.ceil(0.5 + delay))  # the first tick t >= k + 1/2 + d
    for heard in talker.heard.values():
        assert {read - payload for read, _, _, payload in heard} == {expected}


def test_a_loss_window_drops_exactly_what_is_sent_inside_it() -> None:
    talker = Talker()
    lost = schedule(
        {"kind": "message_loss", "start": 3.0, "end": 6.0, "loss": {"kind": "bernoulli", "p": 1.0}}
    )
    record = play(talker, lost, network={})
    sent = {payload for heard in talker.heard.values() for _, _, _, payload in heard}
    assert sent == set(range(11)) - {3, 4, 5}  # sent at 3.5, 4.5, 5.5: lost
    assert record.network.dropped == 3 * 2 * 3


def test_a_partition_cuts_the_groups_apart_during_its_window() -> None:
    talker = Talker()
    network = {"partitions": [{"start": 2.0, "end": 8.0, "groups": [[0], [1, 2]]}]}
    play(talker, network=network)
    across = [p for _, s, _, p in talker.heard["a0"]]
    within = [p for _, s, _, p in talker.heard["a1"] if s == 2]
    assert sorted(set(across)) == [0, 1, 8, 9, 10]
    assert sorted(within) == list(range(11))


def test_a_byzantine_agent_sends_forgeries_from_its_own_stream() -> None:
    byzantine = schedule({"kind": "byzantine", "robots": {"ids": [0]}, "start": 0.0, "end": 5.0})
    liar = Liar()
    record = play(liar, byzantine, network={})
    from_a0 = {sent: p for _, s, sent, p in liar.heard["a1"] if s == 0}
    assert all(from_a0[k + 0.5] == -k for k in range(5))  # the policy's forgery
    assert all(from_a0[k + 0.5] == k for k in range(5, 11))  # honest again
    assert record.faults["a0"]["forged"] == 5 and record.faults["a1"]["forged"] == 0
    # without a forge method: standard normal draws, the same for every policy and run
    draws = []
    for _ in range(2):
        talker = Talker()
        play(talker, byzantine, network={})
        draws.append([p for _, s, sent, p in talker.heard["a2"] if s == 0 and sent < 5])
    assert draws[0] == draws[1] and len(draws[0]) == 5
    assert not set(draws[0]) & {0.0, 1.0, 2.0, 3.0, 4.0}


def test_a_down_agent_sends_nothing_and_what_arrives_at_it_is_dropped() -> None:
    talker = Talker()
    outage = schedule({"kind": "outage", "robots": {"ids": [1]}, "start": 4.0, "end": 8.0})
    play(talker, outage, network={})
    from_a1 = sorted(p for _, s, _, p in talker.heard["a0"] if s == 1)
    # a1 decides at ticks 0-3 and 8-11: its 5th decision is at tick 8 (payloads count its
    # decisions), and it is silent in between
    assert from_a1 == list(range(7))  # decisions 0..3 at ticks 0..3, then 4..6 at 8..10
    heard_by_a1 = [(read, p) for read, s, _, p in talker.heard["a1"]]
    # a1's 5th decision is at tick 8, just back up: what was sent at 7.5 reached it down
    # and was dropped, so it reads nothing; at its 6th (tick 9) it reads the two copies
    # sent at 8.5 (the senders' 9th decisions, payload 8)
    assert [p for read, p in heard_by_a1 if read == 4] == []
    assert [p for read, p in heard_by_a1 if read == 5] == [8.0, 8.0]


def test_network_levels_move_no_episode_of_a_policy_that_ignores_its_inbox() -> None:
    """Common random numbers: the counters, decisions and returns are the same at every
    loss level; only the message counters move (sends equal, deliveries fall)."""
    records = []
    for p in (0.0, 0.3, 0.9):
        lost = schedule({"kind": "message_loss", "loss": {"kind": "bernoulli", "p": p}})
        records.append(play(Talker(), lost, network={}))
    assert len({(tuple(r.returns.values()), r.length) for r in records}) == 1
    assert len({r.network.sent for r in records}) == 1
    delivered = [r.network.delivered for r in records]
    assert delivered[0] > delivered[1] > delivered[2]


def test_what_a_talking_policy_cannot_send_is_one_line() -> None:
    class Bad(Talker):
        def __init__(self, payload: object, extra: bool = False) -> None:
            super().__init__()
            self.payload, self.extra = payload, extra

        def act_and_send(self, observations: Any, inboxes: Any) -> Any:
            actions, _ = super().act_and_send(observations, inboxes)
            said = {a: self.payload for a in observations}
            if self.extra:
                said["ghost"] = np.zeros(1)
            return actions, said

    for policy, words in [
        (Bad(np.array([np.nan])), "the payload of agent 'a0' holds NaN"),
        (Bad("text"), "has dtype <U4, not a number type"),
        (Bad(np.zeros(1), extra=True), "sent for \\['a0', 'a1', 'a2', 'ghost'\\]"),
    ]:
        with pytest.raises(ForeignPolicyError, match=words) as err:
            play(policy, network={})
        assert "\n" not in str(err.value)


def test_a_campaign_plays_a_talking_policy_under_a_message_loss_family(tmp_path: Any) -> None:
    """[runtime.network] and a message-loss family on an [env] campaign: the stored
    message columns are the network's, sends equal at every level (the policy ignores
    its inbox), deliveries falling with the loss; a replay reproduces a lossy episode."""
    from testbed.campaign.load import campaign_from_data
    from testbed.campaign.replay import replay_episode
    from testbed.campaign.run import run_campaign
    from testbed.campaign.store import Store

    data = {
        "name": "talk",
        "seeds": [0, 1],
        "episodes": 2,
        "env": {
            "factory": "examples.counter_env:parallel_env",
            "kwargs": {"n_agents": 3, "max_steps": 10},
            "noop": 0,
            "horizon": 10,
        },
        "runtime": {"phase": "zero", "network": {}},
        "faults": [{"kind": "message_loss", "loss": {"kind": "bernoulli", "p": 0.0}}],
        "families": [
            {"name": "loss", "severity": [0.5, 1.0], "set": {"faults.0.loss.p": [0.5, 1.0]}}
        ],
        "policies": [{"name": "talker", "kind": "import", "target": f"{__name__}:Talker"}],
    }
    spec = campaign_from_data(data, tmp_path / "talk.toml")
    run_campaign(spec, tmp_path / "out", executor="serial")
    with Store.open(tmp_path / "out") as store:
        frame = store.episodes_frame()
    by_level = frame.groupby("level")[["messages_sent", "messages_delivered"]].sum()
    assert by_level["messages_sent"].nunique() == 1 and by_level["messages_sent"].iloc[0] > 0
    delivered = by_level["messages_delivered"].tolist()
    assert delivered[0] > delivered[1] > delivered[2] == 0
    lossy = frame[frame["level"] == 1].iloc[0]
    replayed, _ = replay_episode(tmp_path / "out", str(lossy["cell"]), int(lossy["episode"]))
    assert replayed.messages_delivered == lossy["messages_delivered"]


def test_a_fault_starting_at_k_plus_half_acts_on_the_message_decided_at_k() -> None:
    """The message of tick 3 leaves at 3.5: an outage, a loss window or a partition that
    starts at 3.5 exactly stops it, as one starting a little earlier does."""
    for start in (3.4, 3.5):
        for fault, network in [
            ({"kind": "outage", "robots": {"ids": [1]}, "start": start, "end": 6.0}, {}),
            (
                {
                    "kind": "message_loss",
                    "start": start,
                    "end": 6.0,
                    "loss": {"kind": "bernoulli", "p": 1.0},
                },
                {},
            ),
            (None, {"partitions": [{"start": start, "end": 6.0, "groups": [[0], [1, 2]]}]}),
        ]:
            talker = Talker()
            play(talker, None if fault is None else schedule(fault), network=network)
            from_a1 = {p for _, s, _, p in talker.heard["a0"] if s == 1}
            assert 3.0 not in from_a1, (start, fault, network)
            assert 2.0 in from_a1
