"""The testbed's fault schedules on a foreign env: the same models, processes and streams.

A :class:`~faults.schedule.FaultSchedule` is installed as it is in the box runtime
(``faults.schedule.install``: one SimPy process per fault and targeted agent, each
drawing from its own child of the run's fault stream) on a small SimPy clock of its
own, :class:`FaultClock`, which plays the runtime's part (``faults.robots.RobotControl``)
and is advanced tick by tick. What the box world's sensor effects do is specific to its
observation layout (a blanked window, noise in absolute units clipped at 0), so the
sensor effects are re-stated here for any ``Box`` (:func:`sense`); actuator slip is the
box world's own :func:`faults.robots.slips`.

The message kinds (``byzantine``, ``message_loss``, ``message_delay``) act on a
communicating policy's messages and need a network (``clocks.network``); without one
:func:`check_schedule` refuses them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import simpy
from gymnasium import spaces

from faults.network import Network
from faults.robots import RobotCondition
from faults.schedule import FaultSchedule, install
from testbed.world.events import TraceEvent

SUPPORTED = (
    "crash_stop",
    "crash_recover",
    "outage",
    "sensor_dropout",
    "sensor_noise",
    "actuator_slip",
)
#: the kinds that act on a communicating policy's messages (with a network)
MESSAGE_KINDS = ("byzantine", "message_loss", "message_delay")
SENSOR_KINDS = ("sensor_dropout", "sensor_noise")
COUNTERS = (
    "crashes",
    "recoveries",
    "down_ticks",
    "dropouts",
    "noisy_senses",
    "slips",
    "forged",
)


def check_schedule(schedule: FaultSchedule, messages: bool = False) -> None:
    """A one-line ``ValueError`` for a fault kind a foreign env cannot have: the message
    kinds need ``messages`` (a network, for a communicating policy's messages)."""
    for index, fault in enumerate(schedule.faults):
        if fault.kind in MESSAGE_KINDS and not messages:
            raise ValueError(
                f"faults[{index}]: {fault.kind} acts on messages, and this run has no network "
                "(give [runtime.network] and a communicating policy, testbed.foreign.messages)"
            )
        if fault.kind not in SUPPORTED and fault.kind not in MESSAGE_KINDS:
            raise ValueError(
                f"faults[{index}]: {fault.kind} has no meaning for a foreign env; supported: "
                f"{', '.join(SUPPORTED + MESSAGE_KINDS)}"
            )


@dataclass(frozen=True)
class _Seeds:
    faults: np.random.SeedSequence


@dataclass
class FaultClock:
    """The fault processes of one episode on their own SimPy clock, one condition per agent.

    Time is in ticks. :meth:`advance` runs every fault event up to and including the
    instant ``tick``; an agent is *down at tick k* if it is down at the instant k (a down
    interval ``[a, b)`` covers ticks ``ceil(a)`` .. ``ceil(b) - 1``; one falling between two
    ticks is counted as a crash and a recovery but takes no tick).
    """

    n_robots: int
    fault_seed: np.random.SeedSequence
    env: simpy.Environment = field(default_factory=simpy.Environment)
    network: Network | None = None  # a communicating policy's messages, when configured
    conditions: list[RobotCondition] = field(default_factory=list)
    counts: list[dict[str, int]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.conditions = [RobotCondition() for _ in range(self.n_robots)]
        self.counts = [dict.fromkeys(COUNTERS, 0) for _ in range(self.n_robots)]

    @property
    def seeds(self) -> _Seeds:
        return _Seeds(self.fault_seed)

    def install(self, schedule: FaultSchedule) -> None:
        check_schedule(schedule, self.network is not None)
        if schedule.faults:
            install(schedule, self)

    def advance(self, instant: float) -> None:
        """Run every fault (and message) event up to and including ``instant``; the clock
        then stands at ``instant`` (SimPy's ``run(until=)`` stops short of events at its
        own instant: they are stepped here)."""
        env = self.env
        if instant > env.now:
            env.run(until=instant)
        while env.peek() <= instant:
            env.step()

    # -- faults.robots.RobotControl ---------------------------------------------------------
    def condition(self, robot: int) -> RobotCondition:
        return self.conditions[robot]

    def crash(self, robot: int, cause: str) -> None:
        if self.conditions[robot].up:
            self.conditions[robot].up = False
            self.counts[robot]["crashes"] += 1
            if self.network is not None:
                self.network.set_up(robot, False)

    def recover(self, robot: int, cause: str) -> None:
        if not self.conditions[robot].up:
            self.conditions[robot].up = True
            self.counts[robot]["recoveries"] += 1
            if self.network is not None:
                self.network.set_up(robot, True)

    @property
    def now(self) -> float:
        return float(self.env.now)

    def emit(self, event: TraceEvent) -> None:
        pass  # no trace of fault events yet: the counters say what happened


def sensor_problem(space: spaces.Space[object], noisy: bool, unit: float | None) -> str | None:
    """Why sensor faults cannot act on observations of ``space`` with noise in ``unit``s
    (None: the Box's width) (None: they can)."""
    if not isinstance(space, spaces.Box):
        return f"sensor faults need a Box observation space, got {space}"
    bounded = np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    if noisy and unit is None and not bounded:
        return (
            f"sensor_noise needs finite Box bounds (its std is a fraction of them), got {space}; "
            "or give env.noise_unit, the observation units of one std"
        )
    return None


def sense(
    obs: np.ndarray,
    condition: RobotCondition,
    space: spaces.Box,
    fill: str,
    last: np.ndarray | None,
    counts: dict[str, int],
    unit: float | None = None,
) -> np.ndarray:
    """What an agent with this condition senses of ``obs`` (a new array when degraded).

    Noise: ``N(0, (std * u)**2)`` per element with ``u`` the ``unit`` (default: the
    space's width ``high - low``), clipped to the bounds (infinite ones clip nothing), in
    the space's dtype. Dropout (probability ``p``): zeros, or with ``fill == "last"`` the last
    observation the agent received (zeros before the first). Each fault in force draws
    at every sense, whether the other one hits or not, so that one fault's level never
    moves the other's draws.
    """
    noise = None
    if condition.sensor_noise > 0.0:
        standard = condition.streams["sensor_noise"].standard_normal(np.shape(obs))
        width = (space.high - space.low) if unit is None else unit
        noise = standard * (condition.sensor_noise * width)
    dropped = condition.sensor_dropout > 0.0 and bool(
        condition.streams["sensor_dropout"].random() < condition.sensor_dropout
    )
    if dropped:
        counts["dropouts"] += 1
        if fill == "last" and last is not None:
            return last.copy()
        return np.zeros_like(obs)
    if noise is None:
        return obs
    counts["noisy_senses"] += 1
    noisy = np.clip(np.asarray(obs, dtype=np.float64) + noise, space.low, space.high)
    return noisy.astype(space.dtype)
