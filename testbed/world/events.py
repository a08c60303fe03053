"""The kinds of event a run's trace holds, one typed record each.

A trace (``testbed.runtime.record.Trace``) is the list of these in time order; each is a
plain dict (a ``TypedDict``), so a trace is JSON Lines as it stands and reads back as
it was written. Every event has ``t``, the simulated time in control periods, and
``event``, its kind. The runtime emits the robots' events, the fault schedule the
fault windows, and the network (``faults.network``) each message copy's fate.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, NotRequired, TypedDict

import numpy as np


class Start(TypedDict):
    """The episode's first world: robots, boxes on the grid, and the box queue."""

    t: float
    event: Literal["start"]
    robot_pos: np.ndarray  # int [N, 2]
    box_pos: np.ndarray
    box_weight: np.ndarray
    queue_weight: np.ndarray
    queue_u: np.ndarray


class Decide(TypedDict):
    """A robot chose ``action`` (``testbed.world.scenario.Action``)."""

    t: float
    event: Literal["decide"]
    robot: int
    action: int


class Slip(TypedDict):
    """A robot's move slipped (actuator slip): it stays."""

    t: float
    event: Literal["slip"]
    robot: int


class Move(TypedDict):
    """A robot moved from ``frm`` to ``to``; ``ok`` is False when it was blocked."""

    t: float
    event: Literal["move"]
    robot: int
    frm: np.ndarray | None
    to: np.ndarray
    ok: bool


class Grip(TypedDict):
    """A robot grips the box under it (the asynchronous lift: held for the grip window)."""

    t: float
    event: Literal["grip"]
    robot: int


class Lift(TypedDict):
    """A box was lifted: in continuous time one box (``slot``, ``weight``, the lifting
    ``robots``); in lock-step the tick's lifted box ``slots``."""

    t: float
    event: Literal["lift"]
    slot: NotRequired[int]
    weight: NotRequired[float]
    robots: NotRequired[np.ndarray]
    slots: NotRequired[np.ndarray]


class End(TypedDict):
    """The episode ended: completed or cut at the horizon, with the boxes lifted."""

    t: float
    event: Literal["end"]
    completed: bool
    lifted: int


class Crash(TypedDict):
    """A robot went down; ``cause`` names the fault (``crash_stop``, ``outage``, ...)."""

    t: float
    event: Literal["crash"]
    robot: int
    cause: str


class Recover(TypedDict):
    """A robot came back up (holding no message)."""

    t: float
    event: Literal["recover"]
    robot: int
    cause: str


class FaultWindow(TypedDict):
    """A fault's window opened (``fault_start``) or closed (``fault_end``): on one robot,
    or on the network (no ``robot``)."""

    t: float
    event: Literal["fault_start", "fault_end"]
    fault: str
    robot: NotRequired[int]


class Send(TypedDict):
    """A robot broadcast message ``seq`` (``receiver`` -1: to every teammate)."""

    t: float
    event: Literal["send"]
    sender: int
    receiver: int
    seq: int


class Deliver(TypedDict):
    """A copy of message ``seq`` arrived (``duplicate``: the network's second copy)."""

    t: float
    event: Literal["deliver"]
    sender: int
    receiver: int
    seq: int
    duplicate: bool
    send_time: float


class Drop(TypedDict):
    """A copy of message ``seq`` was lost; ``reason``: one of
    ``faults.network.DROP_REASONS``."""

    t: float
    event: Literal["drop"]
    sender: int
    receiver: int
    seq: int
    reason: str
    duplicate: bool


TraceEvent = (
    Start
    | Decide
    | Slip
    | Move
    | Grip
    | Lift
    | End
    | Crash
    | Recover
    | FaultWindow
    | Send
    | Deliver
    | Drop
)
#: What takes a run's events (``Trace``, or nothing kept).
Tracer = Callable[[TraceEvent], None]
