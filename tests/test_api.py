"""The public API (``from testbed import ...``, ``testbed.api``) and ``python -m testbed``.

* ``fault_schedule`` builds what a campaign file's ``[[faults]]`` would, from keyword
  arguments or TOML, and refuses bad input in one line;
* ``evaluate`` plays the very episodes a campaign with the same settings plays (record
  for record, for a baseline and for an imported callable), and its table is the
  campaign report's statistics of those episodes;
* ``check_policy`` passes the shipped policies and names each way a policy can break
  the protocol;
* the README's ten lines run; ``python -m testbed --help`` lists every command;
  importing ``testbed`` imports none of the layers above the world.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from examples.wall_follower import policy as wall_follower
from faults.schedule import FaultSchedule
from reports.stats.tables import completion_table
from testbed import check_policy, evaluate, evaluate_episodes, fault_schedule, paper_team
from testbed.api import PolicyCheckError
from testbed.campaign.load import campaign_from_data
from testbed.campaign.run import run_campaign
from testbed.campaign.store import Store
from testbed.evaluation import BASE_RUNTIME
from testbed.world.protocol import Decision

ROOT = Path(__file__).parents[1]
SCENARIO = paper_team(3, task_size=6, horizon=120)
CRASHES = {"kind": "crash_recover", "robots": {"fraction": 1.0}, "mtbf": 40.0, "mttr": 10.0}


def test_fault_schedule_from_keywords_and_from_toml_is_the_campaign_files() -> None:
    given = fault_schedule(
        crash_recover={"mtbf": 40.0, "mttr": 10.0},
        message_loss={"loss": {"kind": "bernoulli", "p": 0.3}},
    )
    toml = fault_schedule(
        """
        [[faults]]
        kind = "crash_recover"
        robots = { fraction = 1.0 }
        mtbf = 40.0
        mttr = 10.0

        [[faults]]
        kind = "message_loss"
        loss = { kind = "bernoulli", p = 0.3 }
        """
    )
    expected = FaultSchedule.model_validate(
        {"faults": [CRASHES, {"kind": "message_loss", "loss": {"kind": "bernoulli", "p": 0.3}}]}
    )
    assert given == toml == expected
    only_one = fault_schedule(sensor_noise={"std": 0.5, "robots": {"ids": [1]}})
    assert tuple(only_one.faults[0].robots.ids) == (1,)  # type: ignore[union-attr]
    for call, words in [
        (lambda: fault_schedule("x = 1"), r"only \[\[faults\]\] tables"),
        (lambda: fault_schedule("[[faults]"), "not TOML"),
        (lambda: fault_schedule(teleport={}), "teleport"),
        (lambda: fault_schedule(crash_recover={"mtbf": -1.0, "mttr": 1.0}), "mtbf"),
        (lambda: fault_schedule("", crash_stop={}), "not both"),
    ]:
        with pytest.raises(ValueError, match=words) as err:
            call()
        assert "\n" not in str(err.value)


def _campaign_episodes(tmp_path: Path, policy: dict[str, Any]) -> pd.DataFrame:
    data = {
        "name": "same",
        "seeds": [0, 1],
        "episodes": 4,
        "scenario": SCENARIO.model_dump(mode="json"),
        "runtime": dict(BASE_RUNTIME),
        "faults": [CRASHES],
        "policies": [policy],
    }
    run_campaign(campaign_from_data(data, ROOT / "x.toml"), tmp_path, executor="serial")
    with Store.open(tmp_path) as store:
        return store.episodes_frame()


COLUMNS = ["cell_seed", "episode_seed", "completed", "completion_time", "decisions", "team_return"]


@pytest.mark.parametrize(
    ("given", "table"),
    [
        ("greedy", {"name": "greedy", "kind": "greedy"}),
        (
            wall_follower,
            {"name": "wall", "kind": "import", "target": "examples.wall_follower:policy"},
        ),
    ],
    ids=["baseline", "callable"],
)
def test_evaluate_plays_the_campaigns_episodes(
    given: Any, table: dict[str, Any], tmp_path: Path
) -> None:
    crashes = fault_schedule(crash_recover={"mtbf": 40.0, "mttr": 10.0})
    mine = evaluate_episodes(given, SCENARIO, crashes, seeds=2, episodes=4)
    theirs = _campaign_episodes(tmp_path, table)
    key = ["cell_seed", "episode_seed"]
    left = mine[COLUMNS].sort_values(key).reset_index(drop=True)
    right = theirs[COLUMNS].sort_values(key).reset_index(drop=True)
    pd.testing.assert_frame_equal(left, right, check_dtype=False)
    assert mine["robot_downtime"].gt(0).any()  # the faults were in force


def test_evaluate_compares_policies_on_the_same_episodes_with_intervals() -> None:
    policies = {"wall": wall_follower, "greedy": "greedy", "random": "random"}
    episodes = evaluate_episodes(policies, SCENARIO, seeds=2, episodes=5)
    seeds = episodes.groupby("policy")["episode_seed"].apply(lambda s: sorted(s.tolist()))
    assert seeds["wall"] == seeds["greedy"] == seeds["random"]  # common random numbers
    table = evaluate(policies, SCENARIO, seeds=2, episodes=5)
    expected = completion_table(episodes, ["policy"]).set_index("policy")
    pd.testing.assert_frame_equal(table, expected)
    assert set(table.index) == set(policies)
    for name, row in table.iterrows():
        share = episodes.loc[episodes["policy"] == name, "completed"].mean()
        assert row["success"] == pytest.approx(share)
        assert row["success_low"] <= share <= row["success_high"]
    assert table.loc["greedy", "success"] > table.loc["random", "success"]


class Answers:
    """A policy for check_policy's failure cases: ``how`` says what it gets wrong."""

    def __init__(self, how: str) -> None:
        self.how = how

    def act(
        self, obs: np.ndarray, robot: np.ndarray, integrated: Any = None, rng: Any = None
    ) -> Any:
        n = len(obs)
        if self.how == "raises":
            raise RuntimeError("no weights loaded")
        if self.how == "tuple":
            return (0,) * n
        if self.how == "shape":
            return Decision(actions=np.zeros((n, 1), dtype=np.int64))
        if self.how == "mutates":
            obs[:] = 0.0
        if self.how == "global_rng":
            return Decision(actions=np.random.randint(0, 6, size=n))
        if self.how == "batch":
            return Decision(actions=np.full(n, n % 6, dtype=np.int64))
        if self.how == "talks_badly":
            return Decision(actions=np.zeros(n, dtype=np.int64), send=np.ones(1, dtype=bool))
        return Decision(actions=np.zeros(n, dtype=np.int64))


