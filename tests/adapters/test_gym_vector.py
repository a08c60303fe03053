"""The Gymnasium vector view (B worlds x N robots as rows) and the single-robot Env.

``gymnasium.utils.env_checker.check_env`` does not take vector envs, so the
vector view's contract is checked here by hand (Gymnasium 1.x has no vector env
checker): space containment, reset and step shapes and dtypes, both autoreset modes,
dead rows, seeding, and Gymnasium's own vector wrappers on the default env.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from testbed.adapters.gym_vector import BoxLiftingVectorEnv, SingleRobotEnv, vector_env
from testbed.adapters.pettingzoo import make_scenario
from testbed.world.batched import BatchedWorld
from testbed.world.scenario import paper_team


def rollout(env: BoxLiftingVectorEnv, seed: int, steps: int) -> list[tuple[np.ndarray, ...]]:
    """Every step's outputs (a SAME_STEP env: ``info["final_obs"]`` included)."""
    rng = np.random.default_rng(seed + 100)
    out = [(env.reset(seed=seed)[0],)]
    for _ in range(steps):
        obs, rew, term, trunc, info = env.step(rng.integers(0, 6, size=env.num_envs))
        out.append((obs, rew, term, trunc, info["final_obs"], info["alive"]))
    return out


def test_shapes_spaces_and_metadata() -> None:
    env = vector_env(
        num_worlds=3, team=3, task_size=3, horizon=25, crash_rate=0.02, autoreset_mode="SameStep"
    )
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
    env = BoxLiftingVectorEnv(scenario, num_worlds=2, autoreset_mode=AutoresetMode.SAME_STEP)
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


@pytest.mark.parametrize("mode", ["SameStep", "NextStep"])
def test_crash_hazard_kills_rows_until_the_world_resets(mode: str) -> None:
    """Crashed rows stay dead (zero observations) until the episode ends; the fresh
    episode has everyone alive: on the ending step under SAME_STEP, on the reset step
    under NEXT_STEP, whose ending step still shows the finished episode's dead."""
    env = vector_env(num_worlds=2, task_size=20, horizon=10, crash_rate=0.2, autoreset_mode=mode)
    env.reset(seed=2)
    alive_before = np.ones(12, dtype=bool)
    for t in range(1, 11):
        obs, _, _, trunc, info = env.step(np.zeros(12, dtype=np.int64))
        if t < 10 or mode == "NextStep":
            assert not (alive_before < info["alive"]).any()  # nobody comes back mid-episode
            assert not obs[~info["alive"]].any()
            alive_before = info["alive"]
        if t == 10:
            assert trunc.all()
            assert info["alive"].all() == (mode == "SameStep")  # SAME_STEP: the new episode
    assert not alive_before.all()
    if mode == "NextStep":  # the reset step: the new episode's first observation, all alive
        obs, rew, term, trunc, info = env.step(np.zeros(12, dtype=np.int64))
        assert info["alive"].all() and obs.any(axis=1).all()
        assert not (rew.any() or term.any() or trunc.any())


def test_seeding_is_deterministic() -> None:
    make = lambda: vector_env(  # noqa: E731
        num_worlds=2, task_size=3, horizon=15, crash_rate=0.05, autoreset_mode="SameStep"
    )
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


def _episodes(mode: str, steps: int = 80, seed: int = 3) -> list[list[tuple[np.ndarray, ...]]]:
    """Per world, its complete episodes as (observations, rewards) stacks, from a 2-world
    env under one autoreset mode. World ``b``'s k-th real step takes ``table[b, k]`` in
    both modes; a NEXT_STEP reset step gets a different, random action (it must be
    ignored) and is checked on the spot: reward 0, no flags, every robot alive."""
    env = vector_env(num_worlds=2, autoreset_mode=mode, team=1, task_size=2, horizon=6)
    worlds, n = env.num_worlds, env.n_robots
    table = np.random.default_rng(0).integers(0, 6, size=(worlds, steps + 1, n))
    noise = np.random.default_rng(1)
    taken = np.zeros(worlds, dtype=np.int64)  # real steps taken per world
    obs = env.reset(seed=seed)[0].reshape(worlds, n, -1)
    current: list[list[tuple[np.ndarray, np.ndarray]]] = [
        [(obs[b], np.zeros(n))] for b in range(worlds)
    ]
    done_episodes: list[list[tuple[np.ndarray, ...]]] = [[] for _ in range(worlds)]
    pending = np.zeros(worlds, dtype=bool)
    for _ in range(steps):
        chosen = table[np.arange(worlds), taken]
        chosen[pending] = noise.integers(0, 6, size=(int(pending.sum()), n))
        o, r, term, trunc, info = env.step(chosen.reshape(-1))
        o, r = o.reshape(worlds, n, -1), r.reshape(worlds, n)
        done = (term | trunc).reshape(worlds, n)[:, 0]
        alive = info["alive"].reshape(worlds, n)
        for b in range(worlds):
            if pending[b]:  # NEXT_STEP's reset step: the new episode's first observation
                assert not done[b] and not r[b].any() and alive[b].all()
                current[b] = [(o[b], np.zeros(n))]
                continue
            taken[b] += 1
            last = info["final_obs"].reshape(worlds, n, -1)[b] if "final_obs" in info else o[b]
            current[b].append((last if done[b] else o[b], r[b]))
            if done[b]:
                obs_seq, rew_seq = zip(*current[b], strict=True)
                done_episodes[b].append((np.stack(obs_seq), np.stack(rew_seq)))
                current[b] = [(o[b], np.zeros(n))]  # SAME_STEP: already the new episode
        pending = done & (env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP)
    return done_episodes


