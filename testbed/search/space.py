"""The search space of a worst-case fault search: timed fault events under a budget.

An *event* is one fault of one *family* over one time window: robot 2 down from 48 to 57,
every link losing 60 % of copies from 100 to 130, the team split in two from 20 to 80.
A *schedule* is a tuple of events; it turns into the fault syntax campaigns read
(``[[faults]]`` tables, and ``[[runtime.network.partitions]]`` for partitions).

A :class:`Budget` bounds each family by a number of events and a total *cost*, the
family's "amount of fault": window length times the event's rate for the rate families
(loss-seconds for message loss: 30 s at 50 % cost 15), window length for the others
(robot-seconds of downtime, seconds of partition). Schedules outside the budget are
repaired, not refused (:func:`repair`), so every point the optimiser proposes is a valid,
affordable schedule and the same parameters always give the same schedule.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal, Protocol, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from faults.network_config import Partition
from faults.schedule import FaultSchedule, MessageDelay, MessageLoss
from testbed.runtime.config import RuntimeConfig
from testbed.world.errors import one_line

Family = Literal[
    "outage",
    "loss",
    "delay",
    "partition",
    "sensor_dropout",
    "sensor_noise",
    "actuator_slip",
    "byzantine",
]
FAMILIES: tuple[Family, ...] = get_args(Family)  # in this order everywhere
ROBOT_FAMILIES = frozenset(
    {"outage", "sensor_dropout", "sensor_noise", "actuator_slip", "byzantine"}
)
NETWORK_FAMILIES = frozenset({"loss", "delay", "partition"})
# families whose level is a rate in [0, 1]: cost = window length x level
RATE_FAMILIES = frozenset({"loss", "sensor_dropout", "actuator_slip"})
# the level's meaning and default range, for families that have one
LEVELS: dict[str, tuple[str, tuple[float, float]]] = {
    "loss": ("loss probability of each copy", (0.2, 1.0)),
    "delay": ("mean delay of each copy, time units", (0.5, 5.0)),
    "sensor_dropout": ("probability that a sense fails", (0.2, 1.0)),
    "sensor_noise": ("noise standard deviation", (0.5, 3.0)),
    "actuator_slip": ("probability that a move fails", (0.2, 1.0)),
}
# the fault kinds a family's events may contradict (same kind, or both crashes)
FAULT_KINDS: dict[str, frozenset[str]] = {
    "outage": frozenset({"outage", "crash_stop", "crash_recover"}),
    "loss": frozenset({"message_loss"}),
    "delay": frozenset({"message_delay"}),
    "partition": frozenset(),  # partitions are network config, several may hold at once
    "sensor_dropout": frozenset({"sensor_dropout"}),
    "sensor_noise": frozenset({"sensor_noise"}),
    "actuator_slip": frozenset({"actuator_slip"}),
    "byzantine": frozenset({"byzantine"}),
}
MIN_WINDOW = 1e-3  # a repaired event shorter than this is dropped


class Event(BaseModel):
    """One fault of one family over ``[start, start + duration)``."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    family: Family
    start: float = Field(ge=0.0)
    duration: float = Field(gt=0.0)
    robot: int | None = Field(None, ge=0)  # robot families
    level: float | None = Field(None, ge=0.0)  # families of LEVELS
    side: tuple[int, ...] | None = None  # partition: the robots cut off from the rest

    @property
    def end(self) -> float:
        return self.start + self.duration

    @property
    def cost(self) -> float:
        """What the event spends of its family's budget total."""
        rate = self.level if self.family in RATE_FAMILIES and self.level is not None else 1.0
        return self.duration * rate

    def label(self, who: str = "robot") -> str:
        """A short human description, e.g. ``outage robot 2 [48.0, 57.0)`` (``who``: what
        the faulted ones are called, "agent" in a foreign env)."""
        parts: list[str] = [self.family]
        if self.robot is not None:
            parts.append(f"{who} {self.robot}")
        if self.side is not None:
            parts.append(f"{who}s {list(self.side)} cut off")
        if self.level is not None:
            parts.append(f"level {self.level:.3g}")
        parts.append(f"[{self.start:.1f}, {self.end:.1f})")
        return " ".join(parts)


