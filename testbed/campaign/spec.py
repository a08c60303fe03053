"""Campaign files: a TOML description of a sweep, validated and expanded into cells.

A campaign is a base (scenario, runtime, faults), sweep axes over any of their
fields by dotted path, the policies, the seeds and the episodes per cell:

    name = "quick"
    seeds = [0, 1]
    episodes = 5
    [scenario]               # Scenario fields; preset = "scouts" starts from a named world
    task_size = 10
    [runtime]                # RuntimeConfig fields; [runtime.network] a NetworkConfig
    jitter = 0.1
    [[faults]]               # a FaultSchedule's faults
    kind = "crash_recover"
    robots = { count = 1 }
    mtbf = 100.0
    mttr = 10.0
    [sweep]
    team = [1, 4]                       # the paper's team presets
    "scenario.task_size" = [10, 20]
    "runtime.network.loss.p" = { start = 0.0, stop = 0.5, num = 3 }   # a range
    [[sweep.zip]]                       # axes that move together
    "scenario.task_size" = [20, 40]
    "scenario.horizon" = [400, 800]
    [[policies]]
    name = "dqn"
    kind = "dqn"        # random | greedy | sharing_greedy | dqn | dqn_shared | cedqn | import
    train = { total_steps = 20000 }     # TrainConfig fields; or checkpoint = "file.safetensors"
    train_on = { "scenario.task_size" = 10 }   # overrides for the training scenario
    [executor]
    kind = "process"                    # serial | process | dask
    workers = 2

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

A foreign env. A campaign may name a PettingZoo ``ParallelEnv`` instead of a
scenario (``[env]``: ``factory = "module:callable"``, ``kwargs``, ``noop``,
``between``, ``horizon`` in ticks, optional ``success = "module:callable"`` and
``n_agents``; ``testbed.campaign.envs``). ``[runtime]`` is then the agents'
clocks (no network), ``[[faults]]`` is checked against what a foreign env can
have, sweep axes and families may name ``env.`` paths (``env.kwargs.n_agents``,
``env.between``), and the policies are of kind ``random`` or ``import``. Its
cell keys hold the ``[env]`` table in place of the scenario, and the pairing
key of ``"policy_and_faults"`` the env itself (factory and kwargs) in place of
the world; a box-world campaign's keys are what they were.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    JsonValue,
    SerializerFunctionWrapHandler,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_serializer,
)

from faults.schedule import FaultSchedule
from policies.train.config import TrainConfig, default_config
from testbed.campaign.envs import (
    ENV_KINDS,
    EnvSetting,
    box_only,
    check_env_cell,
    check_env_code,
    check_env_faults,
    env_policy,
    env_setting,
    with_roots,
    world_of,
)
from testbed.campaign.imports import (
    import_policy,
    import_root,
    locate_target,
    sb3_class,
    sb3_options,
    sb3_policy,
)
from testbed.campaign.keys import policy_key_fields, without_unset
from testbed.runtime.config import RuntimeConfig
from testbed.world.errors import UnreadableFile, one_line, read_bounded
from testbed.world.presets import scenario_fields
from testbed.world.scenario import PAPER_TEAMS, Scenario

PolicyKind = Literal[
    "random", "greedy", "sharing_greedy", "dqn", "dqn_shared", "cedqn", "import", "sb3"
]
Pairing = Literal["policy_and_faults", "policy", "none"]
LEARNED = ("dqn", "dqn_shared", "cedqn")


class PolicySpec(BaseModel):
    """One policy of a campaign."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1, max_length=64)
    kind: PolicyKind
    checkpoint: str | None = None
    train: dict[str, Any] | None = None
    train_on: dict[str, Any] = Field(default_factory=dict)
    target: str | None = None  # for kind = "import": "package.module:attribute"
    # where an import target is looked up first: the folder its module was found in (the
    # campaign file's, else the working directory's; None when installed), filled in when
    # the file is loaded so a replay from elsewhere imports it again; never in a cell key
    import_root: str | None = None
    # kind = "import": TOML values the target (a class or factory) is built with, after the
    # scenario; kind = "sb3": kwargs only (algorithm). In the cell key only when given
    args: list[JsonValue] | None = None
    kwargs: dict[str, JsonValue] | None = None
    # kind = "sb3": the saved model (.zip), relative to the campaign file's folder or
    # absolute; made absolute when the file is loaded
    path: str | None = None
    # kind = "sb3": the SHA-256 of the model file, set when the file is loaded: the cell
    # key holds it instead of the path (a model is what it computes, not where it lies),
    # and a replay on another clone finds the model by it in the results folder
    model_sha256: str | None = None
    eval_epsilon: float | None = Field(None, ge=0.0, le=1.0)  # learned policies' acting epsilon
    # train CE-DQN's messages under the evaluation cell's own network (TrainConfig.network):
    # its loss rate and delay law, in periods of the cell's runtime period
    train_under_network: bool = False
    # CE-DQN's send decision when evaluated: its learned gate, or forced open ("always",
    # the every-step broadcaster of a cost-free channel) or shut ("never": Q without b)
    gate: Literal["learned", "always", "never"] = "learned"

    @field_validator("train_on")
    @classmethod
    def _scenario_paths(cls, value: dict[str, Any]) -> dict[str, Any]:
        for path in value:
            if not path.startswith("scenario.") and path != "team":
                raise ValueError(f"train_on: {path!r} must be 'team' or start with 'scenario.'")
        return value

    def model_post_init(self, context: Any) -> None:
        if self.kind in LEARNED and (self.checkpoint is None) == (self.train is None):
            raise ValueError(f"policies.{self.name}: give exactly one of checkpoint or train")
        if self.train_under_network and (self.kind != "cedqn" or self.train is None):
            raise ValueError(
                f"policies.{self.name}.train_under_network: only for kind 'cedqn' with train"
            )
        if self.kind not in ("dqn", "cedqn") and "warm_start" in (self.train or {}):
            raise ValueError(f"policies.{self.name}.train.warm_start: only for dqn and cedqn")
        if self.gate != "learned" and self.kind != "cedqn":
            raise ValueError(f"policies.{self.name}.gate: only for kind 'cedqn'")
        if self.kind == "import" and not self.target:
            raise ValueError(f"policies.{self.name}: kind 'import' needs target = 'module:attr'")
        if (self.kind == "sb3") != (self.path is not None):
            raise ValueError(f"policies.{self.name}: path = 'model.zip' is for kind 'sb3' only")
        if self.args is not None and self.kind != "import":
            raise ValueError(f"policies.{self.name}.args: only for kind 'import'")
        if self.kwargs is not None and self.kind not in ("import", "sb3"):
            raise ValueError(f"policies.{self.name}.kwargs: only for kinds 'import' and 'sb3'")

    @model_serializer(mode="wrap")
    def _without_unset(self, handler: SerializerFunctionWrapHandler) -> dict[str, object]:
        """Unset ``args``, ``kwargs``, ``path`` and ``model_sha256`` are left out, so a
        policy without them dumps as before they existed (``testbed.campaign.keys``)."""
        return without_unset(handler(self))

    def key_fields(self) -> dict[str, Any]:
        """The spec as JSON for cell keys (``testbed.campaign.keys``: what is left out)."""
        return policy_key_fields(self)


