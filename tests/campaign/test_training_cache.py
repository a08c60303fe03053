"""Trained policies are found by their key on disk: no retraining on resume or when shared."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from testbed.campaign.load import load_campaign
from testbed.campaign.run import run_campaign
from testbed.campaign.store import Store
from testbed.campaign.sweep import expand
from testbed.campaign.training import training_key
from tests.reports.test_report_e2e import tiny_quick

QUICK = Path(__file__).parents[2] / "campaigns" / "quick.toml"


def test_policies_on_disk_are_reused_not_retrained(tmp_path: Path) -> None:
    spec = load_campaign(tiny_quick(tmp_path))
    spec = spec.model_copy(update={"sweep": {"team": [1]}, "seeds": [0]})
    phases: list[str] = []
    trained = run_campaign(
        spec, tmp_path / "a", executor="serial", on_phase=lambda p, n: phases.append(p)
    )
    assert "training" in phases
    assert 0.0 < trained.training_seconds < trained.seconds
    shutil.copytree(tmp_path / "a" / "policies", tmp_path / "b" / "policies")
    phases.clear()
    reused = run_campaign(
        spec, tmp_path / "b", executor="serial", on_phase=lambda p, n: phases.append(p)
    )
    assert "training" not in phases
    # the run's split: nothing trained, so its training share is the look-up only
    assert reused.training_seconds < 0.5 * trained.training_seconds
    a, b = Store(tmp_path / "a"), Store(tmp_path / "b")
    try:
        assert len(b.training_frame()) == len(a.training_frame()) == 2
        rows_a = a.episodes_frame().drop(columns=["cell"]).sort_values(["policy", "episode"])
        rows_b = b.episodes_frame().drop(columns=["cell"]).sort_values(["policy", "episode"])
        assert rows_a.reset_index(drop=True).equals(rows_b.reset_index(drop=True))
    finally:
        a.close()
        b.close()


def test_training_key_follows_the_resolved_config(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A `train` table and the same table with a default spelled out share a key; a changed
    library default (here: the search memory switched off) gives a new key, so no policy
    trained under the old default is reused."""
    from policies.train.config import TrainConfig
    from testbed.campaign import training as campaign_training

    quick = tiny_quick(tmp_path)
    original_cells = expand(load_campaign(quick))
    cell = next(c for c in original_cells if training_key(c) is not None)
    assert cell.policy.train is not None and "memory" not in cell.policy.train
    spelled_out = {**cell.policy.train, "memory": "search"}
    spelled = replace(cell, policy=cell.policy.model_copy(update={"train": spelled_out}))
    assert TrainConfig().memory == "search"
    assert training_key(spelled) == training_key(cell)
    before = training_key(cell)
    monkeypatch.setattr(
        campaign_training,
        "train_config",
        lambda spec, runtime=None: TrainConfig.model_validate(
            {"memory": "none", **(spec.train or {})}
        ),
    )
    assert training_key(cell) != before
    # and the cells that evaluate it are new cells: a resumed campaign folder runs them
    # again instead of passing off the old policy's results as the new one's
    again = {c.key for c in expand(load_campaign(quick))}
    assert cell.key not in again
    baselines = {c.key for c in expand(load_campaign(quick)) if training_key(c) is None}
    assert baselines <= {c.key for c in original_cells}


def test_bad_train_tables_fail_when_the_file_is_loaded(tmp_path: Path) -> None:
    """A bad `train` table is a one-line user error at load time, before any store exists."""
    from testbed.campaign.schema import CampaignError

    quick = tiny_quick(tmp_path).read_text()
    text = quick.replace('"total_steps" = 800', '"total_steps" = -5', 1)
    assert text != quick
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(CampaignError, match=r"policies\.dqn\.train\.total_steps"):
        load_campaign(bad)


def test_a_copied_campaign_folder_reads_its_own_checkpoints(tmp_path: Path) -> None:
    """The store keeps policy paths relative to its folder: after `cp -a`, damaging the
    original's checkpoints leaves the copy's replays and resumes untouched."""
    from testbed.campaign.replay import replay_episode

    spec = load_campaign(tiny_quick(tmp_path))
    spec = spec.model_copy(update={"sweep": {"team": [1]}, "seeds": [0], "episodes": 1})
    run_campaign(spec, tmp_path / "a", executor="serial")
    shutil.copytree(tmp_path / "a", tmp_path / "copy")
    for weights in (tmp_path / "a" / "policies").glob("*.safetensors"):
        weights.write_bytes(b"damaged")
    store = Store(tmp_path / "copy")
    try:
        frame = store.episodes_frame()
        paths = store.training_frame()["checkpoint"]
    finally:
        store.close()
    assert not any(Path(p).is_absolute() for p in paths)
    learned = frame[frame["policy"].isin(["dqn", "cedqn"])]
    assert len(learned) == 2
    for row in learned.itertuples():
        record, _ = replay_episode(tmp_path / "copy", str(row.cell), int(row.episode))
        assert record.decisions == row.decisions and record.team_return == row.team_return


def test_a_folder_of_cells_the_file_no_longer_produces_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """After a library default of training changes, the same campaign file resolves to new
    cells; running it into the old folder would mix both under one policy name."""
    from policies.train.config import TrainConfig
    from testbed.campaign import training as campaign_training
    from testbed.campaign.schema import CampaignError

    spec = load_campaign(tiny_quick(tmp_path))
    spec = spec.model_copy(update={"sweep": {"team": [1]}, "seeds": [0], "episodes": 1})
    run_campaign(spec, tmp_path / "a", executor="serial")
    monkeypatch.setattr(
        campaign_training,
        "train_config",
        lambda spec, runtime=None: TrainConfig.model_validate(
            {"memory": "none", **(spec.train or {})}
        ),
    )
    with pytest.raises(CampaignError, match="no longer produces"):
        run_campaign(spec, tmp_path / "a", executor="serial")
    # the stored episodes still replay: the store keeps the training key they used
    from testbed.campaign.replay import replay_episode

    store = Store(tmp_path / "a")
    try:
        frame = store.episodes_frame()
    finally:
        store.close()
    row = frame[frame["policy"] == "cedqn"].iloc[0]
    record, _ = replay_episode(tmp_path / "a", str(row["cell"]), int(row["episode"]))
    assert record.decisions == row["decisions"] and record.team_return == row["team_return"]