Schedule = tuple[Event, ...]


class FamilyBudget(BaseModel):
    """How much of one family a schedule may hold: ``events`` events costing ``total`` in
    all, each window ``duration`` long (a range) and, where the family has a level, at a
    level in ``level``."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    events: int = Field(1, ge=0, le=16)
    total: float = Field(gt=0.0)
    duration: tuple[float, float] | None = None  # default: 1 time unit to the whole window
    level: tuple[float, float] | None = None  # default: LEVELS

    @model_validator(mode="after")
    def _ranges(self) -> FamilyBudget:
        for name in ("duration", "level"):
            pair = getattr(self, name)
            if pair is not None and not 0.0 <= pair[0] <= pair[1]:
                raise ValueError(f"{name}: needs 0 <= low <= high, got {list(pair)}")
        if self.duration is not None and self.duration[1] <= 0.0:
            raise ValueError(f"duration: the longest window must be > 0, got {self.duration[1]}")
        return self


class Budget(BaseModel):
    """The search space: the families a schedule may use, each with its budget, the time
    ``window`` events may start in (default: the whole episode) and the ``robots`` robot
    faults may hit (default: every robot)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    window: tuple[float, float] | None = None
    robots: tuple[int, ...] | None = None
    outage: FamilyBudget | None = None
    loss: FamilyBudget | None = None
    delay: FamilyBudget | None = None
    partition: FamilyBudget | None = None
    sensor_dropout: FamilyBudget | None = None
    sensor_noise: FamilyBudget | None = None
    actuator_slip: FamilyBudget | None = None
    byzantine: FamilyBudget | None = None

    def families(self) -> list[tuple[Family, FamilyBudget]]:
        """The families in use (at least one event allowed), in :data:`FAMILIES` order."""
        out: list[tuple[Family, FamilyBudget]] = []
        for family in FAMILIES:
            budget = getattr(self, family)
            if budget is not None and budget.events > 0:
                out.append((family, budget))
        return out

    def resolve(self, n_robots: int, horizon: float, has_network: bool) -> Space:
        """The concrete space for a team of ``n_robots`` and an episode of ``horizon`` time
        units; ValueError naming the field when the budget cannot be met or names what the
        setting does not have."""
        window = self.window or (0.0, horizon)
        if not 0.0 <= window[0] < window[1]:
            raise ValueError(f"budget.window: needs 0 <= start < end, got {list(window)}")
        if window[0] >= horizon:
            raise ValueError(
                f"budget.window: starts at {window[0]:g}, at or after the horizon {horizon:g}"
            )
        robots = tuple(sorted(set(self.robots))) if self.robots is not None else None
        if robots is not None:
            bad = [r for r in robots if not 0 <= r < n_robots]
            if bad:
                raise ValueError(
                    f"budget.robots: {bad} out of range for a team of {n_robots} "
                    f"(0..{n_robots - 1})"
                )
            if not robots:
                raise ValueError("budget.robots: names no robot")
        families = self.families()
        if not families:
            raise ValueError("budget: allows no fault (give a family with events >= 1)")
        resolved: dict[Family, FamilyRange] = {}
        length = window[1] - window[0]
        for family, budget in families:
            where = f"budget.{family}"
            if family in NETWORK_FAMILIES and not has_network:
                raise ValueError(f"{where}: the runtime has no network ([runtime.network])")
            if family == "partition" and n_robots < 2:
                raise ValueError(f"{where}: a team of one robot cannot be split")
            duration = budget.duration or (min(1.0, length), length)
            if duration[0] < MIN_WINDOW:
                raise ValueError(f"{where}.duration: the shortest window must be >= {MIN_WINDOW:g}")
            level = budget.level
            if family in LEVELS:
                level = level or LEVELS[family][1]
                if family in RATE_FAMILIES and level[1] > 1.0:
                    raise ValueError(f"{where}.level: a probability, at most 1, got {level[1]}")
                if level[1] <= 0.0:
                    raise ValueError(f"{where}.level: the highest level must be > 0")
            elif level is not None:
                raise ValueError(f"{where}.level: {family} has no level")
            cheapest = duration[0] * (level[0] if family in RATE_FAMILIES and level else 1.0)
            if cheapest > budget.total:
                raise ValueError(
                    f"{where}: the cheapest event costs {cheapest:g}, more than total "
                    f"{budget.total:g} (shorten duration or raise total)"
                )
            resolved[family] = FamilyRange(budget.events, budget.total, duration, level)
        space = Space(window, robots or tuple(range(n_robots)), n_robots, resolved)
        for family, fr in resolved.items():  # the fault syntax's own limits, e.g. noise <= 100
            probe = Event(
                family=family,
                start=window[0],
                duration=fr.duration[0],
                robot=space.robots[0] if family in ROBOT_FAMILIES else None,
                level=fr.level[1] if fr.level is not None else None,
                side=(0,) if family == "partition" else None,
            )
            try:
                FaultSchedule.model_validate({"faults": to_faults((probe,))})
            except ValidationError as err:
                raise ValueError(f"budget.{family}.level: {one_line(err)}") from None
        return space


