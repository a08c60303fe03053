"""Bad network configs fail early, with errors that name the field."""

from __future__ import annotations

import numpy as np
import pytest
import simpy
from pydantic import ValidationError

from faults.network import DelayModel, LossModel, Network, NetworkConfig, Partition


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: DelayModel(mean=-1.0), "mean"),
        (lambda: DelayModel(minimum=-0.1), "minimum"),
        (lambda: DelayModel(jitter=-0.1), "jitter"),
        (lambda: DelayModel(kind="uniform", low=2.0, high=1.0), "high"),
        (lambda: DelayModel(kind="gamma"), "kind"),
        (lambda: DelayModel(mean=float("nan")), "mean"),
        (lambda: DelayModel(means=1.0), "means"),  # type: ignore[call-arg]
        (lambda: LossModel(kind="bernoulli", p=1.5), "p"),
        (lambda: LossModel(p_good_to_bad=-0.1), "p_good_to_bad"),
        (lambda: LossModel(loss_bad=2.0), "loss_bad"),
        (lambda: LossModel(kind="bursty"), "kind"),
        (lambda: Partition(start=5.0, end=1.0, groups=[[0], [1]]), "end"),
        (lambda: Partition(start=0.0, end=1.0, groups=[[0, 1], [1]]), "groups"),
        (lambda: Partition(start=0.0, end=1.0, groups=[[-1], [1]]), "groups"),
        (lambda: NetworkConfig(duplication=1.2), "duplication"),
        (lambda: NetworkConfig(bandwidth=0.0), "bandwidth"),
        (lambda: NetworkConfig(queue_limit=-1), "queue_limit"),
        (lambda: NetworkConfig(comm_range=-2.0), "comm_range"),
        (lambda: NetworkConfig.model_validate({"loss": {"kind": "bernoulli", "p": -1}}), "p"),
    ],
)
def test_bad_config_names_field(build: object, field: str) -> None:
    with pytest.raises(ValidationError) as err:
        build()  # type: ignore[operator]
    assert field in str(err.value)


def test_partition_robot_out_of_range_at_construction() -> None:
    config = NetworkConfig(partitions=[Partition(start=0.0, end=1.0, groups=[[0], [7]])])
    with pytest.raises(ValueError, match=r"partitions\[0\]\.groups.*7"):
        Network(simpy.Environment(), 4, config, np.random.SeedSequence(0))


def test_runtime_misuse_is_rejected() -> None:
    env = simpy.Environment()
    net = Network(env, 3, NetworkConfig(comm_range=1.0), np.random.SeedSequence(0))
    with pytest.raises(ValueError, match="positions"):
        net.broadcast(0, np.zeros(1))
    with pytest.raises(ValueError, match="robot"):
        net.broadcast(3, np.zeros(1), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="partitions"):
        net.add_partition(Partition(start=0.0, end=1.0, groups=[[5]]))
    with pytest.raises(ValidationError, match="duplication"):
        net.set_duplication(-0.5)


def test_mid_run_changes_and_down_robots() -> None:
    env = simpy.Environment()
    events: list[dict[str, object]] = []
    net = Network(env, 3, NetworkConfig(), np.random.SeedSequence(0), events.append)
    net.broadcast(0, np.array([1.0]))
    env.run(until=1.0)
    assert [len(net.inbox(r)) for r in range(3)] == [0, 1, 1]
    net.set_loss(LossModel(kind="bernoulli", p=1.0))
    net.broadcast(0, np.array([2.0]))
    assert net.stats.dropped_by_reason["loss"] == 2
    net.set_loss(LossModel())
    net.set_delay(DelayModel(mean=2.0))
    net.set_up(1, False)
    assert net.inbox(1) == [] and net.broadcast(1, np.zeros(1)) == -1
    net.broadcast(0, np.array([3.0]))
    env.run(until=1.5)
    net.set_up(1, True)  # back up before the copy arrives at t = 3: it is delivered
    env.run(until=4.0)
    msgs = net.take(1)
    assert [m.seq for m in msgs] == [2] and msgs[0].send_time == 1.0
    assert not msgs[0].payload.flags.writeable
    net.set_up(2, False)
    net.broadcast(0, np.zeros(1))
    env.run(until=7.0)
    assert net.stats.dropped_by_reason["receiver_down"] == 1
    s = net.stats
    assert s.copies == s.delivered + s.dropped + s.in_flight


def test_queue_cleared_when_sender_goes_down() -> None:
    env = simpy.Environment()
    net = Network(env, 2, NetworkConfig(bandwidth=1.0, queue_limit=2), np.random.SeedSequence(0))
    for _ in range(4):  # one leaves now, two wait, one is dropped: queue_full
        net.broadcast(0, np.zeros(1))
    assert net.queue_length(0) == 2 and net.stats.dropped_by_reason["queue_full"] == 1
    net.set_up(0, False)
    assert net.queue_length(0) == 0 and net.stats.dropped_by_reason["sender_down"] == 2
    net.set_up(0, True)
    env.run(until=0.5)
    net.broadcast(0, np.zeros(1))  # waits for the slot at t = 1, not an old timer
    env.run()
    assert [m.depart_time for m in net.take(1)] == [0.0, 1.0]
    s = net.stats
    assert s.copies == s.delivered + s.dropped and s.sent == 5
