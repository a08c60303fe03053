"""The foreign runner's faults and clocks on the counter env, whose dynamics are known exactly.

Each test states the counters or observations it expects, computed by hand from the
semantics of ``testbed.foreign``; the counter env's ``history`` says when every increment
happened, the record's ``trace`` which agents were down and what was applied.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import parallel_api_test

from examples.counter_env import CounterEnv
from testbed.foreign import ForeignRunner
from tests.foreign.helpers import Logging, config, increments, schedule


def run(env: CounterEnv, policy: object, cfg: object, seed: int = 0, faults: object = None):
    runner = ForeignRunner(lambda: env, policy, cfg)  # type: ignore[arg-type]
    return runner.episode(seed, faults)  # type: ignore[arg-type]


def test_counter_env_is_a_correct_parallel_env() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(CounterEnv(n_agents=3, max_steps=30), num_cycles=100)


# -- crashes ---------------------------------------------------------------------------------
def test_an_outage_holds_the_counter_flat_exactly_over_its_down_interval() -> None:
    env = CounterEnv(n_agents=3, max_steps=12)
    policy = Logging()
    record = run(
        env,
        policy,
        config(12),
        faults=schedule({"kind": "outage", "robots": {"ids": [1]}, "start": 3, "end": 7}),
    )
    assert increments(env.history, "a1") == [0, 1, 2, 7, 8, 9, 10, 11]  # ticks 3..6 down
    assert increments(env.history, "a0") == list(range(12))
    assert record.decisions["a1"] == (0, 1, 2, 7, 8, 9, 10, 11)  # no policy call while down
    assert len(policy.seen["a1"]) == 8
    assert record.faults["a1"] == {
        "crashes": 1,
        "recoveries": 1,
        "down_ticks": 4,
        "dropouts": 0,
        "noisy_senses": 0,
        "slips": 0,
        "forged": 0,
    }
    assert record.returns == {"a0": 12.0, "a1": 8.0, "a2": 12.0}


def test_crash_stop_at_a_time_stops_the_counter_for_good() -> None:
    env = CounterEnv(n_agents=2, max_steps=10)
    run(
        env,
        Logging(),
        config(10),
        faults=schedule({"kind": "crash_stop", "robots": {"ids": [0]}, "at": 4.5}),
    )
    assert increments(env.history, "a0") == [0, 1, 2, 3, 4]  # down from the instant 5 on
    assert env.history[-1] == {"a0": 5, "a1": 10}


def test_crash_recover_moves_the_counter_on_exactly_the_up_ticks() -> None:
    for seed in range(5):
        env = CounterEnv(n_agents=3, max_steps=60)
        cfg = config(60, trace=True, between="noop")
        record = run(
            env,
            Logging(),
            cfg,
            seed=seed,
            faults=schedule(
                {"kind": "crash_recover", "robots": {"fraction": 1.0}, "mtbf": 6.0, "mttr": 3.0}
            ),
        )
        assert record.trace is not None
        for agent in env.possible_agents:
            down = [t.tick for t in record.trace if agent in t.down]
            up = [k for k in range(60) if k not in down]
            assert increments(env.history, agent) == up
            assert record.decisions[agent] == tuple(up)
            assert record.faults[agent]["down_ticks"] == len(down)
        assert record.fault_totals()["crashes"] > 0


def test_a_crash_voids_the_actions_in_flight() -> None:
    """Latency 2, outage over ticks 4..5: what a0 chose at ticks 2 and 3 was due at 4 and 5
    (down: the no-op anyway); after recovery its first choice (tick 6) lands at 8."""
    env = CounterEnv(n_agents=1, max_steps=12)
    run(
        env,
        Logging(),
        config(12, clocks={"phase": "zero", "latency": 2}),
        faults=schedule({"kind": "outage", "robots": {"ids": [0]}, "start": 4, "end": 6}),
    )
    assert increments(env.history, "a0") == [2, 3, 8, 9, 10, 11]


# -- actuators -------------------------------------------------------------------------------
@pytest.mark.parametrize(("p", "moves"), [(1.0, 0), (0.0, 20)])
def test_slip_at_one_never_moves_and_at_zero_always_does(p: float, moves: int) -> None:
    env = CounterEnv(n_agents=2, max_steps=20)
    record = run(
        env,
        Logging(),
        config(20),
        faults=schedule({"kind": "actuator_slip", "robots": {"ids": [0]}, "p": p}),
    )
    assert env.history[-1] == {"a0": moves, "a1": 20}
    assert record.faults["a0"]["slips"] == 20 - moves


def test_slip_takes_exactly_the_counted_moves() -> None:
    env = CounterEnv(n_agents=2, max_steps=200)
    record = run(
        env,
        Logging(),
        config(200),
        faults=schedule({"kind": "actuator_slip", "robots": {"ids": [0, 1]}, "p": 0.3}),
    )
    for agent in ("a0", "a1"):
        slipped = record.faults[agent]["slips"]
        assert env.history[-1][agent] == 200 - slipped
        assert 40 <= slipped <= 80  # Binomial(200, 0.3): mean 60, sd 6.5


@pytest.mark.parametrize("latency", [1, 3, 7])
def test_latency_delays_each_increment_by_exactly_l_ticks(latency: int) -> None:
    pattern = np.random.default_rng(5).integers(0, 2, size=40)

    def choose(agent: str, n: int) -> int:
        return int(pattern[n])

    plain, late = CounterEnv(1, 40), CounterEnv(1, 40)
    run(plain, Logging(choose), config(40, between="noop"))
    run(
        late,
        Logging(choose),
        config(40, between="noop", clocks={"phase": "zero", "latency": latency}),
    )
    on_time = increments(plain.history, "a0")
    assert on_time == [k for k in range(40) if pattern[k]]
    assert increments(late.history, "a0") == [k + latency for k in on_time if k + latency < 40]


# -- sensors ---------------------------------------------------------------------------------
@pytest.mark.parametrize("fill", ["empty", "last"])
def test_dropout_at_one_gives_zeros_or_repeats_the_last(fill: str) -> None:
    env = CounterEnv(n_agents=2, max_steps=12, base=10.0)
    policy = Logging()
    record = run(
        env,
        policy,
        config(12, dropout_fill=fill),
        faults=schedule({"kind": "sensor_dropout", "robots": {"ids": [0]}, "p": 1.0, "start": 5}),
    )
    seen = np.array([o[0] for o in policy.seen["a0"]])
    np.testing.assert_array_equal(seen[:5], 10.0 + np.arange(5))  # the true counter
    expected = 0.0 if fill == "empty" else 14.0  # the observation received at tick 4
    np.testing.assert_array_equal(seen[5:], np.full(7, expected))
    np.testing.assert_array_equal([o[0] for o in policy.seen["a1"]], 10.0 + np.arange(12))
    assert record.faults["a0"]["dropouts"] == 7
    assert env.history[-1] == {"a0": 12, "a1": 12}  # dropout blinds, it does not stop


def test_dropout_last_before_any_sense_reads_zeros() -> None:
    policy = Logging()
    run(
        CounterEnv(1, 5, base=10.0),
        policy,
        config(5, dropout_fill="last"),
        faults=schedule({"kind": "sensor_dropout", "robots": {"ids": [0]}, "p": 1.0}),
    )
    assert [float(o[0]) for o in policy.seen["a0"]] == [0.0] * 5


def test_noise_has_the_stated_std_as_a_fraction_of_the_bounds() -> None:
    """Counters held at 50 in Box(0, 100), std 0.1: noise of sd 10 (5 sd from each bound,
    so clipping is negligible). 4 x 400 draws: the sample sd is within 0.5 (2.8 of its
    standard errors, 10 / sqrt(2 * 1600)) and the mean within 0.75 (3 standard errors)."""
    env = CounterEnv(n_agents=4, max_steps=400, base=50.0, high=100.0)
    policy = Logging(lambda agent, n: 0)
    record = run(
        env,
        policy,
        config(400),
        seed=3,
        faults=schedule({"kind": "sensor_noise", "robots": {"fraction": 1.0}, "std": 0.1}),
    )
    errors = np.concatenate([np.array(v)[:, 0] - 50.0 for v in policy.seen.values()])
    assert errors.size == 1600 and record.fault_totals()["noisy_senses"] == 1600
    assert abs(errors.std() - 10.0) < 0.5
    assert abs(errors.mean()) < 0.75
    assert all(v[0].dtype == np.float32 for v in policy.seen.values())


def test_noise_stays_within_the_bounds() -> None:
    env = CounterEnv(n_agents=2, max_steps=100, base=0.0, high=100.0)
    policy = Logging()
    run(
        env,
        policy,
        config(100),
        faults=schedule({"kind": "sensor_noise", "robots": {"fraction": 1.0}, "std": 2.0}),
    )
    seen = np.concatenate([np.array(v)[:, 0] for v in policy.seen.values()])
    assert seen.min() >= 0.0 and seen.max() <= 100.0
    assert (seen == 0.0).sum() > 20 and (seen == 100.0).sum() > 20  # it did clip, both sides


def test_noise_needs_finite_bounds() -> None:
    env = CounterEnv(1, 5)
    env.observation_spaces = {"a0": spaces.Box(0.0, np.inf, (1,), np.float32)}
    with pytest.raises(ValueError, match="finite Box bounds"):
        run(
            env,
            Logging(),
            config(5),
            faults=schedule({"kind": "sensor_noise", "robots": {"ids": [0]}, "std": 0.1}),
        )


# -- clocks ----------------------------------------------------------------------------------
@pytest.mark.parametrize(("between", "count"), [("repeat", 10), ("noop", 5)])
def test_period_two_decides_every_other_tick(between: str, count: int) -> None:
    env = CounterEnv(n_agents=1, max_steps=10)
    record = run(env, Logging(), config(10, between=between, clocks={"period": 2, "phase": "zero"}))
    assert record.decisions["a0"] == (0, 2, 4, 6, 8)
    assert env.history[-1]["a0"] == count
    expected = list(range(10)) if between == "repeat" else [0, 2, 4, 6, 8]
    assert increments(env.history, "a0") == expected


def test_repeat_repeats_the_last_choice_not_a_fixed_action() -> None:
    """Period 3, choices 1, 0, 1, 0: repeat gives 1 1 1 0 0 0 1 1 1 0 0 0; the no-op mode
    1 0 0 0 0 0 1 0 0 0 0 0."""
    choose = lambda agent, n: (n + 1) % 2  # noqa: E731
    for between, expected in [("repeat", [0, 1, 2, 6, 7, 8]), ("noop", [0, 6])]:
        env = CounterEnv(n_agents=1, max_steps=12)
        run(
            env, Logging(choose), config(12, between=between, clocks={"period": 3, "phase": "zero"})
        )
        assert increments(env.history, "a0") == expected


def test_phases_and_fractional_periods_fire_in_their_ticks() -> None:
    env = CounterEnv(n_agents=3, max_steps=10)
    clocks = {"periods": [2.0, 1.5, 3.0], "phase": [1.0, 0.0, 0.5]}
    record = run(env, Logging(), config(10, clocks=clocks))
    assert record.decisions == {
        "a0": (1, 3, 5, 7, 9),
        "a1": (0, 1, 3, 4, 6, 7, 9),  # instants 0, 1.5, 3, 4.5, 6, 7.5, 9
        "a2": (0, 3, 6, 9),  # instants 0.5, 3.5, 6.5, 9.5
    }


def test_random_phase_and_jitter_follow_the_runtime_draws() -> None:
    """The first instant is U[0, period) and each next period * (1 + U(-1, 1) * jitter),
    from the agent's clock stream: recomputed here from that stream."""
    from testbed.foreign import foreign_seeds

    env = CounterEnv(n_agents=2, max_steps=50)
    record = run(env, Logging(), config(50, clocks={"period": 2.5, "jitter": 0.3}), seed=11)
    for i, agent in enumerate(env.possible_agents):
        rng = np.random.default_rng(foreign_seeds(11, 2).clocks[i])
        t, ticks = float(rng.uniform(0.0, 2.5)), []
        while t < 50:
            if not ticks or int(t) != ticks[-1]:
                ticks.append(int(t))
            t += 2.5 * (1.0 + rng.uniform(-1.0, 1.0) * 0.3)
        assert record.decisions[agent] == tuple(ticks)
