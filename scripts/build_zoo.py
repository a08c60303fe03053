"""Fill policies/zoo from a campaign folder's trained policies.

    .venv/bin/python scripts/build_zoo.py docs/results/paper

Copies, for each paper team, the seed-0 DQN and CE-DQN trained with the library's
defaults on the paper scenario (K = 20, horizon 400) into ``policies/zoo/<family>-team<k>``
and writes ``policies/zoo/index.toml``. Each entry's ``regenerate`` command trains the
same checkpoint again with ``testbed train`` (same scenario, config and seed).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from policies.config import TrainConfig, default_config
from policies.zoo import FOLDER
from testbed.scenario import Scenario, paper_team

TASK, HORIZON, SEED = 20, 400, 0
LABEL = {"dqn": "DQN", "cedqn": "CE-DQN"}


def main(source: Path) -> None:
    chosen: dict[tuple[str, int], Path] = {}
    for meta_path in sorted((source / "policies").glob("*.json")):
        meta = json.loads(meta_path.read_text())
        if meta.get("seed") != SEED or meta["kind"] not in ("dqn", "cedqn"):
            continue
        scenario = Scenario.model_validate(meta["scenario"])
        config = TrainConfig.model_validate(meta["config"])
        if config != default_config(meta["kind"]):
            continue
        for team in range(1, 5):
            if scenario == paper_team(team, task_size=TASK, horizon=HORIZON):
                chosen[(meta["kind"], team)] = meta_path
    missing = [(k, t) for k in ("dqn", "cedqn") for t in range(1, 5) if (k, t) not in chosen]
    if missing:
        raise SystemExit(f"{source}: no default seed-{SEED} policy for {missing}")
    FOLDER.mkdir(exist_ok=True)
    lines = [
        "# The policy zoo's index (written by scripts/build_zoo.py; docs/zoo.md).",
        "",
    ]
    for (kind, team), meta_path in sorted(chosen.items()):
        name = f"{kind}-team{team}"
        shutil.copy(meta_path.with_suffix(".safetensors"), FOLDER / f"{name}.safetensors")
        shutil.copy(meta_path, FOLDER / f"{name}.json")
        meta = json.loads(meta_path.read_text())
        steps = meta["config"]["total_steps"]
        warm = meta["config"].get("warm_start")
        how = f"{steps:,} transitions"
        if warm:
            how += f", then {warm['steps']:,} on with messages at lr {warm['lr']:g}"
            cost = meta["config"].get("message_cost")
            how += f", message cost {cost:g}" if cost is not None else ""
        lines += [
            "[[policies]]",
            f'name = "{name}"',
            f'family = "{kind}"',
            f'kind = "{kind}"',
            f"team = {team}",
            f'sha256 = "{meta["weights_sha256"]}"',
            f'summary = "{LABEL[kind]} with the library defaults, paper team {team}, '
            f'K = {TASK}, horizon {HORIZON}, seed {SEED}: {how}"',
            f'regenerate = "testbed train --kind {kind} --team {team} --task-size {TASK} '
            f'--horizon {HORIZON} --seed {SEED} --out policies/zoo/{name}"',
            "",
        ]
    (FOLDER / "index.toml").write_text("\n".join(lines))
    print(f"{len(chosen)} policies into {FOLDER}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
