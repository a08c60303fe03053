"""Checkpoints: safetensors weights plus JSON metadata, validated on load. Never pickle.

A checkpoint is two files next to each other: ``<stem>.safetensors`` (the
network tensors, which cannot execute code when read) and ``<stem>.json``:

    {"format": 1, "kind": "dqn" | "cedqn", "package_version": ...,
     "observation_layout": observation_layout(scenario),
     "memory_layout": memory_layout(config.memory, config.memory_horizon),
     "scenario": ...,
     "config": TrainConfig, "summary": learning-curve summary, "seed": ...,
     "weights_sha256": the SHA-256 of the weights file,
     "metadata_sha256": the SHA-256 of all the above but the version and the summary}

:func:`load` first passes every check of ``policies.checkpoint_files.check`` (no
torch there, so a campaign's plan runs them too): it refuses weights whose checksum
does not match (a flipped byte would otherwise load and change results silently;
checkpoints saved before checksums load unchecked), metadata whose checksum does not
match (a configuration edited by hand, which the weights' checksum cannot see), a
scenario whose observation layout or team size differs from the one the weights were
trained on, a stored
memory layout (the policy-side input block of ``policies.memory``) that does not
match the stored config, and weights whose tensors are not the ones the config
builds. Checkpoints from before a field existed load with the value they were
trained with: ``memory = "none"``, ``eval_epsilon = 0``, ``team_reward = 0``,
``message_model = "legacy"`` (messages aged 0 at the next tick, before the shared
communication model). Then it rebuilds the policy and loads the weights.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

import testbed
from policies.cedqn import CEDQNPolicy
from policies.checkpoint_files import FORMAT, check, metadata_sha256, paths, sha256
from policies.memory_layout import memory_layout
from policies.train.config import TrainConfig
from policies.train.loop import LearnedPolicy, make_policy
from testbed.world.observation_layout import observation_layout
from testbed.world.scenario import Scenario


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
    weights, meta_path = paths(path)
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
    meta["weights_sha256"] = sha256(staged)
    meta["metadata_sha256"] = metadata_sha256(meta)
    staged.replace(weights)
    staged_meta = meta_path.with_suffix(".json.tmp")
    staged_meta.write_text(json.dumps(meta, indent=2, sort_keys=True), encoding="utf-8")
    staged_meta.replace(meta_path)
    return weights


def load(path: str | Path, scenario: Scenario | None = None) -> LearnedPolicy:
    """Rebuild the policy; ``scenario`` (default: the stored one) must match the stored layout.

    ``path`` may name a zoo checkpoint (``zoo:dqn-team3``, or ``zoo:dqn`` for the member
    trained on ``scenario``'s paper team; ``policies.zoo``)."""
    checked = check(path, scenario)
    generator = torch.Generator().manual_seed(0)
    policy = make_policy(checked.kind, checked.scenario, checked.config, generator)
    try:
        tensors = load_file(str(checked.weights))
    except (OSError, SafetensorError) as err:
        raise ValueError(f"{checked.weights}: not readable safetensors ({err})") from None
    broken = sorted(name for name, value in tensors.items() if not bool(value.isfinite().all()))
    if broken:
        raise ValueError(f"{checked.weights}: {', '.join(broken)} hold NaN or infinite weights")
    policy.q.load_state_dict({k[2:]: v for k, v in tensors.items() if k.startswith("q.")})
    if isinstance(policy, CEDQNPolicy):
        policy.gate.load_state_dict({k[5:]: v for k, v in tensors.items() if k.startswith("gate.")})
    return policy
