"""What a cell's learned policy trains on, with which resolved config, and under which
cache key (the training key: ``keys.policy_key`` of kind, config, scenario and seed)."""

from __future__ import annotations

from pydantic import ValidationError

from policies.train.config import TrainConfig, default_config
from testbed.campaign.keys import policy_key
from testbed.campaign.schema import LEARNED, Cell, PolicySpec, paper_team_counts
from testbed.runtime.config import RuntimeConfig
from testbed.world.errors import one_line
from testbed.world.scenario import Scenario


def training_scenario(cell: Cell) -> Scenario:
    """The scenario this cell's learned policy trains on: the cell's (or the clean base's
    of a fault family's level), with ``train_on``."""
    return policy_training_scenario(cell.policy, training_setting(cell)[0])


def training_setting(cell: Cell) -> tuple[Scenario, RuntimeConfig]:
    """The scenario and runtime this cell's policy trains on, before ``train_on``."""
    return cell.trains_on or (cell.scenario, cell.runtime)


def policy_training_scenario(policy: PolicySpec, scenario: Scenario) -> Scenario:
    """``scenario`` with ``policy``'s ``train_on`` overrides."""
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
    return policy_training_key(cell.policy, *training_setting(cell), cell.seed)


def policy_training_key(
    policy: PolicySpec, scenario: Scenario, runtime: RuntimeConfig, seed: int
) -> str | None:
    """The training key of ``policy`` trained in this setting from ``seed`` (None: it
    trains nothing)."""
    if policy.kind not in LEARNED or policy.train is None:
        return None
    config = train_config(policy, runtime)
    return policy_key(policy.kind, config, policy_training_scenario(policy, scenario), seed)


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
