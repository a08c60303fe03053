"""How a decided action takes effect: at its instant, or at the tick's barrier.

The robot loop (``testbed.runtime.kernel``) is the same in both modes; it
hands each carried-out action to a resolver:

* :class:`ApplyNow` (asynchronous runtime): the action takes effect at its
  instant through the rulebook. A move is ``rules.move_one``; a ``lift``
  starts a grip held for ``grip_window``, and at each grip instant the lift
  rule is applied with every live robot whose grip still holds lifting, so a
  box is lifted at the instant the summed capacity of live grippers reaches
  its weight. A grip that ends without a lift (it expired, the robot did
  something else, crashed, or the episode ended) is one failed lift.
* :class:`Barrier` (lock-step): every robot's action of a tick waits for the
  others; the last one resolves them all with ``rules.step``, the batched
  world's transition, and releases the tick.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
import simpy

from faults.robots import RobotCondition, slips
from testbed.runtime.scoring import Scoring
from testbed.world import rules
from testbed.world.events import Lift, Move, TraceEvent
from testbed.world.scenario import Action, Scenario
from testbed.world.state import WorldState

_UP, _RIGHT, _LIFT = int(Action.UP), int(Action.RIGHT), int(Action.LIFT)  # plain ints: hot path
_STAY = int(Action.STAY)

Emit = Callable[[TraceEvent], None]


class World(Protocol):
    """What a resolver changes: the one shared world, and what follows a lift."""

    state: WorldState
    env: simpy.Environment

    @property
    def now(self) -> float: ...

    def after_lift(self) -> None: ...


class Resolver(Protocol):
    def act(self, i: int, action: int) -> simpy.Event | None:
        """Carry out robot ``i``'s action; an event to wait for before going on, or None."""
        ...

    def release(self, i: int) -> None:
        """Robot ``i`` stops acting (it crashed): whatever it held ends now."""
        ...

    def close(self) -> None:
        """The episode ends now."""
        ...


class ApplyNow:
    """Continuous time: each action at its own instant; grips held for ``grip_window``."""

    def __init__(
        self,
        world: World,
        scenario: Scenario,
        scoring: Scoring,
        conditions: list[RobotCondition],
        grip_window: float,
        emit: Emit,
        tracing: bool,
    ) -> None:
        self.world, self.scenario, self.scoring = world, scenario, scoring
        self.conditions, self.grip_window, self.emit = conditions, grip_window, emit
        self.tracing = tracing
        n = scenario.n_robots
        self.grip_until = np.full(n, -np.inf)  # -inf: no grip held
        self._robots = np.arange(n)

    def act(self, i: int, action: int) -> None:
        world = self.world
        self.scoring.decision()
        if self.tracing:
            self.emit({"t": world.now, "event": "decide", "robot": i, "action": action})
        self.release(i)  # any new decision ends the robot's previous grip
        if _UP <= action <= _RIGHT:
            if slips(self.conditions[i]):
                self.emit({"t": world.now, "event": "slip", "robot": i})
                return None
            before = world.state.robot_pos[0, i].copy() if self.tracing else None
            world.state, blocked = rules.move_one(world.state, 0, i, action, self.scenario)
            if blocked:
                self.scoring.collision()
            if self.tracing:
                to = world.state.robot_pos[0, i]
                move: Move = {
                    "t": world.now,
                    "event": "move",
                    "robot": i,
                    "frm": before,
                    "to": to,
                    "ok": not blocked,
                }
                self.emit(move)
        elif action == _LIFT:
            now = world.env.now
            self.grip_until[i] = now + self.grip_window
            gripping = (self.grip_until > now) | (self._robots == i)
            actions = np.where(gripping & world.state.alive[0], _LIFT, _STAY)[None]
            self.emit({"t": world.now, "event": "grip", "robot": i})
            self._lift(actions)
        return None

    def _lift(self, actions: np.ndarray) -> None:
        """The lift rule at this instant. Only the lifters' shares count here: a grip
        that lifts nothing is charged once, when it ends, not at every instant the rule
        is re-applied to it."""
        world = self.world
        world.state, outcome = rules.act(world.state, actions, self.scenario)
        if not outcome.lifted_now[0]:
            return
        self.scoring.lifted(float(outcome.rewards[outcome.lift_success].sum()))
        lifters = np.nonzero(outcome.lift_success[0])[0]
        for r in lifters:
            self._end_grip(int(r), lifted=True)
        for slot in np.nonzero(outcome.lifted_slots[0])[0]:
            weight = float(outcome.lifted_weight[0, slot])
            lift: Lift = {
                "t": world.now,
                "event": "lift",
                "slot": int(slot),
                "weight": weight,
                "robots": lifters,
            }
            self.emit(lift)
        world.after_lift()

    def release(self, i: int) -> None:
        self._end_grip(i, lifted=False)

    def _end_grip(self, i: int, lifted: bool) -> None:
        if self.grip_until[i] > -np.inf:
            if not lifted:
                self.scoring.failed_lift()
            self.grip_until[i] = -np.inf

    def close(self) -> None:
        for i in range(len(self.grip_until)):  # grips still held at the end never lifted
            self.release(i)


class Barrier:
    """Lock-step: the actions of a tick are resolved together by ``rules.step``."""

    def __init__(
        self,
        world: World,
        scenario: Scenario,
        scoring: Scoring,
        emit: Emit,
        on_step: Callable[[WorldState, rules.Outcome], None],
        finish: Callable[[], None],
        tracing: bool,
    ) -> None:
        self.world, self.scenario, self.scoring, self.emit = world, scenario, scoring, emit
        self.on_step, self.finish, self.tracing = on_step, finish, tracing
        self.pending: dict[int, int] = {}
        self.tick_done = world.env.event()

    def act(self, i: int, action: int) -> simpy.Event:
        self.pending[i] = action
        if self.tracing:
            now = self.world.now
            self.emit({"t": now, "event": "decide", "robot": i, "action": action})
        done = self.tick_done
        if len(self.pending) == self.scenario.n_robots:
            self._resolve()
        return done

    def _resolve(self) -> None:
        world, n = self.world, self.scenario.n_robots
        actions = np.array([[self.pending[i] for i in range(n)]])
        world.state, outcome = rules.step(world.state, actions, self.scenario)
        self.scoring.tick(outcome, n)
        self.on_step(world.state, outcome)
        if outcome.lifted_now[0]:
            slots = np.nonzero(outcome.lifted_slots[0])[0]
            self.emit({"t": world.now, "event": "lift", "slots": slots})
        world.after_lift()
        if outcome.truncated[0]:
            self.finish()
        self.pending = {}
        done, self.tick_done = self.tick_done, world.env.event()
        done.succeed()

    def release(self, i: int) -> None:
        raise RuntimeError(
            f"lock-step: robot {i} cannot stop; the barrier waits for every robot each tick "
            "(faults are refused in lock-step mode)"
        )

    def close(self) -> None:
        return None
