"""The few calls a researcher needs to evaluate their own policy under faults, in Python.

    from testbed import check_policy, evaluate, fault_schedule, paper_team

    scenario = paper_team(3, task_size=20)
    check_policy(my_policy, scenario)                        # the protocol, exercised
    crashes = fault_schedule(crash_recover={"mtbf": 40.0, "mttr": 10.0})
    table = evaluate({"mine": my_policy, "greedy": "greedy"}, scenario, crashes)

* :func:`fault_schedule`: a ``faults.schedule.FaultSchedule`` from keyword arguments, one
  per fault kind with its fields (every robot unless ``robots`` says otherwise), or from
  a TOML string of ``[[faults]]`` tables (a campaign file's, or a fault search's
  ``minimal.toml``).
* :func:`evaluate`: plays each policy on the same episodes (common random numbers: the
  very episodes a campaign with these settings plays, in the paper campaign's runtime,
  ``testbed.evaluation.BASE_RUNTIME``) and returns one row per policy: success with its
  Wilson interval, completion times with bootstrap intervals, censored runs counted as
  censored. :func:`evaluate_episodes` returns the episodes themselves.
* :func:`check_policy`: what PettingZoo's ``api_test`` is to an env, for a policy: it
  calls ``act`` as the runtime and the trainer do and says, in one message per problem,
  what is wrong and how to mend it.

A policy is a ``testbed.world.protocol.Policy`` (batched ``act``), a class of one (built with
the scenario), a callable ``obs -> action`` (one robot's observation, float32 ``[D]``,
to an action in 0..5), or a name: ``"greedy"``, ``"random"``, ``"sharing_greedy"``,
``"zoo:<name>"``, a checkpoint file.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np
import pandas as pd
from pydantic import ValidationError

from faults.schedule import FaultSchedule
from policies.base import wrap_callable
from reports.stats.tables import completion_table
from testbed.campaign.load import campaign_from_data
from testbed.campaign.policies import build_policy
from testbed.campaign.run import REUSABLE, episode_runtime
from testbed.campaign.schema import Cell
from testbed.campaign.sweep import expand
from testbed.evaluation import BASE_RUNTIME, policy_table
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.kernel import Runtime
from testbed.world import protocol
from testbed.world.batched import BatchedWorld
from testbed.world.errors import one_line
from testbed.world.presets import merge_tables
from testbed.world.protocol import Decision, Policy, PolicyError
from testbed.world.scenario import N_ACTIONS, Scenario

#: What :func:`evaluate` takes as a policy (see the module docstring).
PolicyLike: TypeAlias = Policy | type | Callable[[np.ndarray], int] | str


class PolicyCheckError(ValueError):
    """:func:`check_policy` found problems: one line each, saying what to mend."""


# -- fault schedules ------------------------------------------------------------------------
def fault_schedule(toml: str | None = None, /, **faults: Mapping[str, Any]) -> FaultSchedule:
    """A fault schedule from a TOML string of ``[[faults]]`` tables, or from keyword
    arguments ``kind={fields}`` (``crash_recover={"mtbf": 40.0, "mttr": 10.0}``), a robot
    fault on every robot unless its fields name ``robots``; a bad value is a one-line
    ``ValueError`` naming the fault."""
    if toml is not None and faults:
        raise ValueError("fault_schedule: give a TOML string or keyword arguments, not both")
    if toml is not None:
        try:
            data = tomllib.loads(toml)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"fault_schedule: not TOML ({err})") from None
        extra = sorted(set(data) - {"faults"})
        if extra:
            raise ValueError(f"fault_schedule: only [[faults]] tables, not {extra}")
        tables = list(data.get("faults", []))
    else:
        tables = []
        for kind, fields in faults.items():
            table = {"kind": kind, **dict(fields)}
            if "robots" not in table and _has_robots(kind):
                table["robots"] = {"fraction": 1.0}
            tables.append(table)
    try:
        return FaultSchedule.model_validate({"faults": tables})
    except ValidationError as err:
        raise ValueError(f"fault_schedule: {one_line(err)}") from None


def _has_robots(kind: str) -> bool:
    """Whether the fault model of ``kind`` targets robots (network faults do not)."""
    for model in _fault_models():
        if model.model_fields["kind"].default == kind:
            return "robots" in model.model_fields
    return True  # an unknown kind: validation names it


def _fault_models() -> list[Any]:
    from typing import get_args

    from faults.schedule import Fault

    union = get_args(Fault)[0]
    return list(get_args(union))


# -- evaluation -----------------------------------------------------------------------------
def evaluate_episodes(
    policies: PolicyLike | Mapping[str, PolicyLike],
    scenario: Scenario,
    faults: FaultSchedule | None = None,
    *,
    seeds: int = 3,
    episodes: int = 10,
    runtime: RuntimeConfig | Mapping[str, Any] | None = None,
) -> pd.DataFrame:
    """Every episode's record, one row each, for each policy on the same ``seeds`` x
    ``episodes`` episodes of ``scenario`` under ``faults``, in the paper campaign's runtime
    with ``runtime``'s fields merged over it (a ``RuntimeConfig``: that one instead)
    (columns as a campaign store's:
    ``policy``, ``cell_seed``, ``episode``, ``episode_seed``, ``completed``,
    ``completion_time``, ``horizon``, ...)."""
    table = policies if isinstance(policies, Mapping) else {_name(policies): policies}
    if not table:
        raise ValueError("evaluate: no policy given")
    cells = _cells(scenario, seeds, episodes, _runtime_table(runtime), faults or FaultSchedule())
    rows = []
    for name, policy in table.items():
        reuse = _reusable(policy)
        for cell in cells:
            built: Policy | None = None
            for episode in range(cell.episodes):
                if built is None or not reuse:
                    built = _built(policy, cell)
                record = episode_runtime(cell, None, episode, policy=built).run()
                rows.append(
                    {
                        "policy": name,
                        "team": 0,
                        "cell_seed": cell.seed,
                        "episode": episode,
                        "episode_seed": cell.episode_seed(episode),
                        **record.as_row(),
                    }
                )
    return pd.DataFrame(rows)


def _cells(
    scenario: Scenario,
    seeds: int,
    episodes: int,
    runtime: Mapping[str, Any],
    faults: FaultSchedule,
) -> list[Cell]:
    """The cells of a one-setting campaign of ``scenario``, one per seed: their episodes
    are the ones any policy of such a campaign plays (the placeholder policy is not
    keyed into the episodes: pairing is by policy and faults)."""
    spec = campaign_from_data(
        {
            "name": "evaluate",
            "seeds": list(range(seeds)),
            "episodes": episodes,
            "scenario": scenario.model_dump(mode="json"),
            "runtime": dict(runtime),
            "faults": [f.model_dump(mode="json") for f in faults.faults],
            "policies": [{"name": "placeholder", "kind": "random"}],
            "executor": {"kind": "serial"},
        },
        Path.cwd() / "evaluate.toml",
    )
    return expand(spec)


def _reusable(policy: PolicyLike) -> bool:
    """Whether one object may play all of a cell's episodes, as the campaign runner lets it
    (``REUSABLE`` kinds, reset by the runtime between episodes); an outside object is
    wrapped afresh for each episode, as a campaign builds an imported policy."""
    return isinstance(policy, str) and policy_table(policy)["kind"] in REUSABLE


def evaluate(
    policies: PolicyLike | Mapping[str, PolicyLike],
    scenario: Scenario,
    faults: FaultSchedule | None = None,
    *,
    seeds: int = 3,
    episodes: int = 10,
    runtime: RuntimeConfig | Mapping[str, Any] | None = None,
) -> pd.DataFrame:
    """One row per policy over the same episodes (:func:`evaluate_episodes`): episodes,
    censored runs, success with its 95 % Wilson interval, and completion times (restricted
    mean, Kaplan-Meier median, mean of completed) with 95 % bootstrap intervals."""
    frame = evaluate_episodes(
        policies, scenario, faults, seeds=seeds, episodes=episodes, runtime=runtime
    )
    return completion_table(frame, ["policy"]).set_index("policy")


def _runtime_table(runtime: RuntimeConfig | Mapping[str, Any] | None) -> dict[str, Any]:
    """The runtime of an evaluation: a table merged over the paper campaign's (as a fault
    file's ``[runtime]`` is), or a whole ``RuntimeConfig`` used as it is."""
    if isinstance(runtime, RuntimeConfig):
        return runtime.model_dump(mode="json", exclude_defaults=True)
    return merge_tables(BASE_RUNTIME, dict(runtime or {}))


