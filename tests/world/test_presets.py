"""Scenario presets: the paper's world unchanged, the scouts world as documented, and a
preset round-tripping through campaign files, checkpoints and the CLI."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from policies.cedqn import CEDQNPolicy
from policies.checkpoint import load, save
from policies.train.config import TrainConfig
from testbed.campaign.load import load_campaign
from testbed.campaign.sweep import expand
from testbed.cli.main import app
from testbed.world.presets import PRESETS, preset, scenario_fields, world_of
from testbed.world.scenario import PAPER_TEAMS, paper_team


@pytest.mark.parametrize("team", sorted(PAPER_TEAMS))
def test_paper_preset_is_the_default_world(team: int) -> None:
    world = PRESETS["paper"].scenario(team, task_size=20, horizon=500)
    assert world == paper_team(team, task_size=20, horizon=500)
    assert world.model_dump() == paper_team(team).model_dump() | {"task_size": 20, "horizon": 500}
    assert world_of(world) == "paper"


def test_scouts_world() -> None:
    world = PRESETS["scouts"].scenario(3)
    assert (world.team.standard, world.team.disturbance) == PAPER_TEAMS[3]
    # lifters see the cells next to them, scouts three cells every way
    assert world.sights.tolist() == [1, 1, 1, 1, 3, 3]
    assert world_of(world) == "scouts"
    assert world_of(world.with_(task_size=7, horizon=99)) == "scouts"
    assert world_of(world.with_(grid_size=12)) is None  # a world of its own
    with pytest.raises(ValueError, match="paper, scouts"):
        preset("nope")


def test_a_preset_round_trips_through_a_campaign_file(tmp_path: Path) -> None:
    file = tmp_path / "c.toml"
    file.write_text(
        'name = "c"\nseeds = [0]\nepisodes = 1\n'
        '[scenario]\npreset = "scouts"\ntask_size = 4\n'
        "[sweep]\nteam = [3, 4]\n"
        '[[policies]]\nname = "sharing_greedy"\nkind = "sharing_greedy"\n'
    )
    cells = expand(load_campaign(file))
    worlds = sorted((c.scenario for c in cells), key=lambda s: s.team.disturbance)
    assert worlds == [PRESETS["scouts"].scenario(t, task_size=4) for t in (3, 4)]
    assert scenario_fields({"task_size": 5}) == {"task_size": 5}  # no preset: as given
    file.write_text(file.read_text().replace('"scouts"', '"nope"'))
    with pytest.raises(Exception, match="nope"):
        load_campaign(file)


def test_a_checkpoint_refuses_another_presets_world_in_one_line(tmp_path: Path) -> None:
    scouts = PRESETS["scouts"].scenario(3)
    config = TrainConfig(hidden=(8,), gate_hidden=(4,))
    policy = CEDQNPolicy(scouts, config, torch.Generator().manual_seed(0))
    path = save(tmp_path / "p", policy, scouts, config)
    again = load(path, scouts)
    assert isinstance(again, CEDQNPolicy)
    for mine, loaded in zip(policy.q.parameters(), again.q.parameters(), strict=True):
        assert torch.equal(mine, loaded)
    paper = PRESETS["paper"].scenario(3)
    with pytest.raises(ValueError) as err:
        load(path, paper)
    message = str(err.value)
    assert "\n" not in message and "'scouts'" in message and "'paper'" in message


def test_the_cli_lists_and_plays_presets() -> None:
    listed = CliRunner().invoke(app, ["scenarios"])
    assert listed.exit_code == 0
    for name, p in PRESETS.items():
        assert name in listed.output and p.summary.split()[0] in listed.output
    played = CliRunner().invoke(
        app, ["demo", "--scenario", "scouts", "--team", "3", "--horizon", "5"]
    )
    assert played.exit_code == 0, played.output
    bad = CliRunner().invoke(app, ["demo", "--scenario", "nope"])
    assert bad.exit_code != 0 and "nope" in bad.output and "\nTraceback" not in bad.output
