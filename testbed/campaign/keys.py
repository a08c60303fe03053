"""What the keys hold, and what may change without a new one: the rules that keep old cell
keys, training keys and stores valid, in one place.

A cell key (:func:`cell_key` of the cell's payload, ``testbed.campaign.sweep``), its
pairing key (:func:`pair_key`), a training key (:func:`policy_key`,
``testbed.campaign.training``) and a campaign's hash (:func:`spec_hash`) are hashes of JSON
dumps. A stored result is found again by its key, so a field added
after results were first stored must dump, at the value that reproduces the behaviour from
before it, exactly as nothing did: it is left out there, and adding it re-keys nothing.
Fields that say *where* something is rather than *what* it is are left out always.

Left out at their neutral value:

* a training config (``policies.train.config.TrainConfig``): the fields of
  ``policies.train.config.KEY_NEUTRAL`` (``profile``, ``total_episodes``, ``warm_start``,
  ``fault_training``, ``message_frame``);
* a campaign policy (``testbed.campaign.schema.PolicySpec``): those of
  :data:`POLICY_NEUTRAL` (``gate``), and ``args``, ``kwargs``, ``path`` and
  ``model_sha256`` when unset (the policy's serializer, so stores dump them likewise);
  ``warm_start = false`` inside ``train``, which spells out what an absent warm start
  meant before CE-DQN defaulted to one (the training key tells the two apart);
* an executor: ``worker_timeout`` at its default (:func:`spec_hash`);
* a foreign env's setting: the fields of :data:`ENV_NEUTRAL` (``noise_unit``);
* a network partition: ``every`` when unset (``faults.network.Partition``'s serializer,
  in the faults layer below this one).

Left out always:

* a policy's ``import_root`` and an env's factory and predicate roots: where a module was
  found, not what it is (a replay imports from them; a key never holds them);
* an SB3 model's ``path`` once its ``model_sha256`` is known: the model is what it holds;
* a campaign's ``factors``, which only the report reads.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from policies.train.config import TrainConfig, neutral_dump

if TYPE_CHECKING:
    from testbed.campaign.schema import CampaignSpec, Pairing, PolicySpec
    from testbed.world.scenario import Scenario

#: A campaign policy's fields left out of its key at these values.
POLICY_NEUTRAL: dict[str, Any] = {"gate": "learned"}
#: A policy's fields left out of its dump (store, hash, key) when unset.
POLICY_UNSET = ("args", "kwargs", "path", "model_sha256")
#: A foreign env setting's fields left out of its table (and so of keys) at these values.
ENV_NEUTRAL: dict[str, Any] = {"noise_unit": None}
#: The import root of each of a foreign env's own modules (``PolicySpec.import_root``'s
#: rule): set when the file is loaded, stored with the cell, never in a key or the hash.
ROOTS = {"factory": "factory_root", "success": "success_root"}


def without_unset(dump: dict[str, object]) -> dict[str, object]:
    """A policy's dump without the :data:`POLICY_UNSET` fields it leaves unset."""
    for name in POLICY_UNSET:
        if dump.get(name) is None:
            dump.pop(name, None)
    return dump


def policy_key_fields(policy: PolicySpec) -> dict[str, Any]:
    """``policy`` as its cell keys and the campaign hash see it (see the module docstring)."""
    dump = neutral_dump(policy, POLICY_NEUTRAL)
    dump.pop("import_root", None)
    if policy.model_sha256 is not None:
        dump.pop("path", None)
    if isinstance(dump.get("train"), dict) and dump["train"].get("warm_start") is False:
        dump["train"] = {k: v for k, v in dump["train"].items() if k != "warm_start"}
    return dump


def env_fields_left_out(values: dict[str, Any]) -> set[str]:
    """The fields of a foreign env's setting (``values``: its run settings) that its table
    leaves out: those at their :data:`ENV_NEUTRAL` value."""
    return {k for k, neutral in ENV_NEUTRAL.items() if k in values and values[k] == neutral}


def spec_hash(spec: CampaignSpec) -> str:
    """What makes two campaign files the same campaign: everything but the report-only
    ``factors``, each policy as its cell keys see it, the env without its import roots,
    and the executor without ``worker_timeout`` at its default."""
    dump = spec.model_dump(mode="json", exclude={"factors"})
    dump["policies"] = [policy.key_fields() for policy in spec.policies]
    if "env" in dump:
        dump["env"] = without_roots(dump["env"])
    timeout = type(spec.executor).model_fields["worker_timeout"].default
    dump["executor"] = neutral_dump(spec.executor, {"worker_timeout": timeout})
    return hashlib.sha256(json.dumps(dump, sort_keys=True).encode()).hexdigest()


def without_roots(table: Mapping[str, Any]) -> dict[str, Any]:
    """A foreign env's table without its import roots: what the campaign hash sees."""
    return {k: v for k, v in table.items() if k not in ROOTS.values()}


def env_world(table: Mapping[str, Any]) -> dict[str, Any]:
    """The part of a stored ``[env]`` table that decides which episodes are played: the
    env itself (factory and kwargs). The rest (no-op, ``between``, horizon, success) is
    how agents act and when an episode is cut, which, like the runtime, draws nothing:
    the pairing key of ``pairing = "policy_and_faults"``."""
    return {"factory": table["factory"], "kwargs": table["kwargs"]}


def cell_key(payload: dict[str, Any]) -> str:
    """The 24-hex-digit hash of a key payload (a cell's, a training's)."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[
        :24
    ]


def pair_key(payload: dict[str, Any], pairing: Pairing) -> str:
    """The pairing key of a cell with this key payload: which cells play the same
    episodes (``testbed.campaign.sweep``: common random numbers)."""
    if pairing == "none":
        return cell_key(payload)
    if pairing == "policy":
        return cell_key({k: v for k, v in payload.items() if k not in ("policy", "training")})
    if "env" in payload:  # a foreign env's cell: the env in place of the world
        return cell_key({"env": env_world(payload["env"]), "seed": payload["seed"]})
    world = dict(payload["scenario"])
    team = world.pop("team")
    world["n_robots"] = team["standard"] + team["disturbance"]
    return cell_key({"world": world, "seed": payload["seed"]})


def policy_key(kind: str, config: TrainConfig, scenario: Scenario, seed: int) -> str:
    """The cache key of the ``kind`` policy trained with ``config`` on ``scenario`` from
    ``seed``: the resolved config, library defaults included, so a changed default never
    reuses a policy trained under the old one and ``{}`` equals its spelled-out defaults."""
    payload = {
        "kind": kind,
        "config": config.key_fields(),
        "scenario": scenario.model_dump(mode="json"),
        "seed": seed,
    }
    return cell_key(payload)
