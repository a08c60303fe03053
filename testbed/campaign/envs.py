"""Campaign cells over a foreign PettingZoo env (``[env]`` in a campaign file).

A campaign that names an env instead of a scenario runs its cells with
:class:`testbed.foreign.ForeignRunner`: one runner (one env) per cell on the worker,
each episode from the cell's episode seed under the cell's faults, stored in the box
world's episode columns (``ForeignEpisode.record``). ``[runtime]`` is the agents' clocks
(``ForeignConfig.clocks``), ``[[faults]]`` the schedule, checked against what a foreign
env can have (``testbed.foreign.check_schedule``).

Policies: ``kind = "random"`` (:class:`testbed.foreign.UniformRandom`, on each agent's
policy stream) and ``kind = "import"`` (what ``ForeignRunner`` takes: a callable
``obs -> action``, a dict of them per agent, or a batched object with ``act``; a class,
or with ``args``/``kwargs`` a factory, is called to build it), built afresh for every
episode so that an episode replayed alone plays as it did in its cell. The other kinds
play the box world only and are refused when the file is loaded.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import partial
from typing import TYPE_CHECKING, Any, cast

from pydantic import BaseModel, ConfigDict, Field, JsonValue, ValidationError

from faults.schedule import FaultSchedule
from testbed.campaign.imports import (
    import_root,
    load_target,
    locate_target,
    looked_for,
    sb3_options,
)
from testbed.campaign.keys import ROOTS, env_fields_left_out
from testbed.campaign.schema import CampaignError, box_only
from testbed.foreign.config import EnvSpec, ForeignConfig
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.record import EpisodeRecord, PlayedEpisode
from testbed.world.errors import one_line

if TYPE_CHECKING:
    from testbed.campaign.schema import Cell, PolicySpec
    from testbed.foreign.runner import ForeignRunner, Policy, Success

_TARGET = r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$"
# what [env] holds besides EnvSpec's and ForeignConfig's fields
_OWN = ("success", "n_agents", *ROOTS.values())


class EnvSetting(BaseModel):
    """What a campaign's ``[env]`` table resolves to at one sweep point: the env
    (``EnvSpec``), how it is run (``ForeignConfig``, its clocks the cell's ``[runtime]``),
    the success predicate (``module:callable``, ``success(env, infos) -> bool``) and the
    number of agents, when given, against which fault targets are checked at load."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    spec: EnvSpec
    run: ForeignConfig
    success: str | None = Field(None, pattern=_TARGET)
    n_agents: int | None = Field(None, ge=1, le=100_000)
    factory_root: str | None = None
    success_root: str | None = None

    def table(self, roots: bool = False) -> dict[str, Any]:
        """The setting as its ``[env]`` table spells it, every default filled in: what cell
        keys hold, and with the import ``roots`` the store (the clocks stay in the cell's
        runtime), without the fields added later at their neutral value
        (``testbed.campaign.keys.ENV_NEUTRAL``)."""
        unset = env_fields_left_out(self.run.model_dump(mode="json"))
        table = {
            **self.spec.model_dump(mode="json"),
            **self.run.model_dump(mode="json", exclude={"clocks", "trace", *unset}),
            "success": self.success,
            "n_agents": self.n_agents,
        }
        return {**table, **{r: getattr(self, r) for r in ROOTS.values()}} if roots else table


def env_code(table: Mapping[str, Any]) -> list[tuple[str, str, str | None]]:
    """The env's own code an ``[env]`` table names: each field naming a module (factory,
    success), its target and its import root."""
    return [
        (field, target, table.get(root))
        for field, root in ROOTS.items()
        if isinstance(target := table.get(field), str)
    ]


def with_roots(table: Mapping[str, Any], folder: str) -> dict[str, Any]:
    """``table`` with each import root not given set to where its module is found (the
    campaign file's ``folder``, else the working directory; None when installed)."""
    found = dict(table)
    for field, target, root in env_code(table):
        if root is None:
            found[ROOTS[field]] = import_root(target, folder)
    return found


def env_setting(table: Mapping[str, Any], runtime: RuntimeConfig) -> EnvSetting:
    """The validated setting of an ``[env]`` table under ``runtime`` (the clocks); a bad
    value is a one-line ValueError naming ``env.<field>`` (or ``runtime.<field>`` for what
    a foreign env's clocks cannot have: a network, a horizon, a fractional latency)."""
    fields = dict(table)
    for name, why in (("clocks", "the clocks are [runtime]"), ("trace", "not in a campaign")):
        if name in fields:
            raise ValueError(f"env.{name}: {why}")
    own = {k: fields.pop(k) for k in _OWN if k in fields}
    spec_fields = {k: fields.pop(k) for k in EnvSpec.model_fields if k in fields}
    try:
        spec = EnvSpec.model_validate(spec_fields)
    except ValidationError as err:
        raise ValueError(f"env.{one_line(err)}") from None
    try:
        run = ForeignConfig.model_validate({**fields, "clocks": runtime})
    except ValidationError as err:
        first = err.errors()[0]
        if not first["loc"]:  # ForeignConfig's check of the clocks: about [runtime]
            message = str(first["msg"]).removeprefix("Value error, ").removeprefix("clocks.")
            raise ValueError(f"runtime.{message}") from None
        raise ValueError(f"env.{one_line(err)}") from None
    try:
        return EnvSetting(spec=spec, run=run, **own)
    except ValidationError as err:
        raise ValueError(f"env.{one_line(err).removeprefix('campaign: ')}") from None


def check_env_faults(setting: EnvSetting, faults: FaultSchedule) -> None:
    """A one-line ValueError for a fault a foreign env cannot have (a message fault
    without ``[runtime.network]``), or one naming an agent beyond ``n_agents`` (when
    given)."""
    from testbed.foreign.faults import check_schedule

    check_schedule(faults, messages=setting.run.clocks.network is not None)
    if setting.n_agents is not None:
        faults.check_robots(setting.n_agents)


def check_env_code(setting: EnvSetting, execute: bool) -> None:
    """The factory and the success predicate exist: imported and callable (``execute``),
    or only their modules found on the path (``campaign plan``, which runs nothing)."""
    for field, target, root in env_code(setting.table(roots=True)):
        if execute:
            _callable(field, target, root)
        else:
            try:
                locate_target(target, root)
            except ValueError as err:
                raise ValueError(f"env.{field}: {str(err).removeprefix('target: ')}") from None


def _callable(field: str, target: str, root: str | None) -> Callable[..., object]:
    """``env.<field>``'s callable, imported from its ``root``; a one-line ValueError naming
    the module and where it was looked for."""
    try:
        found = load_target(target, root)
    except ValueError as err:
        message = str(err).removeprefix("target: ")
        raise ValueError(f"env.{field}: {message}{looked_for(target, root)}") from None
    if not callable(found):
        raise ValueError(f"env.{field}: {target!r} is not callable")
    return cast("Callable[..., object]", found)


def env_policy(policy: PolicySpec) -> Policy:
    """A fresh policy of an env cell (see the module docstring); ValueError in one line."""
    from testbed.foreign.messages import CommunicatingPolicy
    from testbed.foreign.policies import UniformRandom
    from testbed.foreign.runner import TeamPolicy

    if policy.kind == "random":
        return UniformRandom()
    if policy.kind == "sb3":
        return sb3_team_policy(policy.path or "", policy.kwargs)
    if policy.kind != "import":
        raise ValueError(box_only(policy))
    target = policy.target or ""
    found = load_target(target, policy.import_root)
    built: object = found
    if policy.args is not None or policy.kwargs is not None or isinstance(found, type):
        if not callable(found) or isinstance(found, TeamPolicy):
            raise ValueError(f"target: {target!r} is a policy object: it takes no args or kwargs")
        make = cast("Callable[..., object]", found)
        args, kwargs = list(policy.args or ()), dict(policy.kwargs or {})
        try:
            built = make(*args, **kwargs)
        except (Exception, SystemExit) as err:  # the user's constructor or factory
            raise ValueError(
                f"target: {target!r} could not be built: {type(err).__name__}: {err}"
            ) from None
    if not (isinstance(built, TeamPolicy | CommunicatingPolicy | Mapping) or callable(built)):
        raise ValueError(
            f"target: {target!r} gives {type(built).__name__}, not a policy for an env "
            "(a callable obs -> action, a dict of them per agent, or an object with act or "
            "act_and_send)"
        )
    return cast("Policy", built)


def sb3_team_policy(path: str, kwargs: Mapping[str, JsonValue] | None) -> Policy:
    """``kind = "sb3"`` on an env: the saved model as a team policy
    (``testbed.foreign.sb3.SB3TeamPolicy``); without the extra, a one-line ValueError."""
    algorithm, deterministic = sb3_options(kwargs)
    try:
        from testbed.foreign.sb3 import SB3TeamPolicy
    except ImportError as err:
        raise ValueError(f"kind 'sb3': {err}") from None
    return SB3TeamPolicy(path, algorithm, deterministic)


def env_runner(setting: EnvSetting, policy: PolicySpec) -> ForeignRunner:
    """A runner of the setting's env with a fresh policy; construction failures (the env's
    or the setting's against it) as one-line ValueErrors."""
    from testbed.foreign.runner import ForeignEnvError, ForeignRunner

    code = {f: _callable(f, target, root) for f, target, root in env_code(setting.table(True))}
    factory, success = code["factory"], cast("Success | None", code.get("success"))
    env = partial(factory, **setting.spec.kwargs)
    try:
        runner = ForeignRunner(env, env_policy(policy), setting.run, success, setting.spec.label)
    except ForeignEnvError as err:
        raise ValueError(str(err)) from None
    except ValueError as err:  # the setting against the env: named as the campaign file has it
        message = str(err)
        for field, table in (("noop", "env.noop"), ("clocks.", "runtime.")):
            if message.startswith(field):
                message = table + message.removeprefix(field)
        raise ValueError(message) from None
    if setting.n_agents is not None and setting.n_agents != len(runner.agents):
        runner.close()
        raise ValueError(
            f"env.n_agents: {setting.n_agents}, but env {runner.name!r} has "
            f"{len(runner.agents)} agents"
        )
    return runner


def check_env_cell(cell: Cell) -> None:
    """Build the cell's env and policy once (``campaign run`` checks this per distinct
    setting at load): a no-op outside the action space, clocks for another number of
    agents, ``n_agents`` not the env's, a random policy on a space it cannot draw from."""
    assert cell.env is not None
    env_runner(cell.env, cell.policy).close()


def play_env_episode(runner: ForeignRunner, cell: Cell, episode: int) -> EpisodeRecord:
    """Episode ``episode`` of an env cell on ``runner`` (its policy fresh for the episode)."""
    from testbed.foreign.runner import ForeignEnvError, ForeignPolicyError
    from testbed.world.protocol import PolicyError

    assert cell.env is not None
    seed = cell.episode_seed(episode)
    where = f"cell {cell.key}, episode {episode}"
    try:
        played = runner.episode(seed, cell.faults if cell.faults.faults else None)
    except ForeignPolicyError as err:
        raise PolicyError(f"policies.{cell.policy.name} ({where}): {err}") from None
    except (ForeignEnvError, ValueError) as err:
        raise CampaignError(f"{where}: {err}") from None
    return played.record(cell.env.run.horizon)


def run_env_cell(cell: Cell, first: int = 0) -> list[PlayedEpisode]:
    """Episodes ``first`` .. ``cell.episodes - 1`` of an env cell on one runner: a pure
    function of the cell, as ``run_cell`` is (workers call it)."""

    assert cell.env is not None
    try:
        runner = env_runner(cell.env, cell.policy)
    except ValueError as err:
        raise CampaignError(f"cell {cell.key}: {err}") from None
    records: list[PlayedEpisode] = []
    try:
        for episode in range(first, cell.episodes):
            if episode > first and cell.policy.kind == "import":
                try:
                    runner.use(env_policy(cell.policy))
                except ValueError as err:  # the user's module, on this worker
                    message = f"cell {cell.key}: policies.{cell.policy.name}.{err}"
                    raise CampaignError(message) from None
            record = play_env_episode(runner, cell, episode)
            records.append(PlayedEpisode(episode, cell.episode_seed(episode), record))
    finally:
        runner.close()
    return records
