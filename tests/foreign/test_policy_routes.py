"""Policies from the tools people train with, on a foreign env: Stable-Baselines3
(``testbed.foreign.sb3``: the parameter-shared ``ParallelVecEnv`` and ``SB3TeamPolicy``)
and a plain PyTorch module (``testbed.foreign.torch_policy``).

* the VecEnv's rows are the env's agents, copy by copy, as stepping the copies by hand
  gives them (seeds ``s + c``, rewards, the terminal observation, termination against
  truncation), and it refuses envs it cannot serve in one line;
* a saved model acts in the runner exactly as ``model.predict`` does agent by agent;
* a campaign plays ``kind = "sb3"`` on an [env] and replays its records;
* a torch module's actions are its argmax, its weights come from safetensors only, and
  a module or file that does not fit is one line.
"""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from gymnasium import spaces
from safetensors.torch import save_file

from examples.counter_env import CounterEnv
from testbed.foreign import ForeignConfig, ForeignRunner
from testbed.foreign.torch_policy import TorchTeamPolicy, torch_policy
from testbed.runtime.config import RuntimeConfig
from tests.foreign.helpers import config

needs_sb3 = pytest.mark.skipif(
    importlib.util.find_spec("stable_baselines3") is None,
    reason="stable-baselines3 is not installed (the sb3 extra)",
)


class EarlyLeaver(CounterEnv):
    """The counter env with agent ``a0`` terminated at the second step, alone."""

    def step(self, actions: Any) -> Any:
        obs, rewards, terminated, truncated, infos = super().step(actions)
        if self.steps == 2 and "a0" in self.agents:
            terminated["a0"] = True
            self.agents = [a for a in self.agents if a != "a0"]
        return obs, rewards, terminated, truncated, infos


class Mixed(CounterEnv):
    """The counter env with a third action for agent ``a1`` only."""

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return spaces.Discrete(3 if agent == "a1" else 2)


class Seeded(CounterEnv):
    """The counter env, remembering the seed of each reset."""

    def reset(self, seed: int | None = None, options: Any = None) -> Any:
        self.seeds = [*getattr(self, "seeds", []), seed]
        return super().reset(seed=seed, options=options)


@needs_sb3
def test_the_vec_env_rows_are_the_copies_agents_stepped_by_hand() -> None:
    from testbed.foreign.sb3 import ParallelVecEnv

    def vec_env() -> ParallelVecEnv:
        vec = ParallelVecEnv(lambda: Seeded(n_agents=3, max_steps=5, target=3), copies=2)
        vec.seed(7)
        return vec

    vec = vec_env()
    rows = vec.reset()
    hand = [CounterEnv(n_agents=3, max_steps=5, target=3) for _ in range(2)]
    for env in hand:
        env.reset()
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(12):
        actions = rng.integers(0, 2, size=6)
        rows, rewards, dones, infos = vec.step(actions)
        for c, env in enumerate(hand):
            step = {a: int(actions[3 * c + i]) for i, a in enumerate(env.possible_agents)}
            obs, reward, terminated, truncated, _ = env.step(step)
            mine = slice(3 * c, 3 * c + 3)
            np.testing.assert_array_equal(rewards[mine], list(reward.values()))
            assert dones[mine].all() == (not env.agents) and dones[mine].any() == dones[mine].all()
            if env.agents:
                np.testing.assert_array_equal(rows[mine], np.stack(list(obs.values())))
                continue
            ends += 1
            for i, agent in enumerate(env.possible_agents):
                info = infos[3 * c + i]
                np.testing.assert_array_equal(info["terminal_observation"], obs[agent])
                assert info["TimeLimit.truncated"] == (truncated[agent] and not terminated[agent])
                assert info["episode"]["l"] == env.steps
            new, _ = env.reset()  # the row already holds the next episode (SB3's autoreset)
            np.testing.assert_array_equal(rows[mine], np.stack(list(new.values())))
    assert ends >= 4
    # seeds: copy c's first reset is s + c, the later ones drawn from s, the same each run
    seeds = [env.seeds for env in vec.envs]
    assert [s[0] for s in seeds] == [7, 8] and all(len(s) >= 3 for s in seeds)
    again = vec_env()
    again.reset()
    for _ in range(12):
        again.step(np.ones(6, dtype=np.int64))
    assert [env.seeds[:3] for env in again.envs] == [s[:3] for s in seeds]