@dataclass(frozen=True)
class FamilyRange:
    """One family's resolved budget."""

    events: int
    total: float
    duration: tuple[float, float]
    level: tuple[float, float] | None


@dataclass(frozen=True)
class Space:
    """A budget resolved against a scenario and runtime: what :func:`suggest` draws from."""

    window: tuple[float, float]
    robots: tuple[int, ...]
    n_robots: int
    families: dict[Family, FamilyRange]


class Suggester(Protocol):
    """The part of an ``optuna.Trial`` that :func:`suggest` uses."""

    def suggest_int(self, name: str, low: int, high: int) -> int: ...

    def suggest_float(self, name: str, low: float, high: float) -> float: ...

    def suggest_categorical(self, name: str, choices: Any) -> Any: ...


def suggest(trial: Suggester, space: Space) -> Schedule:
    """Draw a schedule through ``trial`` (define-by-run: an event's parameters exist only
    when its family's count includes it), repaired into the budget."""
    events: list[Event] = []
    start_low, start_high = space.window
    for family, budget in space.families.items():
        count = trial.suggest_int(f"{family}.n", 0, budget.events)
        for i in range(count):
            name = f"{family}.{i}"
            fields: dict[str, Any] = {
                "family": family,
                "start": trial.suggest_float(f"{name}.start", start_low, start_high),
                "duration": _suggest_range(trial, f"{name}.duration", budget.duration),
            }
            if family in ROBOT_FAMILIES:
                fields["robot"] = int(trial.suggest_categorical(f"{name}.robot", space.robots))
            if budget.level is not None:
                fields["level"] = _suggest_range(trial, f"{name}.level", budget.level)
            if family == "partition":
                mask = trial.suggest_int(f"{name}.side", 1, 2 ** (space.n_robots - 1) - 1)
                fields["side"] = tuple(r for r in range(space.n_robots) if mask >> r & 1)
            events.append(Event(**fields))
    return canonical(repair(events, space))


def _suggest_range(trial: Suggester, name: str, bounds: tuple[float, float]) -> float:
    low, high = bounds
    return low if high <= low else trial.suggest_float(name, low, high)


