"""A folder belongs to one command and keeps one meaning: a campaign folder is
refused by ``testbed break`` and a search folder by ``testbed campaign run``; a refused
``--extend`` leaves the store as it was; a policy name keeps one definition in a folder.

Every refusal is held to the bad-input corpus's contract: exit 2, one line on stderr
starting ``error:``, no traceback, and the folder's files unchanged (bytes and mtimes).
"""

from __future__ import annotations

import copy
import shutil
from pathlib import Path
from typing import Any

import pytest

from testbed.cli.main import app
from tests.cli.test_bad_input_corpus import PLANTED_FILE, SMOKE, _snapshot, runner
from tests.support.toml_writer import dumps


def tiny(**changes: Any) -> dict[str, Any]:
    """The smoke campaign cut to two cells of one episode, run serially (a second)."""
    data = copy.deepcopy(SMOKE)
    data.update(seeds=[0], episodes=1, sweep={"team": [1]}, executor={"kind": "serial"})
    data.update(changes)
    return data


def run(data: dict[str, Any], file: Path, out: Path, *extra: str) -> Any:
    file.write_text(dumps(data))
    return runner.invoke(app, ["campaign", "run", str(file), "--out", str(out), *extra])


def assert_refused(argv: list[str], root: Path, *needles: str) -> str:
    """Run ``argv``; it must exit 2 with one ``error:`` line holding ``needles`` and leave
    every file under ``root`` as it was. Returns the line."""
    before = _snapshot(root)
    bytes_before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    result = runner.invoke(app, argv)
    assert isinstance(result.exception, SystemExit) or result.exception is None, (
        f"traceback: {result.exception!r}"
    )
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2, f"exit {result.exit_code}: {result.stdout[-300:]} {lines}"
    assert len(lines) == 1 and lines[0].startswith("error:"), lines
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert _snapshot(root) == before, "the command wrote or changed files"
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file()} == bytes_before
    return lines[0]


@pytest.fixture
def campaign_folder(tmp_path: Path) -> Path:
    """A finished campaign folder with its report."""
    out = tmp_path / "camp"
    assert run(tiny(), tmp_path / "first.toml", out).exit_code == 0
    assert runner.invoke(app, ["report", str(out)]).exit_code == 0
    assert (out / "report.md").exists()
    return out


# ---------------------------------------------------------------- 1. one command per folder
def test_break_refuses_a_campaign_folder(campaign_folder: Path, tmp_path: Path) -> None:
    argv = ["break", str(PLANTED_FILE), "--out", str(campaign_folder), "--evaluations", "2"]
    assert_refused(argv, tmp_path, str(campaign_folder), "campaign")


def test_break_compare_random_refuses_a_campaign_folder_where_the_rival_goes(
    campaign_folder: Path, tmp_path: Path
) -> None:
    """``--compare-random`` writes its rival search into OUT/random: a campaign's folder
    there is refused too, before the main search writes anything."""
    out = tmp_path / "search"
    out.mkdir()
    shutil.copytree(campaign_folder, out / "random")
    argv = ["break", str(PLANTED_FILE), "--out", str(out), "--evaluations", "2"]
    assert_refused([*argv, "--compare-random"], tmp_path, str(out / "random"), "campaign")


def test_campaign_run_refuses_a_search_folder(tmp_path: Path) -> None:
    search = tmp_path / "search"
    made = runner.invoke(
        app, ["break", str(PLANTED_FILE), "--out", str(search), "--evaluations", "2"]
    )
    assert made.exit_code == 0, made.stderr
    (tmp_path / "c.toml").write_text(dumps(tiny()))
    argv = ["campaign", "run", str(tmp_path / "c.toml"), "--out", str(search)]
    assert_refused(argv, tmp_path, str(search), "search")
    # as is ``evaluate --out``, which keeps its evaluation as a campaign folder
    argv = ["evaluate", "greedy", "--team", "1", "--episodes", "1", "--out", str(search)]
    assert_refused(argv, tmp_path, str(search), "search")


