"""Checkpoints: safetensors weights plus JSON metadata, validated on load. Never pickle.

A checkpoint is two files next to each other: ``<stem>.safetensors`` (the
network tensors, which cannot execute code when read) and ``<stem>.json``:

    {"format": 1, "kind": "dqn" | "cedqn", "package_version": ...,
     "observation_layout": observation_layout(scenario),
     "memory_layout": memory_layout(config.memory, config.memory_horizon),
     "scenario": ...,
     "config": TrainConfig, "summary": learning-curve summary, "seed": ...,
     "weights_sha256": the SHA-256 of the weights file}

:func:`load` refuses weights whose checksum does not match (a flipped byte would
otherwise load and change results silently; checkpoints saved before checksums
load unchecked), then rebuilds the policy for the scenario it will be used with and
refuses (``ValueError``) when that scenario's observation layout or team size
differs from the one the weights were trained on, or when the stored
memory layout (the policy-side input block of ``policies.memory``) does not
match the stored config. Checkpoints from before a field existed load with the
value they were trained with: ``memory = "none"``, ``eval_epsilon = 0``,
``team_reward = 0``, ``message_model = "legacy"`` (messages aged 0 at the
next tick, before the shared communication model).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, TypeVar

import torch
from pydantic import BaseModel, ValidationError
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

import testbed
from policies import zoo
from policies.cedqn import CEDQNPolicy
from policies.config import TrainConfig
from policies.memory import memory_layout
from policies.train import KINDS, LearnedPolicy, make_policy
from testbed.errors import one_line
from testbed.observe import observation_layout
from testbed.presets import world_of
from testbed.scenario import Scenario

FORMAT = 1
M = TypeVar("M", bound=BaseModel)


def _paths(path: str | Path) -> tuple[Path, Path]:
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in {".safetensors", ".json"} else path
    return stem.with_suffix(".safetensors"), stem.with_suffix(".json")


def _tensors(policy: LearnedPolicy) -> dict[str, torch.Tensor]:
    tensors = {f"q.{k}": v.detach().clone() for k, v in policy.q.state_dict().items()}
    if isinstance(policy, CEDQNPolicy):
        tensors.update(
            {f"gate.{k}": v.detach().clone() for k, v in policy.gate.state_dict().items()}
        )
    return tensors


def save(
    path: str | Path,
    policy: LearnedPolicy,
    scenario: Scenario,
    config: TrainConfig,
    summary: dict[str, float] | None = None,
    seed: int | None = None,
) -> Path:
    """Write ``<stem>.safetensors`` and ``<stem>.json``; returns the weights path."""
    weights, meta_path = _paths(path)
    weights.parent.mkdir(parents=True, exist_ok=True)
    meta: dict[str, Any] = {
        "format": FORMAT,
        "kind": policy.name,
        "package_version": testbed.__version__,
        "observation_layout": observation_layout(scenario),
        "memory_layout": memory_layout(config.memory, config.memory_horizon),
        "n_robots": scenario.n_robots,
        "scenario": scenario.model_dump(mode="json"),
        "config": config.model_dump(mode="json"),
        "summary": summary or {},
        "seed": seed,
    }
    # each file written whole or not at all (a rename), the weights before the metadata
    # that vouches for them with their checksum
    staged = weights.with_suffix(".safetensors.tmp")
    save_file(_tensors(policy), str(staged), metadata={"kind": policy.name})
    meta["weights_sha256"] = _sha256(staged)
    staged.replace(weights)
    staged_meta = meta_path.with_suffix(".json.tmp")
    staged_meta.write_text(json.dumps(meta, indent=2, sort_keys=True), encoding="utf-8")
    staged_meta.replace(meta_path)
    return weights


def _validated(model: type[M], data: object, meta_path: Path, field: str) -> M:
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ValueError(f"{meta_path}: {field}.{one_line(err)}") from None


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The checkpoint's JSON metadata; ValueError in one line if it is not a checkpoint's."""
    _, meta_path = _paths(path)
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(
            f"{meta_path}: no such file (a checkpoint is .safetensors + .json)"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{meta_path}: not JSON ({err})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{meta_path}: not checkpoint metadata (a JSON object)")
    if meta.get("format") != FORMAT:
        raise ValueError(f"{meta_path}: unsupported checkpoint format {meta.get('format')!r}")
    missing = sorted({"kind", "scenario", "config", "observation_layout", "n_robots"} - set(meta))
    if missing:
        raise ValueError(f"{meta_path}: checkpoint metadata without {', '.join(missing)}")
    if meta["kind"] not in KINDS:
        raise ValueError(f"{meta_path}: kind must be one of {KINDS}, got {meta['kind']!r}")
    return meta


def load(path: str | Path, scenario: Scenario | None = None) -> LearnedPolicy:
    """Rebuild the policy; ``scenario`` (default: the stored one) must match the stored layout.

    ``path`` may name a zoo checkpoint (``zoo:dqn-team3``, or ``zoo:dqn`` for the member
    trained on ``scenario``'s paper team; ``policies.zoo``)."""
    expected_zoo_sha = None
    if zoo.is_zoo(path):
        entry = zoo.resolve(str(path), scenario)
        path, expected_zoo_sha = entry.path, entry.sha256
    weights, meta_path = _paths(path)
    meta = read_metadata(path)
    if expected_zoo_sha is not None and meta.get("weights_sha256") != expected_zoo_sha:
        raise ValueError(f"{meta_path}: not the checkpoint the zoo index lists (SHA-256 differs)")
    if not weights.is_file():
        raise ValueError(f"{weights}: no such file (a checkpoint is .safetensors + .json)")
    expected_sha = meta.get("weights_sha256")  # checkpoints before checksums have none
    if expected_sha is not None and _sha256(weights) != expected_sha:
        raise ValueError(
            f"{weights}: the weights do not match the checksum in {meta_path.name} "
            "(damaged or replaced file); restore the file or train the policy again"
        )
    stored = _validated(Scenario, meta["scenario"], meta_path, "scenario")
    scenario = scenario or stored
    trained_in, asked = world_of(stored), world_of(scenario)
    if trained_in != asked and None not in (trained_in, asked):
        raise ValueError(
            f"{meta_path}: trained in the {trained_in!r} scenario preset, asked to play in "
            f"{asked!r} (use --scenario {trained_in}, or a checkpoint trained in {asked!r})"
        )
    layout = observation_layout(scenario)
    if layout != meta["observation_layout"]:
        raise ValueError(
            f"{meta_path}: checkpoint observation layout does not match the scenario "
            f"(checkpoint: sight_radius={meta['observation_layout']['sight_radius']}, "
            f"grid_size={meta['observation_layout']['grid_size']}, "
            f"size={meta['observation_layout']['size']}; scenario: "
            f"sight_radius={layout['sight_radius']}, grid_size={layout['grid_size']}, "
            f"size={layout['size']})"
        )
    if scenario.n_robots != meta["n_robots"]:
        raise ValueError(
            f"{meta_path}: checkpoint was trained for {meta['n_robots']} robots, "
            f"the scenario has {scenario.n_robots}"
        )
    if meta["kind"] == "cedqn" and scenario.boxes_on_grid != stored.boxes_on_grid:
        raise ValueError(
            f"{meta_path}: CE-DQN message size depends on boxes.on_grid "
            f"({stored.boxes_on_grid} in the checkpoint, {scenario.boxes_on_grid} here)"
        )
    # fields a checkpoint predates take the value it was trained (and acts) with
    before = {
        "memory": "none",
        "eval_epsilon": 0.0,
        "team_reward": 0.0,
        "message_model": "legacy",
    }
    if not isinstance(meta["config"], dict):
        raise ValueError(f"{meta_path}: config: not a JSON object")
    config = _validated(TrainConfig, {**before, **meta["config"]}, meta_path, "config")
    stored_memory = meta.get("memory_layout", memory_layout("none", config.memory_horizon))
    if stored_memory != memory_layout(config.memory, config.memory_horizon):
        raise ValueError(
            f"{meta_path}: memory_layout {stored_memory} does not match the stored config "
            f"(memory={config.memory!r}, memory_horizon={config.memory_horizon})"
        )
    policy = make_policy(meta["kind"], scenario, config, torch.Generator().manual_seed(0))
    try:
        tensors = load_file(str(weights))
    except (OSError, SafetensorError) as err:
        raise ValueError(f"{weights}: not readable safetensors ({err})") from None
    expected = _tensors(policy)
    if set(tensors) != set(expected):
        raise ValueError(f"{weights}: tensors {sorted(tensors)} != expected {sorted(expected)}")
    for name, value in tensors.items():
        if value.shape != expected[name].shape:
            raise ValueError(
                f"{weights}: {name} has shape {tuple(value.shape)}, expected "
                f"{tuple(expected[name].shape)}"
            )
    policy.q.load_state_dict({k[2:]: v for k, v in tensors.items() if k.startswith("q.")})
    if isinstance(policy, CEDQNPolicy):
        policy.gate.load_state_dict({k[5:]: v for k, v in tensors.items() if k.startswith("gate.")})
    return policy