class RangeAxis(BaseModel):
    model_config = ConfigDict(extra="forbid")
    start: float
    stop: float
    num: int = Field(ge=1, le=10_000)

    def values(self) -> list[float]:
        return [float(v) for v in np.linspace(self.start, self.stop, self.num)]


class ExecutorSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    kind: Literal["serial", "process", "dask"] = "process"
    workers: int | None = Field(None, ge=1, le=1024)
    address: str | None = None  # dask scheduler address; None starts a local cluster
    # dask: seconds to wait for the scheduler to answer and for a first worker to join
    # before giving up (a cluster without workers would otherwise wait forever)
    worker_timeout: float = Field(60.0, gt=0.0, le=86_400.0)


class FactorArm(BaseModel):
    """One side of a factor: policy ``a`` against policy ``b`` on the rows whose swept
    values match ``where`` (e.g. ``{"runtime.lockstep" = true}``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    a: str
    b: str
    where: dict[str, Any] = Field(default_factory=dict)


class FactorSpec(BaseModel):
    """A factor of an ablation, for the report only (it changes no cell): its effect is
    how much the gap ``a - b`` moves from the ``base`` arm to the ``level`` arm, on the
    same episodes (reports.stats.ablation)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1, max_length=128)
    base: FactorArm
    level: FactorArm