@needs_sb3
def test_the_vec_env_refuses_what_parameter_sharing_cannot_serve() -> None:
    from testbed.foreign.sb3 import ParallelVecEnv

    with pytest.raises(ValueError, match="different spaces"):
        ParallelVecEnv(lambda: Mixed(n_agents=2, max_steps=5))
    vec = ParallelVecEnv(lambda: EarlyLeaver(n_agents=2, max_steps=9), copies=1)
    vec.reset()
    vec.step(np.ones(2, dtype=np.int64))
    with pytest.raises(ValueError, match=r"\['a0'\] left the episode before the others"):
        vec.step(np.ones(2, dtype=np.int64))


@pytest.fixture(scope="module")
def saved_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from testbed.foreign.sb3 import ParallelVecEnv

    vec = ParallelVecEnv(lambda: CounterEnv(n_agents=3, max_steps=20, target=10), copies=2)
    vec.seed(0)
    model = PPO("MlpPolicy", vec, n_steps=32, batch_size=64, seed=0, device="cpu")
    model.learn(total_timesteps=192)
    path = tmp_path_factory.mktemp("sb3") / "counter_ppo.zip"
    model.save(path)
    return path


@needs_sb3
def test_a_saved_model_acts_in_the_runner_as_predict_does_agent_by_agent(
    saved_model: Path,
) -> None:
    from stable_baselines3 import PPO

    from testbed.foreign.sb3 import SB3TeamPolicy

    model = PPO.load(saved_model, device="cpu")
    team = SB3TeamPolicy(saved_model)
    for seed in range(3):
        runner = ForeignRunner(
            lambda: CounterEnv(n_agents=3, max_steps=20, target=10),
            team,
            config(20, clocks={"periods": [1.0, 2.0, 3.0], "jitter": 0.3}, trace=True),
        )
        record = runner.episode(seed)
        assert record.trace is not None and record.n_decisions > 0
    rng = np.random.default_rng(1)
    batch = {f"a{i}": rng.uniform(0, 12, size=1).astype(np.float32) for i in range(3)}
    acted = team.act(batch)
    for agent, obs in batch.items():
        alone, _ = model.predict(obs, deterministic=True)
        assert acted[agent] == int(alone)
    with pytest.raises(ValueError, match="the model acts in Discrete"):
        team.bind({"a0": spaces.Discrete(5)})