def _name(policy: PolicyLike) -> str:
    if isinstance(policy, str):
        return policy
    return str(getattr(policy, "name", None) or getattr(policy, "__name__", type(policy).__name__))


def _built(policy: PolicyLike, cell: Cell) -> Policy:
    """A fresh policy object for one episode: a name built as a campaign builds it, an
    object used as it is (the runtime resets it), a class or callable wrapped."""
    if isinstance(policy, str):
        spec = policy_table(policy)
        from testbed.campaign.schema import PolicySpec

        return build_policy(PolicySpec.model_validate(spec), cell.scenario, spec.get("checkpoint"))
    return wrap_callable(policy, cell.scenario)


# -- the conformance check ------------------------------------------------------------------
def check_policy(policy: PolicyLike, scenario: Scenario, seed: int = 0) -> list[str]:
    """Exercise ``policy`` on ``scenario`` the way the runtime and the trainer call it, and
    return what was checked; a :class:`PolicyCheckError` lists every problem found, one
    line each, with what to mend. Checked: ``act`` on one robot at a time and on the whole
    team at once returns a ``Decision`` of one action per row, each an integer in 0..5;
    it leaves the observations it is given unchanged; a batch answers as its rows do
    alone (for a policy without randomness); the same generator seed gives the same
    actions; a communicating policy's gate and messages have their shapes; and one
    episode in the asynchronous runtime plays to its end."""
    cell = _cells(scenario, 1, 1, BASE_RUNTIME, FaultSchedule())[0]
    built = _built(policy, cell) if isinstance(policy, str) else None
    obj: Policy = built if built is not None else wrap_callable(policy, scenario)
    name = _name(policy)
    world = BatchedWorld(scenario, 1)
    observations = world.reset(seed=seed)[0].astype(np.float32)
    robots = np.arange(scenario.n_robots)
    problems: list[str] = []
    checked: list[str] = []

    def call(obs: np.ndarray, robot: np.ndarray, rng_seed: int) -> Decision | None:
        protocol.reset(obj)  # as the runtime does before an episode: memories start empty
        rng = np.random.default_rng(rng_seed)
        integrated = _silence(obj, robot, scenario.n_robots)
        try:
            return obj.act(obs, robot, integrated, rng)
        except PolicyError as err:  # a callable's bad action, named by the wrapper
            problems.append(str(err))
        except Exception as err:
            problems.append(
                f"act raised {type(err).__name__}: {err} (on {len(obs)} row(s), robots "
                f"{robot.tolist()}): act must answer any batch of rows"
            )
        return None

    def actions_of(decision: Decision | None, rows: int, what: str) -> np.ndarray | None:
        if decision is None:
            return None
        if not isinstance(decision, Decision):
            problems.append(
                f"{what}: act returned {type(decision).__name__}, not a Decision "
                "(return testbed.world.protocol.Decision(actions=np.array([...])))"
            )
            return None
        actions = np.asarray(decision.actions)
        if actions.shape != (rows,):
            problems.append(
                f"{what}: actions of shape {actions.shape} for {rows} row(s): one action per "
                "row, a 1-D array"
            )
            return None
        if not np.issubdtype(actions.dtype, np.integer) or not (
            (actions >= 0).all() and (actions < N_ACTIONS).all()
        ):
            problems.append(
                f"{what}: actions {actions.tolist()} are not integers in 0..{N_ACTIONS - 1}"
            )
            return None
        if getattr(obj, "communicates", False):
            _check_messages(obj, decision, rows, what, problems)
        return actions

    alone: list[int | None] = []
    for robot in range(scenario.n_robots):
        obs = observations[robot : robot + 1].copy()
        before = obs.copy()
        got = actions_of(call(obs, np.array([robot]), seed), 1, f"robot {robot} alone")
        if not np.array_equal(obs, before):
            problems.append(f"robot {robot} alone: act changed its observation in place: copy it")
        alone.append(None if got is None else int(got[0]))
    checked.append("one robot at a time: a Decision of one action in 0..5")
    batch = actions_of(call(observations.copy(), robots, seed), len(robots), "the whole team")
    checked.append("the whole team at once: one action per row")
    randomised = getattr(obj, "communicates", False) or not _same(obj, observations, robots, seed)
    if batch is not None and None not in alone and not randomised:
        if batch.tolist() != alone:
            problems.append(
                f"the whole team: actions {batch.tolist()} in one batch but {alone} row by row: "
                "a row's action must not depend on the other rows of the batch"
            )
        checked.append("a batch answers as its rows alone")
    again = actions_of(call(observations.copy(), robots, seed), len(robots), "the same seed")
    if batch is not None and again is not None and batch.tolist() != again.tolist():
        problems.append(
            "the same generator seed gave other actions: draw randomness only from the rng "
            "act is given (no global numpy or torch random state)"
        )
    checked.append("the same rng seed gives the same actions")
    if not problems:
        try:
            Runtime(scenario, obj, RuntimeConfig.model_validate(BASE_RUNTIME), seed=seed).run()
            checked.append("one episode in the asynchronous runtime")
        except Exception as err:
            problems.append(f"an episode in the runtime failed: {type(err).__name__}: {err}")
    if problems:
        said = [p.removeprefix(f"policy {name!r}: ") for p in _distinct(problems)]
        raise PolicyCheckError(f"policy {name!r}: " + "; ".join(said))
    return checked


