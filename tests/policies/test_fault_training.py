"""Training under faults drawn per episode (TrainConfig.fault_training)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError
from scipy import stats

from faults.network import NetworkConfig
from policies.train.config import FaultTraining, TrainConfig, default_config
from policies.train.faults import FAULTS, EpisodeFaults
from policies.train.loop import train
from testbed.world.comms import IidChannel
from testbed.world.scenario import Action, Scenario

RANGES = {
    "message_loss": (0.1, 0.5),
    "message_delay": (0.0, 3.0),
    "robot_dropout": (0.0, 0.01),
    "sensor_noise": (0.2, 0.6),
    "sensor_dropout": (0.0, 0.4),
    "actuator_slip": (0.05, 0.3),
}


def test_each_episode_draws_its_levels_uniformly_from_the_ranges() -> None:
    """Every training episode's recorded levels lie in their ranges, and over ~300 episodes
    each fault's levels pass a Kolmogorov-Smirnov test against the uniform law on its
    range (fixed seed; the test fails at p < 0.001)."""
    config = default_config(
        "dqn",
        {"total_steps": 4000, "n_worlds": 8, "learning_starts": 10_000, "fault_training": RANGES},
    )
    curve = train("dqn", Scenario(task_size=4, horizon=12), config, seed=3, progress=False).curve
    assert len(curve) >= 250
    for name, (low, high) in RANGES.items():
        drawn = curve[f"fault_{name}"].to_numpy()
        assert drawn.min() >= low and drawn.max() <= high, name
        if high > low:
            assert stats.kstest(drawn, "uniform", args=(low, high - low)).pvalue > 1e-3, name
    # distinct episodes draw distinct levels: per-episode, not per-run
    assert curve["fault_sensor_noise"].nunique() == len(curve)


def test_training_without_faults_keeps_its_key_and_curve_columns() -> None:
    plain = default_config("dqn", {"total_steps": 100})
    assert "fault_training" not in plain.key_fields()
    result = train("dqn", Scenario(task_size=2, horizon=8), plain, seed=0, progress=False)
    assert not any(c.startswith("fault_") for c in result.curve.columns)


def _faults(**ranges: tuple[float, float]) -> EpisodeFaults:
    scenario = Scenario()
    window = (2 * scenario.sight_radius + 1) ** 2
    return EpisodeFaults(FaultTraining(**ranges), 4, window, np.random.default_rng(0))


def test_effects_at_certain_levels() -> None:
    obs = np.random.default_rng(1).integers(0, 3, size=(4, 6, 60)).astype(np.float32)
    window = (2 * Scenario().sight_radius + 1) ** 2
    blind = _faults(sensor_dropout=(1.0, 1.0)).sense(obs)
    assert not blind[..., : 3 * window].any()
    np.testing.assert_array_equal(blind[..., 3 * window :], obs[..., 3 * window :])
    np.testing.assert_array_equal(_faults().sense(obs), obs)  # no ranges: nothing changes
    noisy = _faults(sensor_noise=(0.5, 0.5)).sense(obs)
    assert (noisy[..., : 2 * window] != obs[..., : 2 * window]).mean() > 0.5
    assert noisy.min() >= 0.0
    np.testing.assert_array_equal(noisy[..., 2 * window :], obs[..., 2 * window :])

    actions = np.tile(np.arange(6), (4, 1))
    slipped = _faults(actuator_slip=(1.0, 1.0)).slip(actions)
    moves = (actions >= Action.UP) & (actions <= Action.RIGHT)
    assert (slipped[moves] == Action.STAY).all()
    np.testing.assert_array_equal(slipped[~moves], actions[~moves])
    assert _faults(robot_dropout=(1.0, 1.0)).deaths((4, 6)).all()
    assert not _faults().deaths((4, 6)).any()


def test_one_world_loses_everything_the_other_nothing() -> None:
    faults = _faults(message_loss=(0.0, 0.0))
    faults.levels["message_loss"][:] = [0.0, 1.0, 0.0, 1.0]
    channel = IidChannel(4, 3, 2, np.random.default_rng(0), loss=faults.levels["message_loss"])
    channel.send(0, np.ones((4, 3), dtype=bool), np.ones((4, 3, 2), dtype=np.float32))
    arrived = channel.arrivals(1)
    assert set(arrived.world.tolist()) == {0, 2}
    assert len(arrived.world) == 2 * 3 * 2  # every copy of the lossless worlds


def test_delays_follow_each_worlds_level() -> None:
    faults = _faults(message_delay=(0.0, 0.0))
    faults.levels["message_delay"][:] = [0.0, 2.7, 5.0, 1.0]
    delay = faults.message_delay(np.random.default_rng(0), (4, 3, 3, 200))
    assert [int(delay[w].max()) for w in range(4)] == [1, 3, 6, 2]
    assert [int(delay[w].min()) for w in range(4)] == [1, 1, 1, 1]


def test_bad_ranges_and_conflicts_are_refused() -> None:
    with pytest.raises(ValidationError, match="sensor_dropout: need 0 <= low <= high <= 1"):
        FaultTraining(sensor_dropout=(0.5, 0.2))
    with pytest.raises(ValidationError, match="message_delay"):
        FaultTraining(message_delay=(0.0, 100.0))
    with pytest.raises(ValidationError, match="leave network out"):
        TrainConfig(fault_training=FaultTraining(), network=NetworkConfig())
    with pytest.raises(ValidationError, match="robot_dropout as its range"):
        TrainConfig(fault_training=FaultTraining(), robot_dropout=0.1)
    assert set(FAULTS) == set(RANGES)


def test_a_warm_start_meets_its_faults_in_the_second_phase_only() -> None:
    """Training under faults warm-started: the first phase is the clean DQN (the same
    config as a plain DQN's, so a campaign's stored ``dqn`` serves), and only the second
    phase's episodes draw fault levels, from the ranges."""
    faulty = {"fault_training": RANGES, "warm_start": {"steps": 600, "eps_start": 0.2}}
    small = {"total_steps": 600, "n_worlds": 4, "learning_starts": 100}
    config = default_config("dqn", {**small, **faulty})
    assert config.dqn_phase() == default_config("dqn", {**small, "warm_start": False})
    curve = train("dqn", Scenario(task_size=2, horizon=8), config, seed=1, progress=False).curve
    first, second = curve[curve["phase"] == 0], curve[curve["phase"] == 1]
    assert len(first) > 20 and len(second) > 20
    assert first["fault_sensor_noise"].isna().all()
    for name, (low, high) in RANGES.items():
        drawn = second[f"fault_{name}"]
        assert drawn.notna().all() and drawn.between(low, high).all(), name