def test_next_step_and_same_step_play_the_same_episodes() -> None:
    """Per world, NEXT_STEP and SAME_STEP give the same episodes, observation for
    observation and reward for reward: NEXT_STEP only spends one extra step per episode
    end showing the new episode's first observation (reward 0, no flags, its action
    ignored), which SAME_STEP shows on the ending step."""
    same, nxt = _episodes("SameStep"), _episodes("NextStep")
    for b in range(2):
        shared = min(len(same[b]), len(nxt[b]))
        assert shared >= 5 and len(same[b]) > len(nxt[b])  # NEXT_STEP spent reset steps
        for (s_obs, s_rew), (n_obs, n_rew) in zip(same[b], nxt[b], strict=False):
            np.testing.assert_array_equal(n_obs, s_obs)
            np.testing.assert_array_equal(n_rew, s_rew)
    assert not np.array_equal(same[0][0][0][0], same[0][1][0][0])  # episodes really differ


def test_default_env_runs_under_gymnasiums_vector_wrappers() -> None:
    """The default env is NEXT_STEP (Gymnasium's own default), so its stateful vector
    wrappers accept it. Over 300 steps: ``NormalizeObservation``'s running mean and
    variance are those of the raw observations (the same seed and actions on an
    unwrapped twin), and ``RecordEpisodeStatistics`` records each finished episode's
    return and length as the env knows them (the reset steps counted in neither)."""
    make = lambda: vector_env(num_worlds=3, team=2, task_size=2, horizon=8)  # noqa: E731
    env, twin = make(), make()
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    normalized = gym.wrappers.vector.NormalizeObservation(env)
    stats = gym.wrappers.vector.RecordEpisodeStatistics(normalized)
    obs, _ = stats.reset(seed=4)
    raw = [twin.reset(seed=4)[0]]
    rng = np.random.default_rng(5)
    episodes = 0
    for _ in range(300):
        actions = rng.integers(0, 6, size=env.num_envs)
        obs, _, term, trunc, info = stats.step(actions)
        raw_obs, *_, raw_info = twin.step(actions)
        raw.append(raw_obs)
        done = term | trunc
        if done.any():
            assert np.array_equal(info["_episode"], done)
            np.testing.assert_allclose(
                info["episode"]["r"][done], raw_info["episode_return"][done], rtol=1e-6
            )
            length = np.where(term, raw_info["completion_time"], 8)
            assert np.array_equal(info["episode"]["l"][done], length[done])
            episodes += int(done.sum())
    seen = np.concatenate(raw)
    np.testing.assert_allclose(normalized.obs_rms.mean, seen.mean(axis=0), atol=1e-5)
    np.testing.assert_allclose(normalized.obs_rms.var, seen.var(axis=0), atol=1e-4)
    expected = (raw[-1] - normalized.obs_rms.mean) / np.sqrt(normalized.obs_rms.var + 1e-8)
    np.testing.assert_allclose(obs, expected, rtol=1e-4, atol=1e-4)
    assert episodes >= 3 * 4 * 30  # 3 worlds x 4 robots, at least 30 episodes each


