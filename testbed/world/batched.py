"""BatchedWorld: B worlds stepped together, with auto-reset, for training.

A thin stateful shell around the pure rulebook. Each world owns a
``numpy.random.Generator`` spawned from the root seed with
``SeedSequence(seed).spawn(B)``; every episode of world ``b`` draws from
that world's generator only, so world ``b`` of a batch replays exactly as a
single world reset with ``world_seeds(seed, B)[b]``.

Auto-reset: when a world terminates or is truncated, ``step`` returns the
reward, flags and info of the finished episode and the observation of the
*new* episode; the finished episode's last observation is in
``info["final_obs"]``.

``rollout(actions[T, B, N])`` is T such steps in one call: a compiled loop
calls the same transition and observation kernels as ``step`` and comes back to
Python only when a world's episode ends (its next episode is drawn from that
world's generator by the same code as ``step``'s). It returns the stacked
observations, rewards and flags, and leaves the world where T calls of ``step``
would, bit for bit (a Hypothesis test holds the two equal).

The crash hazard, the one law for robot crashes in stepped and continuous time, is
``testbed.world.hazard``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from testbed.world.observe import _observe_kernel, _walls, observation_size, observe, sights
from testbed.world.rules import (
    _BAD_ACTION,
    _NO_FREE_CELL,
    _OK,
    Outcome,
    _transition_worlds,
    step,
    transition_scratch,
)
from testbed.world.scenario import N_ACTIONS, Scenario
from testbed.world.state import (
    WorldState,
    draw_episode,
    initial_state,
    replace_worlds,
    stack_draws,
    start_episodes,
)

SeedLike = int | np.random.SeedSequence


def world_seeds(seed: SeedLike, batch_size: int) -> list[np.random.SeedSequence]:
    """The per-world seeds a batch of ``batch_size`` derives from ``seed``."""
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return root.spawn(batch_size)


@dataclass(frozen=True)
class StepResult:
    obs: np.ndarray  # float32 [B, N, D], after auto-reset
    rewards: np.ndarray  # float64 [B, N]
    terminated: np.ndarray  # bool [B]
    truncated: np.ndarray  # bool [B]
    info: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class Rollout:
    """T steps of B worlds (:meth:`BatchedWorld.rollout`): entry ``s`` holds what the
    ``s``-th call of ``step`` would return as ``obs``, ``rewards``, ``terminated`` and
    ``truncated`` (observations after auto-reset); ``step``'s info is not kept."""

    obs: np.ndarray  # float32 [T, B, N, D], after auto-reset
    rewards: np.ndarray  # float64 [T, B, N]
    terminated: np.ndarray  # bool [T, B]
    truncated: np.ndarray  # bool [T, B]


def held_outcome(outcome: Outcome, hold: np.ndarray) -> Outcome:
    """``outcome`` with nothing happening in the worlds of ``hold`` (bool [B]): every
    per-world field at zero (no reward, lift, collision, end)."""
    fields = {}
    for name, value in outcome.__dict__.items():
        mask = hold.reshape((-1,) + (1,) * (value.ndim - 1))
        fields[name] = np.where(mask, np.zeros_like(value), value)
    return Outcome(**fields)


