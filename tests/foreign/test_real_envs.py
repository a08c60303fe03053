"""The three real environments of ``testbed.foreign.envs`` (Level-Based Foraging, MPE's
simple_spread, the multi-robot warehouse): PettingZoo's own API test on each as the
campaigns build it, the wrapper's split of ``done`` into termination and truncation, the
success predicates, sensor noise in the env's units, and common random numbers across
fault levels for a policy that ignores the faulted channel. Each test skips without its
env's package (the ``envs`` extra)."""

from __future__ import annotations

import importlib.util
import tomllib
import warnings
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from testbed.foreign import EnvSpec, ForeignConfig, ForeignRunner, UniformRandom
from testbed.runtime.config import RuntimeConfig
from tests.foreign.helpers import Logging, schedule

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = {"lbf": "lbforaging", "spread": "mpe2", "rware": "rware"}


def needs(name: str) -> pytest.MarkDecorator:
    return pytest.mark.skipif(
        importlib.util.find_spec(PACKAGE[name]) is None,
        reason=f"{PACKAGE[name]} is not installed (the envs extra)",
    )


def campaign_env(name: str) -> dict[str, Any]:
    """The [env] table of ``campaigns/<name>.toml``: the env as its campaign builds it."""
    text = (ROOT / "campaigns" / f"{name}.toml").read_text(encoding="utf-8")
    return dict(tomllib.loads(text)["env"])


def make(name: str, **overrides: Any) -> Any:
    table = campaign_env(name)
    spec = EnvSpec(factory=table["factory"], kwargs={**table["kwargs"], **overrides})
    return partial(spec.resolve(), **spec.kwargs)


def foreign_config(name: str, **fields: Any) -> ForeignConfig:
    table = campaign_env(name)
    return ForeignConfig(
        noop=table["noop"],
        horizon=fields.pop("horizon", table["horizon"]),
        noise_unit=table.get("noise_unit"),
        clocks=RuntimeConfig(period=1.0, jitter=0.2),
        **fields,
    )


ENVS = [pytest.param(name, marks=needs(name)) for name in ("lbf", "spread", "rware")]


