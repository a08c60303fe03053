"""`testbed evaluate`: one policy on one paper team, under an optional fault file.

An evaluation is a campaign of one policy and one setting (``seeds`` x ``episodes``)
run by the campaign runner, so its episodes are the very ones a campaign with the same
settings plays (common random numbers), and its folder is a campaign folder that
``testbed report`` reads and a rerun resumes.

The setting is the paper campaign's runtime (clock jitter 0.05, messages delayed 0.1)
with the fault file's ``[runtime]`` tables merged over it and its ``[[faults]]`` added:
a break search's ``minimal.toml`` or ``worst.toml`` is such a file.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from policies import zoo
from policies.checkpoint_files import read_metadata
from reports.stats.tables import completion_table, pretty
from testbed.campaign.load import campaign_from_data, read_toml
from testbed.campaign.run import episode_runtime
from testbed.campaign.schema import CampaignError, CampaignSpec, Cell
from testbed.campaign.sweep import expand
from testbed.runtime.record import plain_json
from testbed.world.presets import DEFAULT as DEFAULT_PRESET
from testbed.world.presets import merge_tables

BASELINES = ("greedy", "sharing_greedy", "random")
# the paper campaign's runtime: the base every fault file is merged over
BASE_RUNTIME: dict[str, Any] = {
    "jitter": 0.05,
    "network": {"delay": {"kind": "constant", "mean": 0.1}},
}
FAULT_FILE_TABLES = ("runtime", "faults")
RECORD_FORMATS = (".csv", ".json", ".parquet")


def policy_table(policy: str, kind: str | None = None) -> dict[str, Any]:
    """The campaign ``[[policies]]`` table of ``policy``: a baseline name, ``zoo:<name>``,
    a checkpoint file, or an import target ``module:attr``. The kind of a zoo name or a
    checkpoint is read from it; ``kind`` must agree when given."""
    if policy in BASELINES:
        found, table = policy, {"kind": policy}
    elif zoo.is_zoo(policy):
        try:
            zoo.check_name(policy)
        except ValueError as err:
            raise CampaignError(f"policy: {err}") from None
        name = policy.removeprefix(zoo.PREFIX)
        members = [e for e in zoo.entries().values() if name in (e.name, e.family)]
        found, table = members[0].kind, {"checkpoint": policy}
    elif Path(policy).suffix in (".safetensors", ".json") or Path(policy).exists():
        try:
            found = str(read_metadata(policy)["kind"])
        except ValueError as err:
            raise CampaignError(f"policy: {err}") from None
        table = {"checkpoint": str(Path(policy).resolve())}
    elif re.fullmatch(r"[\w.]+:[\w.]+", policy):
        found, table = "import", {"target": policy}
    else:
        raise CampaignError(
            f"policy: {policy!r} is none of greedy, random, zoo:<name>, a checkpoint file "
            "(.safetensors) or an import target module:attr"
        )
    if kind is not None and kind != found:
        raise CampaignError(f"--kind: {policy} is a {found} policy, not {kind}")
    return {"name": policy_name(policy), "kind": found, **table}


def policy_name(policy: str) -> str:
    """A short name for tables: the zoo name, the checkpoint's stem, the import's attribute."""
    if zoo.is_zoo(policy):
        return policy.removeprefix(zoo.PREFIX)
    if ":" in policy and not Path(policy).exists():
        return policy.rsplit(":", 1)[1]
    return Path(policy).stem if Path(policy).suffix else policy


def fault_tables(path: Path | None) -> dict[str, Any]:
    """The setting of a fault file: ``runtime`` (over ``BASE_RUNTIME``) and ``faults``."""
    data = read_toml(path, "fault file") if path is not None else {}
    unknown = sorted(set(data) - set(FAULT_FILE_TABLES))
    if unknown:
        raise CampaignError(
            f"{path}: {', '.join(unknown)}: a fault file holds only [runtime] "
            "(with [runtime.network]) and [[faults]] tables"
        )
    runtime = data.get("runtime", {})
    if not isinstance(runtime, Mapping):
        raise CampaignError(f"{path}: runtime: a table, not {type(runtime).__name__}")
    return {"runtime": merge_tables(BASE_RUNTIME, runtime), "faults": data.get("faults", [])}


def evaluation_spec(
    policy: dict[str, Any],
    team: int,
    task_size: int,
    horizon: int,
    faults: Path | None,
    episodes: int,
    seeds: int,
    executor: str = "process",
    workers: int | None = None,
    preset: str = DEFAULT_PRESET,
) -> CampaignSpec:
    """The one-policy campaign of an evaluation (a CampaignError on any bad value)."""
    world = "" if preset == DEFAULT_PRESET else f" of the {preset} world"
    scenario: dict[str, Any] = {"task_size": task_size, "horizon": horizon}
    if preset != DEFAULT_PRESET:
        scenario = {"preset": preset, **scenario}
    data: dict[str, Any] = {
        "name": "evaluate",
        "description": f"{policy['name']} on team {team}{world}, K = {task_size}"
        + (f", faults from {faults}" if faults else ", no faults"),
        "seeds": list(range(seeds)),
        "episodes": episodes,
        "scenario": scenario,
        "sweep": {"team": [team]},
        **fault_tables(faults),
        "policies": [policy],
        "executor": {"kind": executor, "workers": workers},
    }
    anchor = faults if faults is not None else Path.cwd() / "evaluate.toml"
    return campaign_from_data(data, anchor)


def summary(episodes: pd.DataFrame) -> pd.DataFrame:
    """Success, completion time (restricted mean, KM median, mean of completed) with 95 %
    intervals, censored runs counted as censored."""
    return pretty(completion_table(episodes, ["policy"]))


def write_records(episodes: pd.DataFrame, path: Path) -> None:
    """Every episode's record, as CSV, JSON (records) or Parquet (needs pyarrow)."""
    if path.suffix == ".csv":
        episodes.to_csv(path, index=False)
    elif path.suffix == ".json":
        path.write_text(episodes.to_json(orient="records", indent=1), encoding="utf-8")
    else:
        episodes.to_parquet(path, index=False)


def write_traces(spec: CampaignSpec, folder: Path) -> int:
    """Replay every episode with its event trace into ``folder`` (one JSON file each: the
    episode's seeds, its record and its events); returns how many were written. The
    records equal the stored ones: the same seeds replay the same episode."""
    folder.mkdir(parents=True, exist_ok=True)
    written = 0
    for cell in expand(spec):
        for episode in range(cell.episodes):
            _write_trace(cell, episode, folder)
            written += 1
    return written


def _write_trace(cell: Cell, episode: int, folder: Path) -> None:
    runtime = episode_runtime(cell, cell.policy.checkpoint, episode, trace=True)
    record = runtime.run()
    assert runtime.trace is not None
    payload = {
        "policy": cell.policy.name,
        "policy_seed": cell.seed,
        "episode": episode,
        "episode_seed": cell.episode_seed(episode),
        "record": record.as_row(),
        "events": runtime.trace.events,
    }
    name = f"{cell.policy.name}-seed{cell.seed}-episode{episode}.json"
    (folder / name).write_text(json.dumps(payload, default=plain_json), encoding="utf-8")