class BatchedWorld:
    """B independent worlds of one scenario, auto-resetting."""

    def __init__(self, scenario: Scenario, batch_size: int = 1) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        self.scenario = scenario
        self.batch_size = batch_size
        self.n_robots = scenario.n_robots
        self.obs_size = observation_size(scenario)
        self._capacities = scenario.team.capacities  # read by every rollout call
        self._rngs: list[np.random.Generator] = []
        self._state: WorldState | None = None
        self.episode_return = np.zeros((batch_size, self.n_robots))

    @property
    def state(self) -> WorldState:
        if self._state is None:
            raise RuntimeError("call reset() before using the world")
        return self._state

    def reset(self, seed: SeedLike | Sequence[np.random.SeedSequence] = 0) -> np.ndarray:
        """Start every world afresh; ``seed`` is a root seed or one SeedSequence per world."""
        if isinstance(seed, (int, np.integer, np.random.SeedSequence)):
            seeds = world_seeds(
                seed if not isinstance(seed, np.integer) else int(seed), self.batch_size
            )
        else:
            seeds = list(seed)
            if len(seeds) != self.batch_size:
                raise ValueError(f"need {self.batch_size} world seeds, got {len(seeds)}")
        self._rngs = [np.random.default_rng(s) for s in seeds]
        self._state = initial_state(
            self.scenario, [draw_episode(g, self.scenario) for g in self._rngs]
        )
        self.episode_return = np.zeros((self.batch_size, self.n_robots))
        return observe(self._state, self.scenario)

    def observe(self) -> np.ndarray:
        return observe(self.state, self.scenario)

    def kill(self, robots: np.ndarray) -> None:
        """Mark robots dead (bool [B, N]); they stay on their cells and act no more this episode."""
        self._state = self.state.with_alive(self.state.alive & ~np.asarray(robots, dtype=bool))

    def step(self, actions: np.ndarray, hold: np.ndarray | None = None) -> StepResult:
        """Apply int actions [B, N] to every world and auto-reset the finished ones.

        Worlds marked in ``hold`` (bool [B]) are not stepped: their state stays, their
        rewards are 0 and their episode neither ends nor restarts (a vector env spends
        such a step on showing a new episode's first observation: NEXT_STEP autoreset).
        """
        new_state, outcome = step(self.state, actions, self.scenario)
        if hold is not None and np.any(hold):
            held = np.nonzero(hold)[0]
            new_state = replace_worlds(new_state, held, self.state.select(held))
            outcome = held_outcome(outcome, np.asarray(hold, dtype=bool))
        self.episode_return += outcome.rewards
        final_obs = observe(new_state, self.scenario)
        done = outcome.terminated | outcome.truncated
        info = self._info(new_state, outcome, done)
        info["final_obs"] = final_obs
        obs = final_obs
        if done.any():
            worlds = np.nonzero(done)[0]
            fresh = self._next_episodes(worlds)
            new_state = replace_worlds(new_state, worlds, fresh)
            obs = final_obs.copy()
            obs[worlds] = observe(fresh, self.scenario)
            self.episode_return[worlds] = 0.0
        self._state = new_state
        return StepResult(obs, outcome.rewards, outcome.terminated, outcome.truncated, info)

    def rollout(self, actions: np.ndarray) -> Rollout:
        """Apply int actions [T, B, N], step by step, auto-resetting: what T calls of
        :meth:`step` (without ``hold``) would do, with stacked results, in one call.

        Bad actions are refused before anything changes. The loop is compiled and calls
        the kernels ``step`` calls; it comes back to Python only at the steps where an
        episode ends, to draw the next one the way ``step`` does.
        """
        acts = np.ascontiguousarray(actions, dtype=np.int64)
        b, n = self.batch_size, self.n_robots
        if acts.ndim != 3 or acts.shape[1:] != (b, n):
            raise ValueError(f"actions must have shape (T, {b}, {n}), got {acts.shape}")
        horizon = acts.shape[0]
        out = Rollout(
            obs=np.empty((horizon, b, n, self.obs_size), dtype=np.float32),
            rewards=np.empty((horizon, b, n)),
            terminated=np.empty((horizon, b), dtype=bool),
            truncated=np.empty((horizon, b), dtype=bool),
        )
        work = self.state.copy()  # stepped in place; holders of the old state keep theirs
        worlds, draws = np.empty(0, dtype=np.int64), stack_draws([], self.scenario)
        s = self._run_until_done(work, acts, 0, out, worlds, draws)
        while s < horizon:
            # worlds ended at step s: their next episodes, drawn as step draws them, start
            # in the loop, which puts their first observations at step s
            worlds = np.nonzero(out.terminated[s] | out.truncated[s])[0]
            episodes = [draw_episode(self._rngs[w], self.scenario) for w in worlds]
            draws = stack_draws(episodes, self.scenario)
            s = self._run_until_done(work, acts, s + 1, out, worlds, draws)
        self._state = work
        return out

    def _next_episodes(self, worlds: np.ndarray) -> WorldState:
        """The next episode of each world in ``worlds``, drawn from that world's generator."""
        return initial_state(
            self.scenario, [draw_episode(self._rngs[w], self.scenario) for w in worlds]
        )

    def _run_until_done(
        self,
        work: WorldState,
        acts: np.ndarray,
        start: int,
        out: Rollout,
        worlds: np.ndarray,
        draws: tuple[np.ndarray, np.ndarray, np.ndarray],
    ) -> int:
        """Start the episodes of ``draws`` in ``worlds`` (ended at step ``start - 1``), then
        step ``work`` in place from step ``start`` to the first step where some world's
        episode ends (returned) or to the end of ``acts`` (``len(acts)`` returned)."""
        scenario, rewards = self.scenario, self.scenario.rewards
        robot_u, box_u, box_weights = draws
        status, stop = _rollout_kernel(
            worlds,
            robot_u,
            box_u,
            box_weights,
            self._capacities,
            work.robot_pos,
            work.alive,
            work.capacity,
            work.box_pos,
            work.box_weight,
            work.box_active,
            work.spawned,
            work.lifted,
            work.t,
            work.queue_weight,
            work.queue_u,
            acts,
            start,
            scenario.grid_size,
            scenario.horizon,
            float(rewards.lift),
            float(rewards.step_cost),
            float(rewards.failed_lift),
            _walls(scenario.grid_size, scenario.sight_radius),
            scenario.sight_radius,
            sights(scenario),
            out.obs,
            out.rewards,
            out.terminated,
            out.truncated,
            self.episode_return,
        )
        if status == _BAD_ACTION:
            raise ValueError("actions must be integers in [0, 5]")
        if status != _OK:
            raise ValueError("no free cell left to place on")
        return int(stop)

    def _info(self, state: WorldState, outcome: Outcome, done: np.ndarray) -> dict[str, np.ndarray]:
        return {
            "lifted_now": outcome.lifted_now,
            "lift_failed": outcome.lift_failed,
            "lift_success": outcome.lift_success,
            "lifted_slots": outcome.lifted_slots,
            "lift_capacity": outcome.lift_capacity,
            "lifted_weight": outcome.lifted_weight,
            "final_robot_pos": state.robot_pos,
            "collided": outcome.collided,
            "lifted": state.lifted.copy(),
            "t": state.t.copy(),
            "completion_time": np.where(outcome.terminated, state.t, -1),
            "done": done,
            "episode_return": np.where(done[:, None], self.episode_return, 0.0),
        }