def _distinct(problems: list[str]) -> list[str]:
    """Each problem once: the same one met at several robots (their numbers aside) is said
    for the first, with how many more rows met it."""
    seen: dict[str, list[str]] = {}
    for problem in problems:
        seen.setdefault(re.sub(r"\d+", "#", problem), []).append(problem)
    return [
        p[0] + (f" (and {len(p) - 1} more like it)" if len(p) > 1 else "") for p in seen.values()
    ]


def _silence(policy: Policy, receivers: np.ndarray, n: int) -> np.ndarray | None:
    """What a communicating policy's ``receivers`` hear when none of the ``n`` robots has
    spoken: its integration of no messages (every age infinite); None for a policy that
    does not talk."""
    if not getattr(policy, "communicates", False):
        return None
    size = int(getattr(policy, "message_size", 0))
    messages = np.zeros((len(receivers), n, size), dtype=np.float32)
    ages = np.full((len(receivers), n), np.inf)
    return np.asarray(policy.integrate(messages, ages, receivers))  # type: ignore[attr-defined]


def _same(policy: Policy, obs: np.ndarray, robots: np.ndarray, seed: int) -> bool:
    """Whether two generator seeds give the same actions (a policy without randomness)."""
    try:
        protocol.reset(policy)
        a = policy.act(obs.copy(), robots, None, np.random.default_rng(seed)).actions
        protocol.reset(policy)
        b = policy.act(obs.copy(), robots, None, np.random.default_rng(seed + 1)).actions
    except Exception:
        return False
    return bool(np.array_equal(np.asarray(a), np.asarray(b)))


def _check_messages(
    policy: Policy, decision: Decision, rows: int, what: str, problems: list[str]
) -> None:
    size = int(getattr(policy, "message_size", 0))
    if decision.send is None or np.asarray(decision.send).shape != (rows,):
        problems.append(f"{what}: a communicating policy's Decision.send must be bool [{rows}]")
    if decision.message is None or np.asarray(decision.message).shape != (rows, size):
        problems.append(
            f"{what}: a communicating policy's Decision.message must be float32 [{rows}, {size}]"
        )
