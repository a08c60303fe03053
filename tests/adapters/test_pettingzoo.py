"""The PettingZoo ParallelEnv: PettingZoo's own checkers, crashes, seeding, rendering."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from testbed.adapters.pettingzoo import BoxLiftingParallelEnv, make_scenario, parallel_env
from testbed.world.batched import BatchedWorld
from testbed.world.observe import observe
from testbed.world.render import ascii_grid

# Several scenarios, two of them with robots crashing mid-episode.
SCENARIOS: dict[str, dict[str, Any]] = {
    "small_team1": {"task_size": 4, "horizon": 60},
    "paper_team4": {"team": 4, "task_size": 6, "horizon": 50},
    "tiny_grid_blind": {"grid_size": 3, "team": {"standard": 2}, "sight_radius": 0, "horizon": 40},
    "crash_schedule": {"task_size": 8, "horizon": 80, "crash_schedule": {0: 3, "robot_4": 10}},
    "crash_rate": {"team": 3, "task_size": 8, "horizon": 80, "crash_rate": 0.02},
}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_parallel_api(name: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # PettingZoo reports API slips as warnings
        parallel_api_test(parallel_env(**SCENARIOS[name]), num_cycles=200)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_parallel_seed(name: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(lambda: parallel_env(**SCENARIOS[name]), num_cycles=200)


def rollout(env: BoxLiftingParallelEnv, seed: int, steps: int) -> list[Any]:
    """Random-action rollout with its own action generator; returns every step's output."""
    rng = np.random.default_rng(1000 + seed)
    out: list[Any] = [env.reset(seed=seed)]
    for _ in range(steps):
        if not env.agents:
            break
        out.append(env.step({a: int(rng.integers(0, 6)) for a in env.agents}))
    return out


def same(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return bool(np.array_equal(a, b))


def test_crashed_robot_leaves_agents_and_stays_as_obstacle() -> None:
    env = parallel_env(task_size=20, horizon=60, crash_schedule={"robot_1": 2})
    env.reset(seed=3)
    env.step({})  # everyone stays
    obs, rewards, terms, _, infos = env.step({a: 0 for a in env.agents})
    assert terms["robot_1"] and infos["robot_1"]["crashed"]
    assert not any(terms[a] for a in terms if a != "robot_1")
    assert "robot_1" not in env.agents and len(env.agents) == 5
    assert not obs["robot_1"].any()  # a dead robot sees zeros
    assert rewards["robot_1"] == pytest.approx(-0.01)  # it still paid its last step
    cell = env.world_state.robot_pos[0, 1].copy()
    for _ in range(5):
        obs, *_ = env.step({a: int(np.random.default_rng(0).integers(1, 5)) for a in env.agents})
        assert "robot_1" not in obs
        assert np.array_equal(env.world_state.robot_pos[0, 1], cell)
        assert not env.world_state.alive[0, 1]
    assert "x" in ascii_grid(env.world_state, env.scenario)


def test_everyone_crashing_ends_the_episode() -> None:
    env = parallel_env(task_size=20, horizon=100, crash_rate=1.0)
    env.reset(seed=0)
    _, _, terms, truncs, _ = env.step({})
    assert all(terms.values()) and not any(truncs.values())
    assert env.agents == []
    with pytest.raises(RuntimeError):
        env.step({})


def test_episode_ends_at_the_horizon_without_auto_reset() -> None:
    env = parallel_env(task_size=20, horizon=7)
    env.reset(seed=1)
    for t in range(1, 8):
        _, _, terms, truncs, infos = env.step({a: 0 for a in env.agents})
        assert all(truncs.values()) == (t == 7)
        assert not any(terms.values())
    assert env.agents == [] and int(env.world_state.t[0]) == 7
    assert infos["robot_0"]["completion_time"] == -1


def test_episode_terminates_when_the_task_is_done() -> None:
    from policies.baselines import GreedyPolicy

    env = parallel_env(task_size=2, horizon=400)
    greedy = GreedyPolicy(env.scenario)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    terms: dict[str, bool] = {}
    while env.agents:
        robots = np.arange(env.scenario.n_robots)
        batch = np.stack([obs[a] for a in env.possible_agents])
        decision = greedy.act(batch, robots, rng=rng)
        obs, _, terms, _, infos = env.step(
            {a: int(decision.actions[i]) for i, a in enumerate(env.possible_agents)}
        )
    assert all(terms.values())  # the greedy team lifts both boxes well before the horizon
    assert infos["robot_0"]["completion_time"] == int(env.world_state.t[0])
    assert int(env.world_state.lifted[0]) == 2


def test_seeded_episode_is_the_batched_worlds() -> None:
    scenario = make_scenario(team=2, task_size=5, horizon=40)
    env = BoxLiftingParallelEnv(scenario)
    world = BatchedWorld(scenario, batch_size=1)
    obs, _ = env.reset(seed=11)
    expected = world.reset(seed=11)[0]
    rng = np.random.default_rng(0)
    for _ in range(40):
        assert all(np.array_equal(obs[a], expected[i]) for i, a in enumerate(env.possible_agents))
        actions = rng.integers(0, 6, size=scenario.n_robots)
        obs, rewards, _, _, _ = env.step({a: int(actions[i]) for i, a in enumerate(env.agents)})
        result = world.step(actions[None, :])
        expected = result.info["final_obs"][0]
        assert [rewards[a] for a in env.possible_agents] == result.rewards[0].tolist()
        if not env.agents:
            break


def test_seeding_reproduces_and_differs() -> None:
    make = lambda: parallel_env(task_size=5, horizon=30, crash_rate=0.05)  # noqa: E731
    assert same(rollout(make(), 4, 30), rollout(make(), 4, 30))
    assert not same(rollout(make(), 4, 30), rollout(make(), 5, 30))
    env = make()
    first = env.reset(seed=9)
    env.reset()  # an unseeded reset continues the stream: a new episode
    assert not same(first, env.reset())
    assert same(first, env.reset(seed=9))


def test_spaces_hold_every_observation() -> None:
    env = parallel_env(team=4, task_size=6, horizon=40, crash_rate=0.05)
    for out in rollout(env, 2, 40):
        for agent, ob in out[0].items():
            assert env.observation_space(agent).contains(ob), agent
    space = env.observation_space("robot_0")
    assert space.shape == (78,) and space.dtype == np.float32
    assert env.action_space("robot_0").n == 6
    assert env.observation_space("robot_0") is env.observation_space("robot_0")
    assert np.array_equal(env.state(), observe(env.world_state, env.scenario)[0].ravel())


def test_render_modes() -> None:
    env = parallel_env(render_mode="ansi", task_size=3)
    env.reset(seed=0)
    assert env.render() == ascii_grid(env.world_state, env.scenario)
    frame_env = parallel_env(render_mode="rgb_array", task_size=3)
    frame_env.reset(seed=0)
    frame = frame_env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0
    assert parallel_env().render() is None
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="human")


