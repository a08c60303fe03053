"""Imported policies with arguments (``args``/``kwargs`` of ``kind = "import"``), and the
replay of an imported policy's episode from another working directory.

Arguments are TOML values stored in the cell's policy spec: in its key only when given,
so they reach any executor's workers (here the process executor) and the stored config."""

from __future__ import annotations

import importlib
import shutil
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from testbed.campaign.load import campaign_from_data
from testbed.campaign.policies import build_policy
from testbed.campaign.replay import record_differences, replay_episode
from testbed.campaign.run import run_campaign
from testbed.campaign.schema import CampaignError, PolicySpec
from testbed.campaign.store import Store
from testbed.campaign.sweep import expand

HELPERS = Path(__file__).parents[1] / "support"
MODULE = '''
import numpy as np
from testbed.world.protocol import Decision


class Constant:
    """Every robot plays ``action``: a required argument, so building it without the
    campaign's args fails."""

    def __init__(self, scenario, action, *, label="constant"):
        self.scenario, self.action, self.name = scenario, action, label

    def act(self, obs, robot, integrated=None, rng=None):
        return Decision(actions=np.full(len(obs), self.action, dtype=np.int64))


class NoScenario(Constant):
    def __init__(self, action):
        super().__init__(None, action)


def make(scenario, action):
    return Constant(scenario, action, label="made")


def plain(obs):
    return 0
'''


