"""Training profiles: the "source" profile's defaults, its episode budget, and its round trip
through checkpoints and campaign files."""

from __future__ import annotations

from pathlib import Path

import pytest

from policies.checkpoint import load, save
from policies.checkpoint_files import read_metadata
from policies.train.config import PROFILES, TrainConfig
from policies.train.loop import epsilon_at, train
from testbed.campaign.load import load_campaign
from testbed.campaign.schema import PolicySpec
from testbed.campaign.sweep import expand
from testbed.campaign.training import train_config, training_key
from testbed.world.scenario import Scenario
from tests.support.toml_writer import dumps

TINY = Scenario(grid_size=5, task_size=3, horizon=40, boxes={"on_grid": 2}).with_(
    **{"team.standard": 2, "team.disturbance": 1}
)
SMALL = {"n_worlds": 8, "learning_starts": 16, "batch_size": 16, "buffer_size": 500}


def test_the_source_profile_sets_its_defaults_and_given_fields_win() -> None:
    source = TrainConfig(profile="source")
    assert (source.memory, source.team_reward, source.total_episodes) == ("none", 0.0, 6000)
    assert TrainConfig().memory == "search" and TrainConfig().total_episodes is None
    assert TrainConfig(profile="source", memory="search").memory == "search"
    # a spelled-out config (a checkpoint's) reads back as itself
    assert TrainConfig.model_validate(source.model_dump(mode="json")) == source
    with pytest.raises(ValueError):
        TrainConfig.model_validate({"profile": "paper"})
    assert set(PROFILES) == {"default", "source"}


def test_an_episode_budget_ends_training_and_paces_epsilon() -> None:
    config = TrainConfig(profile="source", total_episodes=12, total_steps=50_000, **SMALL)
    result = train("dqn", TINY, config, seed=0, progress=False)
    # episodes end a batch of worlds at a time: it stops at the first step past the budget
    assert 12 <= len(result.curve) < 12 + config.n_worlds
    assert result.curve["step"].max() < config.total_steps
    # epsilon follows episodes, not steps: half-way through its decay after 20 of 100
    paced = TrainConfig(profile="source", total_episodes=100)
    assert epsilon_at(10_000_000, paced, episodes=0) == paced.eps_start
    assert epsilon_at(0, paced, episodes=20) == pytest.approx((paced.eps_start + paced.eps_end) / 2)
    assert epsilon_at(0, paced, episodes=40) == pytest.approx(paced.eps_end)


@pytest.mark.parametrize("kind", ["dqn", "cedqn"])
def test_the_source_profile_round_trips_through_a_checkpoint(kind: str, tmp_path: Path) -> None:
    config = TrainConfig(profile="source", total_episodes=8, **SMALL)
    result = train(kind, TINY, config, seed=1, progress=False)
    path = save(tmp_path / "pol", result.policy, TINY, result.config, result.summary, seed=1)
    assert read_metadata(path)["config"]["profile"] == "source"
    loaded = load(path, TINY)
    assert loaded.config == config
    assert loaded.mem_size == 0  # no search memory in the network input


def test_the_source_profile_round_trips_through_a_campaign_file(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(
        dumps(
            {
                "name": "profiles",
                "seeds": [0],
                "scenario": {"task_size": 3, "horizon": 40, "grid_size": 5},
                "policies": [
                    {"name": "strong", "kind": "dqn", "train": {}},
                    {"name": "source", "kind": "dqn", "train": {"profile": "source"}},
                ],
            }
        )
    )
    spec = load_campaign(path)
    strong, source = spec.policies
    assert train_config(source) == TrainConfig(profile="source")
    assert train_config(strong) == TrainConfig()
    cells = {c.policy.name: c for c in expand(spec)}
    assert training_key(cells["source"]) != training_key(cells["strong"])
    # the fields added for profiles stay out of the default's key, so existing cached
    # policies keep their keys
    assert "profile" not in TrainConfig().key_fields()
    assert TrainConfig(profile="source").key_fields()["profile"] == "source"
    assert PolicySpec(name="p", kind="dqn", train={"profile": "source"}).train == {
        "profile": "source"
    }
