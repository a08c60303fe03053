"""A campaign's cells: every point of its sweep (and each fault family's level) resolved
into a setting, and one cell per setting, policy and seed.

Each cell (one point of the sweep, one policy, one seed) has a stable key: the
hash of its resolved config and seed, and, for a policy trained by the
campaign, of its training key (the resolved training config with every
library default), so a changed default makes new cells instead of passing
off results of the old policy as the new one's.

Common random numbers. Episode ``e`` of a cell runs from a root seed derived
from the cell's *pairing key* and ``e`` (:meth:`Cell.episode_seed`); the
runtime splits that root into named streams (world, each robot's clock and
policy, network, faults). The campaign's ``pairing`` decides what the pairing
key leaves out, so which cells play the same episodes:

* ``"policy_and_faults"`` (default): the key is (seed, the world-shaping
  scenario): the scenario with its team reduced to the number of robots.
  Every policy, every runtime and network setting, every fault schedule and
  every team composition of the same size play the same episodes: the same
  layout, box queue, robot phases and clock jitter, and the same fault
  draws, so crash instants coincide for equal fault parameters.
* ``"policy"``: the key is the whole setting without the policy: policies
  are paired, fault levels and teams are not.
* ``"none"``: the key is the cell key itself: nothing is paired.

Pairing never changes what one run means (each run's randomness has the
same distribution); it only makes comparisons within a campaign paired.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterable, Iterator
from typing import Any

from pydantic import ValidationError

from faults.schedule import FaultSchedule
from testbed.campaign.envs import EnvSetting, check_env_faults, env_setting
from testbed.campaign.keys import cell_key, pair_key
from testbed.campaign.schema import (
    BASE_FAMILY,
    MAX_CELLS,
    CampaignSpec,
    Cell,
    paper_team_counts,
    sweep_axes,
)
from testbed.campaign.training import policy_training_key
from testbed.runtime.config import RuntimeConfig
from testbed.world.errors import one_line
from testbed.world.presets import scenario_fields
from testbed.world.scenario import Scenario


def _set_path(tree: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    node = tree
    for key in keys[:-1]:
        child = node.get(key)
        if child is None:
            child = node[key] = {}
        if not isinstance(child, dict):
            raise ValueError(f"sweep: {path!r}: {key!r} is not a table")
        node = child
    node[keys[-1]] = value


def check_setting(scenario: Scenario, runtime: RuntimeConfig, faults: FaultSchedule) -> None:
    """ValueError naming the field unless every robot the faults and partitions name is in
    the team and every network fault has a network to act on."""
    if runtime.network is not None:
        runtime.network.check_robots(scenario.n_robots)
    faults.check_robots(scenario.n_robots)
    for fault in faults.faults:
        if fault.kind in ("message_loss", "message_delay") and runtime.network is None:
            raise ValueError(f"faults.{fault.kind}: needs [runtime.network]")


World = Scenario | EnvSetting  # what a cell plays: the box world's scenario, or a foreign env
Setting = tuple[World, RuntimeConfig, FaultSchedule]


def resolve(
    spec: CampaignSpec, assignment: dict[str, Any], add: dict[str, float] | None = None
) -> tuple[Scenario, RuntimeConfig, FaultSchedule]:
    """The scenario, runtime config and faults of one point of the sweep: the base with
    every path of ``assignment`` set, then every path of ``add`` incremented."""
    tree = _tree(spec, assignment, add)
    try:
        scenario = Scenario.model_validate(tree["scenario"])
    except ValidationError as err:
        raise ValueError(f"scenario.{one_line(err)}") from None
    runtime, faults = _runtime_and_faults(tree)
    check_setting(scenario, runtime, faults)
    return scenario, runtime, faults


def resolve_setting(
    spec: CampaignSpec, assignment: dict[str, Any], add: dict[str, float] | None = None
) -> Setting:
    """:func:`resolve`, or for an ``[env]`` campaign its env setting (``env_setting``: the
    clocks are the runtime), runtime and faults (checked: ``check_env_faults``)."""
    if spec.env is None:
        return resolve(spec, assignment, add)
    tree = _tree(spec, assignment, add)
    runtime, faults = _runtime_and_faults(tree)
    setting = env_setting(tree["env"], runtime)
    check_env_faults(setting, faults)
    return setting, runtime, faults


def _tree(
    spec: CampaignSpec, assignment: dict[str, Any], add: dict[str, float] | None
) -> dict[str, Any]:
    """The base tables (a copy) with every path of ``assignment`` set, then every path of
    ``add`` incremented: ``scenario``, or ``env`` for an ``[env]`` campaign."""
    world = "scenario" if spec.env is None else "env"
    tree: dict[str, Any] = {
        "runtime": json.loads(json.dumps(spec.runtime)),
        "faults": {"faults": json.loads(json.dumps(spec.faults))},
    }
    if spec.env is None:
        tree["scenario"] = scenario_fields(json.loads(json.dumps(spec.scenario)))
    else:
        tree["env"] = json.loads(json.dumps(spec.env))
    for path, value in assignment.items():
        if path == "team" and spec.env is None:
            standard, disturbance = paper_team_counts(value, "sweep.team")
            team = tree["scenario"].setdefault("team", {})
            team["standard"], team["disturbance"] = standard, disturbance
            continue
        root = path.split(".", 1)[0]
        if root not in (world, "runtime", "faults") or "." not in path:
            team = "'team' or " if spec.env is None else ""
            raise ValueError(
                f"sweep: {path!r} must be {team}a dotted path under {world}., runtime. or faults."
            )
        if root == "faults":
            _set_fault_path(tree["faults"]["faults"], path, value)
        else:
            _set_path(tree, path, value)
    for path, delta in (add or {}).items():
        _add_path(tree, path, delta)
    return tree


def _runtime_and_faults(tree: dict[str, Any]) -> tuple[RuntimeConfig, FaultSchedule]:
    try:
        runtime = RuntimeConfig.model_validate(tree["runtime"])
    except ValidationError as err:
        raise ValueError(f"runtime.{one_line(err)}") from None
    try:
        faults = FaultSchedule.model_validate(tree["faults"])
    except ValidationError as err:
        raise ValueError(f"{one_line(err)}") from None
    return runtime, faults


def _add_path(tree: dict[str, Any], path: str, delta: float) -> None:
    """Add ``delta`` to the number the base holds at ``path`` (a fault path: the index-th
    base fault's field)."""
    keys = path.split(".")
    node: Any = tree
    if keys[0] == "faults" and len(keys) >= 3 and keys[1].isdigit():
        faults = tree["faults"]["faults"]
        if int(keys[1]) >= len(faults):
            raise ValueError(f"add: {path!r}: there are only {len(faults)} base faults")
        node, keys = faults[int(keys[1])], keys[2:]
    for key in keys[:-1]:
        node = node.get(key) if isinstance(node, dict) else None
    value = node.get(keys[-1]) if isinstance(node, dict) else None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"add: {path!r}: the base holds no number there to add to")
    whole = isinstance(value, int) and float(delta).is_integer()
    node[keys[-1]] = value + int(delta) if whole else value + delta


