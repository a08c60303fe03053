"""The Stable-Baselines3 route of ``testbed.adapters.sb3``: the VecEnv view (seeding, truncation,
crashed robots), and saved models evaluated by a campaign as ``kind = "sb3"``. Tests that
need stable-baselines3 skip without it (the ``sb3`` extra)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from testbed.campaign.imports import sb3_class
from testbed.campaign.load import campaign_from_data
from testbed.campaign.run import run_campaign
from testbed.campaign.schema import CampaignError
from testbed.campaign.store import Store
from testbed.campaign.sweep import expand

needs_sb3 = pytest.mark.skipif(
    importlib.util.find_spec("stable_baselines3") is None,
    reason="stable-baselines3 is not installed (the sb3 extra)",
)
SCENARIO = {"task_size": 2, "horizon": 20}


def _rollout(seed: int, steps: int = 30, crash_rate: float = 0.0) -> list[tuple[object, ...]]:
    from testbed.adapters.sb3 import make_vec_env

    env = make_vec_env(num_worlds=2, crash_rate=crash_rate, team=1, task_size=2, horizon=8)
    env.seed(seed)
    out: list[tuple[object, ...]] = [(env.reset(),)]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        env.step_async(rng.integers(0, 6, size=env.num_envs))
        out.append(env.step_wait())
    return out


@needs_sb3
def test_seed_reaches_the_worlds() -> None:
    a, b, c = _rollout(1), _rollout(1), _rollout(2)
    np.testing.assert_array_equal(a[0][0], b[0][0])
    assert not np.array_equal(a[0][0], c[0][0])
    for x, y in zip(a[1:], b[1:], strict=True):
        np.testing.assert_array_equal(x[0], y[0])


@needs_sb3
def test_the_horizon_is_a_truncation_with_its_last_observation() -> None:
    steps = _rollout(0, steps=8)  # random moves lift nothing in 8 steps: truncated
    obs, _, done, infos = steps[8]
    assert done.all()
    assert all(i["TimeLimit.truncated"] for i in infos)
    assert all(i["terminal_observation"].shape == obs[0].shape for i in infos)
    assert not any(d.any() for _, _, d, _ in steps[1:8])


@needs_sb3
def test_crashed_robots_never_stall_an_episode() -> None:
    steps = _rollout(0, steps=24, crash_rate=0.3)
    ends = [s[2] for s in steps[1:]]
    dead = [np.array([not i["alive"] for i in s[3]]) for s in steps[1:]]
    assert any(d.any() for d in dead)  # robots did crash
    for k in (7, 15, 23):  # every world ends at each horizon, crashed rows included
        assert ends[k].all()


def _campaign(policies: list[dict[str, object]], executor: str) -> dict[str, object]:
    return {
        "name": "sb3",
        "seeds": [0],
        "episodes": 2,
        "scenario": SCENARIO,
        "policies": policies,
        "executor": {"kind": executor, "workers": 2},
    }


@needs_sb3
def test_saved_models_play_a_campaign_as_kind_sb3(tmp_path: Path) -> None:
    """A PPO trained a few hundred steps on the VecEnv view (examples/sb3_ppo.py) and an
    untrained one, saved as two files, are two policies of one campaign (paths relative to
    the campaign file's folder), with two cell keys, evaluated on the process executor."""
    from stable_baselines3 import PPO

    from examples.sb3_ppo import train
    from testbed.adapters.sb3 import SB3Policy, make_vec_env

    (tmp_path / "models").mkdir()
    train(256, seed=0, num_worlds=2, team=1, **SCENARIO).save(tmp_path / "trained.zip")
    untrained = PPO("MlpPolicy", make_vec_env(2, team=1, **SCENARIO), seed=1, device="cpu")
    untrained.save(tmp_path / "models" / "untrained.zip")
    policy = SB3Policy(None, tmp_path / "trained.zip")
    decision = policy.act(np.zeros((6, 78), dtype=np.float32), np.arange(6))
    assert decision.actions.shape == (6,) and set(decision.actions) <= set(range(6))

    policies: list[dict[str, object]] = [
        {"name": "trained", "kind": "sb3", "path": "trained.zip"},
        {"name": "untrained", "kind": "sb3", "path": "models/untrained.zip"},
    ]
    spec = campaign_from_data(_campaign(policies, "process"), tmp_path / "c.toml")
    cells = expand(spec)
    assert len({c.key for c in cells}) == 2
    assert {c.policy.path for c in cells} == {
        str(tmp_path / "trained.zip"),
        str(tmp_path / "models" / "untrained.zip"),
    }
    summary = run_campaign(spec, tmp_path / "out")
    assert summary.ran == 2 and summary.episodes == 4
    with Store.open(tmp_path / "out") as store:
        frame = store.episodes_frame()
    assert sorted(frame["policy"]) == ["trained", "trained", "untrained", "untrained"]
    assert (frame["decisions"] > 0).all()


@needs_sb3
def test_a_bad_model_path_is_refused_at_load(tmp_path: Path) -> None:
    (tmp_path / "folder.zip").mkdir()
    (tmp_path / "junk.zip").write_text("not a model")
    for path, message in [
        ("missing.zip", "policies.m.path: no such file"),
        ("folder.zip", "policies.m.path: not a regular file"),
        ("junk.zip", "not a Stable-Baselines3 PPO model"),
    ]:
        data = _campaign([{"name": "m", "kind": "sb3", "path": path}], "serial")
        with pytest.raises(CampaignError, match=message) as caught:
            campaign_from_data(data, tmp_path / "c.toml")
        assert "\n" not in str(caught.value)
    with pytest.raises(CampaignError, match=r"path = 'model\.zip' is for kind 'sb3' only"):
        campaign_from_data(_campaign([{"name": "m", "kind": "sb3"}], "serial"), tmp_path / "c.toml")


def test_kind_sb3_without_the_extra_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # as if not installed
    for module in ("testbed.adapters.sb3", "policies.sb3_models"):
        monkeypatch.delitem(sys.modules, module, raising=False)
    with pytest.raises(ValueError, match="kind 'sb3': Stable-Baselines3 is not installed") as err:
        sb3_class()
    assert "\n" not in str(err.value) and "sb3 extra" in str(err.value)
