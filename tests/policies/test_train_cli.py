"""`testbed train`: its defaults are TrainConfig's, and a bad value is one line, exit 2."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from policies.train.config import TrainConfig
from testbed.cli.main import app


def test_train_cli_saves_a_checkpoint_with_the_library_defaults(tmp_path: Path) -> None:
    out = tmp_path / "policy"
    result = CliRunner().invoke(
        app,
        [
            "train",
            "--kind",
            "dqn",
            "--team",
            "4",
            "--steps",
            "64",
            "--worlds",
            "2",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    meta = json.loads(out.with_suffix(".json").read_text())
    defaults = TrainConfig()
    config = meta["config"]
    assert config["memory"] == defaults.memory
    assert config["team_reward"] == defaults.team_reward
    assert config["shared"] == defaults.shared
    assert config["total_steps"] == 64 and config["n_worlds"] == 2
    assert (tmp_path / "policy.curve.csv").exists()


def test_train_cli_refuses_a_bad_value_in_one_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["train", "--team-reward", "1.5", "--steps", "8", "--out", str(tmp_path / "p")]
    )
    assert result.exit_code == 2
    assert "team_reward" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "p.json").exists()


def test_train_cli_refuses_unwritable_outputs_before_training(tmp_path: Path) -> None:
    """An --out below a file, an --out that is a folder, or a .parquet curve without
    pyarrow: one line, exit 2, before any training (so nothing trained is lost)."""
    import importlib.util

    (tmp_path / "file").write_text("x")
    cases = [
        ["--out", str(tmp_path / "file" / "p")],
        ["--out", str(tmp_path)],
    ]
    if importlib.util.find_spec("pyarrow") is None:
        cases.append(["--out", str(tmp_path / "q"), "--curve", str(tmp_path / "c.parquet")])
    for extra in cases:
        result = CliRunner().invoke(app, ["train", "--steps", "64", "--worlds", "2", *extra])
        assert result.exit_code == 2, (extra, result.output)
        assert len(result.output.strip().splitlines()) == 1, result.output
    assert not list(tmp_path.glob("q*"))


def test_train_cli_takes_the_source_profile_with_overrides(tmp_path: Path) -> None:
    out = tmp_path / "source"
    result = CliRunner().invoke(
        app,
        ["train", "--profile", "source", "--episodes", "4", "--worlds", "2", "--out", str(out)],
    )
    assert result.exit_code == 0, result.output
    config = json.loads(out.with_suffix(".json").read_text())["config"]
    assert config["profile"] == "source" and config["total_episodes"] == 4
    assert config["memory"] == "none" and config["team_reward"] == 0.0
    bad = CliRunner().invoke(app, ["train", "--profile", "paper", "--out", str(tmp_path / "p")])
    assert bad.exit_code == 2 and "profile" in bad.output


def test_train_cli_warm_starts_cedqn_unless_told_from_scratch(tmp_path: Path) -> None:
    def trained(*extra: str) -> dict[str, object]:
        out = tmp_path / f"ce{len(extra)}"
        args = ["train", "--kind", "cedqn", "--steps", "64", "--worlds", "2"]
        result = CliRunner().invoke(app, [*args, "--out", str(out), *extra])
        assert result.exit_code == 0, result.output
        config: dict[str, object] = json.loads(out.with_suffix(".json").read_text())["config"]
        return config

    warm = trained()
    assert warm["warm_start"] == {"steps": 32, "eps_start": 0.2, "lr": 1e-4}
    assert warm["message_cost"] is None
    assert trained("--from-scratch")["warm_start"] is None
    assert trained("--message-cost", "0.01")["message_cost"] == 0.01


def test_train_cli_warm_steps_give_the_campaign_s_equal_budget_dqn(tmp_path: Path) -> None:
    """``--warm-steps/--warm-lr`` on a DQN is the paper campaign's ``dqn_long``: the same
    config (so the same training key) as its ``train = { warm_start = ... }`` table."""
    from policies.train.config import default_config

    out = tmp_path / "long"
    args = ["train", "--kind", "dqn", "--steps", "64", "--worlds", "2", "--out", str(out)]
    result = CliRunner().invoke(app, [*args, "--warm-steps", "16", "--warm-lr", "1e-4"])
    assert result.exit_code == 0, result.output
    config = TrainConfig.model_validate(json.loads(out.with_suffix(".json").read_text())["config"])
    campaign = default_config(
        "dqn",
        {
            "total_steps": 64,
            "n_worlds": 2,
            "warm_start": {"steps": 16, "eps_start": 0.2, "lr": 1e-4},
        },
    )
    assert config.key_fields() == campaign.key_fields()
    for extra in (["--warm-lr", "1e-4"], ["--warm-steps", "8", "--from-scratch"]):
        bad = CliRunner().invoke(app, [*args, *extra])
        assert bad.exit_code == 2 and len(bad.output.strip().splitlines()) == 1, bad.output