class FamilySpec(BaseModel):
    """One fault family of a robustness campaign: a severity axis, varied from the sweep
    point's clean base one level at a time (``[[families]]``).

    The base point (every family at its clean level) is shared by all families; level
    ``k >= 1`` patches the base with the ``k``-th value of every path of ``set`` (the
    value replaces the base's) and of ``add`` (the value is added to the base's number:
    "two more disturbance robots, two fewer standard ones" whatever the team).
    ``severity`` places the levels on the family's own scale (``unit``) for the report;
    the base sits at ``base_severity``. Learned policies train on the base, never on a
    family's level: the families are what they are tested against."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1, max_length=64, pattern=r"^[a-z][a-z0-9_]*$")
    title: str = ""
    unit: str = ""
    severity: list[float] = Field(min_length=1)
    base_severity: float = 0.0
    # how the report names each level after the base (default: its severity)
    labels: list[str] = Field(default_factory=list)
    set: dict[str, list[Any]] = Field(default_factory=dict)
    add: dict[str, list[float]] = Field(default_factory=dict)

    def model_post_init(self, context: Any) -> None:
        where = f"families.{self.name}"
        if not self.set and not self.add:
            raise ValueError(f"{where}: give the paths a level changes in set or add")
        if self.name == BASE_FAMILY:
            raise ValueError(f"{where}: {BASE_FAMILY!r} names the clean base point")
        for table, paths in (("set", self.set), ("add", self.add)):
            for path, values in paths.items():
                if len(values) != len(self.severity):
                    raise ValueError(
                        f"{where}.{table}.{path}: {len(values)} values for "
                        f"{len(self.severity)} severity levels"
                    )
        if self.labels and len(self.labels) != len(self.severity):
            raise ValueError(
                f"{where}.labels: {len(self.labels)} labels for {len(self.severity)} levels"
            )
        if not math.isfinite(self.base_severity):
            raise ValueError(f"{where}.base_severity: must be a finite number")
        scale = [self.base_severity, *self.severity]
        if not all(math.isfinite(v) for v in self.severity) or any(
            b <= a for a, b in itertools.pairwise(scale)
        ):
            raise ValueError(
                f"{where}.severity: must be finite and strictly increase from above "
                f"base_severity ({self.base_severity}), got {self.severity}"
            )

    def levels(self) -> list[FamilyLevel]:
        """The family's levels after the base, mildest first."""
        return [
            FamilyLevel(
                self.name,
                k + 1,
                self.severity[k],
                {path: values[k] for path, values in self.set.items()},
                {path: values[k] for path, values in self.add.items()},
            )
            for k in range(len(self.severity))
        ]


BASE_FAMILY = "base"  # the family name of the clean base point in a campaign's params


@dataclass(frozen=True)
class FamilyLevel:
    """One level of a fault family: what it sets and adds on the base, and where it sits."""

    family: str
    level: int
    severity: float
    set: dict[str, Any]
    add: dict[str, float]

    def params(self) -> dict[str, Any]:
        return {"family": self.family, "level": self.level, "severity": self.severity}


