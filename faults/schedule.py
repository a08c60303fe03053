"""Declarative fault schedules: plain, validated data that a TOML campaign can hold.

A schedule is a list of faults. Each names its kind, its targets (robot ids,
a count or a fraction of the team, drawn from the fault's own stream), and
when it holds: from ``start`` to ``end`` (``end = None``: to the end of the
run), or for the timed kinds, at a time or at a rate. When a fault's window
ends it is healed: conditions return to normal, crashed robots of
``crash_recover`` restart, network models are restored. ``crash_stop`` is
permanent by definition.

Every fault draws from its own ``numpy.random.Generator`` spawned from the
run's fault stream, and each targeted robot gets its own child stream, so
adding a fault never changes the randomness of another.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from faults.network_config import DelayModel, LossModel
from faults.robots import RobotControl
from testbed.world.hazard import crash_time

if TYPE_CHECKING:
    import simpy


class Targets(BaseModel):
    """Which robots a fault hits: exactly one of ``ids``, ``count`` or ``fraction``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    ids: tuple[int, ...] | None = None
    count: int | None = Field(None, ge=0)
    fraction: float | None = Field(None, ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _exactly_one(self) -> Targets:
        given = [x is not None for x in (self.ids, self.count, self.fraction)]
        if sum(given) != 1:
            raise ValueError("robots: give exactly one of ids, count or fraction")
        if self.ids is not None and any(i < 0 for i in self.ids):
            raise ValueError("robots.ids: robot ids must be >= 0")
        return self

    def check(self, n_robots: int) -> None:
        """ValueError unless these targets exist in a team of ``n_robots``."""
        if self.ids is not None:
            bad = [i for i in self.ids if i >= n_robots]
            if bad:
                raise ValueError(
                    f"robots.ids: {bad} out of range for a team of {n_robots} (0..{n_robots - 1})"
                )
        elif self._count(n_robots) > n_robots:
            raise ValueError(
                f"robots.count: {self._count(n_robots)} exceeds the team size {n_robots}"
            )

    def _count(self, n_robots: int) -> int:
        return self.count if self.count is not None else round((self.fraction or 0.0) * n_robots)

    def resolve(self, n_robots: int, rng: np.random.Generator) -> list[int]:
        self.check(n_robots)
        if self.ids is not None:
            return sorted(set(self.ids))
        k = self._count(n_robots)
        return sorted(int(i) for i in rng.choice(n_robots, size=k, replace=False))


class _Fault(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    start: float = Field(0.0, ge=0.0)
    end: float | None = Field(None, gt=0.0)

    @model_validator(mode="after")
    def _window(self) -> _Fault:
        if self.end is not None and self.end <= self.start:
            raise ValueError(f"end: must be after start ({self.start}), got {self.end}")
        return self


class CrashStop(_Fault):
    """Robots stop for good, at time ``at`` or after an exponential time of rate ``rate``."""

    kind: Literal["crash_stop"] = "crash_stop"
    robots: Targets
    at: float | None = Field(None, ge=0.0)
    rate: float | None = Field(None, gt=0.0)

    @model_validator(mode="after")
    def _when(self) -> CrashStop:
        if (self.at is None) == (self.rate is None):
            raise ValueError("crash_stop: give exactly one of at or rate")
        return self


class CrashRecover(_Fault):
    """Robots fail after Exp(mtbf) up-time and come back after Exp(mttr) down-time."""

    kind: Literal["crash_recover"] = "crash_recover"
    robots: Targets
    mtbf: float = Field(gt=0.0)
    mttr: float = Field(gt=0.0)


class Outage(_Fault):
    """Robots down from ``start`` to ``end`` and back up at ``end``: a crash and its repair at
    stated instants (``crash_recover`` draws them; a worst-case search names them)."""

    kind: Literal["outage"] = "outage"
    robots: Targets
    end: float = Field(gt=0.0)


class SensorDropout(_Fault):
    kind: Literal["sensor_dropout"] = "sensor_dropout"
    robots: Targets
    p: float = Field(ge=0.0, le=1.0)


class SensorNoise(_Fault):
    kind: Literal["sensor_noise"] = "sensor_noise"
    robots: Targets
    std: float = Field(ge=0.0, le=100.0)


class ActuatorSlip(_Fault):
    kind: Literal["actuator_slip"] = "actuator_slip"
    robots: Targets
    p: float = Field(ge=0.0, le=1.0)


class Byzantine(_Fault):
    kind: Literal["byzantine"] = "byzantine"
    robots: Targets


class MessageLoss(_Fault):
    """Replace every link's loss model during the window (``loss``: a LossModel as a dict)."""

    kind: Literal["message_loss"] = "message_loss"
    loss: LossModel


class MessageDelay(_Fault):
    """Replace every link's delay model during the window (``delay`` is a DelayModel)."""

    kind: Literal["message_delay"] = "message_delay"
    delay: DelayModel


Fault = Annotated[
    CrashStop
    | CrashRecover
    | Outage
    | SensorDropout
    | SensorNoise
    | ActuatorSlip
    | Byzantine
    | MessageLoss
    | MessageDelay,
    Field(discriminator="kind"),
]

_CONDITION_FIELD = {
    "sensor_dropout": "sensor_dropout",
    "sensor_noise": "sensor_noise",
    "actuator_slip": "actuator_slip",
}


class FaultSchedule(BaseModel):
    """A composable list of faults; ``a + b`` holds both."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    faults: tuple[Fault, ...] = ()

    @model_validator(mode="after")
    def _no_contradictions(self) -> FaultSchedule:
        for a_index, a in enumerate(self.faults):
            for b in self.faults[a_index + 1 :]:
                if _contradict(a, b):
                    raise ValueError(
                        f"faults: {a.kind} and {b.kind} overlap in time on the same robots "
                        f"({_ids(a)} and {_ids(b)}); give them disjoint windows or robots"
                    )
        return self

    def __add__(self, other: FaultSchedule) -> FaultSchedule:
        return FaultSchedule(faults=self.faults + other.faults)

    def check_robots(self, n_robots: int) -> None:
        """A ValueError naming the fault unless every robot (or agent) a fault targets is
        one of ``n_robots``."""
        for fault in self.faults:
            robots = getattr(fault, "robots", None)
            if robots is not None:
                try:
                    robots.check(n_robots)
                except ValueError as err:
                    raise ValueError(f"faults.{fault.kind}.{err}") from None


def _ids(fault: Any) -> set[int] | None:
    robots = getattr(fault, "robots", None)
    return None if robots is None or robots.ids is None else set(robots.ids)


def _overlap(a: _Fault, b: _Fault) -> bool:
    a_end = np.inf if a.end is None else a.end
    b_end = np.inf if b.end is None else b.end
    return a.start < b_end and b.start < a_end


def _contradict(a: Any, b: Any) -> bool:
    """Two faults that set the same thing at once: same kind (or both crash kinds) on shared ids,
    or two network replacements of the same model."""
    crash = {"crash_stop", "crash_recover", "outage"}
    same_thing = a.kind == b.kind or {a.kind, b.kind} <= crash
    if not same_thing or not _overlap(a, b):
        return False
    if a.kind in ("message_loss", "message_delay"):
        return True
    ids_a, ids_b = _ids(a), _ids(b)
    return ids_a is not None and ids_b is not None and bool(ids_a & ids_b)


# -- installing a schedule on a runtime ---------------------------------------------------------
def install(schedule: FaultSchedule, runtime: RobotControl) -> None:
    """Start one SimPy process per (fault, robot) on ``runtime``."""
    streams = runtime.seeds.faults.spawn(len(schedule.faults))
    for fault, seed in zip(schedule.faults, streams, strict=True):
        pick, per_robot = seed.spawn(2)
        if isinstance(fault, (MessageLoss, MessageDelay)):
            if runtime.network is None:
                raise ValueError(f"{fault.kind}: the runtime has no network configured")
            runtime.env.process(_network_fault(fault, runtime))
            continue
        robots = fault.robots.resolve(runtime.n_robots, np.random.default_rng(pick))
        for robot, robot_seed in zip(robots, per_robot.spawn(len(robots)), strict=True):
            rng = np.random.default_rng(robot_seed)
            runtime.env.process(_robot_fault(fault, robot, runtime, rng))


def _robot_fault(
    fault: Any, robot: int, runtime: RobotControl, rng: np.random.Generator
) -> Generator[simpy.Event, Any, None]:
    env = runtime.env
    control = runtime
    if fault.start:
        yield env.timeout(fault.start)
    emit = runtime.emit
    if isinstance(fault, CrashStop):
        if fault.at is not None:
            delay = fault.at - fault.start
        else:
            assert fault.rate is not None  # validated: exactly one of at / rate
            delay = crash_time(rng, fault.rate)
        yield env.timeout(max(delay, 0.0))
        if fault.end is None or env.now < fault.end:
            control.crash(robot, "crash_stop")
        return
    emit({"t": runtime.now, "event": "fault_start", "fault": fault.kind, "robot": robot})
    if isinstance(fault, Outage):
        control.crash(robot, "outage")
        yield env.timeout(fault.end - env.now)
        control.recover(robot, "outage")
        emit({"t": runtime.now, "event": "fault_end", "fault": fault.kind, "robot": robot})
        return
    if isinstance(fault, CrashRecover):
        while True:
            up_for = rng.exponential(fault.mtbf)
            if fault.end is not None and env.now + up_for >= fault.end:
                break
            yield env.timeout(up_for)
            control.crash(robot, "crash_recover")
            down_for = rng.exponential(fault.mttr)
            yield env.timeout(down_for)
            control.recover(robot, "crash_recover")
        if fault.end is not None:
            yield env.timeout(fault.end - env.now)
        emit({"t": runtime.now, "event": "fault_end", "fault": fault.kind, "robot": robot})
        return
    condition = control.condition(robot)
    condition.streams[fault.kind] = rng  # the effect's draws come from this fault's stream
    if isinstance(fault, Byzantine):
        condition.byzantine = True
    else:
        value = fault.p if hasattr(fault, "p") else fault.std
        setattr(condition, _CONDITION_FIELD[fault.kind], value)
    if fault.end is None:
        return
    yield env.timeout(fault.end - env.now)
    if isinstance(fault, Byzantine):
        condition.byzantine = False
    else:
        setattr(condition, _CONDITION_FIELD[fault.kind], 0.0)
    emit({"t": runtime.now, "event": "fault_end", "fault": fault.kind, "robot": robot})


def _network_fault(
    fault: MessageLoss | MessageDelay, runtime: RobotControl
) -> Generator[simpy.Event, Any, None]:
    env, network = runtime.env, runtime.network
    assert network is not None  # install refuses network faults without a network
    if fault.start:
        yield env.timeout(fault.start)
    runtime.emit({"t": runtime.now, "event": "fault_start", "fault": fault.kind})
    loss, delay = network.config.loss, network.config.delay  # restored when the window ends
    if isinstance(fault, MessageLoss):
        network.set_loss(fault.loss)
    else:
        network.set_delay(fault.delay)
    if fault.end is None:
        return
    yield env.timeout(fault.end - env.now)
    if isinstance(fault, MessageLoss):
        network.set_loss(loss)
    else:
        network.set_delay(delay)
    runtime.emit({"t": runtime.now, "event": "fault_end", "fault": fault.kind})
