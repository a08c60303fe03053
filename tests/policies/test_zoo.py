"""The policy zoo: its index matches its files, names resolve per team, loading checks the
hash, zoo policies work on their teams, and the index's command regenerates a checkpoint."""

from __future__ import annotations

import hashlib
import json
import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from policies import zoo
from policies.cedqn import CEDQNPolicy
from policies.checkpoint import load
from policies.dqn import DQNPolicy
from testbed.world.presets import PRESETS
from testbed.world.scenario import Scenario, paper_team


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_the_index_matches_the_files() -> None:
    entries = zoo.entries()
    assert {(e.family, e.preset, e.team) for e in entries.values()} == {
        (family, "paper", team) for family in ("dqn", "cedqn") for team in (1, 2, 3, 4)
    } | {("cedqn", "scouts", 3), ("cedqn", "scouts", 4)}
    total = 0
    for entry in entries.values():
        meta = json.loads(entry.path.with_suffix(".json").read_text())
        world = "" if entry.preset == "paper" else f"{entry.preset}-"
        assert entry.name == f"{entry.family}-{world}team{entry.team}"
        assert _sha(entry.path) == entry.sha256 == meta["weights_sha256"]
        assert meta["kind"] == entry.kind
        trained_in = Scenario.model_validate(meta["scenario"])
        if entry.preset == "paper":
            assert trained_in == paper_team(entry.team, task_size=20, horizon=400)
        else:
            assert trained_in == PRESETS[entry.preset].scenario(entry.team)
        total += entry.path.stat().st_size
    assert total < 14 * 2**20  # the zoo's size budget


def test_names_resolve_to_entries_and_families_to_the_scenarios_team() -> None:
    assert zoo.resolve("zoo:dqn-team3").team == 3
    assert zoo.resolve("zoo:dqn-team3", paper_team(1)).team == 3  # an entry is pinned
    for team in (1, 2, 3, 4):
        assert zoo.resolve("zoo:cedqn", paper_team(team)).name == f"cedqn-team{team}"
    for team in (3, 4):  # a preset's world picks the members trained in it
        scouts = PRESETS["scouts"].scenario(team)
        assert zoo.resolve("zoo:cedqn", scouts).name == f"cedqn-scouts-team{team}"
    with pytest.raises(ValueError, match="'scouts' on teams 3, 4, not on this 6/0"):
        zoo.resolve("zoo:cedqn", PRESETS["scouts"].scenario(1))
    with pytest.raises(ValueError, match="needs the scenario"):
        zoo.resolve("zoo:dqn")
    with pytest.raises(ValueError, match="1, 2, 3, 4, not on this 2/4 standard"):
        zoo.resolve("zoo:dqn", Scenario().with_(**{"team.standard": 2, "team.disturbance": 4}))
    with pytest.raises(ValueError, match=r"no such zoo policy.*families cedqn, dqn"):
        zoo.check_name("zoo:ppo")


def test_loading_by_name_gives_the_kind_and_checks_the_hash(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert isinstance(load("zoo:dqn-team2"), DQNPolicy)
    assert isinstance(load("zoo:cedqn", paper_team(4, task_size=60)), CEDQNPolicy)
    entry = zoo.entries()["dqn-team1"]
    forged = {**zoo.entries(), "dqn-team1": entry.model_copy(update={"sha256": "0" * 64})}
    monkeypatch.setattr(zoo, "entries", lambda: forged)
    with pytest.raises(ValueError, match="not the checkpoint the zoo index lists"):
        load("zoo:dqn-team1")


def test_zoo_policies_complete_their_teams_tasks(tmp_path: Path) -> None:
    """A campaign naming the families plays each team with its own network: both learned
    policies complete at least 8 of 10 episodes (5 on team 1, 5 on team 4; K = 20) where
    the random policy completes none (fixed seeds)."""
    from testbed.campaign.load import load_campaign
    from testbed.campaign.run import run_campaign
    from testbed.campaign.store import Store

    file = tmp_path / "zoo.toml"
    file.write_text(
        """
name = "zoo"
seeds = [0]
episodes = 5
[scenario]
task_size = 20
horizon = 400
[runtime.network]
delay = { kind = "constant", mean = 0.1 }
[sweep]
team = [1, 4]
[[policies]]
name = "dqn"
kind = "dqn"
checkpoint = "zoo:dqn"
[[policies]]
name = "cedqn"
kind = "cedqn"
checkpoint = "zoo:cedqn"
[[policies]]
name = "random"
kind = "random"
"""
    )
    run_campaign(load_campaign(file), tmp_path / "out", executor="serial")
    store = Store(tmp_path / "out")
    try:
        done = store.episodes_frame().groupby("policy")["completed"].sum()
    finally:
        store.close()
    assert done["dqn"] >= 8 and done["cedqn"] >= 8
    assert done["random"] == 0


def test_a_campaign_refuses_an_unknown_zoo_name(tmp_path: Path) -> None:
    from testbed.campaign.load import load_campaign

    file = tmp_path / "bad.toml"
    file.write_text(
        'name = "bad"\nseeds = [0]\n[[policies]]\nname = "d"\nkind = "dqn"\n'
        'checkpoint = "zoo:dqn-team9"\n'
    )
    with pytest.raises(ValueError, match=r"policies\.d\.checkpoint: zoo:dqn-team9: no such"):
        load_campaign(file)


@pytest.mark.slow
def test_the_index_command_regenerates_the_checkpoint(tmp_path: Path) -> None:
    """dqn-team1's `regenerate` command, run as written (into tmp_path), trains the very
    weights the zoo ships: same SHA-256."""
    from testbed.cli.main import app

    entry = zoo.entries()["dqn-team1"]
    args = shlex.split(entry.regenerate)[1:]  # drop the program name
    out = args.index("--out") + 1
    args[out] = str(tmp_path / "again")
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert _sha(tmp_path / "again.safetensors") == entry.sha256