def test_fresh_process_makes_the_envs_by_module_prefixed_id() -> None:
    """In a fresh interpreter that imports only gymnasium, the module-prefixed id makes
    both envs (Gymnasium imports ``testbed.adapters.gym_vector``, which registers them), while the
    bare id is unknown: Gymnasium 1.x has no plugin registration to find it."""
    code = """
import hashlib, json
import gymnasium as gym
out = {}
try:
    gym.make_vec("testbed/BoxLifting-v0", num_envs=2)
except Exception as err:
    out["bare"] = type(err).__name__
vec = gym.make_vec("testbed.adapters.gym_vector:BoxLifting-v0", num_envs=4, team=3, task_size=3)
obs, _ = vec.reset(seed=0)
out["vec"] = [type(vec).__name__, vec.num_envs, vec.metadata["autoreset_mode"].value]
out["vec_obs"] = hashlib.sha256(obs.tobytes()).hexdigest()
one = gym.make("testbed.adapters.gym_vector:BoxLifting-v0", team=3, task_size=3)
first = one.reset(seed=1)[0]
out["single"] = [type(one.unwrapped).__name__, hashlib.sha256(first.tobytes()).hexdigest()]
print(json.dumps(out))
"""
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["bare"] == "NamespaceNotFound"
    assert out["vec"] == ["BoxLiftingVectorEnv", 4 * 6, "NextStep"]
    here = vector_env(num_worlds=4, team=3, task_size=3).reset(seed=0)[0]
    assert out["vec_obs"] == hashlib.sha256(here.tobytes()).hexdigest()
    single = SingleRobotEnv(make_scenario(team=3, task_size=3)).reset(seed=1)[0]
    assert out["single"] == ["SingleRobotEnv", hashlib.sha256(single.tobytes()).hexdigest()]


def test_registered_ids_make_the_envs() -> None:
    import testbed.adapters.gym_vector as module

    single = gym.make("testbed.adapters.gym_vector:testbed/BoxLifting-v0", team=3, task_size=3)
    obs, _ = single.reset(seed=1)
    assert single.unwrapped.inner.scenario.team.disturbance == 2
    assert single.observation_space.contains(obs)
    vec = gym.make_vec(module.ENV_ID, num_envs=2, autoreset_mode="SameStep", team=1, task_size=3)
    assert isinstance(vec, module.BoxLiftingVectorEnv) and vec.num_worlds == 2
    assert vec.num_envs == 12 and vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec(module.ENV_ID, num_envs=0)


@pytest.mark.parametrize("team", [1, 2, 3, 4])
def test_make_vec_num_envs_counts_worlds_on_every_paper_team(team: int) -> None:
    """``gym.make_vec(id, num_envs=4, team=t)`` works on every paper team: 4 worlds,
    each world's robots its rows, stepping exactly as ``BatchedWorld`` does."""
    vec = gym.make_vec(
        "testbed.adapters.gym_vector:BoxLifting-v0", num_envs=4, team=team, task_size=3
    )
    assert isinstance(vec, BoxLiftingVectorEnv)
    n = paper_team(team).n_robots
    assert vec.num_worlds == 4 and vec.num_envs == 4 * n and vec.action_space.shape == (4 * n,)
    world = BatchedWorld(vec.scenario, batch_size=4)
    assert np.array_equal(vec.reset(seed=9)[0], world.reset(seed=9).reshape(4 * n, -1))
    rng = np.random.default_rng(team)
    for _ in range(5):  # well inside the horizon: no episode ends
        actions = rng.integers(0, 6, size=(4, n))
        obs, rew, term, trunc, _ = vec.step(actions.reshape(-1))
        result = world.step(actions)
        assert not (term | trunc).any()
        assert np.array_equal(obs, result.obs.reshape(4 * n, -1))
        assert np.array_equal(rew, result.rewards.reshape(-1))


def test_single_robot_env_renders_rgb_frames_that_follow_the_robots() -> None:
    """``render_mode="rgb_array"``: ``check_env``'s render check passes, and a frame is a
    uint8 [H, W, 3] array that changes when the robot moves (two envs, same seed, same
    step count: one robot stays, the other moves)."""
    scenario = make_scenario(task_size=3, horizon=30)

    def make() -> SingleRobotEnv:
        return SingleRobotEnv(scenario, teammates=lambda obs, robot: 0, render_mode="rgb_array")

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # render warnings included (render_fps declared)
        warnings.filterwarnings("ignore", message=".*spec.*")  # not made by gym.make
        check_env(make())
    staying = make()
    staying.reset(seed=0)
    first = staying.render()
    assert isinstance(first, np.ndarray) and first.dtype == np.uint8
    assert first.ndim == 3 and first.shape[2] == 3 and first.shape[0] > 50
    staying.step(np.int64(0))
    still = staying.render()
    assert isinstance(still, np.ndarray) and still.shape == first.shape
    for move in (1, 2, 3, 4):
        moving = make()
        moving.reset(seed=0)
        start = moving.inner.world_state.robot_pos[0, 0].copy()
        moving.step(np.int64(move))
        if not np.array_equal(moving.inner.world_state.robot_pos[0, 0], start):
            break
    else:
        pytest.fail("robot 0 could not move in any direction")
    moved = moving.render()
    assert isinstance(moved, np.ndarray) and moved.shape == first.shape
    assert not np.array_equal(moved, still)  # same t, same boxes: only robot 0 differs
    again = staying.render()
    assert isinstance(again, np.ndarray) and np.array_equal(again, still)  # deterministic


def test_vector_render_gives_one_frame_per_world() -> None:
    from testbed.adapters.gym_vector import vector_env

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
