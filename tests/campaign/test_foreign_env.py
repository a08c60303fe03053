"""Campaigns over a foreign PettingZoo env (``[env]``), on
``campaigns/counter_env.toml``: the counter env, random against a scripted count-to-10,
two fault families of three levels, 3 seeds x 10 episodes.

* plan, run and report end to end (serial, through the CLI): every cell stored, the
  counter env's known outcome (count-to-10 completes at tick 10 on the clean base), a
  report with the completion table (no team column) and the fault families;
* the process pool stores the very same records;
* common random numbers: every policy and fault level of a seed has one pairing key, so
  plays the same episode seeds;
* ``--extend`` with more episodes grows the cells, keeping the stored episodes;
* replay re-runs a stored episode and checks it; ``testbed replay`` refuses an env cell;
* the keys: an [env] campaign's cell keys hold the env table, and a box-world campaign's
  spec dumps without ``env`` (the committed stores' own tests hold their keys);
* the env's factory and success predicate are imported from where they were found at
  load (their import roots): a replay from another folder plays the same record, and
  one whose module is gone says so in one line, naming the module and the root.
"""

from __future__ import annotations

import shutil
import sqlite3
import sys
import tomllib
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from typer.testing import CliRunner

from testbed.campaign.executors import Executor
from testbed.campaign.keys import spec_hash, without_roots
from testbed.campaign.load import campaign_from_data, load_campaign
from testbed.campaign.replay import replay_episode
from testbed.campaign.run import run_campaign
from testbed.campaign.schema import CampaignError
from testbed.campaign.store import Store
from testbed.campaign.sweep import expand
from testbed.cli.main import app
from tests.support.toml_writer import dumps

ROOT = Path(__file__).parents[2]
FILE = ROOT / "campaigns" / "counter_env.toml"
runner = CliRunner()
COLUMNS = ["cell", "episode", "episode_seed", "completed", "completion_time", "team_return"]


def _episodes(folder: Path) -> pd.DataFrame:
    with Store.open(folder) as store:
        frame = store.episodes_frame()
    return frame.sort_values(["cell", "episode"]).reset_index(drop=True)


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("counter") / "serial"
    planned = runner.invoke(app, ["campaign", "plan", str(FILE)])
    assert planned.exit_code == 0, planned.stderr
    assert "42 cells, 420 episodes" in planned.stdout
    ran = runner.invoke(
        app, ["campaign", "run", str(FILE), "--out", str(out), "--executor", "serial"]
    )
    assert ran.exit_code == 0, ran.stderr
    reported = runner.invoke(app, ["report", str(out)])
    assert reported.exit_code == 0, reported.stderr
    return out


def test_plan_run_report_end_to_end(serial: Path) -> None:
    with Store.open(serial) as store:
        assert store.counts() == {"done": 42, "episodes": 420}
    episodes = _episodes(serial)
    base = episodes[(episodes["family"] == "base") & (episodes["policy"] == "count_to_10")]
    # three agents counting every tick (clocks of period 1, between = "repeat") reach 10
    # at tick 10 on the clean base, terminating the env: success, completion time 10
    assert base["completed"].all() and (base["completion_time"] == 10.0).all()
    assert (base["team_return"] == 30.0).all() and (base["horizon"] == 50.0).all()
    assert (base["robot_downtime"] == 0.0).all()
    crashed = episodes[(episodes["family"] == "crashes") & (episodes["level"] == 3)]
    assert (crashed["robot_downtime"] > 0).any()  # down ticks recorded
    assert (episodes["boxes_lifted"] == 0).all() and (episodes["messages_sent"] == 0).all()
    censored = episodes[~episodes["completed"]]
    assert censored["completion_time"].isna().all() and len(censored) > 0
    report = (serial / "report.md").read_text()
    assert "foreign PettingZoo env `examples.counter_env:parallel_env`" in report
    assert "| policy | episodes | censored | success |" in report  # no team column
    assert "## Fault families" in report and "**slip**" in report and "**crashes**" in report
    assert "rendering needs the box world" in report
    assert "Learning curves" not in report
    # the env's own reward: count-to-10 earns 30 on the clean base, random about half that
    returns = report.split("## Returns")[1].split("## ")[0]
    assert "| count_to_10 | 30 | 30.00 [30.00, 30.00] |" in returns
    assert "**slip** at its harshest level (0.6)" in returns
    curves = pd.read_csv(serial / "tables" / "family_returns.csv")
    assert set(curves["family"]) == {"slip", "crashes"}


