"""One episode of a foreign PettingZoo ``ParallelEnv`` under the barrier resolver.

Each tick is one ``env.step`` of every agent still in ``env.agents``: the barrier, as in the
runtime's lock-step mode. Per tick, per agent: the fault events up to the tick, the clock,
then sense and decide (if the clock fired and the agent is up), the latency pipeline,
actuator slip, and the step. The semantics are stated in the package docstring.

Everything the env and the policy return is checked, and each failure (an exception, a
malformed step, an action outside its space, a call over ``step_timeout``) ends the
episode with a one-line :class:`ForeignError` naming the env and the tick.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import partial
from types import FrameType
from typing import NoReturn, Protocol, TypeAlias, TypeVar, cast, runtime_checkable

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from faults.network import Message, Network, NetworkConfig, NetworkStats
from faults.robots import slips
from faults.schedule import FaultSchedule
from testbed.foreign.config import Action, EnvSpec, ForeignConfig, NoopValue, foreign_seeds
from testbed.foreign.faults import COUNTERS, SENSOR_KINDS, FaultClock, sense, sensor_problem
from testbed.foreign.messages import CommunicatingPolicy, forged, payload_problem
from testbed.runtime.record import EpisodeRecord

#: One agent's policy: its observation (an array, for ``Box`` spaces) to its action.
AgentPolicy: TypeAlias = Callable[[np.ndarray], Action]
#: ``success(env, infos)``: whether the episode achieved its task, from the env and the
#: infos of its last step (or of the reset, for an episode of no step).
Success: TypeAlias = Callable[[ParallelEnv, Mapping[str, Mapping[str, object]]], bool]
EnvFactory: TypeAlias = EnvSpec | Callable[[], ParallelEnv]
T = TypeVar("T")


@runtime_checkable
class TeamPolicy(Protocol):
    """A batched policy: once per tick, the observations of the agents that decide (never
    empty) to one action for each of them."""

    def act(self, observations: Mapping[str, np.ndarray]) -> Mapping[str, Action]: ...


@runtime_checkable
class Reseedable(Protocol):
    """A team policy with randomness: ``reset`` is called before every episode with one
    generator per agent, from the agents' policy streams (common random numbers)."""

    def reset(self, rngs: Mapping[str, np.random.Generator]) -> None: ...


@runtime_checkable
class SpaceBound(Protocol):
    """A team policy that needs the env's action spaces (a uniform random policy): ``bind``
    is called once with them, when the runner takes the policy (:meth:`ForeignRunner.use`)."""

    def bind(self, action_spaces: Mapping[str, spaces.Space[object]]) -> None: ...


Policy: TypeAlias = TeamPolicy | CommunicatingPolicy | AgentPolicy | Mapping[str, AgentPolicy]


class ForeignError(RuntimeError):
    """A foreign env or its policy broke the run: one line naming the env and the tick."""


class ForeignEnvError(ForeignError):
    """The env raised, returned a malformed reset or step, or took too long."""


class ForeignPolicyError(ForeignError):
    """The policy raised, answered for the wrong agents, or chose an action outside its space."""


@dataclass(frozen=True)
class Tick:
    """What happened at one tick (kept with ``trace = True``)."""

    tick: int
    decided: tuple[str, ...]  # agents whose policy was called
    down: tuple[str, ...]  # agents down (crashed) at this tick
    applied: dict[str, Action]  # the actions the env was stepped with


