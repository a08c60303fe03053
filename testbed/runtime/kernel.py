"""The asynchronous runtime: each robot a SimPy process acting on one shared world.

A robot's loop: sense (its local observation, degraded by sensor faults, and
for communicating policies the integrated latest messages of teammates with
their ages), decide through the policy protocol, wait the decision latency,
act through the rulebook (``testbed.rules.act``) at that instant, broadcast
if its gate opened, then sleep until its next control instant.

Lifting in continuous time: ``lift`` starts a grip held for
``grip_window``. At each grip instant the rulebook is applied with every
live robot whose grip still holds lifting, so a box is lifted at the instant
the summed capacity of live grippers reaches its weight. A grip that ends
without a lift (it expired, or the robot did something else) is a failed lift.

In lock-step mode robots sense and decide at the same ticks and a barrier
resolves all actions of a tick with ``testbed.rules.step``: exactly the
batched world's transition.

Seeds: the root seed is split with ``SeedSequence`` into independent, named
streams (:func:`run_seeds`): the world, each robot's clock, each robot's
policy, the network (each link below it) and the faults (each fault and each
robot it targets below it). Nothing draws from another's stream, so a policy
that draws more random numbers (exploration, a random walk) cannot move the
clocks, the network or the fault instants of a run, and two policies run
from one root seed play the same world on the same clocks.

Scoring: every decision a live robot carries out costs ``rewards.step_cost``
(in lock-step mode, one decision per live robot per tick: exactly the
batched world's per-step cost); a lifted box pays ``rewards.lift`` split
among its lifters; a grip that ends without lifting is one failed lift,
charged ``rewards.failed_lift`` once; a broadcast costs
``rewards.message_cost``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import simpy

from faults.robots import RobotCondition, byzantine_view, degrade_observation, slips
from policies.base import Policy
from testbed import rules
from testbed.observe import observe, observe_one
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.record import EpisodeRecord, Trace
from testbed.scenario import Action, Scenario
from testbed.state import WorldState, draw_episode, initial_state

_UP, _RIGHT, _LIFT = int(Action.UP), int(Action.RIGHT), int(Action.LIFT)  # plain ints: hot path


@dataclass(frozen=True)
class RunSeeds:
    """The named streams of one run: who draws from which."""

    world: np.random.SeedSequence  # the episode's layout and box queue, drawn at reset
    clocks: list[np.random.SeedSequence]  # robot i's phase and clock jitter
    policies: list[np.random.SeedSequence]  # robot i's policy draws (exploration, random walks)
    network: np.random.SeedSequence  # split per directed link by the network
    faults: np.random.SeedSequence  # split per fault, then per targeted robot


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


def run_seeds(seed: int, n_robots: int) -> RunSeeds:
    """The independent streams of one run, split from its root seed.

    ``SeedSequence(seed).spawn(4)`` gives world, robots, network and faults; each
    robot's child splits again into its clock and its policy stream. Spawned
    children depend only on their index, so adding a stream never moves another.
    """
    world, robots, network, faults = np.random.SeedSequence(seed).spawn(4)
    per_robot = [robot.spawn(2) for robot in robots.spawn(n_robots)]
    return RunSeeds(
        world=world,
        clocks=[clock for clock, _ in per_robot],
        policies=[policy for _, policy in per_robot],
        network=network,
        faults=faults,
    )


class Runtime:
    """One episode of one scenario under one policy, run on a SimPy event scheduler."""

    def __init__(
        self,
        scenario: Scenario,
        policy: Policy,
        config: RuntimeConfig | None = None,
        seed: int = 0,
        faults: Any = None,
        keep_history: bool = False,
        snapshot_every: float | None = None,
    ) -> None:
        self.scenario = scenario
        self.policy = policy
        self.config = config or RuntimeConfig()
        self.n_robots = scenario.n_robots
        if self.config.periods is not None and len(self.config.periods) != self.n_robots:
            raise ValueError(
                f"periods: need {self.n_robots} values, got {len(self.config.periods)}"
            )
        if self.config.lockstep and faults is not None:
            raise ValueError("lockstep: faults must be empty in lock-step mode")
        self.seed = seed
        self.seeds = run_seeds(seed, self.n_robots)
        self.env = simpy.Environment()
        self.state: WorldState = initial_state(
            scenario, [draw_episode(np.random.default_rng(self.seeds.world), scenario)]
        )
        self.clock_rngs = [np.random.default_rng(s) for s in self.seeds.clocks]
        self.policy_rngs = [np.random.default_rng(s) for s in self.seeds.policies]
        self.conditions = [RobotCondition() for _ in range(self.n_robots)]
        self.trace: Trace | None = Trace() if self.config.trace else None
        self.horizon = self.config.horizon or scenario.horizon * self.config.period
        self.record = EpisodeRecord(seed=seed, horizon=self.horizon)
        self.history: list[WorldState] | None = [self.state] if keep_history else None
        self.rewards_history: list[np.ndarray] = []
        self.finished = self.env.event()
        self.snapshots: list[dict[str, Any]] = []
        self._snapshot_every = snapshot_every

        self._window = (2 * scenario.sight_radius + 1) ** 2
        self._grip_until = np.full(self.n_robots, -np.inf)  # -inf: no grip held
        self._epoch = [0] * self.n_robots  # bumped by every crash: decisions in progress void
        self._robot_ids = [np.array([i]) for i in range(self.n_robots)]  # batch-of-one indices
        for ids in self._robot_ids:
            ids.flags.writeable = False
        self._recovered = [self.env.event() for _ in range(self.n_robots)]
        self._down_since = np.full(self.n_robots, np.nan)
        # latest message of each teammate, per receiver: payload [N, N, M] and send time [N, N]
        self._latest_sent = np.full((self.n_robots, self.n_robots), -np.inf)
        self._latest_payload: np.ndarray | None = None
        self._age_sum, self._age_count = 0.0, 0  # ages of teammates' messages at use
        self.network = self._make_network()
        self._messaging = self.policy.communicates and self.network is not None
        if self.policy.communicates:  # without a network, b_i stays "nothing received"
            from policies.messages import integrate_latest, message_size

            self._integrate = integrate_latest
            self._message_size = message_size(scenario)
            self._latest_payload = np.zeros(
                (self.n_robots, self.n_robots, self._message_size), dtype=np.float32
            )
        if faults is not None:
            from faults.schedule import install

            install(faults, self)

    # -- the episode --------------------------------------------------------------------------
    def run(self) -> EpisodeRecord:
        """Run the episode to its K-th lift or its horizon and return its record."""
        if self.config.lockstep:
            self._start_lockstep()
        else:
            for i in range(self.n_robots):
                self.env.process(self._robot(i))
        if self._snapshot_every:
            self.env.process(self._snapshotter(self._snapshot_every))
        if self.trace is not None:
            state = self.state
            self.emit(
                "start",
                robot_pos=state.robot_pos[0],
                box_pos=state.box_pos[0],
                box_weight=state.box_weight[0],
                queue_weight=state.queue_weight[0],
                queue_u=state.queue_u[0],
            )
        end = self.env.timeout(self.horizon)
        self.env.run(until=self.env.any_of([self.finished, end]))
        self._close()
        return self.record

    def _snapshotter(self, every: float) -> Any:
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
        for i in range(self.n_robots):  # grips still held at the end never lifted
            self._release_grip(i)
        if self.network is not None:
            stats = self.network.stats
            self.record.messages_delivered = int(stats.delivered)
            self.record.messages_dropped = int(stats.dropped)
            self.record.messages_duplicated = int(stats.duplicated)
            if stats.delivered:
                self.record.mean_delivery_delay = float(stats.total_delay / stats.delivered)
        if self._age_count:
            self.record.mean_age_at_use = self._age_sum / self._age_count
        self.emit("end", completed=self.record.completed, lifted=self.record.boxes_lifted)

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
        self._release_grip(robot)
        self._down_since[robot] = self.env.now
        self._set_up(robot, False)
        self.emit("crash", robot=robot, cause=cause)

    def recover(self, robot: int, cause: str) -> None:
        """Restart a crashed robot with an empty inbox and no remembered messages."""
        cond = self.conditions[robot]
        if cond.up:
            return
        cond.up = True
        self.record.robot_downtime += float(self.env.now - self._down_since[robot])
        self._down_since[robot] = np.nan
        self._latest_sent[robot] = -np.inf
        self._set_up(robot, True)
        event, self._recovered[robot] = self._recovered[robot], self.env.event()
        event.succeed()
        self.emit("recover", robot=robot, cause=cause)

    def _set_up(self, robot: int, up: bool) -> None:
        """The robot's live flag in the world and on the network."""
        alive = self.state.alive.copy()
        alive[0, robot] = up
        self.state = self.state.with_alive(alive)
        if self.network is not None:
            self.network.set_up(robot, up)

    # -- asynchronous robots --------------------------------------------------------------------
    def _robot(self, i: int) -> Any:
        clock, rng = self.clock_rngs[i], self.policy_rngs[i]
        step_cost = float(self.scenario.rewards.step_cost)
        period = self.config.period_of(i)
        phase = self.config.phase
        latency, jitter = self.config.latency, self.config.jitter
        condition, ids, epochs = self.conditions[i], self._robot_ids[i], self._epoch
        if phase == "random":
            yield self.env.timeout(float(clock.uniform(0.0, period)))
        elif isinstance(phase, tuple):
            yield self.env.timeout(float(phase[i]))
        while True:
            if not condition.up:
                yield self._recovered[i]
                continue
            epoch = epochs[i]
            obs, integrated = self._sense(i)
            decision = self.policy.act(obs[None], ids, integrated, rng)
            action = int(decision.actions[0])
            if latency > 0:
                yield self.env.timeout(latency)
            if epochs[i] == epoch:  # not crashed while deciding
                self.record.decisions += 1
                self.record.team_return -= step_cost
                self._act(i, action)
                if self._messaging and decision.send is not None and decision.send[0]:
                    self._broadcast(i, obs, decision)
            stretch = 1.0 + clock.uniform(-1.0, 1.0) * jitter if jitter else 1.0
            yield self.env.timeout(period * stretch)

    def _sense(self, i: int) -> tuple[np.ndarray, np.ndarray | None]:
        obs = observe_one(self.state, self.scenario, 0, i)
        cond = self.conditions[i]
        if cond.sensor_dropout or cond.sensor_noise:
            obs = degrade_observation(obs, cond, self._window)
        if not self.policy.communicates:
            return obs, None
        return obs, self._integrated(i)

    def _integrated(self, i: int) -> np.ndarray:
        assert self._latest_payload is not None
        payload = self._latest_payload[i]
        if self.network is not None:
            messages = self.network.take(i)
            if messages:
                sent = self._latest_sent[i].tolist()
                for message in messages:  # a reordered, older copy never overwrites a newer one
                    sender, send_time = message.sender, message.send_time
                    if send_time >= sent[sender]:
                        sent[sender] = send_time
                        payload[sender] = message.payload
                self._latest_sent[i] = sent
        integrated, age_sum, known = self._integrate(
            payload, self._latest_sent[i], self.env.now, self._robot_ids[i]
        )  # [1, I]: the batch of one robot the policy acts for
        self._age_sum += age_sum
        self._age_count += known
        return integrated

    def _broadcast(self, i: int, obs: np.ndarray, decision: Any) -> None:
        assert self.network is not None
        payload = decision.message[0]
        cond = self.conditions[i]
        if cond.byzantine:
            from policies.messages import encode_message

            fake = byzantine_view(obs, self._window, cond.streams["byzantine"])
            payload = encode_message(fake[None], self.scenario)[0]
        seq = self.network.broadcast(i, payload, self.state.robot_pos[0])
        if seq >= 0:
            self.record.messages_sent += 1
            self.record.team_return -= self.scenario.rewards.message_cost

    def _act(self, i: int, action: int) -> None:
        now = self.env.now
        tracing = self.trace is not None
        if tracing:
            self.emit("decide", robot=i, action=action)
        self._release_grip(i)  # any new decision ends the robot's previous grip
        if _UP <= action <= _RIGHT:
            if slips(self.conditions[i]):
                self.emit("slip", robot=i)
                return
            before = self.state.robot_pos[0, i].copy() if tracing else None
            self.state, blocked = rules.move_one(self.state, 0, i, action, self.scenario)
            if blocked:
                self.record.collisions += 1
            if tracing:
                self.emit(
                    "move", robot=i, frm=before, to=self.state.robot_pos[0, i], ok=not blocked
                )
        elif action == _LIFT:
            self._grip_until[i] = now + self.config.grip_window
            gripping = (self._grip_until > now) | (np.arange(self.n_robots) == i)
            actions = np.where(gripping & self.state.alive[0], _LIFT, int(Action.STAY))[None]
            self.emit("grip", robot=i)
            self._apply_lifts(actions)

    def _apply_lifts(self, actions: np.ndarray) -> None:
        """The lift rule at this instant, every robot still gripping lifting. Only the
        lifters' shares count here: a grip that lifts nothing is charged once, when it
        ends (:meth:`_release_grip`), not at every instant it is re-applied."""
        before = self.state
        self.state, outcome = rules.act(before, actions, self.scenario)
        if not outcome.lifted_now[0]:
            return
        self.record.team_return += float(outcome.rewards[outcome.lift_success].sum())
        lifters = np.nonzero(outcome.lift_success[0])[0]
        for r in lifters:
            self._release_grip(int(r), lifted=True)
        for slot in np.nonzero(outcome.lifted_slots[0])[0]:
            self.emit(
                "lift", slot=int(slot), weight=float(outcome.lifted_weight[0, slot]), robots=lifters
            )
        self._after_lift()

    def _after_lift(self) -> None:
        if self.state.lifted[0] >= self.scenario.task_size and not self.finished.triggered:
            self.record.completed = True
            if self.config.lockstep:  # tick k's step ends at k + 1, as in the batched world
                self.record.completion_time = float(self.state.t[0]) * self.config.period
            else:
                self.record.completion_time = float(self.env.now)
            self.finished.succeed()

    def _release_grip(self, i: int, lifted: bool = False) -> None:
        """End robot ``i``'s grip, if it holds one; a grip that lifted nothing is one
        failed lift, counted and charged here once."""
        if self._grip_until[i] > -np.inf:
            if not lifted:
                self.record.failed_lifts += 1
                self.record.team_return -= float(self.scenario.rewards.failed_lift)
            self._grip_until[i] = -np.inf

    # -- lock-step mode -------------------------------------------------------------------------
    def _start_lockstep(self) -> None:
        self._pending: dict[int, int] = {}
        self._all_decided = self.env.event()
        self._tick_done = self.env.event()
        self._tick_obs: np.ndarray | None = None
        for i in range(self.n_robots):
            self.env.process(self._lockstep_robot(i))
        self.env.process(self._barrier())

    def _lockstep_robot(self, i: int) -> Any:
        rng = self.policy_rngs[i]
        while True:
            if self._tick_obs is None:
                self._tick_obs = observe(self.state, self.scenario)[0]
            obs = self._tick_obs[i]
            integrated = self._integrated(i) if self.policy.communicates else None
            decision = self.policy.act(obs[None], self._robot_ids[i], integrated, rng)
            self._pending[i] = int(decision.actions[0])
            self.emit("decide", robot=i, action=self._pending[i])
            if len(self._pending) == self.n_robots:
                self._all_decided.succeed()
            yield self._tick_done
            yield self.env.timeout(self.config.period)

    def _barrier(self) -> Any:
        while True:
            yield self._all_decided
            actions = np.array([[self._pending[i] for i in range(self.n_robots)]])
            self.record.decisions += self.n_robots
            self.state, outcome = rules.step(self.state, actions, self.scenario)
            self.rewards_history.append(outcome.rewards[0])
            if self.history is not None:
                self.history.append(self.state)
            self.record.team_return += float(outcome.rewards.sum())
            self.record.collisions += int(outcome.collided.sum())
            self.record.failed_lifts += int(outcome.lift_failed.sum())
            if outcome.lifted_now[0]:
                self.emit("lift", slots=np.nonzero(outcome.lifted_slots[0])[0])
            self._after_lift()
            if outcome.truncated[0]:
                self.finished.succeed()
            if self.finished.triggered:
                return
            self._pending = {}
            self._tick_obs = None
            self._all_decided = self.env.event()
            done, self._tick_done = self._tick_done, self.env.event()
            done.succeed()

    # -- networking and tracing -----------------------------------------------------------------
    def _make_network(self) -> Any:
        if self.config.network is None:
            return None
        from faults.network import Network

        return Network(self.env, self.n_robots, self.config.network, self.seeds.network, self.trace)

    def emit(self, event: str, **fields: Any) -> None:
        """Append one event at the current time to the trace, if the run keeps one."""
        if self.trace is not None:
            if self.network is not None:  # copies due by now enter the trace first: time order
                self.network.settle()
            self.trace({"t": float(self.env.now), "event": event, **fields})
