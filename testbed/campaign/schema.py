"""Campaign files: the TOML schema of a sweep, validated (``load`` reads a file, ``sweep``
expands it into cells).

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
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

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
from testbed.campaign.keys import policy_key_fields, without_unset
from testbed.runtime.config import RuntimeConfig
from testbed.world.errors import one_line
from testbed.world.scenario import PAPER_TEAMS, Scenario

if TYPE_CHECKING:
    from testbed.campaign.envs import EnvSetting

PolicyKind = Literal[
    "random", "greedy", "sharing_greedy", "dqn", "dqn_shared", "cedqn", "import", "sb3"
]
Pairing = Literal["policy_and_faults", "policy", "none"]
LEARNED = ("dqn", "dqn_shared", "cedqn")
#: The policy kinds an ``[env]`` campaign plays.
ENV_KINDS = ("random", "import", "sb3")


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
        axes = {path for axis in sweep_axes(self.sweep) for path in axis[0]}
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


def sweep_axes(sweep: dict[str, Any]) -> list[list[dict[str, Any]]]:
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


def paper_team_counts(value: Any, where: str) -> tuple[int, int]:
    """(standard, disturbance) of a paper team preset, or a ValueError naming ``where``."""
    if value not in PAPER_TEAMS:
        raise ValueError(f"{where}: must be one of {sorted(PAPER_TEAMS)}, got {value!r}")
    return PAPER_TEAMS[value]


def box_only(policy: PolicySpec) -> str:
    """Why ``policy`` cannot play in an ``[env]`` campaign."""
    return (
        f"policies.{policy.name}: kind {policy.kind!r} plays the box world only; an [env] "
        f"campaign's policies are of kind {' or '.join(map(repr, ENV_KINDS))}"
    )