def test_the_process_pool_stores_identical_records(serial: Path, tmp_path: Path) -> None:
    spec = load_campaign(FILE)
    run_campaign(spec, tmp_path / "process", executor="process", workers=2)
    pooled, alone = _episodes(tmp_path / "process"), _episodes(serial)
    pd.testing.assert_frame_equal(pooled.drop(columns="censored"), alone.drop(columns="censored"))


def test_every_policy_and_fault_level_of_a_seed_shares_episode_seeds(serial: Path) -> None:
    cells = expand(load_campaign(FILE))
    for seed in (0, 1, 2):
        pairs = {c.pair_key for c in cells if c.seed == seed}
        assert len(pairs) == 1  # 2 policies x 7 levels: one pairing key
    assert len({c.pair_key for c in cells}) == 3
    episodes = _episodes(serial)
    per_episode = episodes.groupby(["cell_seed", "episode"])["episode_seed"].nunique()
    assert (per_episode == 1).all() and len(per_episode) == 30
    assert episodes.groupby(["cell_seed", "episode"]).size().eq(14).all()
    assert episodes["episode_seed"].nunique() == 30


def test_extend_with_more_episodes_grows_the_cells(serial: Path, tmp_path: Path) -> None:
    folder = tmp_path / "grown"
    shutil.copytree(serial, folder)
    data = tomllib.loads(FILE.read_text())
    data["episodes"] = 12
    (tmp_path / "more.toml").write_text(dumps(data))
    before = _episodes(folder)
    summary = run_campaign(
        load_campaign(tmp_path / "more.toml"), folder, executor="serial", extend=True
    )
    assert summary.episodes == 42 * 2  # only the two new episodes of each cell ran
    after = _episodes(folder)
    with Store.open(folder) as store:
        assert store.counts() == {"done": 42, "episodes": 504}
    who = ["policy", "cell_seed", "family", "level", "episode"]
    old = after[after["episode"] < 10].sort_values(who).reset_index(drop=True)
    kept = before.sort_values(who).reset_index(drop=True)
    pd.testing.assert_frame_equal(old[who + COLUMNS[2:]], kept[who + COLUMNS[2:]])


def test_replay_reproduces_a_stored_episode_and_refuses_an_edited_one(
    serial: Path, tmp_path: Path
) -> None:
    episodes = _episodes(serial)
    row = episodes[(episodes["policy"] == "random") & (episodes["family"] == "slip")].iloc[4]
    record, trace = replay_episode(serial, str(row["cell"]), int(row["episode"]))
    assert trace is None
    assert record.team_return == row["team_return"] and record.completed == row["completed"]
    folder = tmp_path / "edited"
    shutil.copytree(serial, folder)
    with sqlite3.connect(folder / "results.sqlite") as db:
        db.execute(
            "UPDATE episodes SET team_return = team_return + 1 WHERE episode = ? AND cell = "
            "(SELECT id FROM cells WHERE key = ?)",
            (int(row["episode"]), str(row["cell"])),
        )
    with pytest.raises(CampaignError, match="does not reproduce its stored record"):
        replay_episode(folder, str(row["cell"]), int(row["episode"]))
    drawn = runner.invoke(
        app, ["replay", str(serial), "--cell", str(row["cell"]), "--out", str(tmp_path / "r.gif")]
    )
    assert drawn.exit_code == 2
    lines = drawn.stderr.strip().splitlines()
    assert len(lines) == 1 and "rendering needs the box world" in lines[0]


def test_env_keys_hold_the_env_and_box_campaigns_dump_without_it() -> None:
    spec = load_campaign(FILE, import_targets=False)
    assert spec.model_dump()["env"]["factory"] == "examples.counter_env:parallel_env"
    assert type(spec).model_validate(spec.model_dump()) == spec  # no scenario in the dump
    smoke = load_campaign(ROOT / "campaigns" / "smoke.toml", import_targets=False)
    assert "env" not in smoke.model_dump() and "env" not in smoke.model_dump(mode="json")
    assert spec_hash(smoke) == spec_hash(smoke.model_copy())


