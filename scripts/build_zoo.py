"""Train the policy zoo (policies/zoo) and write its index.

    .venv/bin/python scripts/build_zoo.py            # train what is missing or stale
    .venv/bin/python scripts/build_zoo.py dqn        # only the DQN family

Each family is one recipe per scenario preset, trained on each of the preset's teams
(seed 0). In the paper's world (K = 20, horizon 400, every paper team):

* ``dqn``: DQN at CE-DQN's training budget, the paper campaign's ``dqn_long``: the
  200k-transition DQN, then 100k transitions on at lr 1e-4 (no messages);
* ``cedqn``: CE-DQN with the library defaults, the paper campaign's ``cedqn``: the same
  200k-transition DQN, then 100k transitions on with messages at lr 1e-4.

So the two families have the same first phase and the same budget (docs/zoo.md). In the
``scouts`` world (its own K = 10 and horizon 300, teams 3 and 4), ``cedqn`` is the scouts
campaign's ``cedqn_async``: a 300k-transition DQN, then 150k on with messages read in
the receiver's frame and clocks out of phase at lr 1e-4 (``zoo:cedqn`` with
``--scenario scouts`` picks it). An
entry whose checkpoint already holds its recipe's scenario, config and seed is kept, not
trained again. Each entry's ``regenerate`` is the ``testbed train`` command that trains
the same weights (tests/policies/test_zoo.py runs one).
"""

from __future__ import annotations

import json
import shlex
import sys
from dataclasses import dataclass
from typing import Any

from policies.checkpoint import save
from policies.train.config import TrainConfig, default_config
from policies.train.loop import train
from policies.zoo import FOLDER
from testbed.world.presets import DEFAULT, PRESETS
from testbed.world.scenario import Scenario, paper_team

TASK, HORIZON, SEED, TEAMS = 20, 400, 0, (1, 2, 3, 4)
SECOND_PHASE = {"steps": 100_000, "eps_start": 0.2, "lr": 1e-4}


@dataclass(frozen=True)
class Recipe:
    family: str
    kind: str
    fields: dict[str, Any]
    summary: str
    preset: str = DEFAULT
    teams: tuple[int, ...] = TEAMS

    def name(self, team: int) -> str:
        world = "" if self.preset == DEFAULT else f"{self.preset}-"
        return f"{self.family}-{world}team{team}"

    def scenario(self, team: int) -> Scenario:
        if self.preset == DEFAULT:
            return paper_team(team, task_size=TASK, horizon=HORIZON)
        return PRESETS[self.preset].scenario(team)

    def where(self, team: int) -> str:
        s = self.scenario(team)
        world = "" if self.preset == DEFAULT else f"{self.preset} preset, "
        return f"{world}paper team {team}, K = {s.task_size}, horizon {s.horizon}, seed {SEED}"

    def options(self, team: int) -> list[str]:
        """The ``testbed train`` options that train this entry (a warm start's
        ``eps_start`` is WarmStart's default, which the slow regenerate test holds)."""
        out = ["--kind", self.kind, "--team", str(team)]
        if self.preset == DEFAULT:
            out += ["--task-size", str(TASK), "--horizon", str(HORIZON)]
        else:
            out = ["--scenario", self.preset, *out]
        out += ["--seed", str(SEED)]
        if "total_steps" in self.fields:
            out += ["--steps", str(self.fields["total_steps"])]
        warm = self.fields.get("warm_start")
        if warm:
            out += ["--warm-steps", str(warm["steps"]), "--warm-lr", f"{warm['lr']:g}"]
        for field in ("message_frame", "message_model"):
            if field in self.fields:
                out += [f"--{field.replace('_', '-')}", self.fields[field]]
        return out


RECIPES: tuple[Recipe, ...] = (
    Recipe(
        "cedqn",
        "cedqn",
        {},
        "CE-DQN with the library defaults: 200,000 transitions as DQN, then 100,000 on "
        "with messages at lr 0.0001",
    ),
    Recipe(
        "dqn",
        "dqn",
        {"warm_start": SECOND_PHASE},
        "DQN at CE-DQN's budget: 200,000 transitions, then 100,000 on at lr 0.0001",
    ),
    Recipe(
        "cedqn",
        "cedqn",
        {
            "total_steps": 300_000,
            "message_frame": "receiver",
            "message_model": "async",
            "warm_start": {"steps": 150_000, "eps_start": 0.2, "lr": 1e-4},
        },
        "CE-DQN as the scouts campaign trains cedqn_async: 300,000 transitions as DQN, then "
        "150,000 on with messages read in the receiver's frame, clocks out of phase, at "
        "lr 0.0001",
        preset="scouts",
        teams=(3, 4),
    ),
)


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
    for recipe in (r for r in RECIPES if r.family in families):
        kind = recipe.kind
        for team in recipe.teams:
            name = recipe.name(team)
            scenario = recipe.scenario(team)
            config = default_config(kind, recipe.fields)
            if _holds(name, scenario, config):
                print(f"{name}: up to date")
                continue
            print(f"{name}: training", flush=True)
            result = train(kind, scenario, config, SEED)
            save(FOLDER / name, result.policy, scenario, config, result.summary, SEED)
    write_index()


def write_index() -> None:
    lines = ["# The policy zoo's index (written by scripts/build_zoo.py; docs/zoo.md).", ""]
    for recipe in RECIPES:
        for team in recipe.teams:
            name = recipe.name(team)
            if not (FOLDER / f"{name}.json").exists():
                continue  # not built yet (a family built on its own)
            meta = json.loads((FOLDER / f"{name}.json").read_text())
            command = ["testbed", "train", *recipe.options(team), "--out", f"policies/zoo/{name}"]
            lines += [
                "[[policies]]",
                f'name = "{name}"',
                f'family = "{recipe.family}"',
                f'kind = "{recipe.kind}"',
                f"team = {team}",
                *([f'preset = "{recipe.preset}"'] if recipe.preset != DEFAULT else []),
                f'sha256 = "{meta["weights_sha256"]}"',
                f'summary = "{recipe.summary}; {recipe.where(team)}"',
                f'regenerate = "{shlex.join(command)}"',
                "",
            ]
    (FOLDER / "index.toml").write_text("\n".join(lines))
    print(f"index: {FOLDER / 'index.toml'}")


if __name__ == "__main__":
    known = sorted({r.family for r in RECIPES})
    asked = sys.argv[1:] or known
    unknown = [f for f in asked if f not in known]
    if unknown:
        raise SystemExit(f"unknown families {unknown}; the zoo's are {known}")
    build(asked)
