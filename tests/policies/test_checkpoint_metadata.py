"""A checkpoint's JSON vouches for its configuration: a saved checkpoint carries the
SHA-256 of what it says about the network (weights' checksum included), and one whose
configuration was edited after saving is refused in one line, before any network is
built. Checkpoints saved before the checksum existed (the zoo's) load as they did."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from policies import zoo
from policies.checkpoint import load, save
from policies.checkpoint_files import metadata_sha256, read_metadata


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    entry = zoo.entries()["dqn-team1"]
    policy = load(entry.path)
    meta = read_metadata(entry.path)
    from policies.train.config import TrainConfig
    from testbed.world.scenario import Scenario

    scenario = Scenario.model_validate(meta["scenario"])
    config = TrainConfig.model_validate(meta["config"])
    return save(tmp_path / "p", policy, scenario, config, {"episodes": 1.0}, seed=0)


def _edit(path: Path, change: dict[str, object], where: str = "config") -> None:
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    meta[where] = {**meta[where], **change} if isinstance(meta[where], dict) else change
    meta_path.write_text(json.dumps(meta))


def test_a_saved_checkpoint_vouches_for_its_metadata(saved: Path) -> None:
    meta = read_metadata(saved)
    assert meta["metadata_sha256"] == metadata_sha256(meta)
    load(saved)  # loads as saved


@pytest.mark.parametrize(
    ("change", "where"),
    [
        ({"hidden": [100_000, 100_000]}, "config"),  # huge layers: refused, nothing built
        ({"eval_epsilon": 0.5}, "config"),  # acts otherwise, with the same weights
        ({"horizon": 10}, "scenario"),
    ],
    ids=["huge layers", "eval epsilon", "scenario"],
)
def test_an_edited_configuration_is_refused(
    saved: Path, change: dict[str, object], where: str
) -> None:
    _edit(saved, change, where)
    with pytest.raises(ValueError, match="metadata checksum differs") as err:
        load(saved)
    assert "\n" not in str(err.value)


def test_the_summary_is_not_vouched_for(saved: Path) -> None:
    """The training summary describes the run, not the network: editing it changes
    nothing a policy does, so it loads."""
    _edit(saved, {"episodes": 2.0}, "summary")
    load(saved)


def test_checkpoints_from_before_the_checksum_load(tmp_path: Path) -> None:
    assert "metadata_sha256" not in read_metadata(zoo.entries()["cedqn-team4"].path)
    load(zoo.entries()["cedqn-team4"].path)
