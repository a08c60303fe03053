"""The Stable-Baselines3 route of examples/sb3_ppo.py: seeding, truncation, crashed robots,
and a trained PPO evaluated as a campaign policy. Skipped without stable-baselines3."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from examples.sb3_ppo import PPOPolicy, make_vec_env, train
from testbed.campaign.runner import run_campaign
from testbed.campaign.spec import campaign_from_data
from testbed.campaign.store import Store


def _rollout(seed: int, steps: int = 30, crash_rate: float = 0.0) -> list[tuple[object, ...]]:
    env = make_vec_env(num_worlds=2, crash_rate=crash_rate, team=1, task_size=2, horizon=8)
    env.seed(seed)
    out: list[tuple[object, ...]] = [(env.reset(),)]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        env.step_async(rng.integers(0, 6, size=env.num_envs))
        out.append(env.step_wait())
    return out


def test_seed_reaches_the_worlds() -> None:
    a, b, c = _rollout(1), _rollout(1), _rollout(2)
    np.testing.assert_array_equal(a[0][0], b[0][0])
    assert not np.array_equal(a[0][0], c[0][0])
    for x, y in zip(a[1:], b[1:], strict=True):
        np.testing.assert_array_equal(x[0], y[0])


def test_the_horizon_is_a_truncation_with_its_last_observation() -> None:
    steps = _rollout(0, steps=8)  # random moves lift nothing in 8 steps: truncated
    obs, _, done, infos = steps[8]
    assert done.all()
    assert all(i["TimeLimit.truncated"] for i in infos)
    assert all(i["terminal_observation"].shape == obs[0].shape for i in infos)
    assert not any(d.any() for _, _, d, _ in steps[1:8])


def test_crashed_robots_never_stall_an_episode() -> None:
    steps = _rollout(0, steps=24, crash_rate=0.3)
    ends = [s[2] for s in steps[1:]]
    dead = [np.array([not i["alive"] for i in s[3]]) for s in steps[1:]]
    assert any(d.any() for d in dead)  # robots did crash
    for k in (7, 15, 23):  # every world ends at each horizon, crashed rows included
        assert ends[k].all()


def test_trained_ppo_plays_a_campaign(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    model = train(512, seed=0, num_worlds=2, team=1, task_size=2, horizon=20)
    path = tmp_path / "ppo.zip"
    model.save(path)
    monkeypatch.setenv("TESTBED_PPO", str(path))
    policy = PPOPolicy(None)  # type: ignore[arg-type]
    obs = np.zeros((6, model.observation_space.shape[0]), dtype=np.float32)
    decision = policy.act(obs, np.arange(6))
    assert (
        decision.actions.shape == (6,) and ((decision.actions >= 0) & (decision.actions < 6)).all()
    )
    data = {
        "name": "ppo",
        "seeds": [0],
        "episodes": 2,
        "scenario": {"task_size": 2, "horizon": 20},
        "policies": [{"name": "ppo", "kind": "import", "target": "examples.sb3_ppo:PPOPolicy"}],
        "executor": {"kind": "serial"},
    }
    spec = campaign_from_data(data, tmp_path / "ppo.toml")
    run_campaign(spec, tmp_path / "out", executor="serial")
    store = Store.open(tmp_path / "out")
    try:
        assert len(store.episodes_frame()) == 2
    finally:
        store.close()