def test_active_faults_are_a_uniform_choice_per_episode() -> None:
    """With ``active = 1`` each episode has exactly one fault on, a fault with a range,
    each about equally often (a chi-squared test over 6000 episodes, p > 0.001); its level
    follows its range. The draws without ``active`` are unchanged by it."""
    ranges = {**RANGES, "message_delay": (0.5, 3.0)}  # every level > 0 when on
    faults = EpisodeFaults(FaultTraining(**ranges, active=1), 6000, 49, np.random.default_rng(2))
    on = np.stack([faults.levels[name] > 0 for name in FAULTS], axis=1)
    assert (on.sum(axis=1) == 1).all()
    assert stats.chisquare(on.sum(axis=0)).pvalue > 1e-3
    for name, (low, high) in ranges.items():
        drawn = faults.levels[name][faults.levels[name] > 0]
        assert drawn.min() >= low and drawn.max() <= high, name
    two = EpisodeFaults(FaultTraining(**ranges, active=2), 500, 49, np.random.default_rng(2))
    assert (np.stack([two.levels[n] > 0 for n in FAULTS], axis=1).sum(axis=1) == 2).all()
    # a fault without a range is never chosen
    few = FaultTraining(sensor_noise=(0.1, 0.2), actuator_slip=(0.1, 0.2), active=1)
    chosen = EpisodeFaults(few, 500, 49, np.random.default_rng(3)).levels
    assert ((chosen["sensor_noise"] > 0) ^ (chosen["actuator_slip"] > 0)).all()
    all_on = EpisodeFaults(FaultTraining(**ranges), 50, 49, np.random.default_rng(2)).levels
    first = EpisodeFaults(FaultTraining(**ranges, active=1), 50, 49, np.random.default_rng(2))
    for name in FAULTS:
        kept = first.levels[name] > 0
        np.testing.assert_array_equal(first.levels[name][kept], all_on[name][kept])
    assert "active" not in FaultTraining(**ranges).model_dump()
