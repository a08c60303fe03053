"""The Gymnasium vector view (B worlds x N robots as rows) and the single-robot Env.

``gymnasium.utils.env_checker.check_env`` does not take vector envs, so the
vector view's contract is checked here by hand: space containment, reset and
step shapes and dtypes, same-step autoreset, dead rows, and seeding.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from testbed.gym_vector import BoxLiftingVectorEnv, SingleRobotEnv, vector_env
from testbed.pettingzoo import make_scenario
from testbed.world import BatchedWorld


def rollout(env: BoxLiftingVectorEnv, seed: int, steps: int) -> list[tuple[np.ndarray, ...]]:
    rng = np.random.default_rng(seed + 100)
    out = [(env.reset(seed=seed)[0],)]
    for _ in range(steps):
        obs, rew, term, trunc, info = env.step(rng.integers(0, 6, size=env.num_envs))
        out.append((obs, rew, term, trunc, info["final_obs"], info["alive"]))
    return out


def test_shapes_spaces_and_metadata() -> None:
    env = vector_env(num_worlds=3, team=3, task_size=3, horizon=25, crash_rate=0.02)
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert env.num_envs == 18
    assert env.single_observation_space.shape == (78,)
    assert env.observation_space.shape == (18, 78)
    assert env.action_space.shape == (18,)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert info["alive"].shape == (18,) and info["alive"].all()
    saw_done = False
    for _ in range(80):
        obs, rew, term, trunc, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert env.observation_space.contains(info["final_obs"])
        assert rew.shape == term.shape == trunc.shape == (18,)
        assert rew.dtype == np.float64 and term.dtype == trunc.dtype == np.bool_
        assert np.array_equal(info["_final_obs"], term | trunc)
        saw_done |= bool((term | trunc).any())
    assert saw_done


def test_rows_follow_the_batched_world_with_same_step_autoreset() -> None:
    scenario = make_scenario(task_size=2, horizon=12)
    env = BoxLiftingVectorEnv(scenario, num_worlds=2)
    world = BatchedWorld(scenario, batch_size=2)
    assert np.array_equal(env.reset(seed=5)[0], world.reset(seed=5).reshape(12, -1))
    rng = np.random.default_rng(0)
    for _ in range(30):
        actions = rng.integers(0, 6, size=(2, 6))
        obs, rew, term, trunc, info = env.step(actions.reshape(-1))
        result = world.step(actions)
        assert np.array_equal(obs, result.obs.reshape(12, -1))  # the new episode's obs
        assert np.array_equal(info["final_obs"], result.info["final_obs"].reshape(12, -1))
        assert np.array_equal(rew, result.rewards.reshape(-1))
        assert np.array_equal(term, np.repeat(result.terminated, 6))
        assert np.array_equal(trunc, np.repeat(result.truncated, 6))


def test_dead_rows_see_zeros_and_earn_nothing() -> None:
    env = vector_env(num_worlds=2, task_size=20, horizon=50)
    env.reset(seed=1)
    dead = np.zeros(12, dtype=bool)
    dead[[1, 8]] = True
    env.kill(dead)
    for _ in range(10):
        obs, rew, term, trunc, info = env.step(np.full(12, 5))
        assert not obs[dead].any() and not rew[dead].any()
        assert np.array_equal(info["alive"], ~dead)
        assert (rew[~dead] != 0).all()  # live rows pay the step cost at least
        assert not (term | trunc).any()


def test_crash_hazard_kills_rows_until_the_world_resets() -> None:
    env = vector_env(num_worlds=2, task_size=20, horizon=10, crash_rate=0.2)
    env.reset(seed=2)
    alive_before = np.ones(12, dtype=bool)
    for t in range(1, 11):
        obs, _, _, trunc, info = env.step(np.zeros(12, dtype=np.int64))
        if t < 10:
            assert not (alive_before < info["alive"]).any()  # nobody comes back mid-episode
            assert not obs[~info["alive"]].any()
            alive_before = info["alive"]
        else:
            assert trunc.all() and info["alive"].all()  # fresh episodes, everyone alive
    assert not alive_before.all()


def test_seeding_is_deterministic() -> None:
    make = lambda: vector_env(num_worlds=2, task_size=3, horizon=15, crash_rate=0.05)  # noqa: E731
    a, b, c = rollout(make(), 7, 40), rollout(make(), 7, 40), rollout(make(), 8, 40)
    for x, y in zip(a, b, strict=True):
        assert all(np.array_equal(u, v) for u, v in zip(x, y, strict=True))
    assert not np.array_equal(a[0][0], c[0][0])
    env = make()
    first = env.reset(seed=3)[0]
    assert not np.array_equal(first, env.reset()[0])  # unseeded: new episodes
    assert np.array_equal(first, env.reset(seed=3)[0])
    with pytest.raises(ValueError, match="per-row seeds"):
        env.reset(seed=[0, 1])


@pytest.mark.parametrize(
    "fields", [{"task_size": 3, "horizon": 30}, {"team": 4, "crash_rate": 0.05}]
)
def test_single_robot_env_passes_gymnasium_check_env(fields: dict[str, object]) -> None:
    crash_rate = float(fields.pop("crash_rate", 0.0))  # type: ignore[arg-type]
    env = SingleRobotEnv(make_scenario(**fields), robot=1, crash_rate=crash_rate)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*spec.*")  # not registered with gym.make
        check_env(env, skip_render_check=True)


def test_single_robot_env_with_teammates_policy() -> None:
    calls: list[int] = []

    def teammates(obs: np.ndarray, robot: int) -> int:
        calls.append(robot)
        return 0

    env = SingleRobotEnv(make_scenario(task_size=3, horizon=5), teammates=teammates)
    env.reset(seed=0)
    done = False
    steps = 0
    while not done:
        _, _, term, trunc, _ = env.step(np.int64(1))
        done = term or trunc
        steps += 1
    assert steps == 5 and sorted(set(calls)) == [1, 2, 3, 4, 5]


def _play(mode: str, steps: int, seed: int = 3) -> list[tuple[Any, ...]]:
    """Steps of a 2-world vector env under one autoreset mode, actions from a fixed stream
    (the same action at the same step in both modes)."""
    from testbed.gym_vector import vector_env

    env = vector_env(num_worlds=2, autoreset_mode=mode, team=1, task_size=2, horizon=6)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    out: list[tuple[Any, ...]] = [("reset", obs)]
    for _ in range(steps):
        out.append(env.step(rng.integers(0, 6, size=env.num_envs)))
    return out


def test_next_step_autoreset_is_same_step_with_a_reset_step_inserted() -> None:
    """NEXT_STEP plays the episodes SAME_STEP plays, one extra step per episode end: the
    ending step shows the last observation (SAME_STEP's ``final_obs``), the next one the
    new episode's first (SAME_STEP's observation at the end) with reward 0, no flags, and
    the world not stepped (its action ignored)."""
    same = _play("SameStep", 40)
    nxt = _play("NextStep", 40)
    i = j = 1  # step indices into same and nxt
    checked_ends = 0
    while i < len(same) and j < len(nxt):
        s_obs, s_rew, s_term, s_trunc, s_info = same[i]
        n_obs, n_rew, n_term, n_trunc, _ = nxt[j]
        np.testing.assert_array_equal(n_rew, s_rew)
        np.testing.assert_array_equal(n_term | n_trunc, s_term | s_trunc)
        ended = s_term | s_trunc
        if ended.any():
            np.testing.assert_array_equal(n_obs[ended], s_info["final_obs"][ended])
            if j + 1 < len(nxt):
                r_obs, r_rew, r_term, r_trunc, _ = nxt[j + 1]
                np.testing.assert_array_equal(r_obs[ended], s_obs[ended])
                assert (r_rew[ended] == 0).all() and not (r_term | r_trunc)[ended].any()
                checked_ends += 1
            break  # the streams of actions part ways after the first extra step
        np.testing.assert_array_equal(n_obs, s_obs)
        i, j = i + 1, j + 1
    assert checked_ends == 1


def test_gymnasiums_own_vector_wrappers_accept_the_next_step_env() -> None:
    from gymnasium.vector import AutoresetMode

    from testbed.gym_vector import vector_env

    env = vector_env(num_worlds=2, autoreset_mode=AutoresetMode.NEXT_STEP, team=1, task_size=2)
    wrapped = gym.wrappers.vector.NormalizeObservation(env)
    obs, _ = wrapped.reset(seed=0)
    for _ in range(5):
        obs, *_ = wrapped.step(wrapped.action_space.sample())
    assert obs.shape == (12, env.single_observation_space.shape[0]) and np.isfinite(obs).all()


def test_registered_ids_make_the_envs() -> None:
    import testbed.gym_vector as module

    single = gym.make("testbed.gym_vector:testbed/BoxLifting-v0", team=3, task_size=3)
    obs, _ = single.reset(seed=1)
    assert single.unwrapped.inner.scenario.team.disturbance == 2
    assert single.observation_space.contains(obs)
    vec = gym.make_vec(
        module.ENV_ID, num_envs=12, vectorization_mode="vector_entry_point", team=1, task_size=3
    )
    assert isinstance(vec, module.BoxLiftingVectorEnv) and vec.num_worlds == 2
    with pytest.raises(ValueError, match="multiple of the team size 6"):
        gym.make_vec(module.ENV_ID, num_envs=7, vectorization_mode="vector_entry_point")


def test_vector_render_gives_one_frame_per_world() -> None:
    from testbed.gym_vector import vector_env

    env = vector_env(num_worlds=3, render_mode="ansi", team=1, task_size=3)
    env.reset(seed=0)
    frames = env.render()
    assert frames is not None and len(frames) == 3 and len(set(frames)) == 3  # three layouts
    pictures = vector_env(num_worlds=2, render_mode="rgb_array", team=1, task_size=3)
    pictures.reset(seed=0)
    arrays = pictures.render()
    assert arrays is not None and arrays[0].ndim == 3 and arrays[0].dtype == np.uint8
    assert not np.array_equal(arrays[0], arrays[1])
    with pytest.raises(ValueError, match="render_mode"):
        vector_env(render_mode="human")
