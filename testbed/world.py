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

The crash hazard (one law for robot crashes, written once here): in stepped
time each live robot crashes at the end of a step with probability ``p``, the
per-step hazard, independently of the others and of the past
(:func:`crash_draws`: the PettingZoo and Gymnasium adapters' ``crash_rate``,
training's ``robot_dropout``); in continuous time a robot crashes after an
exponential time of rate ``lambda`` (:func:`crash_time`: the runtime's
``crash_stop`` fault with ``rate``). Both are memoryless, and they give the
same survival to step ``k`` of period ``T``, ``(1 - p)**k = exp(-lambda k T)``,
exactly when ``lambda = -log(1 - p) / T`` (:func:`crash_rate`), i.e.
``p = 1 - exp(-lambda T)`` (:func:`step_hazard`). For small ``p``,
``lambda ~ p / T``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from testbed.observe import observation_size, observe
from testbed.rules import Outcome, step
from testbed.scenario import Scenario
from testbed.state import WorldState, draw_episode, initial_state, replace_worlds

SeedLike = int | np.random.SeedSequence


def crash_draws(
    rng: np.random.Generator, shape: int | tuple[int, ...], hazard_per_step: float
) -> np.ndarray:
    """Which robots crash at the end of this step: a bool mask of ``shape``, each entry
    true with probability ``hazard_per_step`` (the per-step hazard ``p``).

    It draws exactly ``rng.random(shape)`` whatever the hazard (0 included), so a caller
    that calls it every step keeps its stream aligned. The mask is not restricted to live
    robots: callers and ``BatchedWorld.kill`` drop the dead ones.
    """
    if not 0.0 <= hazard_per_step <= 1.0:
        raise ValueError(f"hazard_per_step must be in [0, 1], got {hazard_per_step}")
    return rng.random(shape) < hazard_per_step


def crash_rate(hazard_per_step: float, period: float = 1.0) -> float:
    """The continuous-time crash rate with the survival of a per-step hazard ``p`` at
    steps of ``period``: ``-log(1 - p) / period`` (``inf`` for ``p = 1``)."""
    if not 0.0 <= hazard_per_step <= 1.0:
        raise ValueError(f"hazard_per_step must be in [0, 1], got {hazard_per_step}")
    if period <= 0.0:
        raise ValueError(f"period must be greater than 0, got {period}")
    if hazard_per_step == 1.0:
        return float("inf")
    return float(-np.log1p(-hazard_per_step) / period)


def step_hazard(rate: float, period: float = 1.0) -> float:
    """The per-step hazard with the survival of a crash ``rate`` at steps of ``period``:
    ``1 - exp(-rate * period)`` (the inverse of :func:`crash_rate`)."""
    if rate < 0.0:
        raise ValueError(f"rate must be >= 0, got {rate}")
    if period <= 0.0:
        raise ValueError(f"period must be greater than 0, got {period}")
    return float(-np.expm1(-rate * period))


def crash_time(rng: np.random.Generator, rate: float) -> float:
    """When a robot crashing at ``rate`` (per time unit) crashes, from now: one
    exponential draw of mean ``1 / rate`` from ``rng``."""
    if not rate > 0.0:
        raise ValueError(f"rate must be greater than 0, got {rate}")
    return float(rng.exponential(1.0 / rate))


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
            fresh = initial_state(
                self.scenario, [draw_episode(self._rngs[w], self.scenario) for w in worlds]
            )
            new_state = replace_worlds(new_state, worlds, fresh)
            obs = final_obs.copy()
            obs[worlds] = observe(fresh, self.scenario)
            self.episode_return[worlds] = 0.0
        self._state = new_state
        return StepResult(obs, outcome.rewards, outcome.terminated, outcome.truncated, info)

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