@dataclass(frozen=True)
class ForeignEpisode:
    """The record of one foreign episode.

    ``terminated``: every agent left the env by termination; ``truncated``: the episode
    ended otherwise (an agent truncated by the env, or the horizon with agents left).
    ``decisions[a]``: the ticks at which ``a``'s policy was called. ``faults[a]``: counters
    (crashes, recoveries, down_ticks, dropouts, noisy_senses, slips, forged). ``network``:
    the messages' counters, when the policy talked (``testbed.foreign.messages``).
    """

    env: str
    seed: int
    reset_seed: int
    length: int
    returns: dict[str, float]
    terminated: bool
    truncated: bool
    success: bool | None
    decisions: dict[str, tuple[int, ...]]
    faults: dict[str, dict[str, int]]
    reset_observations: dict[str, np.ndarray]
    trace: tuple[Tick, ...] | None = None
    network: NetworkStats | None = None  # a communicating policy's messages

    @property
    def team_return(self) -> float:
        return float(sum(self.returns.values()))

    @property
    def n_decisions(self) -> int:
        return sum(len(ticks) for ticks in self.decisions.values())

    def fault_totals(self) -> dict[str, int]:
        return {c: sum(counts[c] for counts in self.faults.values()) for c in COUNTERS}

    def record(self, horizon: int) -> EpisodeRecord:
        """This episode in the columns a campaign stores (the box runtime's record):
        completed is ``success`` when a predicate judged it, else ``terminated``; the
        completion time is the length (ticks) when completed, else missing (censored at
        ``horizon``, the run's limit in ticks); ``robot_downtime`` is the agents' down
        ticks summed; the message columns are the network's counters when the policy
        talked. The box world's own columns (boxes, lifts, collisions) have no meaning
        here and keep their zero or missing defaults."""
        completed = self.terminated if self.success is None else self.success
        net = self.network
        record = EpisodeRecord(
            seed=self.seed,
            completed=completed,
            completion_time=float(self.length) if completed else None,
            horizon=float(horizon),
            decisions=self.n_decisions,
            robot_downtime=float(self.fault_totals()["down_ticks"]),
            team_return=self.team_return,
        )
        if net is None:
            return record
        return replace(
            record,
            messages_sent=net.sent,
            messages_delivered=net.delivered,
            messages_dropped=net.dropped,
            messages_duplicated=net.duplicated,
            mean_delivery_delay=None if net.delivered == 0 else net.mean_delay,
        )


def _one_line(text: str, limit: int = 400) -> str:
    return " ".join(text.split())[:limit]


class _TimedOut(BaseException):
    """Raised into an env call by the alarm (not an Exception: the env cannot swallow it)."""


def _on_alarm(signum: int, frame: FrameType | None) -> None:
    raise _TimedOut


def _in_thread(call: Callable[[], T], limit: float) -> T:
    """``call()`` on a daemon thread, waited for ``limit`` seconds: a stuck env is left
    behind (nothing can stop it) without holding the interpreter's exit."""
    box: list[tuple[bool, object]] = []

    def target() -> None:
        try:
            box.append((True, call()))
        except BaseException as err:
            box.append((False, err))

    thread = threading.Thread(target=target, name="foreign-env", daemon=True)
    thread.start()
    thread.join(limit)
    if thread.is_alive():
        raise _TimedOut
    ok, value = box[0]
    if not ok:
        raise value  # type: ignore[misc]  # an exception from the call
    return value  # type: ignore[return-value]  # call()'s value


class _AgentPolicies:
    """Per-agent callables as one team policy."""

    def __init__(self, table: Mapping[str, AgentPolicy]) -> None:
        self.table = dict(table)

    def act(self, observations: Mapping[str, np.ndarray]) -> Mapping[str, Action]:
        return {agent: self.table[agent](obs) for agent, obs in observations.items()}


def as_team_policy(policy: Policy, agents: list[str]) -> TeamPolicy:
    """A :class:`TeamPolicy` from any of the three shapes: a team policy (itself), one
    callable shared by every agent, or one callable per agent (every agent named)."""
    if isinstance(policy, TeamPolicy):
        return policy
    if isinstance(policy, CommunicatingPolicy):
        raise ValueError("policy: a communicating policy is not a plain team policy")
    if isinstance(policy, Mapping):
        missing = sorted(set(agents) - set(policy))
        if missing:
            raise ValueError(f"policy: no callable for agents {missing}")
        return _AgentPolicies(policy)
    return _AgentPolicies(dict.fromkeys(agents, policy))


