"""The replay's overlays read the trace's events in both resolvers' shapes."""

from __future__ import annotations

from pathlib import Path

import pytest

from policies.baselines import GreedyPolicy
from reports.animation import animate, lifted_slots
from testbed.runtime import Runtime, RuntimeConfig
from testbed.world.scenario import paper_team


@pytest.mark.parametrize(
    "config",
    [RuntimeConfig(trace=True), RuntimeConfig(lockstep=True, phase="zero", trace=True)],
    ids=["async", "lockstep"],
)
def test_every_lifted_box_is_starred_once(config: RuntimeConfig) -> None:
    """A lift event is one box in continuous time (``slot``) and a tick's boxes in
    lock-step (``slots``); either way the stars are the boxes the record counts, each
    slot a box that stood on the grid."""
    scenario = paper_team(1).with_(task_size=8, horizon=300)
    runtime = Runtime(scenario, GreedyPolicy(scenario), config, seed=4)
    record = runtime.run()
    assert runtime.trace is not None
    slots = lifted_slots(runtime.trace.events)
    assert record.boxes_lifted >= 3  # the check means something
    assert len(slots) == record.boxes_lifted
    assert all(0 <= s < scenario.boxes_on_grid for s in slots)


def test_a_lockstep_episode_animates(tmp_path: Path) -> None:
    """The replay of a lock-step run draws through its lifts."""
    scenario = paper_team(1).with_(task_size=8, horizon=12)
    config = RuntimeConfig(lockstep=True, phase="zero", trace=True)
    runtime = Runtime(scenario, GreedyPolicy(scenario), config, seed=4, snapshot_every=1.0)
    runtime.run()
    assert runtime.trace is not None and lifted_slots(runtime.trace.events)
    made = animate(runtime.snapshots, runtime.trace.events, scenario, tmp_path / "r.gif", title="r")
    assert made.stat().st_size > 0
