"""A departure whose copies all arrive at the same instant and draw nothing (constant
delay, no jitter, loss or duplication) is one entry of the network's heap: it delivers,
drops and traces exactly what one entry per copy did, crashes and partitions included."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from faults.network import Network
from faults.schedule import FaultSchedule
from policies.checkpoint import load
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.kernel import Runtime
from testbed.world.scenario import paper_team

SCENARIO = paper_team(1, task_size=10, horizon=200)
FAULTS = FaultSchedule.model_validate(
    {"faults": [{"kind": "crash_recover", "robots": {"count": 2}, "mtbf": 20.0, "mttr": 5.0}]}
)


def episode(grouped: bool, network: dict[str, Any], seed: int) -> tuple[Any, list[Any]]:
    config = RuntimeConfig.model_validate(
        {"jitter": 0.05, "network": network, "trace": True, "horizon": 120.0}
    )
    runtime = Runtime(SCENARIO, load("zoo:cedqn-team1", SCENARIO), config, seed=seed, faults=FAULTS)
    assert runtime.network is not None
    if not grouped:  # one heap entry per copy, as before grouping
        runtime.network._grouped = False
    else:
        assert runtime.network._grouped
    record = runtime.run()
    events = [
        {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in event.items()}
        for event in runtime.trace.events
    ]
    return record, events


@pytest.mark.parametrize(
    "network",
    [
        {"delay": {"kind": "constant", "mean": 0.1}},
        {
            "delay": {"kind": "constant", "mean": 0.5},
            "partitions": [{"start": 10.0, "end": 60.0, "groups": [[0, 1, 2], [3, 4, 5]]}],
        },
    ],
    ids=["constant", "partitioned"],
)
def test_grouped_copies_deliver_what_single_copies_did(network: dict[str, Any]) -> None:
    for seed in range(2):
        grouped, grouped_trace = episode(True, network, seed)
        single, single_trace = episode(False, network, seed)
        assert grouped == single
        assert grouped_trace == single_trace
        assert any(e["event"] == "deliver" for e in grouped_trace)
        assert any(e["event"] == "crash" for e in grouped_trace)


def test_a_grouped_network_counts_each_copy_in_flight() -> None:
    import numpy as np
    import simpy

    from faults.network import NetworkConfig

    env = simpy.Environment()
    net = Network(
        env,
        4,
        NetworkConfig.model_validate({"delay": {"kind": "constant", "mean": 1.0}}),
        np.random.SeedSequence(0),
    )
    assert net._grouped
    net.broadcast(0, np.zeros(3, dtype=np.float32))
    assert net.stats.in_flight == 3 and len(net._heap) == 1
    env.run(until=2.0)
    s = net.stats
    assert (s.delivered, s.in_flight, s.copies) == (3, 0, 3)