@njit(cache=True)
def _rollout_kernel(
    worlds: np.ndarray,
    robot_u: np.ndarray,
    box_u: np.ndarray,
    box_weights: np.ndarray,
    capacities: np.ndarray,
    robot_pos: np.ndarray,
    alive: np.ndarray,
    capacity: np.ndarray,
    box_pos: np.ndarray,
    box_weight: np.ndarray,
    box_active: np.ndarray,
    spawned: np.ndarray,
    lifted: np.ndarray,
    t: np.ndarray,
    queue_weight: np.ndarray,
    queue_u: np.ndarray,
    actions: np.ndarray,
    start: int,
    g: int,
    horizon: int,
    lift_reward: float,
    step_cost: float,
    failed_lift: float,
    walls: np.ndarray,
    r: int,
    sight: np.ndarray,
    obs: np.ndarray,
    rewards: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    episode_return: np.ndarray,
) -> tuple[int, int]:
    """First starts the episodes of the draws (rows of ``robot_u``, ``box_u``,
    ``box_weights``) in ``worlds``, whose episodes ended at step ``start - 1``, as
    :func:`testbed.world.state.start_episodes` (their observations to ``obs[start - 1]``, their
    returns to 0). Then steps ``start``, ``start + 1``, ... of ``actions`` [T, B, N] on the
    state arrays, in place, by :func:`testbed.world.rules._transition_worlds` and
    :func:`testbed.world.observe._observe_kernel`: step ``s``'s results go to ``[s]`` of the
    outputs and its rewards into ``episode_return``. Stops after a step where some
    world's episode ends, or after the last; returns (status, that step or T). From
    step 0 it first checks every action, so a bad one is refused before any step."""
    n_worlds, n = alive.shape
    m = box_active.shape[1]
    if start == 0:  # bad actions anywhere: refused before the first step
        for a in actions.ravel():
            if a < 0 or a >= N_ACTIONS:
                return _BAD_ACTION, 0
    if not start_episodes(
        worlds,
        robot_u,
        box_u,
        box_weights,
        capacities,
        g,
        robot_pos,
        alive,
        capacity,
        box_pos,
        box_weight,
        box_active,
        spawned,
        lifted,
        t,
        queue_weight,
        queue_u,
    ):
        return _NO_FREE_CELL, start
    for w in worlds:
        episode_return[w] = 0.0
        for i in range(n):
            _observe_kernel(
                obs[start - 1, w : w + 1, i : i + 1],
                robot_pos,
                alive,
                capacity,
                box_pos,
                box_weight,
                box_active,
                walls,
                r,
                sight,
                w,
                i,
            )
    # the transition reads the start-of-step state and writes the next one: two sets of
    # arrays, swapped every step; the caller's hold the state again on return
    state = (robot_pos, box_pos, box_weight, box_active, spawned, lifted, t)
    spare = (
        np.empty_like(robot_pos),
        np.empty_like(box_pos),
        np.empty_like(box_weight),
        np.empty_like(box_active),
        np.empty_like(spawned),
        np.empty_like(lifted),
        np.empty_like(t),
    )
    # what step's info would hold: not kept
    lifted_now = np.empty(n_worlds, dtype=np.int64)
    lift_success = np.empty((n_worlds, n), dtype=np.bool_)
    lift_failed = np.empty((n_worlds, n), dtype=np.bool_)
    lift_capacity = np.empty((n_worlds, m))
    lifted_slots = np.empty((n_worlds, m), dtype=np.bool_)
    lifted_weight = np.empty((n_worlds, m))
    collided = np.empty((n_worlds, n), dtype=np.bool_)
    scratch = transition_scratch(n, m, g)
    status, stop, swapped = _OK, actions.shape[0], False
    for s in range(start, actions.shape[0]):
        pos, bpos, weight, active, spawned_, lifted_, t_ = state
        new_pos, new_bpos, new_weight, new_active, new_spawned, new_lifted, new_t = spare
        status = _transition_worlds(
            pos,
            alive,
            capacity,
            bpos,
            weight,
            active,
            spawned_,
            lifted_,
            t_,
            queue_weight,
            queue_u,
            actions[s],
            g,
            horizon,
            lift_reward,
            step_cost,
            failed_lift,
            True,
            new_pos,
            new_bpos,
            new_weight,
            new_active,
            new_spawned,
            new_lifted,
            new_t,
            rewards[s],
            lifted_now,
            lift_success,
            lift_failed,
            lift_capacity,
            lifted_slots,
            lifted_weight,
            collided,
            terminated[s],
            truncated[s],
            scratch,
        )
        if status != _OK:
            return status, s
        state, spare, swapped = spare, state, not swapped
        episode_return += rewards[s]
        _observe_kernel(
            obs[s],
            new_pos,
            alive,
            capacity,
            new_bpos,
            new_weight,
            new_active,
            walls,
            r,
            sight,
            -1,
            -1,
        )
        for w in range(n_worlds):
            if terminated[s, w] or truncated[s, w]:
                stop = s
        if stop == s:
            break
    if swapped:
        robot_pos[:] = state[0]
        box_pos[:] = state[1]
        box_weight[:] = state[2]
        box_active[:] = state[3]
        spawned[:] = state[4]
        lifted[:] = state[5]
        t[:] = state[6]
    return status, stop