def _set_fault_path(faults: list[dict[str, Any]], path: str, value: Any) -> None:
    """``faults.<index>.<field...>``: the index-th fault of the base schedule."""
    parts = path.split(".")
    if len(parts) < 3 or not parts[1].isdigit():
        raise ValueError(f"sweep: {path!r}: fault paths look like 'faults.0.p'")
    index = int(parts[1])
    if index >= len(faults):
        raise ValueError(f"sweep: {path!r}: there are only {len(faults)} base faults")
    _set_path(faults[index], ".".join(parts[2:]), value)


def sweep_points(axes: list[list[dict[str, Any]]], mode: str) -> list[tuple[dict[str, Any], ...]]:
    """The sweep's points, each a tuple of one assignment per axis."""
    if not axes:
        return [()]
    if mode == "product":
        return list(itertools.product(*axes))
    base = tuple(axis[0] for axis in axes)
    points = [base]
    for k, axis in enumerate(axes):
        for value in axis[1:]:
            points.append((*base[:k], value, *base[k + 1 :]))
    return points


def cell_count(spec: CampaignSpec) -> int:
    """How many cells ``spec`` has, counted without making them."""
    lengths = [len(axis) for axis in sweep_axes(spec.sweep)]
    product = spec.sweep_mode == "product"
    points = math.prod(lengths) if product else 1 + sum(n - 1 for n in lengths)
    levels = 1 + sum(len(f.severity) for f in spec.families)
    return points * levels * len(spec.policies) * len(spec.seeds)