@pytest.mark.parametrize("name", ENVS)
def test_each_campaign_env_passes_pettingzoos_parallel_api_test(name: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the envs' own deprecation notes, not the API's
        parallel_api_test(make(name)(), num_cycles=300)


@needs("lbf")
def test_lbf_done_is_a_termination_only_when_every_food_is_eaten() -> None:
    from testbed.foreign.envs import lbf_all_eaten

    seen = {"terminated": 0, "truncated": 0}
    for seed in range(30):
        env = make("lbf", max_episode_steps=12, field_size=[5, 5])()
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        while env.agents:
            actions = {a: int(rng.integers(6)) for a in env.agents}
            _, _, terminated, truncated, _ = env.step(actions)
        ended_by = "terminated" if all(terminated.values()) else "truncated"
        assert all(terminated.values()) != all(truncated.values())
        assert (ended_by == "terminated") == lbf_all_eaten(env, {})
        assert (ended_by == "truncated") == (env.inner.current_step == 12)
        seen[ended_by] += 1
    assert seen["terminated"] > 0 and seen["truncated"] > 0  # both ends were met


@needs("rware")
def test_rware_is_always_cut_at_its_step_limit() -> None:
    env = make("rware", max_steps=7)()
    env.reset(seed=0)
    for step in range(7):
        _, _, terminated, truncated, _ = env.step(dict.fromkeys(env.agents, 1))
        assert not any(terminated.values())
        assert all(truncated.values()) == (step == 6)
    assert env.agents == []
    with pytest.raises(ValueError, match="size 'huge'"):
        make("rware", size="huge")()


@needs("spread")
def test_spread_covered_reads_the_landmarks_distance_to_their_nearest_agent() -> None:
    from testbed.foreign.envs import spread_covered

    env = make("spread")()
    env.reset(seed=3)
    world = env.unwrapped.world
    assert not spread_covered(env, {})  # random starts are not a cover
    for agent, landmark in zip(world.agents, world.landmarks, strict=True):
        agent.state.p_pos = landmark.state.p_pos + np.array([0.05, 0.0])
    assert spread_covered(env, {})
    world.agents[0].state.p_pos = world.landmarks[0].state.p_pos + np.array([0.0, 0.12])
    assert not spread_covered(env, {})  # one landmark 0.12 from its nearest agent


@needs("spread")
def test_noise_unit_sets_the_noise_std_in_the_envs_own_units() -> None:
    """MPE observations are unbounded: without noise_unit sensor noise is refused; with
    it, the noise's std is std * unit (measured over 1000 senses, within 10 %)."""
    faults = schedule({"kind": "sensor_noise", "robots": {"fraction": 1.0}, "std": 0.2})
    plain = ForeignConfig(noop=0, horizon=25, clocks=RuntimeConfig(phase="zero"))
    with pytest.raises(ValueError, match="noise_unit"):
        ForeignRunner(make("spread"), Logging(lambda a, n: 0), plain).episode(0, faults)
    for unit in (0.5, 2.0):
        cfg = ForeignConfig(noop=0, horizon=25, noise_unit=unit, clocks=RuntimeConfig(phase="zero"))
        noisy, clean = Logging(lambda a, n: 0), Logging(lambda a, n: 0)
        for seed in range(14):
            ForeignRunner(make("spread"), noisy, cfg).episode(seed, faults)
            ForeignRunner(make("spread"), clean, cfg).episode(seed)
        errors = np.concatenate(
            [
                np.stack(noisy.seen[a]) - np.stack(clean.seen[a])
                for a in ("agent_0", "agent_1", "agent_2")
            ]
        )
        assert errors.shape[0] >= 1000
        assert abs(float(errors.std()) / (0.2 * unit) - 1.0) < 0.1
        assert abs(float(errors.mean())) < 0.05 * unit


@pytest.mark.parametrize("name", ENVS)
def test_a_policy_blind_to_its_senses_plays_the_same_episodes_at_every_sensor_level(
    name: str,
) -> None:
    """Common random numbers on each real env: the random policy never reads its
    observations, so sensor dropout and noise at any level leave every return, length and
    decision as they are with no fault, while slip (which acts) moves them."""

    def play(faults: object, seed: int) -> tuple[object, ...]:
        runner = ForeignRunner(make(name), UniformRandom(), foreign_config(name, horizon=40))
        record = runner.episode(seed, faults)  # type: ignore[arg-type]
        return (record.returns, record.length, record.decisions, record.reset_seed)

    levels = [
        schedule(
            {"kind": "sensor_dropout", "robots": {"fraction": 1.0}, "p": p},
            {"kind": "sensor_noise", "robots": {"fraction": 1.0}, "std": s},
        )
        for p, s in ((0.0, 0.0), (0.3, 0.1), (0.9, 0.5))
    ]
    slip = schedule({"kind": "actuator_slip", "robots": {"fraction": 1.0}, "p": 0.9})
    moved = 0
    for seed in range(8):
        base = play(levels[0], seed)
        assert all(play(level, seed) == base for level in levels[1:])
        moved += play(slip, seed)[:2] != base[:2]
    if name != "rware":  # a random rware robot delivers nothing in 40 ticks, slipping or not
        assert moved > 0


@needs("lbf")
def test_the_committed_lbf_models_argmax_fails_only_by_looping() -> None:
    """The committed LBF report's reading: argmax PPO leaves a third of its clean episodes
    unfinished, and each is a loop. Played lock-step from 40 seeds, every episode that
    ends with food left revisits a state (positions and field) before its end: with a
    deterministic policy in a deterministic env it then repeats until the step limit."""
    pytest.importorskip("stable_baselines3")
    from testbed.foreign.sb3 import SB3TeamPolicy

    policy = SB3TeamPolicy(ROOT / "docs" / "results" / "lbf" / "ppo.zip")
    unfinished = looped = 0
    for seed in range(40):
        env = make("lbf")()
        observations, _ = env.reset(seed=seed)
        states, repeated = set(), False
        while env.agents:
            state = (tuple(p.position for p in env.inner.players), env.inner.field.tobytes())
            repeated = repeated or state in states
            states.add(state)
            observations, *_ = env.step(policy.act(observations))
        if env.inner.field.sum() > 0:
            unfinished += 1
            looped += repeated
    assert 5 <= unfinished <= 25 and looped == unfinished