def _module(folder: Path, name: str, text: str = MODULE) -> str:
    """Write a policy module named after the test (imports are cached by name)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.py").write_text(text)
    importlib.invalidate_caches()
    return name


def _data(policies: list[dict[str, object]], executor: str = "serial") -> dict[str, object]:
    return {
        "name": "args",
        "seeds": [0],
        "episodes": 1,
        "scenario": {"task_size": 2, "horizon": 30},
        "policies": policies,
        "executor": {"kind": executor, "workers": 2},
    }


def test_args_and_kwargs_build_the_target_and_key_the_cell(tmp_path: Path) -> None:
    mod = _module(tmp_path, "args_policy_build")
    policies: list[dict[str, object]] = [
        {"name": "bare", "kind": "import", "target": f"{mod}:Constant", "args": [1]},
        {"name": "kw", "kind": "import", "target": f"{mod}:Constant", "args": [2],
         "kwargs": {"label": "two"}},
        {"name": "factory", "kind": "import", "target": f"{mod}:make", "kwargs": {"action": 3}},
        {"name": "noscn", "kind": "import", "target": f"{mod}:NoScenario", "args": [4]},
    ]  # fmt: skip
    spec = campaign_from_data(_data(policies, "process"), tmp_path / "c.toml")
    cells = {c.policy.name: c for c in expand(spec)}
    built = {n: build_policy(c.policy, c.scenario, None) for n, c in cells.items()}
    assert {n: (p.action, p.name) for n, p in built.items()} == {  # type: ignore[attr-defined]
        "bare": (1, "constant"),
        "kw": (2, "two"),
        "factory": (3, "made"),
        "noscn": (4, "constant"),
    }
    assert built["bare"].scenario == cells["bare"].scenario  # type: ignore[attr-defined]
    assert cells["kw"].policy.key_fields()["kwargs"] == {"label": "two"}
    # given arguments are the cell's: another value, another key; none given, none keyed
    other = PolicySpec(name="bare", kind="import", target=f"{mod}:Constant", args=[5])
    assert other.key_fields() != cells["bare"].policy.key_fields()
    none = PolicySpec(name="bare", kind="import", target=f"{mod}:Constant")
    assert {"args", "kwargs", "path"}.isdisjoint(none.key_fields())
    assert {"args", "kwargs", "path"}.isdisjoint(none.model_dump())
    empty = PolicySpec(name="bare", kind="import", target=f"{mod}:Constant", args=[])
    assert empty.key_fields() != none.key_fields()
    # the process executor's workers build them from the cell alone
    summary = run_campaign(spec, tmp_path / "out")
    assert summary.ran == 4
    with Store.open(tmp_path / "out") as store:
        frame = store.episodes_frame()
        stored = {n: store.stored_cell(c.key).config["policy"] for n, c in cells.items()}
    assert sorted(frame["policy"]) == ["bare", "factory", "kw", "noscn"]
    assert stored["kw"]["args"] == [2] and stored["kw"]["kwargs"] == {"label": "two"}


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        ({"target": "plain", "args": [1]}, r"plain\(obs\) cannot be called with the scenario"),
        ({"target": "plain", "args": []}, "is not a class or a factory returning a policy"),
        ({"target": "Constant", "kwargs": {"colour": 1}}, "kwargs {'colour': 1}"),
        ({"target": "Constant"}, "could not be built: TypeError"),  # its args are required
        ({"target": "make", "args": [1, 2, 3]}, r"make\(scenario, action\) cannot be called"),
    ],
)
def test_bad_arguments_are_one_line_errors_at_load(
    tmp_path: Path, policy: dict[str, object], message: str
) -> None:
    mod = _module(tmp_path, "args_policy_bad")
    entry = {"name": "p", "kind": "import", **policy, "target": f"{mod}:{policy['target']}"}
    with pytest.raises(CampaignError, match=message) as err:
        campaign_from_data(_data([entry]), tmp_path / "c.toml")
    assert "\n" not in str(err.value) and "policies.p.target:" in str(err.value)


def test_args_only_for_imports(tmp_path: Path) -> None:
    for entry, message in [
        ({"kind": "greedy", "args": [1]}, "policies.p.args: only for kind 'import'"),
        ({"kind": "random", "kwargs": {"a": 1}}, "policies.p.kwargs: only for kinds"),
    ]:
        with pytest.raises(CampaignError, match=message):
            campaign_from_data(_data([{"name": "p", **entry}]), tmp_path / "c.toml")


@pytest.fixture
def clean_imports(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """``sys.path`` as it was before the test (the campaign loader adds folders to it);
    restored afterwards."""
    saved = list(sys.path)
    monkeypatch.setattr(sys, "path", list(saved))
    return saved


def _run_from_project(tmp_path: Path, name: str) -> tuple[Path, str]:
    """A project folder holding a policy module (tests/support/counting_policy.py) and, in a
    subfolder, a campaign importing it; run from the project folder (so the module is
    found in the working directory, not the campaign's folder). Returns the store and
    the cell key."""
    project = tmp_path / "project"
    _module(project, name, (HELPERS / "counting_policy.py").read_text())
    (project / "campaigns").mkdir()
    spec = campaign_from_data(
        _data([{"name": "mine", "kind": "import", "target": f"{name}:Counting"}]),
        project / "campaigns" / "c.toml",
    )
    assert spec.policies[0].import_root == str(project.resolve())
    run_campaign(spec, tmp_path / "out")
    return tmp_path / "out", expand(spec)[0].key


def _forget(name: str, saved_path: list[str]) -> None:
    """As in a fresh process: the module not imported, the path without its folders."""
    sys.modules.pop(name, None)
    sys.path[:] = saved_path
    importlib.invalidate_caches()


def test_replay_imports_the_policy_from_another_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, clean_imports: list[str]
) -> None:
    name = "replay_probe_policy"
    (tmp_path / "project").mkdir()
    monkeypatch.chdir(tmp_path / "project")
    out, key = _run_from_project(tmp_path, name)
    _forget(name, clean_imports)
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    record, _ = replay_episode(out, key, 0)
    with Store.open(out) as store:
        stored = store.episode_row(key, 0)
    assert stored is not None and record_differences(asdict(record), stored) == []
    assert record.decisions > 0
    _forget(name, clean_imports)


def test_replay_that_cannot_import_names_the_module_and_root(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, clean_imports: list[str]
) -> None:
    name = "replay_probe_gone"
    (tmp_path / "project").mkdir()
    monkeypatch.chdir(tmp_path / "project")
    out, key = _run_from_project(tmp_path, name)
    _forget(name, clean_imports)
    shutil.move(tmp_path / "project", tmp_path / "moved")  # the module is gone from its root
    monkeypatch.chdir(tmp_path)
    with pytest.raises(CampaignError) as err:
        replay_episode(out, key, 0)
    message = str(err.value)
    assert "\n" not in message and f"module {name!r}" in message
    assert str((tmp_path / "project").resolve()) in message
    _forget(name, clean_imports)