@needs_sb3
def test_a_campaign_plays_an_sb3_model_on_an_env_and_replays_it(
    saved_model: Path, tmp_path: Path
) -> None:
    from policies.checkpoint_files import sha256
    from testbed.campaign.load import campaign_from_data
    from testbed.campaign.replay import replay_episode
    from testbed.campaign.run import run_campaign
    from testbed.campaign.schema import CampaignError
    from testbed.campaign.store import Store
    from testbed.campaign.sweep import expand

    data = {
        "name": "counter_sb3",
        "seeds": [0, 1],
        "episodes": 3,
        "env": {
            "factory": "examples.counter_env:parallel_env",
            "kwargs": {"n_agents": 3, "max_steps": 20, "target": 10},
            "noop": 0,
            "horizon": 20,
        },
        "faults": [{"kind": "actuator_slip", "robots": {"fraction": 1.0}, "p": 0.3}],
        "policies": [
            {"name": "ppo", "kind": "sb3", "path": str(saved_model)},
            {"name": "bad", "kind": "sb3", "path": str(saved_model), "kwargs": {"x": 1}},
        ],
    }
    with pytest.raises(ValueError, match="takes only algorithm"):
        campaign_from_data({**data, "policies": data["policies"][1:]}, tmp_path / "c.toml")
    spec = campaign_from_data({**data, "policies": data["policies"][:1]}, tmp_path / "c.toml")
    out = tmp_path / "run"
    run_campaign(spec, out, executor="serial")
    with Store.open(out) as store:
        frame = store.episodes_frame()
    assert len(frame) == 6 and frame["team_return"].gt(0).all()
    row = frame.iloc[4]
    replayed, _ = replay_episode(out, str(row["cell"]), int(row["episode"]))
    assert replayed.team_return == pytest.approx(float(row["team_return"]))
    # the key holds the model's SHA-256, not its path: the same file elsewhere keys the
    # same cells, another file others
    keys = {cell.key for cell in expand(spec)}
    moved = tmp_path / "elsewhere" / "ppo.zip"
    moved.parent.mkdir()
    shutil.copy(saved_model, moved)
    policy = {"name": "ppo", "kind": "sb3", "path": str(moved)}
    again = campaign_from_data({**data, "policies": [policy]}, tmp_path / "c.toml")
    assert {cell.key for cell in expand(again)} == keys
    fields = spec.policies[0].key_fields()
    assert "path" not in fields and fields["model_sha256"] == sha256(saved_model)
    retrained = spec.policies[0].model_copy(update={"model_sha256": "0" * 64})
    assert retrained.key_fields() != fields  # another model file: other cells
    # a store whose model is gone from its stored path (another clone): the replay finds
    # the model of the same SHA-256 under the results folder
    (out / "models").mkdir()
    shutil.copy(saved_model, out / "models" / "copy.zip")
    hidden = saved_model.with_suffix(".away")
    saved_model.rename(hidden)
    try:
        replayed, _ = replay_episode(out, str(row["cell"]), int(row["episode"]))
        assert replayed.team_return == pytest.approx(float(row["team_return"]))
        (out / "models" / "copy.zip").unlink()
        with pytest.raises(CampaignError, match=r"is gone, and no \.zip under"):
            replay_episode(out, str(row["cell"]), int(row["episode"]))
    finally:
        hidden.rename(saved_model)


class Scores(torch.nn.Module):
    """Scores (obs, -obs): action 1 exactly when the observation is negative; its bias
    makes the two scores tie at obs == 0."""

    def __init__(self, width: int = 2) -> None:
        super().__init__()
        self.linear = torch.nn.Linear(1, width)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.linear(obs)


def _scores_weights(path: Path) -> Path:
    save_file(
        {"linear.weight": torch.tensor([[1.0], [-1.0]]), "linear.bias": torch.zeros(2)}, str(path)
    )
    return path


def test_a_torch_module_acts_by_its_argmax_with_ties_to_the_lowest(tmp_path: Path) -> None:
    weights = _scores_weights(tmp_path / "scores.safetensors")
    policy = torch_policy("tests.foreign.test_policy_routes:Scores", str(weights))
    obs = {"a0": np.array([2.0]), "a1": np.array([-3.0]), "a2": np.array([0.0])}
    assert policy.act(obs) == {"a0": 0, "a1": 1, "a2": 0}
    policy.bind({"a0": spaces.Discrete(2)})
    with pytest.raises(ValueError, match="needs Discrete"):
        policy.bind({"a0": spaces.Box(0, 1, (1,))})
    # in the runner: a counter agent observing c counts while the module scores 1 above 0,
    # i.e. never (its counter is never negative): every counter stays at 0
    runner = ForeignRunner(
        lambda: CounterEnv(n_agents=2, max_steps=6),
        policy,
        ForeignConfig(noop=0, horizon=6, clocks=RuntimeConfig(phase="zero")),
    )
    assert runner.episode(0).team_return == 0.0


def test_a_torch_module_that_does_not_fit_is_one_line(tmp_path: Path) -> None:
    target = "tests.foreign.test_policy_routes:Scores"
    with pytest.raises(ValueError, match="no such file"):
        torch_policy(target, str(tmp_path / "missing.safetensors"))
    wrong = tmp_path / "wrong.safetensors"
    save_file({"linear.weight": torch.zeros(3, 1), "linear.bias": torch.zeros(3)}, str(wrong))
    with pytest.raises(ValueError, match="not this module's state_dict"):
        torch_policy(target, str(wrong))
    with pytest.raises(ValueError, match=r"not a torch\.nn\.Module"):
        torch_policy("collections:OrderedDict")
    with pytest.raises(ValueError, match=r"is not 'package\.module:Name'"):
        torch_policy("collections")
    flat = TorchTeamPolicy(torch.nn.Flatten(0))
    with pytest.raises(ValueError, match="one row of action scores per observation"):
        flat.act({"a0": np.zeros(1), "a1": np.zeros(1)})