def expand(spec: CampaignSpec) -> list[Cell]:
    """Every cell of the campaign, in a stable order (sweep point, family level, policy,
    seed)."""
    cells = list(iter_cells(spec))
    check_distinct(c.key for c in cells)
    return cells


def iter_cells(spec: CampaignSpec) -> Iterator[Cell]:
    """:func:`expand`'s cells one setting at a time, without holding them: for callers
    that pass over a large campaign (the runner), with :func:`check_distinct` on the keys.
    """
    count = cell_count(spec)
    if count > MAX_CELLS:
        raise ValueError(
            f"sweep: {count:,} cells (sweep points x policies x seeds), more than the "
            f"{MAX_CELLS:,} one campaign may hold; split it into several campaign files"
        )
    for combo in sweep_points(sweep_axes(spec.sweep), spec.sweep_mode):
        assignment: dict[str, Any] = {}
        for part in combo:
            assignment.update(part)
        base = resolve_setting(spec, assignment)
        if not spec.families:
            yield from _cells_at(spec, assignment, base)
            continue
        yield from _cells_at(spec, {**assignment, "family": BASE_FAMILY, "level": 0}, base)
        for family in spec.families:
            for level in family.levels():
                try:
                    setting = resolve_setting(spec, {**assignment, **level.set}, level.add)
                except ValueError as err:
                    raise ValueError(f"families.{family.name}.level {level.level}: {err}") from None
                params = {**assignment, **level.params()}
                world, runtime, _ = base
                trains_on = (world, runtime) if isinstance(world, Scenario) else None
                yield from _cells_at(spec, params, setting, trains_on=trains_on)


def check_distinct(keys: Iterable[str]) -> list[str]:
    """The cell keys as a list, refusing a campaign two of whose cells are the same."""
    found = list(keys)
    if len(set(found)) != len(found):
        raise ValueError(
            "sweep: two sweep points resolve to the same setting; remove the duplicate"
        )
    return found


def _cells_at(
    spec: CampaignSpec,
    params: dict[str, Any],
    setting: Setting,
    trains_on: tuple[Scenario, RuntimeConfig] | None = None,
) -> list[Cell]:
    """The cells of one setting: every policy, every seed."""
    world, runtime, faults = setting
    env = world if isinstance(world, EnvSetting) else None
    scenario = world if isinstance(world, Scenario) else _UNUSED_SCENARIO
    played = {"env": env.table()} if env else {"scenario": scenario.model_dump(mode="json")}
    cells = []
    for policy in spec.policies:
        for seed in spec.seeds:
            payload = {
                **played,
                "runtime": runtime.model_dump(mode="json"),
                "faults": faults.model_dump(mode="json"),
                "policy": policy.key_fields(),
                "seed": seed,
                "episodes": spec.episodes,
            }
            if "family" in params:  # one setting may be two families' levels (a team's
                # disturbance level is another team's base): each is a cell of its own
                payload["family"] = [params["family"], params["level"]]
            train_scenario, train_runtime = trains_on or (scenario, runtime)
            training = policy_training_key(policy, train_scenario, train_runtime, seed)
            if training is not None:
                payload["training"] = training
            cells.append(
                Cell(
                    cell_key(payload),
                    pair_key(payload, spec.pairing),
                    params,
                    scenario,
                    runtime,
                    faults,
                    policy,
                    seed,
                    spec.episodes,
                    trains_on,
                    env,
                )
            )
    return cells


_UNUSED_SCENARIO = Scenario()  # an env cell's scenario (``Cell.env``): never played
