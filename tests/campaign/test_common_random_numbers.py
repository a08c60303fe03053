"""Common random numbers: which cells play the same episodes, and that they really do."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from testbed.campaign.replay import replay_episode
from testbed.campaign.run import run_campaign
from testbed.campaign.schema import CampaignSpec
from testbed.campaign.store import Store
from testbed.campaign.sweep import expand

NETWORK_COUNTERS = [
    "messages_sent",
    "messages_delivered",
    "messages_dropped",
    "messages_duplicated",
    "mean_delivery_delay",
]


def spec(**changes: Any) -> CampaignSpec:
    base: dict[str, Any] = {
        "name": "crn",
        "seeds": [0, 1],
        "episodes": 3,
        "scenario": {"task_size": 4, "horizon": 120, "grid_size": 6},
        "runtime": {
            "jitter": 0.1,
            "latency": 0.05,
            "network": {"delay": {"kind": "exponential", "mean": 0.3}},
        },
        "faults": [{"kind": "crash_recover", "robots": {"count": 1}, "mtbf": 30.0, "mttr": 5.0}],
        "sweep": {"runtime.network.loss.p": [0.0, 0.3, 0.5]},
        "policies": [{"name": "greedy", "kind": "greedy"}, {"name": "random", "kind": "random"}],
        "executor": {"kind": "serial"},
    }
    return CampaignSpec.model_validate({**base, **changes})


def episodes(folder: Path) -> pd.DataFrame:
    store = Store(folder)
    try:
        return store.episodes_frame()
    finally:
        store.close()


def record_columns(frame: pd.DataFrame) -> list[str]:
    skip = {"cell", "policy", "cell_seed", "pair_key", "censored", *NETWORK_COUNTERS}
    return [c for c in frame.columns if c not in skip and not c.startswith("runtime.")]


def test_non_communicating_policies_are_flat_across_message_loss(tmp_path: Path) -> None:
    """Greedy and random send nothing: every loss level plays the very same episodes, so
    their records are identical but for the network counters."""
    run_campaign(spec(), tmp_path)
    frame = episodes(tmp_path)
    assert len(frame) == 2 * 2 * 3 * 3
    columns = record_columns(frame)
    for policy in ("greedy", "random"):
        rows = frame[frame["policy"] == policy]
        by_level = [
            g.sort_values(["cell_seed", "episode"])[columns].reset_index(drop=True)
            for _, g in rows.groupby("runtime.network.loss.p")
        ]
        assert len(by_level) == 3
        for other in by_level[1:]:
            pd.testing.assert_frame_equal(by_level[0], other)
    # and the episodes differ between seeds and episode indices (no degenerate seeding)
    assert frame["episode_seed"].nunique() == 2 * 3


def test_pairing_none_and_policy_are_weaker(tmp_path: Path) -> None:
    """'policy' pairs policies but not fault levels; 'none' pairs nothing."""
    cells = {mode: expand(spec(pairing=mode)) for mode in ("policy_and_faults", "policy", "none")}

    def groups(mode: str, by: str) -> int:
        seeds: dict[Any, set[int]] = {}
        for cell in cells[mode]:
            group = (cell.seed, cell.policy.name if by == "level" else str(cell.params))
            seeds.setdefault(group, set()).add(cell.episode_seed(0))
        return max(len(v) for v in seeds.values())

    # within (seed, setting), distinct episode seeds across policies; within (seed, policy),
    # across fault levels
    assert groups("policy_and_faults", "policy") == 1 and groups("policy_and_faults", "level") == 1
    assert groups("policy", "policy") == 1 and groups("policy", "level") == 3
    assert groups("none", "policy") == 2 and groups("none", "level") == 3


def test_one_policy_as_function_class_and_object_gives_identical_records(tmp_path: Path) -> None:
    policies = [
        {"name": "as_function", "kind": "import", "target": "examples.wall_follower:policy"},
        {"name": "as_class", "kind": "import", "target": "examples.wall_follower:WallFollower"},
        {"name": "as_object", "kind": "import", "target": "examples.wall_follower:follower"},
    ]
    run_campaign(spec(policies=policies, sweep={}, seeds=[3]), tmp_path)
    frame = episodes(tmp_path)
    columns = record_columns(frame) + NETWORK_COUNTERS
    shapes = [
        g.sort_values("episode")[columns].reset_index(drop=True) for _, g in frame.groupby("policy")
    ]
    assert len(shapes) == 3
    for other in shapes[1:]:
        pd.testing.assert_frame_equal(shapes[0], other)
    assert frame["boxes_lifted"].sum() > 0  # the episodes did something


def test_two_policies_see_the_same_world_spawns_and_crashes(tmp_path: Path) -> None:
    """Read from the traces of a stored campaign, replayed: same initial layout, same box
    queue (the spawn sequence), same crash and recovery instants."""
    crashes = [{"kind": "crash_recover", "robots": {"count": 2}, "mtbf": 6.0, "mttr": 3.0}]
    run_campaign(spec(sweep={}, seeds=[0], episodes=2, faults=crashes), tmp_path)
    frame = episodes(tmp_path)
    for episode in (0, 1):
        traces = {}
        for policy in ("greedy", "random"):
            row = frame[(frame["policy"] == policy) & (frame["episode"] == episode)].iloc[0]
            record, trace = replay_episode(tmp_path, row["cell"], episode, trace=True)
            assert trace is not None
            stored = {k: row[k] for k in asdict(record) if k in row.index}
            assert stored["completed"] == record.completed  # the replay reproduces the row
            assert stored["decisions"] == record.decisions
            assert stored["team_return"] == pytest.approx(record.team_return)
            traces[policy] = trace.events
        starts = [next(e for e in events if e["event"] == "start") for events in traces.values()]
        for name in ("robot_pos", "box_pos", "box_weight", "queue_weight", "queue_u"):
            assert starts[0][name].tolist() == starts[1][name].tolist(), name
        end = min(events[-1]["t"] for events in traces.values())
        faults = [
            [
                (e["t"], e["event"], e["robot"])
                for e in events
                if e["event"] in ("crash", "recover") and e["t"] < end
            ]
            for events in traces.values()
        ]
        assert faults[0] == faults[1]
        assert faults[0], "the fault must have struck in the compared window"


def test_replay_reproduces_every_stored_record(tmp_path: Path) -> None:
    run_campaign(spec(seeds=[1], episodes=2, sweep={"runtime.network.loss.p": [0.2]}), tmp_path)
    frame = episodes(tmp_path)
    for row in frame.itertuples():
        record, _ = replay_episode(tmp_path, str(row.cell), int(row.episode))
        for name, value in asdict(record).items():
            stored = getattr(row, name)
            if value is None:
                assert pd.isna(stored), name
            else:
                assert stored == pytest.approx(value), name


@pytest.mark.parametrize("kind", ["dqn", "cedqn", "greedy"])
def test_one_policy_object_per_cell_plays_what_a_fresh_one_per_episode_plays(kind: str) -> None:
    """run_cell builds a built-in policy once per cell and the runtime resets it between
    episodes; every record equals that of an episode run with a freshly built policy
    (memory, gate and exploration state included)."""
    from testbed.campaign.run import episode_runtime, run_cell
    from testbed.campaign.schema import CampaignSpec
    from testbed.campaign.sweep import expand

    policy: dict[str, object] = {"name": kind, "kind": kind}
    if kind != "greedy":
        policy["checkpoint"] = f"zoo:{kind}"
    spec = CampaignSpec.model_validate(
        {
            "name": "reuse",
            "seeds": [0],
            "episodes": 3,
            "scenario": {"task_size": 4, "horizon": 60},
            "runtime": {"jitter": 0.1, "network": {"delay": {"kind": "constant", "mean": 0.1}}},
            "policies": [policy],
        }
    )
    (cell,) = expand(spec)
    _, records, _ = run_cell(cell, None)
    fresh = [episode_runtime(cell, None, e).run() for e in range(cell.episodes)]
    assert [r for _, _, r in records] == fresh
    assert len({r.decisions for r in fresh}) > 1  # three different episodes