@needs_sb3
def test_a_sampling_model_draws_its_probabilities_from_each_agents_stream(
    saved_model: Path,
) -> None:
    """deterministic = false: over 4000 draws each action's share is within 0.03 of the
    model's probability, and the same streams give the same actions (common random
    numbers), other streams others."""
    from testbed.foreign.sb3 import SB3TeamPolicy, sample

    team = SB3TeamPolicy(saved_model, deterministic=False)
    obs = {f"a{i}": np.array([float(i)], dtype=np.float32) for i in range(3)}
    probs = team.probabilities(np.stack(list(obs.values())))
    assert np.allclose(probs.sum(axis=1), 1.0) and (probs.min(axis=1) > 0.05).all()

    def draws(seed: int, n: int) -> np.ndarray:
        team.reset({a: np.random.default_rng([seed, i]) for i, a in enumerate(obs)})
        return np.array([[team.act(obs)[a] for a in obs] for _ in range(n)])

    many = draws(0, 4000)
    for i in range(3):
        shares = np.bincount(many[:, i], minlength=2) / len(many)
        np.testing.assert_allclose(shares, probs[i], atol=0.03)
    assert (draws(5, 50) == draws(5, 50)).all() and (draws(5, 50) != draws(6, 50)).any()
    # the inverse CDF: u below the first action's probability picks it
    fixed = {"a": np.random.default_rng(0)}
    u = np.random.default_rng(0).random()
    assert sample(np.array([[u + 1e-9, 1 - u - 1e-9]]), ["a"], fixed) == [0]
    with pytest.raises(ValueError, match="reset was not called"):
        sample(probs, list(obs), {})


@needs_sb3
def test_sampling_is_refused_where_it_has_no_meaning(saved_model: Path, tmp_path: Path) -> None:
    from stable_baselines3 import DQN

    from testbed.campaign.imports import sb3_algorithm, sb3_options
    from testbed.foreign.sb3 import ParallelVecEnv, SB3TeamPolicy

    vec = ParallelVecEnv(lambda: CounterEnv(n_agents=2, max_steps=5), copies=1)
    dqn = DQN("MlpPolicy", vec, learning_starts=0, buffer_size=100, device="cpu")
    dqn.save(tmp_path / "dqn.zip")
    with pytest.raises(ValueError, match="no action distribution"):
        SB3TeamPolicy(tmp_path / "dqn.zip", "DQN", deterministic=False)
    assert sb3_options({"deterministic": False}) == ("PPO", False)
    with pytest.raises(ValueError, match="on an \\[env\\] campaign only"):
        sb3_algorithm({"deterministic": False})  # the box world's SB3 policy is argmax only
    with pytest.raises(ValueError, match=r"deterministic = true \| false"):
        sb3_options({"deterministic": "no"})


def test_a_torch_policy_honours_the_spaces_start_and_width(tmp_path: Path) -> None:
    """The action is ``space.start`` plus the argmax; a module narrower or wider than the
    space, a damaged weights file and a target that cannot be found are one line each."""
    weights = _scores_weights(tmp_path / "scores.safetensors")
    policy = torch_policy("tests.foreign.test_policy_routes:Scores", str(weights))
    policy.bind({"a0": spaces.Discrete(2, start=3)})
    assert policy.act({"a0": np.array([-1.0])}) == {"a0": 4}
    policy.bind({"a0": spaces.Discrete(3)})
    with pytest.raises(ValueError, match="the module scores 2 actions, agent 'a0' has 3"):
        policy.act({"a0": np.array([1.0])})
    damaged = tmp_path / "damaged.safetensors"
    damaged.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00not a header")
    with pytest.raises(ValueError, match="not this module's state_dict"):
        torch_policy("tests.foreign.test_policy_routes:Scores", str(damaged))
    with pytest.raises(ValueError, match="cannot import 'no_such_package'"):
        torch_policy("no_such_package:Net")
    with pytest.raises(ValueError, match="has no 'Missing'"):
        torch_policy("tests.foreign.test_policy_routes:Missing")
