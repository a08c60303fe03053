"""Faults drawn per training episode (``TrainConfig.fault_training``).

Training under faults asks whether a policy that has met faults in training holds up
better when it meets them in evaluation. Each world of the batched trainer draws, when
an episode starts in it, one level per fault from the config's ranges, and keeps it to
the episode's end; the trainer then senses, acts and messages through these levels:

* the observations a policy acts on and learns from are degraded as the runtime's
  sensor faults degrade them (``faults.robots``: dropout blanks the window, noise is
  added to the box and robot channels and clipped at 0);
* a move slips (the robot stays) with the episode's slip probability; replay keeps the
  action the policy chose, so slipping is part of the environment it learns;
* robots die with the episode's per-step hazard (``BatchedWorld.kill``);
* CE-DQN's messages are lost and delayed at the episode's levels.

Every draw comes from the one generator handed in (the trainer's fault stream), in a
fixed order: levels for every fault whatever its range, so the levels a world draws do
not depend on which faults are on; then, with ``active``, which faults are on (the
others are set to 0); a sensor or actuator effect draws only when its range is not
``(0, 0)``.

In the training loop these are the fault hook: :class:`EpisodeFaults` with a config's
``fault_training``, else :class:`NoFaults`, which passes everything through and draws
nothing (:func:`training_faults`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from faults.robots import add_sensor_noise, blank_window
from policies.train.config import FAULT_NAMES, FaultTraining, TrainConfig
from testbed.world.scenario import Action, Scenario

if TYPE_CHECKING:
    from testbed.world.batched import BatchedWorld

FAULTS: tuple[str, ...] = FAULT_NAMES
_UP, _RIGHT, _STAY = int(Action.UP), int(Action.RIGHT), int(Action.STAY)


class NoFaults:
    """Training without faults: robots sense what the world shows and do what they chose."""

    columns: tuple[str, ...] = ()  # the learning curve's columns of fault levels

    def sense(self, obs: np.ndarray, worlds: np.ndarray | None = None) -> np.ndarray:
        """What robots sense of ``obs`` [B, N, D] (of ``worlds``, all by default)."""
        return obs

    def slip(self, actions: np.ndarray) -> np.ndarray:
        """The actions [B, N] the worlds carry out."""
        return actions

    def record(self, world: int) -> dict[str, float]:
        """World ``world``'s episode's fault levels, as learning-curve columns."""
        return {}

    def new_episodes(
        self, obs: np.ndarray, sensed_next: np.ndarray, done: np.ndarray
    ) -> np.ndarray:
        """What robots act on next: ``obs`` [B, N, D] is the worlds' observation after the
        step (a new episode's first where ``done``), ``sensed_next`` the sensed end of
        the step's episodes."""
        return obs

    def hazard(self, world: BatchedWorld, obs: np.ndarray) -> np.ndarray:
        """Kill robots at the episodes' hazard after a step; what robots sense then."""
        return obs


class EpisodeFaults:
    """The fault levels of the episodes in progress in ``batch`` worlds, and their effects.

    ``levels[name]`` is a float array [batch], one level per world; arrays are updated in
    place when worlds draw anew, so a channel may hold a reference to one.
    """

    columns: tuple[str, ...] = tuple(f"fault_{name}" for name in FAULTS)

    def __init__(
        self, spec: FaultTraining, batch: int, window: int, rng: np.random.Generator
    ) -> None:
        self.spec, self.window, self.rng = spec, window, rng
        self.levels = {name: np.zeros(batch) for name in FAULTS}
        self.redraw(np.arange(batch))

    def redraw(self, worlds: np.ndarray) -> None:
        """New episodes start in ``worlds``: each draws a level of every fault."""
        ranges = self.spec.ranges()
        for name in FAULTS:
            low, high = ranges[name]
            self.levels[name][worlds] = self.rng.uniform(low, high, size=len(worlds))
        faulty = [name for name in FAULTS if ranges[name][1] > 0.0]
        if self.spec.active is not None and self.spec.active < len(faulty):
            # a random choice of `active` faults per world: the ranks of uniform draws
            ranks = self.rng.random((len(worlds), len(faulty))).argsort(axis=1).argsort(axis=1)
            for column, name in enumerate(faulty):
                off = worlds[ranks[:, column] >= self.spec.active]
                self.levels[name][off] = 0.0

    def sense(self, obs: np.ndarray, worlds: np.ndarray | None = None) -> np.ndarray:
        """What robots sense of ``obs`` [B, N, D] (the observations of ``worlds``, all by
        default) at their episodes' sensor-fault levels."""
        sensed = obs.copy()
        b, n, _ = obs.shape
        at = slice(None) if worlds is None else worlds
        if self.spec.sensor_dropout[1] > 0.0:
            failed = self.rng.random((b, n)) < self.levels["sensor_dropout"][at, None]
            blanked = sensed[failed]
            blank_window(blanked, self.window)
            sensed[failed] = blanked
        if self.spec.sensor_noise[1] > 0.0:
            std = self.levels["sensor_noise"][at, None, None]
            noise = std * self.rng.standard_normal((b, n, 2 * self.window))
            add_sensor_noise(sensed, noise, self.window)
        return sensed

    def slip(self, actions: np.ndarray) -> np.ndarray:
        """The actions [B, N] the worlds carry out: moves that slip become STAY."""
        if self.spec.actuator_slip[1] <= 0.0:
            return actions
        moving = (actions >= _UP) & (actions <= _RIGHT)
        slipped = moving & (self.rng.random(actions.shape) < self.levels["actuator_slip"][:, None])
        return np.where(slipped, _STAY, actions)

    def deaths(self, shape: tuple[int, int]) -> np.ndarray:
        """Which robots [B, N] die at the end of this step (one draw per robot)."""
        return self.rng.random(shape) < self.levels["robot_dropout"][:, None]

    def message_delay(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Delays in ticks of message copies [B, ...]: ``1 + U{0..d}`` with ``d`` the
        world's level rounded down (the trainer's late delivery, per episode)."""
        extra = np.floor(self.levels["message_delay"]).astype(np.int64)
        extra = extra.reshape((-1,) + (1,) * (len(shape) - 1))
        return 1.0 + rng.integers(0, extra + 1, size=shape)

    def record(self, world: int) -> dict[str, float]:
        """The levels of world ``world``'s episode, as learning-curve columns."""
        return {f"fault_{name}": float(self.levels[name][world]) for name in FAULTS}

    def new_episodes(
        self, obs: np.ndarray, sensed_next: np.ndarray, done: np.ndarray
    ) -> np.ndarray:
        """Worlds whose episode ended draw new levels; robots act next on the step's sensed
        end where an episode goes on (sensed once) and on a fresh sense of a new episode's
        first observation."""
        finished = np.nonzero(done)[0]
        self.redraw(finished)
        acting = np.where(done[:, None, None], obs, sensed_next)
        if len(finished):
            acting[finished] = self.sense(obs[finished], finished)
        return acting

    def hazard(self, world: BatchedWorld, obs: np.ndarray) -> np.ndarray:
        if self.spec.robot_dropout[1] <= 0.0:
            return obs
        dying = self.deaths(world.state.alive.shape) & world.state.alive
        if not dying.any():
            return obs
        world.kill(dying)
        return self.sense(world.observe())


def training_faults(
    config: TrainConfig, scenario: Scenario, worlds: int, root: np.random.SeedSequence
) -> EpisodeFaults | NoFaults:
    """The loop's fault hook: the config's ``fault_training`` on a stream of its own (the
    seventh child of ``root``, so every other stream draws as it does without faults)."""
    if config.fault_training is None:
        return NoFaults()
    stream = np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, 6))
    window = (2 * scenario.sight_radius + 1) ** 2
    return EpisodeFaults(config.fault_training, worlds, window, np.random.default_rng(stream))