def test_replaced_checkpoint_files_are_refused_against_the_store(tmp_path: Path) -> None:
    """The store keeps each trained policy's weights checksum: swapping in another valid
    checkpoint (weights and JSON both) is refused before more cells are evaluated with it."""
    import shutil
    import tomllib

    from testbed.campaign.run import run_campaign
    from testbed.campaign.schema import CampaignError, CampaignSpec

    data = tomllib.loads((QUICK.parent / "smoke.toml").read_text())
    tiny = {"total_steps": 64, "n_worlds": 2, "learning_starts": 8, "batch_size": 8}
    data["policies"] = [{"name": "dqn", "kind": "dqn", "train": tiny}]
    data["sweep"] = {"team": [1]}
    spec = CampaignSpec.model_validate(data)
    run_campaign(spec, tmp_path, executor="serial")
    stems = sorted({p.with_suffix("") for p in (tmp_path / "policies").glob("*.safetensors")})
    assert len(stems) == 2  # one per seed
    for suffix in (".safetensors", ".json"):
        shutil.copy(stems[1].with_suffix(suffix), stems[0].with_suffix(suffix))
    more = spec.model_copy(update={"episodes": spec.episodes + 1})
    with pytest.raises(CampaignError, match="checksum differs"):
        run_campaign(more, tmp_path, executor="serial", extend=True)


def test_a_warm_start_loads_the_campaigns_stored_dqn(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """CE-DQN's default warm start begins with the DQN of its config and seed: when the
    campaign folder holds that DQN, it is loaded, not trained again, and the CE-DQN is the
    one trained in one go, whatever its message cost."""
    import policies.train.loop as trainer
    from policies.checkpoint import load

    spec = load_campaign(tiny_quick(tmp_path))
    spec = spec.model_copy(update={"sweep": {"team": [1]}, "seeds": [0]})
    alone_spec = spec.model_copy(
        update={"policies": [p for p in spec.policies if p.name == "cedqn"]}
    )
    run_campaign(alone_spec, tmp_path / "alone", executor="serial")
    dqn_only = spec.model_copy(update={"policies": [p for p in spec.policies if p.name == "dqn"]})
    run_campaign(dqn_only, tmp_path / "dqn", executor="serial")
    shutil.copytree(tmp_path / "dqn" / "policies", tmp_path / "reuse" / "policies")
    phases: list[str] = []
    real = trainer._train

    def recording(kind: str, *args: object, **kwargs: object) -> object:
        phases.append(kind)
        return real(kind, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(trainer, "_train", recording)
    run_campaign(alone_spec, tmp_path / "reuse", executor="serial")
    assert phases == ["cedqn"]  # the DQN phase was loaded
    (cell,) = [c for c in expand(alone_spec) if training_key(c) is not None]
    key = training_key(cell)
    a = load(tmp_path / "alone" / "policies" / f"{key}.safetensors")
    b = load(tmp_path / "reuse" / "policies" / f"{key}.safetensors")
    for pa, pb in zip(a.q.parameters(), b.q.parameters(), strict=True):
        assert (pa == pb).all()


def test_a_damaged_stored_checkpoint_on_an_extend_rerun_is_one_line(tmp_path: Path) -> None:
    """A trained policy's weights damaged after the run (a flipped byte): the rerun that
    would play more episodes with it exits 2 with one line naming the policy and the
    file, before it writes anything (it was a worker's 100-line traceback)."""
    import tomllib

    from typer.testing import CliRunner

    from testbed.cli.main import app
    from tests.support.toml_writer import dumps

    data = tomllib.loads((QUICK.parent / "smoke.toml").read_text())
    tiny = {"total_steps": 64, "n_worlds": 2, "learning_starts": 8, "batch_size": 8}
    data["policies"] = [{"name": "dqn", "kind": "dqn", "train": tiny}]
    data |= {"sweep": {"team": [1]}, "seeds": [0], "executor": {"kind": "serial"}}
    (tmp_path / "c.toml").write_text(dumps(data))
    argv = ["campaign", "run", str(tmp_path / "c.toml"), "--out", str(tmp_path / "out")]
    runner = CliRunner()
    assert runner.invoke(app, argv).exit_code == 0
    (weights,) = (tmp_path / "out" / "policies").glob("*.safetensors")
    damaged = bytearray(weights.read_bytes())
    damaged[-10] ^= 0xFF
    weights.write_bytes(bytes(damaged))
    data["episodes"] += 1
    (tmp_path / "c.toml").write_text(dumps(data))
    before = _files(tmp_path)
    result = runner.invoke(app, [*argv, "--extend"])
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1, lines
    assert lines[0].startswith("error: policies.dqn: ") and weights.name in lines[0], lines
    assert _files(tmp_path) == before


def _files(folder: Path) -> dict[Path, tuple[int, int]]:
    """Every file below ``folder`` with its size and modification time (folders by name:
    opening a store to read it creates and removes its journal files)."""
    return {
        p: (p.stat().st_size, p.stat().st_mtime_ns) if p.is_file() else (0, 0)
        for p in folder.rglob("*")
    }
