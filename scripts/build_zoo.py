"""Train the policy zoo (policies/zoo) and write its index.

    .venv/bin/python scripts/build_zoo.py            # train what is missing or stale
    .venv/bin/python scripts/build_zoo.py dqn        # only the DQN family

Each family is one recipe, trained on each paper team (K = 20, horizon 400, seed 0):

* ``dqn``: DQN at CE-DQN's training budget, the paper campaign's ``dqn_long``: the
  200k-transition DQN, then 100k transitions on at lr 1e-4 (no messages);
* ``cedqn``: CE-DQN with the library defaults, the paper campaign's ``cedqn``: the same
  200k-transition DQN, then 100k transitions on with messages at lr 1e-4.

So the two families have the same first phase and the same budget (docs/zoo.md). An
entry whose checkpoint already holds its recipe's scenario, config and seed is kept, not
trained again. Each entry's ``regenerate`` is the ``testbed train`` command that trains
the same weights (tests/policies/test_zoo.py runs one).
"""

from __future__ import annotations

import json
import shlex
import sys
from typing import Any

from policies.checkpoint import save
from policies.config import TrainConfig, default_config
from policies.train import train
from policies.zoo import FOLDER
from testbed.scenario import Scenario, paper_team

TASK, HORIZON, SEED, TEAMS = 20, 400, 0, (1, 2, 3, 4)
SECOND_PHASE = {"steps": 100_000, "eps_start": 0.2, "lr": 1e-4}

# family -> (kind, training fields, summary)
RECIPES: dict[str, tuple[str, dict[str, Any], str]] = {
    "dqn": (
        "dqn",
        {"warm_start": SECOND_PHASE},
        "DQN at CE-DQN's budget: 200,000 transitions, then 100,000 on at lr 0.0001",
    ),
    "cedqn": (
        "cedqn",
        {},
        "CE-DQN with the library defaults: 200,000 transitions as DQN, then 100,000 on "
        "with messages at lr 0.0001",
    ),
}


def train_options(fields: dict[str, Any]) -> list[str]:
    """The ``testbed train`` options that give a recipe's fields (its warm start: the
    CLI's ``eps_start`` is WarmStart's default, which the slow regenerate test holds)."""
    warm = fields.get("warm_start")
    return ["--warm-steps", str(warm["steps"]), "--warm-lr", f"{warm['lr']:g}"] if warm else []


def _holds(name: str, scenario: Scenario, config: TrainConfig) -> bool:
    """Whether the zoo's ``name`` checkpoint was trained on this recipe."""
    meta_path = FOLDER / f"{name}.json"
    if not meta_path.exists() or not (FOLDER / f"{name}.safetensors").exists():
        return False
    meta = json.loads(meta_path.read_text())
    stored = TrainConfig.model_validate(meta["config"])
    return bool(
        meta.get("seed") == SEED
        and Scenario.model_validate(meta["scenario"]) == scenario
        and stored.key_fields() == config.key_fields()
    )


def build(families: list[str]) -> None:
    FOLDER.mkdir(exist_ok=True)
    for family in families:
        kind, fields, _ = RECIPES[family]
        for team in TEAMS:
            name = f"{family}-team{team}"
            scenario = paper_team(team, task_size=TASK, horizon=HORIZON)
            config = default_config(kind, fields)
            if _holds(name, scenario, config):
                print(f"{name}: up to date")
                continue
            print(f"{name}: training", flush=True)
            result = train(kind, scenario, config, SEED)
            save(FOLDER / name, result.policy, scenario, config, result.summary, SEED)
    write_index()


def write_index() -> None:
    lines = ["# The policy zoo's index (written by scripts/build_zoo.py; docs/zoo.md).", ""]
    for family, (kind, fields, summary) in sorted(RECIPES.items()):
        for team in TEAMS:
            name = f"{family}-team{team}"
            meta = json.loads((FOLDER / f"{name}.json").read_text())
            command = [
                "testbed", "train", "--kind", kind, "--team", str(team),
                "--task-size", str(TASK), "--horizon", str(HORIZON), "--seed", str(SEED),
                *train_options(fields), "--out", f"policies/zoo/{name}",
            ]  # fmt: skip
            lines += [
                "[[policies]]",
                f'name = "{name}"',
                f'family = "{family}"',
                f'kind = "{kind}"',
                f"team = {team}",
                f'sha256 = "{meta["weights_sha256"]}"',
                f'summary = "{summary}; paper team {team}, K = {TASK}, horizon {HORIZON}, '
                f'seed {SEED}"',
                f'regenerate = "{shlex.join(command)}"',
                "",
            ]
    (FOLDER / "index.toml").write_text("\n".join(lines))
    print(f"index: {FOLDER / 'index.toml'}")


if __name__ == "__main__":
    asked = sys.argv[1:] or sorted(RECIPES)
    unknown = [f for f in asked if f not in RECIPES]
    if unknown:
        raise SystemExit(f"unknown families {unknown}; the zoo's are {sorted(RECIPES)}")
    build(asked)
