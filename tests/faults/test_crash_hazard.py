"""One crash law: a per-step hazard p and the crash_stop rate -log(1 - p) / period agree.

``testbed.world.batched`` writes the law once (``crash_draws`` in stepped time,
``crash_time`` in continuous time, ``crash_rate`` / ``step_hazard`` between
them). Here the stepped draws and the runtime's own ``crash_stop`` fault,
installed on a bare SimPy clock, give the same survival to every step.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import simpy

from faults.schedule import CrashStop, FaultSchedule, Targets, install
from testbed.world.hazard import crash_draws, crash_rate, crash_time, step_hazard


class _Clock:
    """The part of the runtime (``faults.robots.RobotControl``) that crash_stop uses."""

    def __init__(self, n_robots: int, seed: int) -> None:
        self.n_robots = n_robots
        self.env = simpy.Environment()
        self.seeds = SimpleNamespace(faults=np.random.SeedSequence(seed))
        self.network = None
        self.crashed_at = np.full(n_robots, np.inf)

    def crash(self, robot: int, cause: str) -> None:
        assert cause == "crash_stop"
        self.crashed_at[robot] = self.env.now

    def emit(self, event: str, **fields: Any) -> None:
        pass


def test_crash_draws_are_the_uniforms_below_the_hazard() -> None:
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    for p in (0.0, 0.2, 1.0):  # the stream moves by prod(shape) whatever the hazard
        np.testing.assert_array_equal(crash_draws(a, (4, 6), p), b.random((4, 6)) < p)
    assert crash_draws(a, 5, 0.0).shape == (5,) and not crash_draws(a, 5, 0.0).any()
    assert crash_draws(a, 5, 1.0).all()
    with pytest.raises(ValueError):
        crash_draws(a, 5, 1.5)


def test_rate_and_hazard_are_inverse() -> None:
    for p in (0.0, 1e-9, 0.01, 0.3, 0.999):
        for period in (0.5, 1.0, 3.0):
            assert step_hazard(crash_rate(p, period), period) == pytest.approx(p, rel=1e-12)
    assert crash_rate(1.0) == np.inf and step_hazard(np.inf) == 1.0
    assert crash_rate(0.01) == pytest.approx(0.01, rel=0.01)  # lambda ~ p for small p
    rng, ref = np.random.default_rng(5), np.random.default_rng(5)
    assert crash_time(rng, 0.25) == ref.exponential(4.0)  # the draw crash_stop makes


@pytest.mark.parametrize(("p", "period"), [(0.05, 1.0), (0.3, 1.0), (0.3, 2.5)])
def test_per_step_hazard_and_crash_stop_rate_give_the_same_survival(
    p: float, period: float
) -> None:
    """M robots, hazard p per step of ``period``: the share alive after step k, stepped
    (crash_draws each step) and continuous (crash_stop at rate crash_rate(p, period), alive
    at time k * period), against (1 - p)**k. Fixed seeds; tolerance: 5 standard errors of
    the difference of two independent shares (M = 10000: at most 0.036)."""
    m, steps = 10_000, 12
    rng = np.random.default_rng(11)
    alive = np.ones(m, dtype=bool)
    stepped = []
    for _ in range(steps):
        alive &= ~crash_draws(rng, m, p)
        stepped.append(alive.mean())

    clock = _Clock(m, seed=12)
    rate = crash_rate(p, period)
    install(FaultSchedule(faults=(CrashStop(robots=Targets(fraction=1.0), rate=rate),)), clock)
    clock.env.run()
    k = np.arange(1, steps + 1)
    continuous = (clock.crashed_at[None, :] > (k * period)[:, None]).mean(axis=1)

    exact = (1.0 - p) ** k
    tolerance = 5 * np.sqrt(2 * exact * (1 - exact) / m)
    np.testing.assert_array_less(np.abs(np.asarray(stepped) - continuous), tolerance)
    np.testing.assert_array_less(np.abs(continuous - exact), tolerance)
    np.testing.assert_array_less(np.abs(np.asarray(stepped) - exact), tolerance)
    if p >= 0.3:  # here the test would catch the small-p shortcut rate = p / period
        assert (np.abs(np.exp(-p * k) - exact) > tolerance).any()