def repair(events: Iterable[Event], space: Space) -> Schedule:
    """The schedule ``events`` become under the budget, deterministically:

    1. windows are clipped to the search window;
    2. events of one family on the same robot (or, for network families, any two) that
       overlap are made disjoint, the later one starting where the earlier ends;
    3. a family over its total has every window shortened by the same factor.

    Events left shorter than :data:`MIN_WINDOW` are dropped. The result is sorted by
    (family, start, robot).
    """
    by_group: dict[tuple[str, int | None], list[Event]] = {}
    for event in events:
        end = min(event.end, space.window[1])
        if end - event.start < MIN_WINDOW:
            continue
        event = event.model_copy(update={"duration": end - event.start})
        by_group.setdefault((event.family, event.robot), []).append(event)
    disjoint: list[Event] = []
    for group in by_group.values():
        free_from = -math.inf
        for event in sorted(group, key=lambda e: (e.start, e.duration)):
            start = max(event.start, free_from)
            if event.end - start >= MIN_WINDOW:
                disjoint.append(
                    event.model_copy(update={"start": start, "duration": event.end - start})
                )
                free_from = event.end
    out: list[Event] = []
    for family, budget in space.families.items():
        mine = [e for e in disjoint if e.family == family]
        spent = sum(e.cost for e in mine)
        factor = min(1.0, budget.total / spent) if spent > 0 else 1.0
        for event in mine:
            duration = event.duration * factor
            if duration >= MIN_WINDOW:
                out.append(event.model_copy(update={"duration": duration}))
    return tuple(sorted(out, key=_order))


def _order(e: Event) -> tuple[int, float, int, tuple[int, ...]]:
    """Schedules are kept in one order: family, start, robot, side."""
    return FAMILIES.index(e.family), e.start, e.robot or 0, e.side or ()


def within_budget(schedule: Schedule, space: Space) -> bool:
    """Whether ``schedule`` keeps every family's event count and total (a check for tests
    and for schedules read back from files)."""
    for family, budget in space.families.items():
        mine = [e for e in schedule if e.family == family]
        spent = sum(e.cost for e in mine)
        # 6-decimal rounding: up to 1e-6 per window, and 5e-7 x window per level
        slack = 1e-6 * (budget.total + sum(e.duration for e in mine) + 2 * len(mine))
        if len(mine) > budget.events or spent > budget.total + slack:
            return False
    return all(e.family in space.families for e in schedule)


# -- schedules as the campaign's fault syntax -----------------------------------------------------
def to_faults(schedule: Schedule) -> list[dict[str, Any]]:
    """The schedule's ``[[faults]]`` tables (partitions excluded: see :func:`partitions`)."""
    out: list[dict[str, Any]] = []
    for e in schedule:
        window = {"start": _round(e.start), "end": _round(e.end)}
        robots = {"robots": {"ids": [e.robot]}}
        if e.family == "outage":
            out.append({"kind": "outage", **robots, **window})
        elif e.family == "loss":
            loss = {"kind": "bernoulli", "p": _round(e.level or 0.0)}
            out.append({"kind": "message_loss", **window, "loss": loss})
        elif e.family == "delay":
            delay = {"kind": "constant", "mean": _round(e.level or 0.0)}
            out.append({"kind": "message_delay", **window, "delay": delay})
        elif e.family == "sensor_dropout":
            out.append({"kind": "sensor_dropout", **robots, **window, "p": _round(e.level or 0.0)})
        elif e.family == "sensor_noise":
            out.append({"kind": "sensor_noise", **robots, **window, "std": _round(e.level or 0.0)})
        elif e.family == "actuator_slip":
            out.append({"kind": "actuator_slip", **robots, **window, "p": _round(e.level or 0.0)})
        elif e.family == "byzantine":
            out.append({"kind": "byzantine", **robots, **window})
    return out


def partitions(schedule: Schedule, n_robots: int) -> list[dict[str, Any]]:
    """The schedule's partitions as ``[[runtime.network.partitions]]`` tables."""
    out: list[dict[str, Any]] = []
    for e in schedule:
        if e.family == "partition" and e.side is not None:
            rest = [r for r in range(n_robots) if r not in e.side]
            groups = [list(e.side), rest]
            out.append({"start": _round(e.start), "end": _round(e.end), "groups": groups})
    return out


def apply(
    schedule: Schedule, runtime: RuntimeConfig, n_robots: int
) -> tuple[FaultSchedule, RuntimeConfig]:
    """The fault schedule and runtime of a setting with ``schedule`` added to it."""
    faults = FaultSchedule.model_validate({"faults": to_faults(schedule)})
    cuts = partitions(schedule, n_robots)
    if cuts:
        if runtime.network is None:  # a search's budget refuses this; a schedule file may not
            raise ValueError("partitions: the runtime has no network ([runtime.network])")
        network = runtime.network.model_copy(
            update={
                "partitions": [*runtime.network.partitions, *map(Partition.model_validate, cuts)]
            }
        )
        runtime = runtime.model_copy(update={"network": network})
    return faults, runtime