def test_folder_kinds(tmp_path: Path, campaign_folder: Path) -> None:
    from testbed.campaign.folders import folder_kind

    assert folder_kind(tmp_path / "none") == "new"
    (tmp_path / "empty").mkdir()
    assert folder_kind(tmp_path / "empty") == "new"
    assert folder_kind(campaign_folder) == "campaign"
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "search.sqlite").write_bytes(b"")
    assert folder_kind(tmp_path / "s") == "search"
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    assert folder_kind(tmp_path / "other") == "other"


# ---------------------------------------------------------------- 2. a refused --extend
def test_fewer_episodes_with_extend_leaves_the_store_untouched(
    campaign_folder: Path, tmp_path: Path
) -> None:
    grown = tmp_path / "grown.toml"
    assert run(tiny(episodes=2), grown, campaign_folder, "--extend").exit_code == 0
    (tmp_path / "fewer.toml").write_text(dumps(tiny(name="fewer")))
    argv = ["campaign", "run", str(tmp_path / "fewer.toml"), "--out", str(campaign_folder)]
    assert_refused([*argv, "--extend"], tmp_path, "episodes = 1 is fewer than the 2")


def test_another_campaign_without_extend_leaves_the_folder_untouched(
    campaign_folder: Path, tmp_path: Path
) -> None:
    (tmp_path / "other.toml").write_text(dumps(tiny(name="other", seeds=[5])))
    argv = ["campaign", "run", str(tmp_path / "other.toml"), "--out", str(campaign_folder)]
    assert_refused(argv, tmp_path, "different campaign file", "--extend")


# ---------------------------------------------------------------- 3. one definition per name
@pytest.mark.parametrize(
    "redefined",
    [
        {"name": "greedy", "kind": "sharing_greedy"},  # the name of another kind
        {"name": "random", "kind": "import", "target": "tests.support.planted_policy:Planted"},
    ],
    ids=["another kind", "an imported policy"],
)
def test_extend_refuses_a_policy_name_defined_differently(
    campaign_folder: Path, tmp_path: Path, redefined: dict[str, Any]
) -> None:
    (tmp_path / "more.toml").write_text(dumps(tiny(name="more", policies=[redefined])))
    argv = ["campaign", "run", str(tmp_path / "more.toml"), "--out", str(campaign_folder)]
    line = assert_refused([*argv, "--extend"], tmp_path, f"policies.{redefined['name']}")
    assert "defined differently" in line


def test_extend_with_the_same_policies_elsewhere_is_accepted(
    campaign_folder: Path, tmp_path: Path
) -> None:
    """The same definitions at new settings (another seed and team) extend the folder."""
    more = tiny(name="more", seeds=[1], sweep={"team": [4]})
    result = run(more, tmp_path / "more.toml", campaign_folder, "--extend")
    assert result.exit_code == 0, result.stderr
    from testbed.campaign.store import Store

    store = Store.open(campaign_folder)
    try:
        definitions = store.policy_definitions()
    finally:
        store.close()
    assert {name: d["kind"] for name, d in definitions.items()} == {
        "random": "random",
        "greedy": "greedy",
    }


def test_a_replaced_checkpoint_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    """Both files of a trained policy replaced by another's: the store's results were
    computed with other weights, so growing the folder is refused, and nothing moves."""
    import shutil

    train = {"total_steps": 64, "n_worlds": 2, "learning_starts": 8, "batch_size": 8}
    data = tiny(seeds=[0, 1], policies=[{"name": "dqn", "kind": "dqn", "train": train}])
    out = tmp_path / "camp"
    assert run(data, tmp_path / "first.toml", out).exit_code == 0
    stems = sorted({p.with_suffix("") for p in (out / "policies").glob("*.safetensors")})
    for suffix in (".safetensors", ".json"):
        shutil.copy(stems[1].with_suffix(suffix), stems[0].with_suffix(suffix))
    (tmp_path / "more.toml").write_text(dumps({**data, "episodes": 2}))
    argv = ["campaign", "run", str(tmp_path / "more.toml"), "--out", str(out), "--extend"]
    assert_refused(argv, tmp_path, "checksum differs")
