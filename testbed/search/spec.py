"""A break file: one policy in one setting (campaign syntax) and a ``[break]`` table.

The campaign part is read by the campaign reader, so scenario, runtime, base faults,
policy (by kind, checkpoint, ``train = {}`` or import) and executor mean what they mean in
a campaign, with one policy and no sweep. ``seeds`` are the policy's seeds (each a trained
policy, for learned kinds) and ``episodes`` the paired episodes per seed on which every
schedule of the search and of shrinking is played. The final check plays
``check_episodes`` further episodes per seed, which the search never saw.

The campaign may name a foreign env (``[env]``) in place of the scenario: its schedules
are then played through the foreign runner, as a campaign's env cells are, over the
families such an env has (outages, sensor dropout and noise, actuator slip; the message
families and ``byzantine`` are refused in one line), on the same paired episodes.

``[break]`` holds the search (objective, threshold, evaluations, sampler, seed, batch) and
``[break.budget]`` the space (:class:`testbed.search.space.Budget`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from testbed.campaign.load import campaign_from_data, read_toml
from testbed.campaign.schema import CampaignError, CampaignSpec, Cell
from testbed.campaign.sweep import expand
from testbed.search.space import FAULT_KINDS, Budget, Space
from testbed.world.errors import one_line

Objective = Literal["success", "completion"]
# the families a foreign env's search may hold (``testbed.foreign.faults.SUPPORTED``)
ENV_FAMILIES = ("outage", "sensor_dropout", "sensor_noise", "actuator_slip")
Sampler = Literal["tpe", "random"]


class BreakSettings(BaseModel):
    """How the search runs.

    ``objective``: ``success`` maximises the drop in success (points of probability,
    0..1) from the fault-free run on the same episodes; ``completion`` maximises the rise
    in restricted-mean completion time (a censored episode counts as its horizon).
    A schedule *breaks* the policy when the lower end of the paired 95 % interval of that
    degradation is above ``threshold``. ``evaluations`` schedules are tried, ``batch`` at a
    time (asked together, played in parallel); the first ``startup`` are random.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    objective: Objective = "success"
    threshold: float = Field(0.0, ge=0.0)
    evaluations: int = Field(60, ge=1, le=100_000)
    sampler: Sampler = "tpe"
    seed: int = Field(0, ge=0, le=2**63 - 1)
    batch: int = Field(4, ge=1, le=256)
    startup: int = Field(10, ge=1, le=100_000)
    check_episodes: int = Field(100, ge=2, le=100_000)
    shrink_evaluations: int = Field(300, ge=0, le=100_000)  # a cap; shrinking stops there
    budget: Budget


