"""A bring-your-own *communicating* policy, with a message format of its own.

``Beacon`` is the wall follower (``examples.wall_follower``) that talks: a
robot that sees a box broadcasts where it is, ``[row, col, weight]`` in grid
units (3 floats; ``[-1, -1, 0]`` when it sees none). A robot that sees no box
itself heads for the freshest box a teammate reported. It shows the whole
communicating protocol (``testbed.world.protocol.Communicating``):

* ``message_size`` and ``encode(obs)``: the format, chosen by the policy;
* ``integrated_size`` and ``integrate(messages, ages, receiver)``: what the
  policy makes of the latest message of each teammate and its age in control
  periods; here ``[row, col, weight, age]`` of the freshest report (or
  ``[-1, -1, 0, inf]``);
* ``act(..., integrated)`` returns the gate (``send``) and the message.

The runtime and campaigns deliver these messages without knowing their
format: ``target = "examples.beacon:Beacon"`` (see ``examples/byo_policy.toml``).
"""

from __future__ import annotations

import numpy as np

from examples.wall_follower import MOVES, policy, window_side
from testbed.world.protocol import Decision
from testbed.world.scenario import Action, Scenario

NOTHING = np.array([-1.0, -1.0, 0.0], dtype=np.float32)


class Beacon:
    """The wall follower, plus box reports to and from teammates."""

    name = "beacon"
    communicates = True
    message_size = 3
    integrated_size = 4

    def __init__(self, scenario: Scenario | None = None) -> None:
        self.grid = (scenario or Scenario()).grid_size

    def _where(self, obs: np.ndarray) -> tuple[int, int]:
        scale = self.grid - 1
        return round(float(obs[-3]) * scale), round(float(obs[-2]) * scale)

    def encode(self, obs: np.ndarray) -> np.ndarray:
        """Each robot's report: the nearest box it sees, in absolute cells."""
        out = np.tile(NOTHING, (len(obs), 1))
        for k, o in enumerate(obs):
            side = window_side(o)
            r = side // 2
            seen = np.argwhere(o[: side * side].reshape(side, side) > 0)
            if len(seen):
                dr, dc = min(seen.tolist(), key=lambda c: abs(c[0] - r) + abs(c[1] - r))
                row, col = self._where(o)
                weight = o[dr * side + dc]
                out[k] = (row + dr - r, col + dc - r, weight)
        return out

    def integrate(self, messages: np.ndarray, ages: np.ndarray, receiver: np.ndarray) -> np.ndarray:
        """The freshest teammate report of a box: ``[row, col, weight, age]``."""
        out = np.tile(np.array([-1.0, -1.0, 0.0, np.inf], dtype=np.float32), (len(messages), 1))
        for k in range(len(messages)):
            best = np.inf
            for sender in range(messages.shape[1]):
                report = messages[k, sender]
                age = ages[k, sender]
                if sender != receiver[k] and report[2] > 0 and age < best:
                    best = age
                    out[k] = (*report, age)
        return out

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        actions = np.array([policy(o) for o in obs], dtype=np.int64)
        messages = self.encode(obs)
        if integrated is not None:
            for k, o in enumerate(obs):
                sees_box = messages[k, 2] > 0
                report = integrated[k]
                if not sees_box and report[2] > 0 and actions[k] != Action.LIFT:
                    actions[k] = self._towards(o, report[:2], int(actions[k]))
        return Decision(actions=actions, send=messages[:, 2] > 0, message=messages)

    def _towards(self, obs: np.ndarray, target: np.ndarray, fallback: int) -> int:
        """A free step that brings the robot closer to ``target`` (else ``fallback``)."""
        side = window_side(obs)
        r, cells = side // 2, side * side
        blocked = (
            (obs[:cells] > 0) | (obs[cells : 2 * cells] > 0) | (obs[2 * cells : 3 * cells] > 0)
        )
        row, col = self._where(obs)
        for action, (dr, dc) in MOVES.items():
            closer = abs(target[0] - row - dr) + abs(target[1] - col - dc) < abs(
                target[0] - row
            ) + abs(target[1] - col)
            if closer and not blocked[(r + dr) * side + (r + dc)]:
                return int(action)
        return fallback