@dataclass
class _Agent:
    """One agent's explicit state over an episode."""

    index: int
    noop: Action
    latency: int
    next_instant: float = 0.0
    last_chosen: Action | None = None
    last_seen: np.ndarray | None = None
    pipeline: deque[Action] = field(default_factory=deque)
    decisions: list[int] = field(default_factory=list)
    was_up: bool = True

    def flush(self) -> None:
        """A crash voids everything in progress: actions in flight, the last action and the
        last observation (a recovered agent starts afresh)."""
        self.pipeline = deque([self.noop] * self.latency)
        self.last_chosen, self.last_seen = None, None


class ForeignRunner:
    """Runs episodes of one foreign env under one policy (the env is built once).

    ``runner.episode(seed, faults)`` plays one episode; the env's reset seed, the clocks
    and the faults' draws come from ``seed`` alone (:func:`foreign_seeds`), never from the
    policy or from another fault's level.
    """

    def __init__(
        self,
        env: EnvFactory,
        policy: Policy,
        config: ForeignConfig,
        success: Success | None = None,
        name: str | None = None,
    ) -> None:
        self.config = config
        self.success = success
        if isinstance(env, EnvSpec):
            self.name = name or env.label
            factory = env.resolve()
            built: object = self._call(lambda: factory(**env.kwargs), "construction", None)
        else:
            self.name = name or getattr(env, "__qualname__", type(env).__name__)
            built = self._call(env, "construction", None)
        self.env: ParallelEnv = cast("ParallelEnv", built)  # checked as it is used
        agents = getattr(self.env, "possible_agents", None)
        if not isinstance(agents, list) or not agents:
            self._fail_env("construction", None, "possible_agents is not a non-empty list")
        self.agents: list[str] = [str(a) for a in agents]
        self.index = {a: i for i, a in enumerate(self.agents)}  # agent i: possible_agents[i]
        clocks = config.clocks
        if clocks.periods is not None and len(clocks.periods) != len(self.agents):
            raise ValueError(
                f"clocks.periods: need {len(self.agents)} values (one per agent), "
                f"got {len(clocks.periods)}"
            )
        if isinstance(clocks.phase, tuple) and len(clocks.phase) != len(self.agents):
            raise ValueError(
                f"clocks.phase: need {len(self.agents)} values, got {len(clocks.phase)}"
            )
        self.action_spaces = {a: self.env.action_space(a) for a in self.agents}
        self.observation_spaces = {a: self.env.observation_space(a) for a in self.agents}
        self.noops = {a: self._noop(a, config.noop) for a in self.agents}
        self.use(policy)

    def use(self, policy: Policy) -> None:
        """Play the next episodes with ``policy``, keeping the env: a campaign builds an
        imported policy afresh for every episode, so an episode replayed alone plays as it
        did in its cell. A :class:`SpaceBound` policy is given the action spaces here. A
        :class:`~testbed.foreign.messages.CommunicatingPolicy` talks through the network
        (``clocks.network``, or a perfect one when unset)."""
        team: TeamPolicy | CommunicatingPolicy
        if isinstance(policy, CommunicatingPolicy):
            team = policy
        else:
            team = as_team_policy(policy, self.agents)
        if isinstance(team, SpaceBound):
            team.bind(self.action_spaces)
        self.policy = team
        self.talks = isinstance(team, CommunicatingPolicy)

    # -- set-up ---------------------------------------------------------------------------
    def _noop(self, agent: str, declared: NoopValue | dict[str, NoopValue]) -> Action:
        if isinstance(declared, dict):
            if agent not in declared:
                raise ValueError(f"noop: no no-op declared for agent {agent!r}")
            declared = declared[agent]
        space = self.action_spaces[agent]
        value: Action = (
            declared
            if isinstance(declared, int)
            else np.asarray(declared, dtype=space.dtype).reshape(space.shape or (-1,))
        )
        if not space.contains(value):
            raise ValueError(f"noop: {declared!r} for agent {agent!r} is outside {space}")
        return value

    def _check_sensors(self, schedule: FaultSchedule) -> None:
        kinds = {f.kind for f in schedule.faults}
        if not kinds & set(SENSOR_KINDS):
            return
        for agent, space in self.observation_spaces.items():
            problem = sensor_problem(space, "sensor_noise" in kinds, self.config.noise_unit)
            if problem is not None:
                raise ValueError(f"faults: agent {agent!r}: {problem}")

    # -- guarded calls ----------------------------------------------------------------------
    def _fail_env(self, what: str, tick: int | None, detail: str) -> NoReturn:
        raise ForeignEnvError(self._where(what, tick) + _one_line(detail))

    def _where(self, what: str, tick: int | None) -> str:
        at = "" if tick is None else f" at tick {tick}"
        return f"env {getattr(self, 'name', '?')!r}: {what}{at}: "

    def _call(self, call: Callable[[], T], what: str, tick: int | None) -> T:
        """``call()`` within ``step_timeout`` seconds: the alarm signal on the main thread,
        a daemon thread elsewhere (a Dask worker's thread); its failures as one line."""
        limit = self.config.step_timeout
        try:
            if threading.current_thread() is threading.main_thread():
                previous = signal.signal(signal.SIGALRM, _on_alarm)
                started = time.monotonic()
                outer, _ = signal.setitimer(signal.ITIMER_REAL, limit)
                try:
                    return call()
                finally:
                    signal.setitimer(signal.ITIMER_REAL, 0.0)
                    signal.signal(signal.SIGALRM, previous)
                    if outer > 0.0:  # someone else's alarm (pytest-timeout): give it back
                        left = outer - (time.monotonic() - started)
                        signal.setitimer(signal.ITIMER_REAL, max(left, 1e-3))
            return _in_thread(call, limit)
        except _TimedOut:
            raise ForeignEnvError(
                self._where(what, tick) + f"took longer than {limit:g} s (step_timeout)"
            ) from None
        except ForeignError:
            raise
        except Exception as err:
            raise ForeignEnvError(
                self._where(what, tick) + _one_line(f"raised {type(err).__name__}: {err}")
            ) from err

    def close(self) -> None:
        """Close the env (errors in its ``close`` are ignored)."""
        close = getattr(self.env, "close", None)
        if callable(close):
            with contextlib.suppress(Exception):  # a broken env's close must not hide its error
                close()

    # -- checks on what the env returns ---------------------------------------------------
    def _dicts(
        self, out: object, names: tuple[str, ...], expected: set[str], what: str, tick: int | None
    ) -> list[dict[str, object]]:
        if not isinstance(out, tuple) or len(out) != len(names):
            self._fail_env(
                what, tick, f"returned {type(out).__name__}, not a tuple ({', '.join(names)})"
            )
        dicts: list[dict[str, object]] = []
        for label, part in zip(names, out, strict=True):
            if not isinstance(part, dict):
                self._fail_env(what, tick, f"{label} is a {type(part).__name__}, not a dict")
            keys = set(part)
            if keys != expected:
                missing, extra = sorted(expected - keys), sorted(map(str, keys - expected))
                self._fail_env(
                    what,
                    tick,
                    f"{label} has the wrong agents (missing {missing}, "
                    f"unexpected {extra}; expected {sorted(expected)})",
                )
            dicts.append(part)
        return dicts

    def _observation(self, agent: str, value: object, what: str, tick: int | None) -> np.ndarray:
        space = self.observation_spaces[agent]
        if isinstance(space, spaces.Box):
            if not isinstance(value, np.ndarray) or value.shape != space.shape:
                shape = getattr(value, "shape", type(value).__name__)
                self._fail_env(
                    what,
                    tick,
                    f"observation of {agent!r} is {shape}, not an array "
                    f"of shape {space.shape} ({space})",
                )
            return value
        return value  # type: ignore[return-value]  # not a Box: passed on as the env gave it

    def _infos(
        self, infos: dict[str, object], what: str, tick: int | None
    ) -> dict[str, Mapping[str, object]]:
        checked: dict[str, Mapping[str, object]] = {}
        for agent, info in infos.items():
            if not isinstance(info, Mapping):
                self._fail_env(what, tick, f"info of {agent!r} is {info!r}, not a dict")
            checked[agent] = info
        return checked

    def _live_agents(self, tick: int | None, what: str) -> list[str]:
        live = getattr(self.env, "agents", None)
        if not isinstance(live, list) or not set(live) <= set(self.agents):
            self._fail_env(what, tick, f"env.agents is {live!r}, not a list of possible agents")
        return list(live)

    # -- the episode ------------------------------------------------------------------------
    def episode(self, seed: int, faults: FaultSchedule | None = None) -> ForeignEpisode:
        """Play one episode from root seed ``seed`` under ``faults``; see the module docs."""
        config, schedule = self.config, faults or FaultSchedule()
        n = len(self.agents)
        seeds = foreign_seeds(seed, n)
        clock = FaultClock(n, seeds.faults)
        network_config = config.clocks.network
        if network_config is None and self.talks:
            network_config = NetworkConfig()  # a talking policy's ideal channel
        if network_config is not None:
            clock.network = Network(clock.env, n, network_config, seeds.network)
        clock.install(schedule)
        self._check_sensors(schedule)
        clock_rngs = [np.random.default_rng(s) for s in seeds.clocks]
        if isinstance(self.policy, Reseedable):
            self.policy.reset(
                {
                    a: np.random.default_rng(s)
                    for a, s in zip(self.agents, seeds.policies, strict=True)
                }
            )
        state = {a: _Agent(i, self.noops[a], config.latency) for i, a in enumerate(self.agents)}
        for agent in state.values():
            agent.flush()
            agent.next_instant = self._first_instant(agent.index, clock_rngs[agent.index])
        reset_seed = seeds.reset_seed
        what = f"reset (seed {reset_seed})"
        out = self._call(lambda: self.env.reset(seed=reset_seed), what, None)
        live = self._live_agents(None, what)
        obs_raw, infos_raw = self._dicts(out, ("observations", "infos"), set(live), what, None)
        infos = self._infos(infos_raw, what, None)
        observations = {a: self._observation(a, o, what, None) for a, o in obs_raw.items()}
        reset_observations = {a: np.array(o, copy=True) for a, o in observations.items()}
        returns = dict.fromkeys(self.agents, 0.0)
        ends: dict[str, str] = {}
        trace: list[Tick] | None = [] if config.trace else None
        length = 0
        for tick in range(config.horizon):
            live = self._live_agents(tick, "step")
            if not live:
                break
            clock.advance(tick)
            deciding, down = {}, []
            for a in live:
                agent, condition = state[a], clock.conditions[state[a].index]
                fired = self._fires(agent, clock_rngs[agent.index], tick)
                if not condition.up:
                    if agent.was_up:
                        agent.flush()
                    agent.was_up = False
                    down.append(a)
                    clock.counts[agent.index]["down_ticks"] += 1
                    continue
                agent.was_up = True
                if fired:
                    seen = observations[a]
                    if condition.sensor_dropout or condition.sensor_noise:
                        seen = sense(
                            seen,
                            condition,
                            self.observation_spaces[a],
                            config.dropout_fill,
                            agent.last_seen,
                            clock.counts[agent.index],
                            config.noise_unit,
                        )
                    if config.dropout_fill == "last":  # a copy: envs may reuse their arrays
                        agent.last_seen = np.array(seen, copy=True)
                    deciding[a] = seen
            if self.talks:
                chosen = self._talk(deciding, clock, tick)
            else:
                chosen = self._decide(deciding, tick)
            applied: dict[str, Action] = {}
            for a in live:
                agent = state[a]
                if a in down:
                    applied[a] = agent.noop
                    continue
                if a in chosen:
                    intended = agent.last_chosen = chosen[a]
                    agent.decisions.append(tick)
                elif config.between == "repeat" and agent.last_chosen is not None:
                    intended = agent.last_chosen
                else:
                    intended = agent.noop
                agent.pipeline.append(intended)
                action = agent.pipeline.popleft()
                if slips(clock.conditions[agent.index]):
                    clock.counts[agent.index]["slips"] += 1
                    action = agent.noop
                applied[a] = action
            out = self._call(partial(self.env.step, applied), "step", tick)
            names = ("observations", "rewards", "terminations", "truncations", "infos")
            obs_raw, rewards, terms, truncs, infos_raw = self._dicts(
                out, names, set(live), "step", tick
            )
            infos = self._infos(infos_raw, "step", tick)
            observations = {a: self._observation(a, o, "step", tick) for a, o in obs_raw.items()}
            for a in live:
                reward = rewards[a]
                if not isinstance(reward, int | float | np.number) or isinstance(reward, bool):
                    self._fail_env("step", tick, f"reward of {a!r} is {reward!r}, not a number")
                returns[a] += float(reward)
                if terms[a]:
                    ends[a] = "terminated"
                elif truncs[a]:
                    ends[a] = "truncated"
            if trace is not None:
                trace.append(Tick(tick, tuple(chosen), tuple(down), applied))
            length = tick + 1
        left = self._live_agents(length, "step")
        terminated = not left and all(ends.get(a) == "terminated" for a in self.agents)
        success = None
        if self.success is not None:
            predicate = self.success
            success = bool(self._call(lambda: predicate(self.env, infos), "success", length))
        return ForeignEpisode(
            env=self.name,
            seed=seed,
            reset_seed=reset_seed,
            length=length,
            returns=returns,
            terminated=terminated,
            truncated=not terminated,
            success=success,
            decisions={a: tuple(state[a].decisions) for a in self.agents},
            faults={a: dict(clock.counts[state[a].index]) for a in self.agents},
            reset_observations=reset_observations,
            trace=None if trace is None else tuple(trace),
            network=None if clock.network is None or not self.talks else clock.network.stats,
        )

    # -- clocks and decisions ----------------------------------------------------------------
    def _first_instant(self, index: int, rng: np.random.Generator) -> float:
        """The first decision instant: the runtime's phase draw (``RuntimeConfig.phase``)."""
        clocks = self.config.clocks
        if clocks.phase == "random":
            return float(rng.uniform(0.0, clocks.period_of(index)))
        if isinstance(clocks.phase, tuple):
            return float(clocks.phase[index])
        return 0.0

    def _fires(self, agent: _Agent, rng: np.random.Generator, tick: int) -> bool:
        """Whether the agent's clock fires in ``[tick, tick + 1)``; the instants after each
        fire are the runtime's (``period * (1 + U(-1, 1) * jitter)``), drawn whatever the
        agent's condition, so faults never move a clock."""
        clocks = self.config.clocks
        period, jitter = clocks.period_of(agent.index), clocks.jitter
        fired = False
        while agent.next_instant < tick + 1:
            fired = fired or agent.next_instant >= tick
            stretch = 1.0 + rng.uniform(-1.0, 1.0) * jitter if jitter else 1.0
            agent.next_instant += period * stretch
        return fired

    def _talk(
        self, deciding: dict[str, np.ndarray], clock: FaultClock, tick: int
    ) -> dict[str, Action]:
        """A communicating policy's tick: the deciding agents' inboxes in, their actions
        out, and their payloads broadcast at ``tick + 1/2`` (forged for a byzantine agent;
        nothing leaves a sender down by then)."""
        network = clock.network
        assert network is not None and isinstance(self.policy, CommunicatingPolicy)
        if not deciding:
            return {}
        index = self.index
        inboxes: dict[str, list[Message]] = {a: network.take(index[a]) for a in deciding}
        said: Mapping[str, np.ndarray] = {}
        talker = self.policy

        def act(observations: Mapping[str, np.ndarray]) -> Mapping[str, Action]:
            nonlocal said
            answer = talker.act_and_send(observations, inboxes)
            if not (isinstance(answer, tuple) and len(answer) == 2):
                raise TypeError(
                    f"act_and_send returned {type(answer).__name__}, not (actions, payloads)"
                )
            actions, said = answer
            return actions

        chosen = self._decide(deciding, tick, act)
        if not isinstance(said, Mapping) or not set(said) <= set(deciding):
            got = sorted(map(str, said)) if isinstance(said, Mapping) else repr(said)
            raise ForeignPolicyError(
                self._where("policy", tick)
                + _one_line(f"sent for {got}, not only for the deciding agents {sorted(deciding)}")
            )
        clock.advance(tick + 0.5)  # what happens by k + 1/2 acts on what leaves then
        for agent in sorted(said, key=index.__getitem__):
            payload = said[agent]
            problem = payload_problem(payload)
            if problem is not None:
                raise ForeignPolicyError(
                    self._where("policy", tick) + f"the payload of agent {agent!r} {problem}"
                )
            i = index[agent]
            condition = clock.conditions[i]
            if not condition.up:  # down by tick + 1/2: nothing leaves
                continue
            if condition.byzantine:
                payload = forged(talker, agent, np.asarray(payload), condition.streams["byzantine"])
                clock.counts[i]["forged"] += 1
            network.broadcast(i, np.asarray(payload))
        return chosen

    def _decide(
        self,
        deciding: dict[str, np.ndarray],
        tick: int,
        act: Callable[[Mapping[str, np.ndarray]], Mapping[str, Action]] | None = None,
    ) -> dict[str, Action]:
        if not deciding:
            return {}
        try:
            if act is None:
                assert isinstance(self.policy, TeamPolicy)
                answer = self.policy.act(deciding)
            else:
                answer = act(deciding)
        except Exception as err:
            agents = sorted(deciding)
            raise ForeignPolicyError(
                self._where("policy", tick)
                + _one_line(f"raised {type(err).__name__} deciding for {agents}: {err}")
            ) from err
        if not isinstance(answer, Mapping) or set(answer) != set(deciding):
            got = sorted(map(str, answer)) if isinstance(answer, Mapping) else repr(answer)
            raise ForeignPolicyError(
                self._where("policy", tick)
                + _one_line(f"answered for {got}, not for the deciding agents {sorted(deciding)}")
            )
        chosen: dict[str, Action] = {}
        for agent in deciding:
            action = answer[agent]
            space = self.action_spaces[agent]
            try:
                inside = bool(space.contains(action))
            except Exception:
                inside = False
            if not inside:
                raise ForeignPolicyError(
                    self._where("step", tick)
                    + _one_line(
                        f"action {action!r} for agent {agent!r} is outside its action space {space}"
                    )
                )
            chosen[agent] = action
        return chosen


def run_episode(
    env: EnvFactory,
    policy: Policy,
    config: ForeignConfig,
    seed: int,
    faults: FaultSchedule | None = None,
    success: Success | None = None,
) -> ForeignEpisode:
    """One episode with a fresh runner (build a :class:`ForeignRunner` to play several)."""
    runner = ForeignRunner(env, policy, config, success)
    try:
        return runner.episode(seed, faults)
    finally:
        runner.close()