def test_sweeps_and_families_may_name_env_paths(tmp_path: Path) -> None:
    data = tomllib.loads(FILE.read_text())
    data.pop("families")
    data["sweep"] = {"env.kwargs.n_agents": [2, 3], "env.between": ["repeat", "noop"]}
    data["env"].pop("n_agents")
    data["episodes"] = 2
    (tmp_path / "swept.toml").write_text(dumps(data))
    cells = expand(load_campaign(tmp_path / "swept.toml"))
    assert len(cells) == 4 * 2 * 3
    assert {c.env.spec.kwargs["n_agents"] for c in cells if c.env} == {2, 3}
    # the pairing key is the env itself: between (how agents act) pairs, the agents do not
    assert len({c.pair_key for c in cells}) == 2 * 3
    summary = run_campaign(load_campaign(tmp_path / "swept.toml"), tmp_path / "o", "serial")
    assert summary.episodes == 48
    # the report's returns: one row per sweep point and policy, never pooled across points
    reported = runner.invoke(app, ["report", str(tmp_path / "o")])
    assert reported.exit_code == 0, reported.stderr
    returns = pd.read_csv(tmp_path / "o" / "tables" / "returns.csv")
    assert len(returns) == 4 * 2 and (returns["episodes"] == 6).all()
    assert {"env.kwargs.n_agents", "env.between"} <= set(returns.columns)


def _small(data: dict[str, Any]) -> dict[str, Any]:
    return {**data, "seeds": [0], "episodes": 2, "executor": {"kind": "serial"}}


def _elsewhere(monkeypatch: pytest.MonkeyPatch, folder: Path, gone: str) -> None:
    """Work from ``folder``, with neither the repository root nor the module ``gone`` (nor
    its submodules) importable any more (both restored after the test)."""
    monkeypatch.chdir(folder)
    for name in [m for m in sys.modules if m == gone or m.startswith(f"{gone}.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if Path(p or ".").resolve() != ROOT])


def test_a_replay_from_another_folder_imports_the_env_where_it_was_found(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(ROOT)
    spec = campaign_from_data(_small(tomllib.loads(FILE.read_text())), FILE)
    assert spec.env is not None and spec.env["factory_root"] == str(ROOT)
    rootless = spec.model_copy(update={"env": without_roots(spec.env)})
    assert [c.key for c in expand(spec)] == [c.key for c in expand(rootless)]  # not keyed
    assert spec_hash(spec) == spec_hash(rootless)
    shipped = Executor.choose(spec.executor, "dask", 1, None, spec.policies, spec.env)
    assert shipped.uploads == (ROOT / "examples",)  # to Dask workers, with the policy's
    run_campaign(spec, tmp_path / "out")
    row = _episodes(tmp_path / "out").iloc[5]
    (tmp_path / "elsewhere").mkdir()
    _elsewhere(monkeypatch, tmp_path / "elsewhere", "examples")
    record, _ = replay_episode(tmp_path / "out", str(row["cell"]), int(row["episode"]))
    assert record.team_return == row["team_return"] and record.completed == row["completed"]


def test_a_replay_whose_env_module_is_gone_names_it_and_its_root(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    code = tmp_path / "code"
    code.mkdir()
    shutil.copy(ROOT / "examples" / "counter_env.py", code / "my_counter.py")
    data = _small(tomllib.loads(FILE.read_text()))
    data.pop("families")
    data["policies"] = [{"name": "random", "kind": "random"}]
    data["env"] |= {"factory": "my_counter:parallel_env", "success": "my_counter:all_counted"}
    monkeypatch.chdir(tmp_path)
    spec = campaign_from_data(data, code / "campaign.toml")  # found in the file's folder
    run_campaign(spec, tmp_path / "out")
    key = str(_episodes(tmp_path / "out").iloc[0]["cell"])
    (code / "my_counter.py").unlink()
    _elsewhere(monkeypatch, tmp_path, "my_counter")
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p != str(code)])
    with pytest.raises(CampaignError) as refused:
        replay_episode(tmp_path / "out", key, 0)
    message = str(refused.value)
    assert "\n" not in message and "'my_counter'" in message and f"{code}, then" in message
