"""Robot faults: the condition a fault model can change on a robot, and what the runtime obeys.

The runtime keeps one :class:`RobotCondition` per robot and reads it at every
decision; fault processes (see ``faults.schedule``) change it on schedule and
call :class:`RobotControl` for the two transitions that need the runtime's
help, crash and recovery. Semantics:

* crash: the robot stops at once. A decision in progress is discarded, it
  moves, lifts and sends nothing, and it is an obstacle on its cell. Copies
  addressed to it are dropped by the network.
* recover: the robot restarts with an empty inbox and no memory of messages.
* sensor dropout ``p``: each sense fails with probability p; the robot then
  sees an empty window (no boxes, robots or obstacles), only its own features.
* sensor noise ``std``: Gaussian noise of that std is added to the box and
  robot channels of the window, clipped at 0.
* actuator slip ``p``: each move fails with probability p (the robot stays).
* byzantine: the robot broadcasts false box reports (its message is built
  from a window whose box channel is replaced by random boxes).
* disturbance robots are not a fault here: they are robots with too little
  capacity, set by the scenario's team.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    import simpy

    from faults.network import Network
    from testbed.world.events import TraceEvent


@dataclass
class RobotCondition:
    """What faults currently do to one robot.

    ``streams`` holds, per fault kind in force (``sensor_dropout``, ``sensor_noise``,
    ``actuator_slip``, ``byzantine``), the generator of the fault that set it: each
    effect draws from its own fault's stream, never from the robot's clock or policy
    streams, so a policy that draws more (or fewer) random numbers cannot move a
    fault's draws, and a fault cannot move the policy's.
    """

    up: bool = True
    sensor_dropout: float = 0.0
    sensor_noise: float = 0.0
    actuator_slip: float = 0.0
    byzantine: bool = False
    streams: dict[str, np.random.Generator] = field(default_factory=dict)


class FaultStreams(Protocol):
    """The part of a run's seeds that faults draw from."""

    @property
    def faults(self) -> np.random.SeedSequence: ...


class RobotControl(Protocol):
    """The runtime's side of faults: its clock, streams and network, robots, and trace."""

    n_robots: int
    env: simpy.Environment
    network: Network | None  # None without a network

    @property
    def seeds(self) -> FaultStreams: ...  # testbed.runtime.seeds.RunSeeds

    def condition(self, robot: int) -> RobotCondition: ...

    def crash(self, robot: int, cause: str) -> None: ...

    def recover(self, robot: int, cause: str) -> None: ...

    @property
    def now(self) -> float: ...  # the simulated time, in control periods

    def emit(self, event: TraceEvent) -> None: ...


# The window channels each sensor fault touches (observation layout: boxes, robots,
# obstacles, then the robot's own features): dropout blanks all three, noise the first two.
DROPOUT_CHANNELS, NOISE_CHANNELS = 3, 2


def blank_window(sensed: np.ndarray, window: int) -> None:
    """A failed sense, in place on the last axis: an empty window, own features kept."""
    sensed[..., : DROPOUT_CHANNELS * window] = 0.0


def add_sensor_noise(sensed: np.ndarray, noise: np.ndarray, window: int) -> None:
    """Sensor noise, in place on the last axis: ``noise`` (shaped like the noisy channels)
    added to the box and robot channels, clipped at 0."""
    part = sensed[..., : NOISE_CHANNELS * window]
    np.maximum(part + noise.astype(part.dtype, copy=False), 0.0, out=part)


def degrade_observation(obs: np.ndarray, condition: RobotCondition, window: int) -> np.ndarray:
    """The observation a robot with this condition senses (a copy; ``obs`` is float32 [D]).

    ``window`` is S*S, the size of one channel block of the observation layout.
    Dropout and noise draw from their own faults' streams (``condition.streams``).
    """
    sensed = obs.copy()
    dropout = condition.sensor_dropout
    if dropout > 0.0 and condition.streams["sensor_dropout"].random() < dropout:
        blank_window(sensed, window)
    if condition.sensor_noise > 0.0:
        rng = condition.streams["sensor_noise"]
        size = NOISE_CHANNELS * window
        add_sensor_noise(sensed, rng.normal(0.0, condition.sensor_noise, size=size), window)
    return sensed


def byzantine_view(obs: np.ndarray, window: int, rng: np.random.Generator) -> np.ndarray:
    """The observation a byzantine robot pretends to have: random boxes of weight 1 or 2."""
    fake = obs.copy()
    boxes = np.zeros(window, dtype=np.float32)
    cells = rng.choice(window, size=rng.integers(1, 4), replace=False)
    boxes[cells] = rng.choice([1.0, 2.0], size=cells.size)
    fake[:window] = boxes
    return fake


def slips(condition: RobotCondition) -> bool:
    """Whether this move fails to actuator slip (a draw from the slip fault's stream)."""
    if condition.actuator_slip <= 0.0:
        return False
    return bool(condition.streams["actuator_slip"].random() < condition.actuator_slip)
