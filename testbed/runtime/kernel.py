"""The runtime kernel: robots on their own clocks, one robot loop, a resolver, a network.

Every robot is one SimPy process running one loop, in both modes:

    sense -> decide -> (latency) -> act through the resolver -> maybe broadcast -> sleep

* **sense**: its local observation (``testbed.world.observe.Sensor``), degraded
  by sensor faults; for communicating policies also ``b_i``, the policy's
  integration of the latest message of each teammate with its age in the
  robot's control periods (``testbed.runtime.messaging``, the model of
  ``testbed.world.comms``).
* **decide**: the policy protocol (``testbed.world.protocol``), with the robot's own
  policy stream.
* **act**: the resolver (``testbed.runtime.resolvers``) applies the action at
  its instant (asynchronous mode) or at the tick's barrier through
  ``rules.step`` (lock-step mode, exactly the batched world's transition).
* **broadcast**: if the gate opened, the message goes to the network model.
* **sleep**: until the next control instant, every ``period`` (or
  ``periods[i]``), each interval stretched by the clock's jitter.

Crashes (``faults.schedule``, through :class:`faults.robots.RobotControl`)
void a decision in progress, end the robot's grip and stop it until it
recovers; a recovered robot holds no messages.

Seeds: the root seed is split with ``SeedSequence`` into independent, named
streams (:func:`run_seeds`): the world, each robot's clock, each robot's
policy, the network (each link below it) and the faults (each fault and each
robot it targets below it). Nothing draws from another's stream, so a policy
that draws more random numbers (exploration, a random walk) cannot move the
clocks, the network or the fault instants of a run, and two policies run
from one root seed play the same world on the same clocks.

Scoring is :mod:`testbed.runtime.scoring`.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

import numpy as np
import simpy

from faults.network import Network
from faults.robots import RobotCondition, degrade_observation
from faults.schedule import FaultSchedule, install
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.messaging import Messaging
from testbed.runtime.record import EpisodeRecord, Trace
from testbed.runtime.resolvers import ApplyNow, Barrier, Resolver
from testbed.runtime.scoring import Scoring
from testbed.runtime.seeds import run_seeds
from testbed.world import protocol
from testbed.world.events import TraceEvent
from testbed.world.observe import Sensor
from testbed.world.protocol import Policy, PolicyError, one_action
from testbed.world.rules import Outcome
from testbed.world.scenario import Scenario
from testbed.world.state import WorldState, draw_episode, initial_state


def snapshot(state: WorldState, t: float) -> dict[str, Any]:
    """World 0 of ``state`` at time ``t`` as plain JSON-ready lists (for replays)."""
    return {
        "t": float(t),
        "robot_pos": state.robot_pos[0].tolist(),
        "alive": state.alive[0].tolist(),
        "box_pos": state.box_pos[0].tolist(),
        "box_weight": state.box_weight[0].tolist(),
        "box_active": state.box_active[0].tolist(),
        "lifted": int(state.lifted[0]),
    }


def from_snapshot(snap: dict[str, Any], scenario: Scenario) -> WorldState:
    """The (one-world) state a :func:`snapshot` holds, for drawing: positions, liveness,
    boxes and the lifted count (the box queue is not in a snapshot; it is left empty)."""
    arr = np.asarray
    return WorldState(
        robot_pos=arr([snap["robot_pos"]]),
        alive=arr([snap["alive"]]),
        capacity=arr([scenario.team.capacities]),
        box_pos=arr([snap["box_pos"]]),
        box_weight=arr([snap["box_weight"]]),
        box_active=arr([snap["box_active"]]),
        spawned=arr([0]),
        lifted=arr([snap["lifted"]]),
        t=arr([int(snap["t"])]),
        queue_weight=np.zeros((1, 1)),
        queue_u=np.zeros((1, 1)),
    )


class Runtime:
    """One episode of one scenario under one policy, run on a SimPy event scheduler."""

    def __init__(
        self,
        scenario: Scenario,
        policy: Policy,
        config: RuntimeConfig | None = None,
        seed: int = 0,
        faults: FaultSchedule | None = None,
        keep_history: bool = False,
        snapshot_every: float | None = None,
    ) -> None:
        self.scenario = scenario
        self.policy = policy
        self.config = config = config or RuntimeConfig()
        self.n_robots = n = scenario.n_robots
        if config.periods is not None and len(config.periods) != n:
            raise ValueError(f"periods: need {n} values, got {len(config.periods)}")
        if config.lockstep and faults is not None and faults.faults:
            raise ValueError("lockstep: faults must be empty in lock-step mode")
        self.seed = seed
        self.seeds = run_seeds(seed, n)
        self.env = simpy.Environment()
        self.state: WorldState = initial_state(
            scenario, [draw_episode(np.random.default_rng(self.seeds.world), scenario)]
        )
        self.clock_rngs = [np.random.default_rng(s) for s in self.seeds.clocks]
        self.policy_rngs = [np.random.default_rng(s) for s in self.seeds.policies]
        self.conditions = [RobotCondition() for _ in range(n)]
        self.trace: Trace | None = Trace() if config.trace else None
        self.horizon = config.horizon or scenario.horizon * config.period
        self.record = EpisodeRecord(seed=seed, horizon=self.horizon)
        self.scoring = Scoring(self.record, scenario.rewards)
        self.history: list[WorldState] | None = [self.state] if keep_history else None
        self.rewards_history: list[np.ndarray] = []
        self.finished = self.env.event()
        self.snapshots: list[dict[str, Any]] = []
        self._snapshot_every = snapshot_every

        self._window = (2 * scenario.sight_radius + 1) ** 2
        self._sensor = Sensor(scenario)
        self._epoch = [0] * n  # bumped by every crash: decisions in progress void
        self._robot_ids = [np.array([i]) for i in range(n)]  # batch-of-one indices
        for ids in self._robot_ids:
            ids.flags.writeable = False
        self._recovered = [self.env.event() for _ in range(n)]
        self._down_since = np.full(n, np.nan)
        self.network: Network | None = None
        if config.network is not None:
            # the runtime runs to its own end and settles before every look and record:
            # copies in flight need no keep-alive timer
            self.network = Network(
                self.env, n, config.network, self.seeds.network, self.trace, keep_alive=False
            )
        self.messaging: Messaging | None = None
        talker = protocol.communicating(policy)
        if talker is not None:
            self.messaging = Messaging(
                talker,
                n,
                self.network,
                self.scoring,
                [config.period_of(i) for i in range(n)],
                self._window,
                lambda: self.state.robot_pos[0],
            )
        self.resolver: Resolver
        if config.lockstep:
            self.resolver = Barrier(
                self,
                scenario,
                self.scoring,
                self.emit,
                self._stepped,
                self._finish,
                self.trace is not None,
            )
        else:
            self.resolver = ApplyNow(
                self,
                scenario,
                self.scoring,
                self.conditions,
                config.grip_window,
                self.emit,
                self.trace is not None,
            )
        if faults is not None and faults.faults:
            install(faults, self)

    # -- the episode --------------------------------------------------------------------------
    def run(self) -> EpisodeRecord:
        """Run the episode to its K-th lift or its horizon and return its record."""
        protocol.reset(self.policy)
        for i in range(self.n_robots):
            self.env.process(self._robot(i))
        if self._snapshot_every:
            self.env.process(self._snapshotter(self._snapshot_every))
        if self.trace is not None:
            state = self.state
            self.emit(
                {
                    "t": self.now,
                    "event": "start",
                    "robot_pos": state.robot_pos[0],
                    "box_pos": state.box_pos[0],
                    "box_weight": state.box_weight[0],
                    "queue_weight": state.queue_weight[0],
                    "queue_u": state.queue_u[0],
                }
            )
        end = self.env.timeout(self.horizon)
        self.env.run(until=self.env.any_of([self.finished, end]))
        self._close()
        return self.record

    def _robot(self, i: int) -> Generator[simpy.Event, Any, None]:
        """Robot ``i``'s one loop: sense, decide, act, maybe broadcast, sleep."""
        clock, rng = self.clock_rngs[i], self.policy_rngs[i]
        config, env = self.config, self.env
        period, phase = config.period_of(i), config.phase
        latency, jitter = config.latency, config.jitter
        condition, ids, epochs = self.conditions[i], self._robot_ids[i], self._epoch
        policy, resolver, messaging = self.policy, self.resolver, self.messaging
        # a policy that integrates and decides in one step (protocol.Hearing) is asked so
        hearing = protocol.hearing(policy) if messaging is not None else None
        if phase == "random":
            yield env.timeout(float(clock.uniform(0.0, period)))
        elif isinstance(phase, tuple):
            yield env.timeout(float(phase[i]))
        lockstep, tick, horizon = config.lockstep, 0, self.horizon
        while True:
            if env.now >= horizon:  # the episode is over at its horizon: no decision there
                return
            if not condition.up:
                yield self._recovered[i]
                continue
            epoch = epochs[i]
            obs = self._sense(i)
            if hearing is not None:
                assert messaging is not None
                messages, ages = messaging.heard(i, env.now)
            else:
                integrated = messaging.integrated(i, env.now) if messaging is not None else None
            try:
                if hearing is not None:
                    decision = hearing.act_heard(obs[None], ids, messages, ages, rng)
                else:
                    decision = policy.act(obs[None], ids, integrated, rng)
            except PolicyError:
                raise
            except Exception as err:  # the policy's own code failed
                raise PolicyError(
                    f"policy {policy.name!r} raised {type(err).__name__} deciding for robot "
                    f"{i} at t={env.now:.2f}: {err}"
                ) from err
            action = one_action(decision, policy.name, i)
            if latency > 0:
                yield env.timeout(latency)
            if epochs[i] == epoch:  # not crashed while deciding
                wait = resolver.act(i, action)
                if wait is not None:
                    yield wait
                if messaging is not None:
                    messaging.broadcast(i, obs, decision, condition)
            if lockstep:  # ticks at exact multiples of the period, never a drifting sum
                tick += 1
                yield env.timeout(max(tick * period - env.now, 0.0))
                continue
            stretch = 1.0 + clock.uniform(-1.0, 1.0) * jitter if jitter else 1.0
            yield env.timeout(period * stretch)

    def _sense(self, i: int) -> np.ndarray:
        obs = self._sensor.one(self.state, 0, i)
        cond = self.conditions[i]
        if cond.sensor_dropout or cond.sensor_noise:
            obs = degrade_observation(obs, cond, self._window)
        return obs

    def after_lift(self) -> None:
        """After any lift: the K-th ends the episode (lock-step: at the end of its tick)."""
        if self.state.lifted[0] >= self.scenario.task_size and not self.finished.triggered:
            self.record.completed = True
            if self.config.lockstep:  # tick k's step ends at k + 1, as in the batched world
                self.record.completion_time = float(self.state.t[0]) * self.config.period
            else:
                self.record.completion_time = float(self.env.now)
            self.finished.succeed()

    def _stepped(self, state: WorldState, outcome: Outcome) -> None:
        self.rewards_history.append(outcome.rewards[0])
        if self.history is not None:
            self.history.append(state)

    def _finish(self) -> None:
        if not self.finished.triggered:
            self.finished.succeed()

    def _snapshotter(self, every: float) -> Generator[simpy.Event, Any, None]:
        while True:
            self.snapshots.append(snapshot(self.state, self.env.now))
            yield self.env.timeout(every)

    def _close(self) -> None:
        now = self.env.now
        if self._snapshot_every:
            self.snapshots.append(snapshot(self.state, now))
        down = ~np.isnan(self._down_since)
        self.record.robot_downtime += float(np.sum(now - self._down_since[down]))
        self.record.boxes_lifted = int(self.state.lifted[0])
        self.resolver.close()
        if self.network is not None:
            stats = self.network.stats
            self.record.messages_delivered = int(stats.delivered)
            self.record.messages_dropped = int(stats.dropped)
            self.record.messages_duplicated = int(stats.duplicated)
            if stats.delivered:
                self.record.mean_delivery_delay = float(stats.total_delay / stats.delivered)
        if self.messaging is not None:
            self.record.mean_age_at_use = self.messaging.mean_age
        record = self.record
        self.emit(
            {
                "t": self.now,
                "event": "end",
                "completed": record.completed,
                "lifted": record.boxes_lifted,
            }
        )

    # -- robot faults (faults.robots.RobotControl) ----------------------------------------------
    def condition(self, robot: int) -> RobotCondition:
        return self.conditions[robot]

    def crash(self, robot: int, cause: str) -> None:
        """Stop a robot now: it becomes an obstacle and its decision in progress is discarded."""
        cond = self.conditions[robot]
        if not cond.up:
            return
        cond.up = False
        self._epoch[robot] += 1
        self.resolver.release(robot)
        self._down_since[robot] = self.env.now
        self._set_up(robot, False)
        self.emit({"t": self.now, "event": "crash", "robot": robot, "cause": cause})

    def recover(self, robot: int, cause: str) -> None:
        """Restart a crashed robot with an empty inbox and no remembered messages."""
        cond = self.conditions[robot]
        if cond.up:
            return
        cond.up = True
        self.record.robot_downtime += float(self.env.now - self._down_since[robot])
        self._down_since[robot] = np.nan
        if self.messaging is not None:
            self.messaging.forget(robot)
        self._set_up(robot, True)
        event, self._recovered[robot] = self._recovered[robot], self.env.event()
        event.succeed()
        self.emit({"t": self.now, "event": "recover", "robot": robot, "cause": cause})

    def _set_up(self, robot: int, up: bool) -> None:
        """The robot's live flag in the world and on the network."""
        alive = self.state.alive.copy()
        alive[0, robot] = up
        self.state = self.state.with_alive(alive)
        if self.network is not None:
            self.network.set_up(robot, up)

    # -- tracing ----------------------------------------------------------------------------------
    @property
    def now(self) -> float:
        """The simulated time, in control periods."""
        return float(self.env.now)

    def emit(self, event: TraceEvent) -> None:
        """Append ``event`` (stamped now) to the trace, if the run keeps one."""
        if self.trace is not None:
            if self.network is not None:  # copies due by now enter the trace first: time order
                self.network.settle()
            self.trace(event)