def _round(x: float) -> float:
    """Times and levels as written to files: 6 significant decimals, so a schedule read
    back is the schedule that was evaluated."""
    return round(float(x), 6)


def canonical(schedule: Schedule) -> Schedule:
    """``schedule`` with every number as :func:`to_faults` writes it: the form evaluated
    and stored, so a schedule and its file give the same episodes."""
    rounded = (
        e.model_copy(
            update={
                "start": _round(e.start),
                "duration": _round(_round(e.end) - _round(e.start)),
                "level": None if e.level is None else _round(e.level),
            }
        )
        for e in schedule
    )
    return tuple(sorted(rounded, key=_order))


def to_toml(schedule: Schedule, n_robots: int) -> str:
    """The schedule in the campaign file syntax, ready to paste into a campaign."""
    lines = []
    for table in to_faults(schedule):
        lines.append("[[faults]]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items())
        lines.append("")
    for table in partitions(schedule, n_robots):
        lines.append("[[runtime.network.partitions]]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items())
        lines.append("")
    return "\n".join(lines) if lines else "# the empty schedule: no fault\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {value!r} as TOML")


def from_faults(faults: list[dict[str, Any]], cuts: list[dict[str, Any]] | None = None) -> Schedule:
    """The schedule back from its fault tables (the inverse of :func:`to_faults` and
    :func:`partitions`), for reading a written schedule. The tables are validated as
    campaign faults first; ValueError names what a search does not write (several robots
    in one fault, loss other than Bernoulli, delay other than constant, a partition that
    leaves no robot on one side)."""
    kinds = {
        "outage": "outage",
        "message_loss": "loss",
        "message_delay": "delay",
        "sensor_dropout": "sensor_dropout",
        "sensor_noise": "sensor_noise",
        "actuator_slip": "actuator_slip",
        "byzantine": "byzantine",
    }
    if not isinstance(faults, list) or not isinstance(cuts or [], list):
        raise ValueError("faults: a list of [[faults]] tables")
    validated = FaultSchedule.model_validate({"faults": faults}).faults
    events: list[Event] = []
    for i, fault in enumerate(validated):
        family = kinds.get(fault.kind)
        if family is None:
            raise ValueError(f"faults.{i}: kind {fault.kind!r} is not one a search writes")
        if fault.end is None:
            raise ValueError(f"faults.{i}: a searched fault has an end")
        robot = None
        if family in ROBOT_FAMILIES:
            ids = fault.robots.ids  # type: ignore[union-attr]
            if ids is None or len(ids) != 1:
                raise ValueError(f"faults.{i}.robots: a searched fault names one robot id")
            robot = ids[0]
        level = getattr(fault, "p", getattr(fault, "std", None))
        if isinstance(fault, MessageLoss):
            if fault.loss.kind != "bernoulli":
                raise ValueError(f"faults.{i}.loss: a searched loss burst is bernoulli")
            level = fault.loss.p
        if isinstance(fault, MessageDelay):
            if fault.delay.kind != "constant":
                raise ValueError(f"faults.{i}.delay: a searched delay spike is constant")
            level = fault.delay.mean
        events.append(
            Event(
                family=family,
                start=fault.start,
                duration=fault.end - fault.start,
                robot=robot,
                level=level,
            )
        )
    for i, raw in enumerate(cuts or []):
        cut = Partition.model_validate(raw)
        if len(cut.groups) != 2 or not all(cut.groups):
            raise ValueError(f"partitions.{i}.groups: a searched partition has two sides")
        events.append(
            Event(
                family="partition",
                start=cut.start,
                duration=cut.end - cut.start,
                side=tuple(cut.groups[0]),
            )
        )
    return tuple(sorted(events, key=_order))
