"""Fault families in a campaign: expansion, what a level sets and adds, what trains where."""

from __future__ import annotations

from typing import Any

import pytest
from pydantic import ValidationError

from testbed.campaign.schema import CampaignSpec
from testbed.campaign.sweep import cell_count, expand
from testbed.campaign.training import training_key, training_scenario


def spec(families: list[dict[str, Any]], **extra: Any) -> CampaignSpec:
    return CampaignSpec.model_validate(
        {
            "name": "t",
            "seeds": [0, 1],
            "scenario": {"task_size": 4, "horizon": 40},
            "runtime": {"network": {"loss": {"kind": "bernoulli", "p": 0.0}}},
            "faults": [{"kind": "sensor_noise", "robots": {"fraction": 1.0}, "std": 0.0}],
            "sweep": {"team": [1, 3]},
            "families": families,
            "policies": [
                {"name": "random", "kind": "random"},
                {"name": "dqn", "kind": "dqn", "train": {"total_steps": 100}},
            ],
            **extra,
        }
    )


LOSS = {"name": "loss", "severity": [0.2, 0.5], "set": {"runtime.network.loss.p": [0.2, 0.5]}}
NOISE = {"name": "noise", "severity": [1.0], "set": {"faults.0.std": [1.0]}}
SWAP = {
    "name": "disturbance",
    "severity": [1.0, 2.0],
    "add": {"scenario.team.disturbance": [1, 2], "scenario.team.standard": [-1, -2]},
}


def test_each_sweep_point_gets_its_base_and_every_level() -> None:
    s = spec([LOSS, NOISE])
    cells = expand(s)
    assert (
        len(cells) == cell_count(s) == 2 * (1 + 2 + 1) * 2 * 2
    )  # teams x levels x policies x seeds
    labels = {(c.params["team"], c.params["family"], c.params["level"]) for c in cells}
    assert labels == {
        (t, f, k) for t in (1, 3) for f, k in (("base", 0), ("loss", 1), ("loss", 2), ("noise", 1))
    }
    for c in cells:
        loss = c.runtime.network.loss.p if c.runtime.network else None
        std = c.faults.faults[0].std
        family, level = c.params["family"], c.params["level"]
        assert loss == (LOSS["severity"][level - 1] if family == "loss" else 0.0)
        assert std == (1.0 if family == "noise" else 0.0)
        assert c.params.get("severity") == (
            None
            if family == "base"
            else {"loss": LOSS, "noise": NOISE}[family]["severity"][level - 1]
        )


def test_add_moves_the_bases_numbers_whatever_the_team() -> None:
    cells = [c for c in expand(spec([SWAP])) if c.policy.name == "random" and c.seed == 0]
    teams = {
        (c.params["team"], c.params["level"]): (
            c.scenario.team.standard,
            c.scenario.team.disturbance,
        )
        for c in cells
    }
    assert teams == {
        (1, 0): (6, 0),
        (1, 1): (5, 1),
        (1, 2): (4, 2),
        (3, 0): (4, 2),
        (3, 1): (3, 3),
        (3, 2): (2, 4),
    }
    # team 1's second level is team 3's base: the same setting, two cells (two labels)
    same = [c for c in cells if (c.scenario.team.standard, c.scenario.team.disturbance) == (4, 2)]
    assert len(same) == 2 and same[0].key != same[1].key and same[0].pair_key == same[1].pair_key


def test_levels_play_the_base_episodes_and_train_on_the_base() -> None:
    cells = expand(spec([LOSS, SWAP]))
    for team in (1, 3):
        for seed in (0, 1):
            mine = [c for c in cells if c.params["team"] == team and c.seed == seed]
            assert len({c.pair_key for c in mine}) == 1  # every level and policy: same episodes
            learned = [c for c in mine if c.policy.name == "dqn"]
            assert len({training_key(c) for c in learned}) == 1
            base = next(c for c in learned if c.params["family"] == "base")
            assert all(training_scenario(c) == base.scenario for c in learned)


@pytest.mark.parametrize(
    ("family", "message"),
    [
        ({"name": "x", "severity": [1.0, 2.0], "set": {"runtime.jitter": [0.1]}}, "1 values for 2"),
        ({"name": "x", "severity": [2.0, 1.0], "set": {"runtime.jitter": [0.1, 0.2]}}, "increase"),
        ({"name": "x", "severity": [1.0]}, "set or add"),
        ({"name": "base", "severity": [1.0], "set": {"runtime.jitter": [0.1]}}, "clean base"),
        (
            {
                "name": "x",
                "severity": [1.0],
                "labels": ["a", "b"],
                "set": {"runtime.jitter": [0.1]},
            },
            "2 labels for 1",
        ),
    ],
)
def test_bad_families_are_refused(family: dict[str, Any], message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        spec([family])


def test_add_needs_a_number_in_the_base() -> None:
    bad = {"name": "x", "severity": [1.0], "add": {"runtime.network.bandwidth": [1.0]}}
    with pytest.raises(
        ValueError, match=r"families\.x\.level 1: add: 'runtime\.network\.bandwidth'"
    ):
        expand(spec([bad]))


def test_duplicate_family_names_are_refused() -> None:
    with pytest.raises(ValidationError, match="names must be distinct"):
        spec([LOSS, LOSS])