def test_scenario_fields_and_bad_crash_models() -> None:
    assert parallel_env(team=4).scenario.team.disturbance == 3
    assert parallel_env(boxes__on_grid=2, task_size=9).scenario.boxes_on_grid == 2
    assert parallel_env(**{"rewards.step_cost": 0.5}).scenario.rewards.step_cost == 0.5
    with pytest.raises(ValueError, match="unknown robot"):
        parallel_env(crash_schedule={"robot_9": 3})
    with pytest.raises(ValueError, match=">= 1"):
        parallel_env(crash_schedule={0: 0})
    with pytest.raises(ValueError, match="crash_rate"):
        parallel_env(crash_rate=1.5)


def test_aec_factories_pass_pettingzoos_api_test_and_state_is_in_its_space() -> None:
    from pettingzoo.test import api_test

    from testbed.adapters.pettingzoo import env, parallel_env, raw_env

    api_test(env(team=3, task_size=3, horizon=30), num_cycles=60)
    from pettingzoo import AECEnv

    raw = raw_env(team=1, task_size=3)
    assert isinstance(raw, AECEnv) and raw.possible_agents == [f"robot_{i}" for i in range(6)]
    wrapped = env(team=1, task_size=3)
    with pytest.raises(Exception, match="reset"):  # order enforced: step before reset
        wrapped.step(0)
    par = parallel_env(team=3, task_size=3, horizon=30)
    par.reset(seed=0)
    for _ in range(10):
        assert par.state_space.contains(par.state())
        par.step({a: par.action_space(a).sample() for a in par.agents})
    assert par.state_space.shape == (6 * par.observation_space("robot_0").shape[0],)


def test_presets_and_max_cycles_follow_pettingzoo_habits() -> None:
    """``max_cycles`` (PettingZoo's usual keyword) is the horizon: the episode truncates
    there; ``preset`` names a world, its team a paper team; the env passes PettingZoo's
    own parallel API test in the scouts world."""
    from testbed.world.presets import PRESETS

    env = parallel_env(preset="scouts", team=3, max_cycles=7)
    assert env.scenario == PRESETS["scouts"].scenario(3, horizon=7)
    env.reset(seed=0)
    steps, truncated = 0, False
    while env.agents:
        _, _, _, truncations, _ = env.step({a: 0 for a in env.agents})  # everyone stays
        steps += 1
        truncated = all(truncations.values())
    assert steps == 7 and truncated
    assert parallel_env(max_cycles=11).scenario.horizon == 11
    parallel_api_test(parallel_env(preset="scouts", team=4, max_cycles=20), num_cycles=30)


def test_max_cycles_with_a_horizon_and_bad_values_are_one_line_errors() -> None:
    """``max_cycles`` given with a different ``horizon`` is refused in one line; with
    the same one it is accepted; a bad value is one line naming ``max_cycles`` (not
    pydantic's multi-line report about ``horizon``). PettingZoo's seed test passes with
    ``max_cycles`` as the horizon."""
    with pytest.raises(ValueError, match=r"^max_cycles=7 and horizon=9 disagree") as err:
        parallel_env(max_cycles=7, horizon=9)
    assert "\n" not in str(err.value)
    assert parallel_env(max_cycles=7, horizon=7).scenario.horizon == 7
    for bad in (0, "x"):
        with pytest.raises(ValueError, match=r"^max_cycles \(the horizon\): ") as err:
            parallel_env(max_cycles=bad)
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match=r"^task_size: ") as err:
        parallel_env(task_size=-1)
    assert "\n" not in str(err.value)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(lambda: parallel_env(team=2, task_size=4, max_cycles=15), num_cycles=40)
