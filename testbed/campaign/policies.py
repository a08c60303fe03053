"""Turning a campaign's policy spec into a policy object: baselines, checkpoints, training, imports.

Learned policies named with ``train = {...}`` are trained once per training
key (``testbed.campaign.training.training_key``: kind, resolved training config
with its library defaults, training scenario, seed) and cached under the
campaign folder by that key, so every cell that needs the same policy loads
the same checkpoint, and a policy trained under other defaults is never
reused.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from policies.base import Policy, RandomPolicy
from policies.train.config import TrainConfig
from policies.train.curves import curve_file, read_curve, write_curve
from testbed.campaign.imports import import_policy, sb3_policy
from testbed.campaign.keys import policy_key
from testbed.campaign.schema import CampaignError, Cell, PolicySpec
from testbed.campaign.store import Store
from testbed.campaign.training import learner_kind, train_config, training_key, training_scenario
from testbed.world.scenario import Scenario

if TYPE_CHECKING:
    from policies.train.loop import TrainResult


def _policy_files(key: str, folder: Path) -> tuple[Path, Path, Path]:
    """Where a trained policy lives: checkpoint, its JSON metadata, its learning curve."""
    return folder / f"{key}.safetensors", folder / f"{key}.json", curve_file(folder, key)


def _training_row(cell: Cell, key: str, folder: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """The store's ``training`` row of this cell's trained policy. Paths are stored
    relative to the campaign folder (``folder``'s parent), so a copied or moved folder
    reads its own files, never the original's."""
    checkpoint, meta, curve = (p.relative_to(folder.parent) for p in _policy_files(key, folder))
    # the weights' checksum, as the checkpoint's JSON vouches for it, kept in the store too
    sha = json.loads((folder.parent / meta).read_text(encoding="utf-8")).get("weights_sha256")
    summary = {**summary, "weights_sha256": sha}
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


def check_stored_checksum(row: dict[str, Any], folder: Path) -> None:
    """Refuse a checkpoint whose JSON no longer vouches for the weights the store recorded
    (both files replaced): the store's results were computed with other weights."""
    stored = json.loads(row["summary"]).get("weights_sha256")
    meta = (folder / row["checkpoint"]).with_suffix(".json")
    if stored is None or not meta.exists():
        return  # stored before checksums were kept in the store
    current = json.loads(meta.read_text(encoding="utf-8")).get("weights_sha256")
    if current != stored:
        raise CampaignError(
            f"{meta}: its weights are not the ones this campaign's results were computed "
            "with (checksum differs from the store's); restore the file or use a new --out"
        )


def train_policy(cell: Cell, folder: Path, progress: bool = False) -> dict[str, Any]:
    """Train this cell's policy and save checkpoint + learning curve; returns the store row."""
    from policies.checkpoint import save
    from policies.train.loop import train
    from testbed.world.perf import limit_threads

    limit_threads(1)
    key = training_key(cell)
    assert key is not None
    folder.mkdir(parents=True, exist_ok=True)
    scenario = training_scenario(cell)
    config = train_config(cell.policy, cell.runtime)
    result = train(
        learner_kind(cell.policy),
        scenario,
        config,
        cell.seed,
        progress=progress,
        first_phase=_stored_dqn_phase(config, scenario, cell.seed, folder),
    )
    checkpoint, _, curve = _policy_files(key, folder)
    save(checkpoint, result.policy, scenario, result.config, result.summary, cell.seed)
    write_curve(result.curve, curve)
    return _training_row(cell, key, folder, result.summary)


def _stored_dqn_phase(
    config: TrainConfig, scenario: Scenario, seed: int, folder: Path
) -> TrainResult | None:
    """A warm start's DQN phase when ``folder`` already holds it (the campaign's own
    ``dqn``, or a copied one): the same DQN, loaded instead of trained again."""
    from policies.checkpoint import load
    from policies.train.loop import TrainResult

    for key in _dqn_phase_keys(config, scenario, seed):
        files = _policy_files(key, folder)
        if all(f.exists() for f in files):
            summary = json.loads(files[1].read_text(encoding="utf-8")).get("summary", {})
            policy = load(files[0], scenario)
            curve = read_curve(files[2])
            wall = float(summary.get("wall_time_s", 0.0))
            first = config.dqn_phase()
            return TrainResult(policy, "dqn", scenario, first, seed, curve, wall, summary)
    return None


def _dqn_phase_keys(config: TrainConfig, scenario: Scenario, seed: int) -> list[str]:
    """The keys a warm start's DQN phase is stored under (the campaign's ``dqn`` or
    ``dqn_shared`` of that seed), or none without a warm start."""
    if config.warm_start is None:
        return []
    first = config.dqn_phase()
    kinds = ("dqn_shared", "dqn") if first.shared else ("dqn",)
    return [policy_key(kind, first, scenario, seed) for kind in kinds]


def dqn_phase_keys(cell: Cell) -> list[str]:
    """The training keys of the DQN phase this cell's policy warm-starts from: a campaign
    trains that policy first, so the warm start loads it instead of training it again."""
    config = train_config(cell.policy, cell.runtime)
    return _dqn_phase_keys(config, training_scenario(cell), cell.seed)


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
    summary = json.loads(files[1].read_text(encoding="utf-8")).get("summary", {})
    return _training_row(cell, key, folder, summary)


def build_policy(spec: PolicySpec, scenario: Scenario, checkpoint: str | None) -> Policy:
    """A fresh policy object for one episode of ``scenario``."""
    if spec.kind == "random":
        return RandomPolicy()
    if spec.kind == "greedy":
        from policies.baselines import GreedyPolicy

        return GreedyPolicy(scenario)
    if spec.kind == "sharing_greedy":
        from policies.sharing import SharingGreedyPolicy

        return SharingGreedyPolicy(scenario)
    if spec.kind == "import":
        return import_policy(spec.target or "", scenario, spec.import_root, spec.args, spec.kwargs)
    if spec.kind == "sb3":
        return sb3_policy(spec.path or "", scenario, spec.kwargs)
    from policies.cedqn import CEDQNPolicy
    from policies.checkpoint import load

    path = checkpoint or spec.checkpoint
    if path is None:
        raise ValueError(f"policies.{spec.name}: no checkpoint to load")
    policy = load(path, scenario)
    if spec.eval_epsilon is not None:
        policy.epsilon = spec.eval_epsilon
    if isinstance(policy, CEDQNPolicy) and spec.gate != "learned":
        # send when sigmoid(C(s)) > threshold: 0 opens it always, 1 never
        policy.threshold = 0.0 if spec.gate == "always" else 1.0
    return policy


def lighten_curves(store: Store) -> int:
    """Rewrite the store's plain-CSV learning curves (``<key>.curve.csv``, as campaigns
    wrote them before) in the light form (``policies.train.curves``), pointing the
    training rows at them; returns the curves rewritten. The light file is written
    before its row moves and the old one removed after, so a crash loses nothing."""
    from policies.train.curves import CURVE_SUFFIX, LEGACY_SUFFIX

    rewritten = 0
    for row in store.training_frame().to_dict("records"):
        old = store.folder / str(row["curve"])
        if not str(row["curve"]).endswith(LEGACY_SUFFIX) or not old.is_file():
            continue
        new = old.with_name(old.name.removesuffix(LEGACY_SUFFIX) + CURVE_SUFFIX)
        write_curve(read_curve(old), new)
        where = new.relative_to(store.folder) if new.is_relative_to(store.folder) else new
        store.write_training({**row, "curve": str(where)})
        old.unlink()
        rewritten += 1
    return rewritten
