"""Faults in the runtime: determinism with every fault, crash semantics, downtime, bad schedules."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from faults.network import DelayModel, LossModel, NetworkConfig
from faults.schedule import (
    ActuatorSlip,
    Byzantine,
    CrashRecover,
    CrashStop,
    FaultSchedule,
    MessageLoss,
    Outage,
    SensorDropout,
    SensorNoise,
    Targets,
)
from policies.base import Decision, RandomPolicy
from policies.messages import MessageFormat
from testbed.runtime import Runtime, RuntimeConfig
from testbed.world.scenario import paper_team

SCENARIO = paper_team(3, task_size=10, horizon=200)
NETWORK = NetworkConfig(
    delay=DelayModel(kind="exponential", mean=0.3, jitter=0.1),
    loss=LossModel(kind="gilbert_elliott", p_good_to_bad=0.1, p_bad_to_good=0.3, loss_bad=0.8),
    duplication=0.05,
    bandwidth=5.0,
)
EVERYTHING = FaultSchedule(
    faults=(
        CrashRecover(robots=Targets(ids=(0, 1)), mtbf=20.0, mttr=5.0),
        CrashStop(robots=Targets(ids=(5,)), at=50.0),
        SensorDropout(robots=Targets(fraction=0.5), p=0.2, start=10.0, end=100.0),
        SensorNoise(robots=Targets(count=2), std=0.1),
        ActuatorSlip(robots=Targets(ids=(2, 3)), p=0.1),
        Byzantine(robots=Targets(ids=(4,)), start=5.0),
        MessageLoss(loss={"kind": "bernoulli", "p": 0.5}, start=30.0, end=60.0),
    )
)
CONFIG = RuntimeConfig(jitter=0.2, latency=0.1, network=NETWORK, trace=True)


class ChattyRandomPolicy(MessageFormat):
    """Random actions; opens its gate half the time. Exercises the message path."""

    name = "chatty-random"
    communicates = True

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        assert rng is not None and integrated is not None
        return Decision(
            actions=rng.integers(0, 6, size=len(obs)),
            send=rng.random(len(obs)) < 0.5,
            message=self.encode(obs),
        )


def run(seed: int, schedule: FaultSchedule | None = EVERYTHING) -> Runtime:
    runtime = Runtime(SCENARIO, ChattyRandomPolicy(SCENARIO), CONFIG, seed=seed, faults=schedule)
    runtime.run()
    return runtime


def test_same_seed_same_trace_with_every_fault() -> None:
    a, b, c = run(3), run(3), run(4)
    assert a.trace is not None and b.trace is not None and c.trace is not None
    assert len(a.trace.events) > 500
    kinds = {e["event"] for e in a.trace.events}
    assert {"decide", "move", "crash", "recover", "fault_start", "send", "deliver", "drop"} <= kinds
    assert a.record.messages_sent > 100 and a.record.messages_delivered > 100
    assert a.record.mean_age_at_use is not None
    assert a.trace.digest() == b.trace.digest()
    assert a.trace.digest() != c.trace.digest()
    assert a.record == b.record
    times = [e["t"] for e in a.trace.events]  # lazy delivery still writes a time-ordered trace
    assert times == sorted(times)


def test_crashed_robot_moves_nothing_until_recovered() -> None:
    runtime = run(5)
    assert runtime.trace is not None
    down: set[int] = set()
    crashes = 0
    for event in runtime.trace.events:
        kind, robot = event["event"], event.get("robot")
        if kind == "crash":
            down.add(robot)
            crashes += 1
        elif kind == "recover":
            down.discard(robot)
        elif kind in ("decide", "move", "grip") and robot in down:
            raise AssertionError(f"robot {robot} acted while down: {event}")
        elif kind == "send" and event.get("sender") in down:
            raise AssertionError(f"robot {event['sender']} sent while down: {event}")
    assert crashes >= 2


def test_crash_recover_downtime_matches_mttr() -> None:
    """Mean down-time per crash against MTTR = 5: 400 crashes give a standard error of
    5 / sqrt(400) = 0.25 for exponential down-times; we allow 4 standard errors (1.0)."""
    downs: list[float] = []
    scenario = paper_team(1, task_size=10_000, horizon=400)
    schedule = FaultSchedule(faults=(CrashRecover(robots=Targets(count=6), mtbf=10.0, mttr=5.0),))
    for seed in range(4):
        runtime = Runtime(
            scenario, RandomPolicy(), RuntimeConfig(trace=True), seed=seed, faults=schedule
        )
        runtime.run()
        assert runtime.trace is not None
        started: dict[int, float] = {}
        for e in runtime.trace.events:
            if e["event"] == "crash":
                started[e["robot"]] = e["t"]
            elif e["event"] == "recover":
                downs.append(e["t"] - started.pop(e["robot"]))
    assert len(downs) >= 300
    assert abs(np.mean(downs) - 5.0) < 4 * 5.0 / np.sqrt(len(downs))


def test_crash_stop_is_permanent_and_counted_as_downtime() -> None:
    schedule = FaultSchedule(faults=(CrashStop(robots=Targets(ids=(0,)), at=10.0),))
    runtime = Runtime(SCENARIO, RandomPolicy(), RuntimeConfig(), seed=1, faults=schedule)
    record = runtime.run()
    assert not runtime.state.alive[0, 0]
    assert record.robot_downtime == pytest.approx(runtime.env.now - 10.0)


def test_an_outage_holds_exactly_its_window_and_then_the_robot_acts_again() -> None:
    schedule = FaultSchedule(faults=(Outage(robots=Targets(ids=(1,)), start=12.5, end=30.0),))
    runtime = Runtime(SCENARIO, RandomPolicy(), RuntimeConfig(trace=True), seed=2, faults=schedule)
    record = runtime.run()
    assert runtime.trace is not None
    events = [e for e in runtime.trace.events if e.get("robot") == 1]
    crash = [e["t"] for e in events if e["event"] == "crash"]
    recover = [e["t"] for e in events if e["event"] == "recover"]
    assert crash == [12.5] and recover == [30.0]
    decided = [e["t"] for e in events if e["event"] == "decide"]
    assert not [t for t in decided if 12.5 < t < 30.0]
    assert any(t >= 30.0 for t in decided)  # back at work after its window
    assert record.robot_downtime == pytest.approx(17.5)


def test_an_outage_contradicts_a_crash_of_the_same_robot() -> None:
    with pytest.raises(ValidationError, match="overlap in time on the same robots"):
        FaultSchedule(
            faults=(
                Outage(robots=Targets(ids=(3,)), start=10.0, end=20.0),
                CrashStop(robots=Targets(ids=(3,)), at=15.0),
            )
        )


@pytest.mark.parametrize(
    ("fault", "field"),
    [
        ({"kind": "meteor_strike", "robots": {"ids": [0]}}, "meteor_strike"),
        ({"kind": "crash_stop", "robots": {"ids": [0]}, "rate": -1.0}, "rate"),
        ({"kind": "crash_recover", "robots": {"count": 1}, "mtbf": 0, "mttr": 1}, "mtbf"),
        ({"kind": "sensor_dropout", "robots": {"ids": [0]}, "p": 1.5}, "p"),
        ({"kind": "actuator_slip", "robots": {"ids": [0], "count": 1}, "p": 0.1}, "exactly one"),
        ({"kind": "sensor_noise", "robots": {"ids": [0]}, "std": 0.1, "start": 5, "end": 2}, "end"),
    ],
)
def test_bad_faults_name_the_field(fault: dict[str, object], field: str) -> None:
    with pytest.raises(ValidationError, match=field):
        FaultSchedule.model_validate({"faults": [fault]})


def test_robot_id_out_of_range_is_refused() -> None:
    schedule = FaultSchedule(faults=(Byzantine(robots=Targets(ids=(9,))),))
    with pytest.raises(ValueError, match=r"robots.ids: \[9\] out of range"):
        Runtime(SCENARIO, RandomPolicy(), RuntimeConfig(), seed=0, faults=schedule)


def test_overlapping_contradictions_are_refused() -> None:
    with pytest.raises(ValidationError, match="overlap in time on the same robots"):
        FaultSchedule(
            faults=(
                ActuatorSlip(robots=Targets(ids=(1, 2)), p=0.1, end=50.0),
                ActuatorSlip(robots=Targets(ids=(2,)), p=0.3, start=40.0),
            )
        )
    # disjoint windows compose fine
    FaultSchedule(
        faults=(
            ActuatorSlip(robots=Targets(ids=(1, 2)), p=0.1, end=50.0),
            ActuatorSlip(robots=Targets(ids=(2,)), p=0.3, start=50.0),
        )
    )
