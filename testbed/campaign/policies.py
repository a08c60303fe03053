"""Turning a campaign's policy spec into a policy object: baselines, checkpoints, training, imports.

Learned policies named with ``train = {...}`` are trained once per (kind,
resolved training config with its library defaults, training scenario, seed)
and cached under the campaign folder by the hash of that payload, so every
cell that needs the same policy loads the same checkpoint, and a policy
trained under other defaults is never reused.
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from pathlib import Path
from typing import Any

from policies.base import Policy, RandomPolicy
from testbed.campaign.spec import LEARNED, Cell, PolicySpec, cell_key, training_scenario
from testbed.scenario import Scenario


def training_key(cell: Cell) -> str | None:
    """The cache key of the policy this cell trains, or None if it trains nothing."""
    if cell.policy.kind not in LEARNED or cell.policy.train is None:
        return None
    payload = {
        "kind": cell.policy.kind,
        # the resolved config, library defaults included: a changed default never reuses
        # a policy trained under the old one, and `{}` equals its spelled-out defaults
        "config": train_config(cell.policy).model_dump(mode="json"),
        "scenario": training_scenario(cell).model_dump(mode="json"),
        "seed": cell.seed,
    }
    return cell_key(payload)


def train_config(spec: PolicySpec) -> Any:
    from policies.config import TrainConfig

    fields = dict(spec.train or {})
    if spec.kind == "dqn_shared":
        fields["shared"] = True
    return TrainConfig.model_validate(fields)


def learner_kind(spec: PolicySpec) -> str:
    return "dqn" if spec.kind == "dqn_shared" else spec.kind


def _policy_files(key: str, folder: Path) -> tuple[Path, Path, Path]:
    """Where a trained policy lives: checkpoint, its JSON metadata, its learning curve."""
    return folder / f"{key}.safetensors", folder / f"{key}.json", folder / f"{key}.curve.csv"


def _training_row(cell: Cell, key: str, folder: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """The store's ``training`` row of this cell's trained policy. Paths are stored
    relative to the campaign folder (``folder``'s parent), so a copied or moved folder
    reads its own files, never the original's."""
    checkpoint, _, curve = (p.relative_to(folder.parent) for p in _policy_files(key, folder))
    return {
        "key": key,
        "policy": cell.policy.name,
        "kind": cell.policy.kind,
        "seed": cell.seed,
        "scenario": json.dumps(training_scenario(cell).model_dump(mode="json")),
        "checkpoint": str(checkpoint),
        "curve": str(curve),
        "summary": json.dumps(summary),
    }


def train_policy(cell: Cell, folder: Path, progress: bool = False) -> dict[str, Any]:
    """Train this cell's policy and save checkpoint + learning curve; returns the store row."""
    from policies.checkpoint import save
    from policies.train import train
    from testbed.perf import limit_threads

    limit_threads(1)
    key = training_key(cell)
    assert key is not None
    folder.mkdir(parents=True, exist_ok=True)
    scenario = training_scenario(cell)
    result = train(
        learner_kind(cell.policy), scenario, train_config(cell.policy), cell.seed, progress=progress
    )
    checkpoint, _, curve = _policy_files(key, folder)
    save(checkpoint, result.policy, scenario, result.config, result.summary, cell.seed)
    result.curve.to_csv(curve, index=False)
    return _training_row(cell, key, folder, result.summary)


def trained_on_disk(cell: Cell, folder: Path) -> dict[str, Any] | None:
    """The store row of a policy already trained into ``folder`` (its files are named by
    its key), or None. Lets a run that died after training resume without retraining,
    and lets campaigns share trained policies by copying the files."""
    key = training_key(cell)
    if key is None:
        return None
    files = _policy_files(key, folder)
    if not all(f.exists() for f in files):
        return None
    summary = json.loads(files[1].read_text()).get("summary", {})
    return _training_row(cell, key, folder, summary)


def build_policy(spec: PolicySpec, scenario: Scenario, checkpoint: str | None) -> Policy:
    """A fresh policy object for one episode of ``scenario``."""
    if spec.kind == "random":
        return RandomPolicy()
    if spec.kind == "greedy":
        from policies.baselines import GreedyPolicy

        return GreedyPolicy(scenario)
    if spec.kind == "import":
        return import_policy(spec.target or "", scenario)
    from policies.checkpoint import load

    path = checkpoint or spec.checkpoint
    if path is None:
        raise ValueError(f"policies.{spec.name}: no checkpoint to load")
    policy = load(path, scenario)
    if spec.eval_epsilon is not None:
        policy.epsilon = spec.eval_epsilon
    return policy


def import_policy(target: str, scenario: Scenario) -> Policy:
    """``module:attr``: a Policy object, a factory ``f(scenario)``, or a callable obs -> action."""
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise ValueError(f"target: {target!r} must look like 'package.module:attribute'")
    if os.getcwd() not in sys.path:  # console scripts do not put the working directory on the path
        sys.path.insert(0, os.getcwd())
    try:
        obj = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"target: cannot import {target!r}: {err}") from None
    from policies.base import wrap_callable

    return wrap_callable(obj, scenario)
