"""The crash hazard, one law for robot crashes, written once.

In stepped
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

import numpy as np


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