class Talker(Answers):
    communicates = True
    message_size = 4

    def integrate(self, messages: np.ndarray, ages: np.ndarray, receiver: np.ndarray) -> np.ndarray:
        return np.zeros((len(messages), 4), dtype=np.float32)


@pytest.mark.parametrize(
    ("policy", "words"),
    [
        (Answers("raises"), "act raised RuntimeError: no weights loaded"),
        (Answers("tuple"), "act returned tuple, not a Decision"),
        (Answers("shape"), r"actions of shape \(1, 1\) for 1 row\(s\)"),
        (Answers("mutates"), "act changed its observation in place"),
        (Answers("global_rng"), "the same generator seed gave other actions"),
        (Answers("batch"), "a row's action must not depend on the other rows"),
        (Talker("talks_badly"), r"Decision.send must be bool \[6\]"),
        (lambda obs: 9, "bad action 9 for robot 0"),
    ],
    ids=["raises", "tuple", "shape", "mutates", "global_rng", "batch", "talker", "callable"],
)
def test_check_policy_names_what_to_mend(policy: Any, words: str) -> None:
    with pytest.raises(PolicyCheckError, match=words) as err:
        check_policy(policy, SCENARIO)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("policy", [wall_follower, "greedy", "random", "zoo:dqn", "zoo:cedqn"])
def test_check_policy_passes_the_shipped_policies(policy: Any) -> None:
    checked = check_policy(policy, SCENARIO)
    assert "one episode in the asynchronous runtime" in checked


def test_the_readmes_ten_lines_run() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = next(b for b in re.findall(r"```python\n(.*?)```", readme, re.S) if "evaluate(" in b)
    assert len([line for line in block.splitlines() if line.strip()]) <= 10
    scope: dict[str, Any] = {}
    exec(compile(block, "README.md", "exec"), scope)
    table = scope["table"]
    assert set(table.index) == {"wall_follower", "greedy"} and "success_low" in table.columns


def test_python_m_testbed_lists_every_command_and_importing_testbed_stays_light() -> None:
    from testbed.cli.main import app

    names = {c.name or c.callback.__name__ for c in app.registered_commands}  # type: ignore[union-attr]
    names |= {g.name for g in app.registered_groups if g.name}
    out = subprocess.run(
        [sys.executable, "-m", "testbed", "--help"], capture_output=True, text=True, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr
    listed = set(re.findall(r"^[│ ]+(\w+)\s{2,}", out.stdout, re.M))
    assert names and names <= listed, (names, listed)
    imported = subprocess.run(  # set-up's bytecode warming imports every module
        [sys.executable, "-c", "import testbed.__main__"], capture_output=True, text=True, cwd=ROOT
    )
    assert imported.returncode == 0 and imported.stdout == "", imported.stdout[:200]
    loaded = subprocess.run(
        [sys.executable, "-c", "import testbed, sys; print(sorted(sys.modules))"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    ).stdout
    for heavy in ("testbed.api", "testbed.campaign", "torch", "pandas", "faults"):
        assert f"'{heavy}'" not in loaded


def test_a_runtime_table_is_merged_over_the_paper_runtime() -> None:
    """``runtime={...}`` adds to the paper campaign's runtime (as a fault file's
    [runtime] does); a whole RuntimeConfig replaces it."""
    from testbed.api import _runtime_table
    from testbed.runtime.config import RuntimeConfig

    merged = _runtime_table({"latency": 0.5})
    assert merged["latency"] == 0.5
    assert {k: v for k, v in merged.items() if k != "latency"} == {
        k: v for k, v in BASE_RUNTIME.items() if k != "latency"
    }
    assert _runtime_table(RuntimeConfig(latency=0.5)) == {"latency": 0.5}
