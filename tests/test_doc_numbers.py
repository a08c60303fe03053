"""Numbers quoted in the docs that no committed result holds are recomputed here, so a
change of code that moves them fails until the doc says what the code does.

Each check runs what the sentence describes, reads the sentence's numbers from the doc
and compares them with the run, formatted as the doc writes them.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from testbed.campaign.load import load_campaign
from testbed.campaign.run import run_campaign
from testbed.campaign.store import Store

ROOT = Path(__file__).parents[1]


def _percent(share: float) -> str:
    return f"{100 * share:.0f}"


def test_the_byo_campaign_rates_in_the_policies_page(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """docs/policies.md: the success rate of each policy of examples/byo_policy.toml."""
    monkeypatch.chdir(ROOT)  # import targets resolve from the repository root, as documented
    run_campaign(load_campaign(ROOT / "examples" / "byo_policy.toml"), tmp_path, executor="serial")
    with Store.open(tmp_path) as store:
        frame = store.episodes_frame()
    rates = frame.groupby("policy")["completed"].mean()
    counts = set(frame.groupby("policy").size())
    text = " ".join((ROOT / "docs" / "policies.md").read_text().split())
    said = re.search(
        r"On the campaign's (\d+) episodes per policy .*? the wall follower completes (\d+) % "
        r"\(function form\) and (\d+) % \(class form\), the beacon (\d+) %, random (\d+) % "
        r"and greedy (\d+) %",
        text,
    )
    assert said is not None, "the sentence is gone from docs/policies.md"
    measured = (
        str(counts.pop()) if len(counts) == 1 else f"unequal counts {counts}",
        *(
            _percent(rates[name])
            for name in ("wall_follower", "wall_follower_class", "beacon", "random", "greedy")
        ),
    )
    assert said.groups() == measured