class CampaignSpec(BaseModel):
    """A validated campaign file."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1, max_length=128)
    description: str = ""
    seeds: list[int] = Field(min_length=1)
    episodes: int = Field(1, ge=1, le=100_000)
    scenario: dict[str, Any] = Field(default_factory=dict)
    runtime: dict[str, Any] = Field(default_factory=dict)
    faults: list[dict[str, Any]] = Field(default_factory=list)
    sweep: dict[str, Any] = Field(default_factory=dict)
    # "product": every combination of the axes; "one_at_a_time": the base point (every
    # axis at its first value) plus each axis varied alone, the others at their first value
    sweep_mode: Literal["product", "one_at_a_time"] = "product"
    # which cells play the same episodes (common random numbers); see the module docstring
    pairing: Pairing = "policy_and_faults"
    policies: list[PolicySpec] = Field(min_length=1)
    executor: ExecutorSpec = ExecutorSpec()
    # ablation factors the report estimates (reports.stats.ablation); they change no cell
    factors: list[FactorSpec] = Field(default_factory=list)
    # fault families (FamilySpec): at every sweep point, its clean base and each family's
    # levels, one family at a time
    families: list[FamilySpec] = Field(default_factory=list)
    # a foreign PettingZoo env in place of the scenario (testbed.campaign.envs); its
    # fields are checked per sweep point, as the scenario's are
    env: dict[str, Any] | None = None

    @model_serializer(mode="wrap")
    def _without_env(self, handler: SerializerFunctionWrapHandler) -> dict[str, object]:
        """``env`` is left out when absent, so a box-world campaign dumps (into stores and
        campaign hashes) as before it existed; an ``[env]`` campaign's dump has no
        (empty) scenario, so it validates again."""
        dump: dict[str, object] = handler(self)
        if dump.get("env") is None:
            dump.pop("env", None)
        else:
            dump.pop("scenario", None)
        return dump

    @field_validator("seeds")
    @classmethod
    def _distinct_seeds(cls, value: list[int]) -> list[int]:
        if len(set(value)) != len(value) or any(not 0 <= s <= MAX_SEED for s in value):
            raise ValueError(f"seeds: must be distinct integers from 0 to {MAX_SEED} (2^63 - 1)")
        return value

    @field_validator("policies", "families")
    @classmethod
    def _distinct_names(
        cls, value: list[PolicySpec] | list[FamilySpec], info: ValidationInfo
    ) -> list[PolicySpec] | list[FamilySpec]:
        names = [item.name for item in value]
        if len(set(names)) != len(names):
            raise ValueError(f"{info.field_name}: names must be distinct, got {names}")
        return value

    def model_post_init(self, context: Any) -> None:
        if self.env is not None:
            if "scenario" in self.model_fields_set:
                raise ValueError(
                    "[env] and [scenario]: a campaign runs either a foreign env or the box "
                    "world; remove one"
                )
            for played in self.policies:
                if played.kind not in ENV_KINDS:
                    raise ValueError(box_only(played))
        if not self.factors:
            return
        names = {p.name for p in self.policies}
        axes = {path for axis in _axes(self.sweep) for path in axis[0]}
        for i, factor in enumerate(self.factors):
            for side in ("base", "level"):
                arm: FactorArm = getattr(factor, side)
                for policy in (arm.a, arm.b):
                    if policy not in names:
                        raise ValueError(f"factors.{i}.{side}: no policy named {policy!r}")
                for path in arm.where:
                    if path not in axes:
                        raise ValueError(f"factors.{i}.{side}.where: {path!r} is not a swept axis")


@dataclass(frozen=True)
class Cell:
    """One unit of work: a resolved setting, one policy, one seed, ``episodes`` episodes."""

    key: str
    pair_key: str  # cells with equal pair keys play the same episodes
    params: dict[str, Any]  # the swept values, by axis name, for reports
    scenario: Scenario
    runtime: RuntimeConfig
    faults: FaultSchedule
    policy: PolicySpec
    seed: int
    episodes: int
    # the setting the cell's policy trains on (before ``train_on``) when it is not the
    # cell's own: a fault family's level trains on its sweep point's clean base
    trains_on: tuple[Scenario, RuntimeConfig] | None = None
    # a foreign env's cell (``[env]``): its env; its ``scenario`` is then the default box
    # world, unused (never keyed, stored or played)
    env: EnvSetting | None = None

    def episode_seed(self, episode: int) -> int:
        """The 63-bit root seed of episode ``episode``: shared by every cell of the same
        pairing key, so those cells play the same episodes."""
        digest = hashlib.sha256(f"{self.pair_key}:{episode}".encode()).digest()
        return int.from_bytes(digest[:8], "big") >> 1


MAX_SEED = 2**63 - 1  # seeds are stored as SQLite's signed 64-bit integers
MAX_CELLS = 1_000_000


class CampaignError(ValueError):
    """A user error in a campaign file: reported in one line, exit code 2."""


def load_campaign(path: str | Path, import_targets: bool = True) -> CampaignSpec:
    """Read and validate a campaign TOML file; raise CampaignError with a one-line message.

    Everything is checked before anything is written: every cell is resolved, each
    checkpoint is loaded for every scenario it is evaluated in (format, checksum, layout,
    team size, kind), and each imported policy's module is imported and its attribute
    looked up. With ``import_targets = False`` (``campaign plan``, which runs nothing)
    imported modules are only located on the path, never executed.
    """
    path = Path(path)
    return campaign_from_data(read_toml(path, "campaign file"), path, import_targets)


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """The tables of the TOML file ``path`` (a ``what``), or a one-line CampaignError."""
    try:
        return tomllib.loads(read_bounded(path, what=what).decode("utf-8"))
    except FileNotFoundError:
        raise CampaignError(f"{path}: no such file") from None
    except UnreadableFile as err:
        raise CampaignError(str(err)) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise CampaignError(f"{path}: not valid TOML: {err}") from None
    except RecursionError:
        raise CampaignError(f"{path}: nested too deeply") from None


def campaign_from_data(
    data: dict[str, Any], path: Path, import_targets: bool = True
) -> CampaignSpec:
    """:func:`load_campaign` on a file's parsed tables (``path`` names it in errors and
    anchors relative checkpoint paths): for files that hold a campaign among other tables."""
    try:
        spec = _with_checkpoints_found(CampaignSpec.model_validate(data), path)
        _check_imports(spec, import_targets)
        # resolves every cell, so a bad value anywhere is reported now (one at a time: a
        # large campaign is never held whole)
        check_distinct(_check_checkpoints(iter_cells(spec), import_targets))
    except ValidationError as err:
        raise CampaignError(f"{path}: {one_line(err)}") from None
    except RecursionError:
        raise CampaignError(f"{path}: nested too deeply") from None
    except (ValueError, TypeError, KeyError) as err:
        raise CampaignError(f"{path}: {err}") from None
    return spec


def _check_checkpoints(cells: Iterable[Cell], execute: bool = True) -> list[str]:
    """Check each checkpoint once per scenario it will play (its files, checksum, layouts
    and tensor shapes, without building a network), so a damaged, foreign or mismatched
    checkpoint is refused before a store exists; with ``execute``, each ``kind = "sb3"``
    model is loaded for every scenario too (its spaces must be the scenario's). Returns
    the cells' keys (the cells themselves are not kept)."""
    from policies.checkpoint_files import check

    keys: list[str] = []
    seen: set[tuple[str, str]] = set()
    for cell in cells:
        keys.append(cell.key)
        if cell.env is not None:
            code = ("env", json.dumps([cell.env.model_dump(mode="json"), cell.policy.name]))
            if code not in seen:
                seen.add(code)
                check_env_code(cell.env, execute)
                if execute:  # built once per env and policy: its setting against its spaces
                    check_env_cell(cell)
            continue
        if cell.policy.path is not None and execute:  # kind "sb3": its spaces are the cell's
            model = (cell.policy.path, cell.scenario.model_dump_json())
            if model not in seen:
                seen.add(model)
                try:
                    sb3_policy(cell.policy.path, cell.scenario, cell.policy.kwargs)
                except ValueError as err:
                    raise ValueError(f"policies.{cell.policy.name}.path: {err}") from None
        checkpoint = cell.policy.checkpoint
        if checkpoint is None:
            continue
        key = (checkpoint, cell.scenario.model_dump_json())
        if key in seen:
            continue
        seen.add(key)
        try:
            found = check(checkpoint, cell.scenario).kind
        except ValueError as err:
            raise ValueError(f"policies.{cell.policy.name}.checkpoint: {err}") from None
        if found != cell.policy.kind:
            raise ValueError(
                f"policies.{cell.policy.name}.checkpoint: {checkpoint} holds a {found!r} "
                f"policy, the campaign names kind {cell.policy.kind!r}"
            )
    return keys


def _with_checkpoints_found(spec: CampaignSpec, file: Path) -> CampaignSpec:
    """Resolve checkpoint paths against the campaign file's folder; refuse missing ones and
    unknown zoo names. Import targets (and the env's factory and success predicate) are
    looked up in that folder first, their import roots set to where they were found."""
    from policies import zoo
    from policies.checkpoint_files import sha256

    policies = []
    for policy in spec.policies:
        if policy.checkpoint is not None and zoo.is_zoo(policy.checkpoint):
            # kept as the name: resolved per scenario when loaded, and portable in keys
            try:
                zoo.check_name(policy.checkpoint)
            except ValueError as err:
                raise ValueError(f"policies.{policy.name}.checkpoint: {err}") from None
        elif policy.checkpoint is not None:
            weights = Path(policy.checkpoint)
            if not weights.is_absolute():
                weights = file.parent / weights
            for needed in (weights, weights.with_suffix(".json")):
                if not needed.exists():
                    raise ValueError(f"policies.{policy.name}.checkpoint: no such file {needed}")
            policy = policy.model_copy(update={"checkpoint": str(weights)})
        if policy.kind == "import" and policy.import_root is None:
            found = import_root(policy.target or "", str(file.parent.resolve()))
            policy = policy.model_copy(update={"import_root": found})
        if policy.path is not None:
            model = Path(policy.path)
            model = (model if model.is_absolute() else file.parent / model).resolve()
            if not model.is_file():
                what = "not a regular file" if model.exists() else "no such file"
                raise ValueError(f"policies.{policy.name}.path: {what} {model}")
            located = {"path": str(model), "model_sha256": sha256(model)}
            policy = policy.model_copy(update=located)
        policies.append(policy)
    env = None if spec.env is None else with_roots(spec.env, str(file.parent.resolve()))
    return spec.model_copy(update={"policies": policies, "env": env})


def _check_imports(spec: CampaignSpec, execute: bool) -> None:
    """Check every ``kind = "import"`` target now, so a typo fails before anything runs:
    import it and build it with its arguments (``execute``), or only find its module on
    the path. A ``kind = "sb3"`` model is loaded (``execute``; the extra is needed either
    way); its spaces are checked against each cell's scenario with the checkpoints."""
    for policy in spec.policies:
        try:
            if spec.env is not None and policy.kind in ("import", "sb3") and execute:
                env_policy(policy)
            elif spec.env is not None and policy.kind == "sb3":
                sb3_options(policy.kwargs)
                sb3_class()
            elif policy.kind == "import" and execute:
                target = policy.target or ""
                import_policy(target, Scenario(), policy.import_root, policy.args, policy.kwargs)
            elif policy.kind == "import":
                locate_target(policy.target or "", policy.import_root)
            elif policy.kind == "sb3" and execute:
                sb3_policy(policy.path or "", None, policy.kwargs)
            elif policy.kind == "sb3":
                sb3_class()
        except (ValueError, TypeError) as err:
            raise ValueError(f"policies.{policy.name}.{err}") from None


def _axes(sweep: dict[str, Any]) -> list[list[dict[str, Any]]]:
    """Each axis as a list of assignments {path: value}; a zip group is one axis."""
    axes: list[list[dict[str, Any]]] = []
    for name, values in sweep.items():
        if name == "zip":
            groups = values if isinstance(values, list) else [values]
            for group in groups:
                columns = {k: _values(k, v) for k, v in group.items()}
                lengths = {len(v) for v in columns.values()}
                if len(lengths) != 1:
                    raise ValueError(f"sweep.zip: axes {list(columns)} must have equal lengths")
                n = lengths.pop()
                axes.append([{k: v[i] for k, v in columns.items()} for i in range(n)])
        else:
            axes.append([{name: v} for v in _values(name, values)])
    return axes


def _values(name: str, values: Any) -> list[Any]:
    if isinstance(values, dict):
        try:
            return list(RangeAxis.model_validate(values).values())
        except ValidationError as err:
            raise ValueError(f"sweep.{name}: {one_line(err)}") from None
    if not isinstance(values, list) or not values:
        raise ValueError(f"sweep.{name}: must be a non-empty list or a range table")
    return values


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


def cell_key(payload: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[
        :24
    ]


def pair_key(payload: dict[str, Any], pairing: Pairing) -> str:
    """The pairing key of a cell with this key payload (see the module docstring)."""
    if pairing == "none":
        return cell_key(payload)
    if pairing == "policy":
        return cell_key({k: v for k, v in payload.items() if k not in ("policy", "training")})
    if "env" in payload:  # a foreign env's cell: the env in place of the world
        return cell_key({"env": world_of(payload["env"]), "seed": payload["seed"]})
    world = dict(payload["scenario"])
    team = world.pop("team")
    world["n_robots"] = team["standard"] + team["disturbance"]
    return cell_key({"world": world, "seed": payload["seed"]})


def cell_count(spec: CampaignSpec) -> int:
    """How many cells ``spec`` has, counted without making them."""
    lengths = [len(axis) for axis in _axes(spec.sweep)]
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
    for combo in sweep_points(_axes(spec.sweep), spec.sweep_mode):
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
            training = _training_key(policy, train_scenario, train_runtime, seed)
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


def paper_team_counts(value: Any, where: str) -> tuple[int, int]:
    """(standard, disturbance) of a paper team preset, or a ValueError naming ``where``."""
    if value not in PAPER_TEAMS:
        raise ValueError(f"{where}: must be one of {sorted(PAPER_TEAMS)}, got {value!r}")
    return PAPER_TEAMS[value]


def training_scenario(cell: Cell) -> Scenario:
    """The scenario this cell's learned policy trains on: the cell's (or the clean base's
    of a fault family's level), with ``train_on``."""
    return _training_scenario(cell.policy, training_setting(cell)[0])


def training_setting(cell: Cell) -> tuple[Scenario, RuntimeConfig]:
    """The scenario and runtime this cell's policy trains on, before ``train_on``."""
    return cell.trains_on or (cell.scenario, cell.runtime)


def _training_scenario(policy: PolicySpec, scenario: Scenario) -> Scenario:
    overrides = {
        path.removeprefix("scenario."): value
        for path, value in policy.train_on.items()
        if path != "team"
    }
    if "team" in policy.train_on:
        where = f"policies.{policy.name}.train_on.team"
        standard, disturbance = paper_team_counts(policy.train_on["team"], where)
        overrides |= {"team.standard": standard, "team.disturbance": disturbance}
    return scenario.with_(**overrides) if overrides else scenario


def training_key(cell: Cell) -> str | None:
    """The cache key of the policy this cell trains, or None if it trains nothing."""
    return _training_key(cell.policy, *training_setting(cell), cell.seed)


def _training_key(
    policy: PolicySpec, scenario: Scenario, runtime: RuntimeConfig, seed: int
) -> str | None:
    if policy.kind not in LEARNED or policy.train is None:
        return None
    return policy_key(
        policy.kind, train_config(policy, runtime), _training_scenario(policy, scenario), seed
    )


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


def train_config(spec: PolicySpec, runtime: RuntimeConfig | None = None) -> TrainConfig:
    """The resolved training config of a learned policy (its ``train`` table and defaults,
    and with ``train_under_network`` the cell's network); a bad table is reported as a
    one-line error naming ``policies.<name>.train``."""
    fields = dict(spec.train or {})
    if spec.kind == "dqn_shared":
        fields["shared"] = True
    if spec.train_under_network:
        if runtime is None or runtime.network is None:
            raise ValueError(f"policies.{spec.name}.train_under_network: needs [runtime.network]")
        fields["network"] = runtime.network.model_dump(mode="json")
        fields["network_period"] = runtime.period
    try:
        return default_config(learner_kind(spec), fields)
    except ValidationError as err:
        raise ValueError(f"policies.{spec.name}.train.{one_line(err)}") from None


def learner_kind(spec: PolicySpec) -> str:
    return "dqn" if spec.kind == "dqn_shared" else spec.kind
