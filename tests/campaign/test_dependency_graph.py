"""A campaign's jobs form a dependency graph, not a barrier: a cell runs once the policy it
plays is trained, a warm start trains once its DQN phase is, and nothing else waits."""

from __future__ import annotations

from pathlib import Path

from testbed.campaign.policies import dqn_phase_keys
from testbed.campaign.run import CampaignJobs, run_campaign
from testbed.campaign.schema import CampaignSpec, Cell
from testbed.campaign.store import Store
from testbed.campaign.sweep import expand
from testbed.campaign.training import training_key

TINY = {"total_steps": 600, "n_worlds": 4, "learning_starts": 50, "batch_size": 16}


def spec(**changes: object) -> CampaignSpec:
    base: dict[str, object] = {
        "name": "graph",
        "seeds": [0, 1],
        "episodes": 2,
        "scenario": {"task_size": 3, "horizon": 40, "grid_size": 6},
        "runtime": {"jitter": 0.05},
        "policies": [
            {"name": "greedy", "kind": "greedy"},
            {"name": "dqn", "kind": "dqn", "train": TINY},
            {"name": "cedqn", "kind": "cedqn", "train": {**TINY, "warm_start": {"steps": 300}}},
        ],
        "executor": {"kind": "serial"},
    }
    return CampaignSpec.model_validate({**base, **changes})


def drain(jobs: CampaignJobs) -> list[tuple[str, Cell]]:
    """Every job ready now, without running any."""
    taken = []
    while (job := jobs.take()) is not None:
        tag, _, args = job
        taken.append((tag, args[0]))
    return taken


def test_cells_wait_for_their_policy_and_warm_starts_for_their_dqn_phase(
    tmp_path: Path,
) -> None:
    campaign = spec()
    cells = expand(campaign)
    missing = list({training_key(c): c for c in cells if training_key(c)}.values())
    jobs = CampaignJobs(lambda: iter(cells), missing, {}, tmp_path, {}, campaign.seeds[0])
    first = drain(jobs)
    # the two DQN trainings, then every greedy cell: nothing else is ready
    assert sorted(c.policy.name for tag, c in first if tag == "train") == ["dqn", "dqn"]
    assert {c.policy.name for tag, c in first if tag == "cell"} == {"greedy"}
    assert len([1 for tag, _ in first if tag == "cell"]) == 2  # one greedy cell per seed
    assert jobs.unfinished()
    # seed 0's DQN is trained: its cells and seed 0's CE-DQN warm start become ready
    dqn0 = next(c for tag, c in first if tag == "train" and c.seed == 0)
    jobs.trained(training_key(dqn0) or "", "dqn0.safetensors")
    second = drain(jobs)
    assert [(tag, c.policy.name, c.seed) for tag, c in second] == [
        ("train", "cedqn", 0),
        ("cell", "dqn", 0),
    ]
    warm = second[0][1]
    assert training_key(dqn0) in dqn_phase_keys(warm)
    # nothing is handed out twice, and the rest follows its trainings
    for tag, cell in [*first, *second]:
        if tag == "train" and cell.key != dqn0.key:
            jobs.trained(training_key(cell) or "", f"{cell.key}.safetensors")
    rest = drain(jobs)
    assert sorted((tag, c.policy.name, c.seed) for tag, c in rest) == [
        ("cell", "cedqn", 0),
        ("cell", "dqn", 1),
        ("train", "cedqn", 1),
    ]
    cedqn1 = next(c for tag, c in rest if tag == "train")
    jobs.trained(training_key(cedqn1) or "", "cedqn1.safetensors")
    assert [(tag, c.policy.name, c.seed) for tag, c in drain(jobs)] == [("cell", "cedqn", 1)]
    assert not jobs.unfinished()
    handed = [c.key for tag, c in [*first, *second, *rest] if tag == "cell"]
    assert len(handed) == len(set(handed)) == len(cells) - 1


def test_a_pool_plays_ready_cells_while_policies_train(tmp_path: Path) -> None:
    """On two workers, greedy cells are stored before the last policy is trained, the run
    reports its workers' idle share, and every record equals the serial run's."""
    campaign = spec(seeds=[0], episodes=6)
    events: list[str] = []
    summary = run_campaign(
        campaign,
        tmp_path / "pool",
        executor="process",
        workers=2,
        on_phase=lambda phase, n: events.append(phase),
        on_progress=lambda new, total: events.append("cell"),
    )
    last_trained = max(i for i, e in enumerate(events) if e == "trained")
    assert "cell" in events[:last_trained]
    assert 0.0 <= summary.idle_share < 1.0
    assert summary.training_busy > 0.0 and summary.episodes_busy > 0.0
    serial = run_campaign(campaign, tmp_path / "serial", executor="serial")
    assert serial.idle_share < 0.2  # one worker, always busy but for the coordinator's share
    frames = []
    for folder in ("pool", "serial"):
        store = Store(tmp_path / folder)
        try:
            frames.append(store.episodes_frame().sort_values(["cell", "episode"]))
        finally:
            store.close()
    assert frames[0].reset_index(drop=True).equals(frames[1].reset_index(drop=True))
