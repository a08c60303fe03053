"""Trained policies are found by their key on disk: no retraining on resume or when shared."""

from __future__ import annotations

import shutil
from pathlib import Path

from testbed.campaign.runner import run_campaign
from testbed.campaign.spec import load_campaign
from testbed.campaign.store import Store
from tests.reports.test_report_e2e import tiny_quick


def test_policies_on_disk_are_reused_not_retrained(tmp_path: Path) -> None:
    spec = load_campaign(tiny_quick(tmp_path))
    spec = spec.model_copy(update={"sweep": {"team": [1]}, "seeds": [0]})
    phases: list[str] = []
    run_campaign(spec, tmp_path / "a", executor="serial", on_phase=lambda p, n: phases.append(p))
    assert "training" in phases
    shutil.copytree(tmp_path / "a" / "policies", tmp_path / "b" / "policies")
    phases.clear()
    run_campaign(spec, tmp_path / "b", executor="serial", on_phase=lambda p, n: phases.append(p))
    assert "training" not in phases
    a, b = Store(tmp_path / "a"), Store(tmp_path / "b")
    try:
        assert len(b.training_frame()) == len(a.training_frame()) == 2
        rows_a = a.episodes_frame().drop(columns=["cell"]).sort_values(["policy", "episode"])
        rows_b = b.episodes_frame().drop(columns=["cell"]).sort_values(["policy", "episode"])
        assert rows_a.reset_index(drop=True).equals(rows_b.reset_index(drop=True))
    finally:
        a.close()
        b.close()