class BreakSpec(BaseModel):
    """A validated break file: the campaign part and the search settings."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    campaign: CampaignSpec
    settings: BreakSettings

    def cells(self) -> list[Cell]:
        """The setting's cell per seed (its faults are the base faults)."""
        return expand(self.campaign)

    def who(self) -> str:
        """What the search's schedules fault: robots of the box world, or a foreign env's
        agents."""
        return "robot" if self.campaign.env is None else "agent"

    def team_size(self) -> int:
        """The robots (a foreign env's agents) fault events may hit: the scenario's team,
        or the env's ``n_agents``, else the agents of the env built once."""
        cell = self.cells()[0]
        if cell.env is None:
            return cell.scenario.n_robots
        if cell.env.n_agents is not None:
            return cell.env.n_agents
        from testbed.campaign.envs import env_runner

        runner = env_runner(cell.env, cell.policy)
        try:
            return len(runner.agents)
        finally:
            runner.close()

    def horizon(self) -> float:
        """An episode's length in time units (a foreign env's: its horizon in ticks)."""
        cell = self.cells()[0]
        if cell.env is not None:
            return float(cell.env.run.horizon)
        return cell.runtime.horizon or cell.scenario.horizon * cell.runtime.period

    def space(self) -> Space:
        cell = self.cells()[0]
        if cell.env is not None:  # a foreign env carries no messages (testbed.foreign)
            for family, _ in self.settings.budget.families():
                if family not in ENV_FAMILIES:
                    raise ValueError(
                        f"budget.{family}: a foreign env has no messages (not yet); an env's "
                        f"search holds {', '.join(ENV_FAMILIES)}"
                    )
        network = cell.runtime.network is not None
        return self.settings.budget.resolve(self.team_size(), self.horizon(), network)

    def digest(self) -> str:
        """What makes two break files the same search (stored, checked on resume): the
        campaign and the search settings, without the fields added since searches were
        first stored when they hold their defaults (no ``families``, a policy's
        ``import_root`` unset), so adding such a field changes no search's digest."""
        return self._digest(spelled_out=False)

    def digests(self) -> tuple[str, ...]:
        """The digests a store of this search may hold: :meth:`digest`, and the one searches
        stored while the campaign's later fields (``families``, a policy's ``import_root``)
        were hashed at their defaults."""
        return self.digest(), self._digest(spelled_out=True)

    def _digest(self, spelled_out: bool) -> str:
        dump = {
            "campaign": self.campaign.model_dump(mode="json"),
            "break": self.settings.model_dump(mode="json"),
        }
        if not spelled_out:
            if not dump["campaign"].get("families"):
                dump["campaign"].pop("families", None)
            for policy in dump["campaign"]["policies"]:
                if policy.get("import_root") is None:
                    policy.pop("import_root", None)
        dump["campaign"].pop("executor", None)  # where it runs changes no result
        dump["break"].pop("evaluations", None)  # more evaluations extend a search
        # what happens after the search (shrinking, the fresh check) changes no trial, and
        # evaluations are stored by schedule and episodes: a new threshold re-shrinks the
        # stored search's worst schedule without playing the search again
        for after in ("threshold", "shrink_evaluations", "check_episodes"):
            dump["break"].pop(after, None)
        return hashlib.sha256(json.dumps(dump, sort_keys=True).encode()).hexdigest()


def load_break(path: str | Path, **overrides: Any) -> BreakSpec:
    """Read and validate a break file; ``overrides`` replace ``[break]`` fields (the CLI's
    options). Raises CampaignError with one line naming the file and field."""
    path = Path(path)
    data = read_toml(path, "break file")
    table = data.pop("break", None)
    if not isinstance(table, dict):
        raise CampaignError(f"{path}: no [break] table (the search settings and budget)")
    data.setdefault("name", path.stem)
    if data.get("sweep"):
        raise CampaignError(f"{path}: sweep: a break file searches one setting; remove [sweep]")
    policies = data.get("policies")
    if "policy" in data:
        if policies is not None:
            raise CampaignError(f"{path}: give [policy] or [[policies]], not both")
        policy = data.pop("policy")
        if isinstance(policy, dict):
            policy.setdefault("name", str(policy.get("kind", "policy")))
        data["policies"] = [policy]
    elif not isinstance(policies, list) or len(policies) != 1:
        raise CampaignError(f"{path}: policy: a break file holds exactly one [policy]")
    campaign = campaign_from_data(data, path)
    try:
        settings = BreakSettings.model_validate({**table, **overrides})
    except ValidationError as err:
        raise CampaignError(f"{path}: break.{one_line(err)}") from None
    spec = BreakSpec(campaign=campaign, settings=settings)
    try:
        spec.space()
    except ValueError as err:
        raise CampaignError(f"{path}: break.{err}") from None
    for family, _ in settings.budget.families():
        clash = [f["kind"] for f in campaign.faults if f.get("kind") in FAULT_KINDS[family]]
        if clash:
            raise CampaignError(
                f"{path}: break.budget.{family}: the base [[faults]] already hold "
                f"{clash[0]}, which searched {family} events may contradict; remove one"
            )
    return spec
