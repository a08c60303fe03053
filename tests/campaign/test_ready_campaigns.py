"""The campaign files shipped in campaigns/ and examples/ load, expand and name their policies."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from testbed.campaign.load import load_campaign
from testbed.campaign.sweep import expand

ROOT = Path(__file__).parents[2]
FILES = sorted((ROOT / "campaigns").glob("*.toml")) + sorted((ROOT / "examples").glob("*.toml"))


@pytest.mark.parametrize("path", FILES, ids=[p.name for p in FILES])
def test_ready_campaign_loads(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    if "break" in tomllib.loads(path.read_text()):  # a break file: one policy, one setting
        from testbed.search.spec import load_break

        found = load_break(path)
        assert len(found.cells()) == len(found.campaign.seeds) and found.space().families
        return
    spec = load_campaign(path)
    cells = expand(spec)
    assert len(cells) == len({c.key for c in cells}) > 0
    assert {c.policy.name for c in cells} == {p.name for p in spec.policies}


def test_paper_campaign_is_the_source_experiment() -> None:
    cells = expand(load_campaign(ROOT / "campaigns" / "paper.toml"))
    teams = {(c.scenario.team.standard, c.scenario.team.disturbance) for c in cells}
    assert teams == {(6, 0), (5, 1), (4, 2), (3, 3)}
    assert {c.scenario.task_size for c in cells} == {20, 40, 60, 80, 100}
    assert {c.scenario.grid_size for c in cells} == {10}
    assert {"dqn", "cedqn"} <= {c.policy.name for c in cells}
    per_setting = len(load_campaign(ROOT / "campaigns" / "paper.toml").seeds) * cells[0].episodes
    assert per_setting >= 100
