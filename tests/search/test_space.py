"""The schedule space: repaired schedules keep their budget, windows and robots; schedules
survive the trip through the campaign fault syntax; suggested schedules are valid."""

from __future__ import annotations

import itertools
import tomllib
from pathlib import Path

import optuna
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from faults.schedule import FaultSchedule
from testbed.runtime.config import RuntimeConfig
from testbed.search.space import (
    FAMILIES,
    LEVELS,
    ROBOT_FAMILIES,
    Budget,
    Event,
    Space,
    apply,
    canonical,
    from_faults,
    repair,
    suggest,
    to_toml,
    within_budget,
)

N = 6
RUNTIME = RuntimeConfig(network={"delay": {"kind": "constant", "mean": 0.1}})
BUDGET = Budget.model_validate(
    {
        "window": [0, 200],
        **{f: {"events": 3, "total": 50.0, "duration": [1.0, 80.0]} for f in FAMILIES},
    }
)
SPACE: Space = BUDGET.resolve(N, 400.0, has_network=True)


@st.composite
def events(draw: st.DrawFn) -> Event:
    family = draw(st.sampled_from(FAMILIES))
    fields = {
        "family": family,
        "start": draw(st.floats(0.0, 250.0)),
        "duration": draw(st.floats(0.01, 150.0)),
    }
    if family in ROBOT_FAMILIES:
        fields["robot"] = draw(st.integers(0, N - 1))
    if family in LEVELS:
        low, high = LEVELS[family][1]
        fields["level"] = draw(st.floats(low, high))
    if family == "partition":
        fields["side"] = tuple(sorted(draw(st.sets(st.integers(0, N - 2), min_size=1))))
    return Event(**fields)


@settings(max_examples=200, deadline=None)
@given(st.lists(events(), max_size=12))
def test_repaired_schedules_keep_budget_window_and_make_valid_faults(raw: list[Event]) -> None:
    schedule = canonical(repair(raw, SPACE))
    per_family = {f: [e for e in schedule if e.family == f] for f in FAMILIES}
    for family, mine in per_family.items():
        assert sum(e.cost for e in mine) <= SPACE.families[family].total + 1e-4
    for e in schedule:
        assert e.start >= 0.0 and e.end <= SPACE.window[1] + 1e-6
    groups: dict[tuple[str, int | None], list[Event]] = {}
    for e in schedule:
        groups.setdefault((e.family, e.robot), []).append(e)
    for group in groups.values():
        group.sort(key=lambda e: e.start)
        for a, b in itertools.pairwise(group):
            assert a.end <= b.start + 1e-6, "overlapping windows on the same target"
    faults, runtime = apply(schedule, RUNTIME, N)  # no contradiction refused
    assert isinstance(faults, FaultSchedule)
    cuts = sum(e.family == "partition" for e in schedule)
    assert runtime.network is not None and len(runtime.network.partitions) == cuts
    # the event count cap is the search's to keep (suggest draws at most `events`)


@settings(max_examples=100, deadline=None)
@given(st.lists(events(), max_size=8))
def test_schedules_survive_the_trip_through_campaign_toml(raw: list[Event]) -> None:
    schedule = canonical(repair(raw, SPACE))
    tables = tomllib.loads(to_toml(schedule, N))
    cuts = tables.get("runtime", {}).get("network", {}).get("partitions", [])
    back = from_faults(tables.get("faults", []), cuts)
    assert len(back) == len(schedule)
    for a, b in zip(back, schedule, strict=True):
        assert (a.family, a.robot, a.side) == (b.family, b.robot, b.side)
        assert abs(a.start - b.start) < 1e-6 and abs(a.end - b.end) < 1e-6
        assert a.level == b.level


@pytest.mark.parametrize("total", [50.0, 0.05])  # small totals: rounding must not count
def test_suggested_schedules_are_within_budget_and_vary(total: float) -> None:
    space = Budget.model_validate(
        {
            "window": [0, 200],
            **{f: {"events": 3, "total": total, "duration": [0.01, 80.0]} for f in FAMILIES},
        }
    ).resolve(N, 400.0, has_network=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=3))
    seen = set()
    for _ in range(60):
        trial = study.ask()
        schedule = suggest(trial, space)
        assert within_budget(schedule, space)
        assert all(len([e for e in schedule if e.family == f]) <= 3 for f in FAMILIES)
        seen.add(tuple(e.family for e in schedule))
        study.tell(trial, 0.0)
    assert len(seen) > 20  # the space is explored, not one schedule over and over


def test_the_order_of_events_does_not_change_what_is_played() -> None:
    from testbed.search.harm import with_schedule
    from testbed.search.spec import load_break

    cell = load_break(Path(__file__).with_name("planted.toml")).cells()[0]
    a = Event(family="sensor_dropout", start=0.0, duration=20.0, robot=0, level=0.6)
    b = Event(family="sensor_dropout", start=0.0, duration=20.0, robot=1, level=0.6)
    assert with_schedule(cell, (a, b), 4).faults == with_schedule(cell, (b, a), 4).faults


def test_over_budget_families_are_shortened_by_one_factor() -> None:
    space = Budget.model_validate(
        {"outage": {"events": 2, "total": 10.0, "duration": [1.0, 50.0]}}
    ).resolve(N, 100.0, has_network=False)
    a = Event(family="outage", start=0.0, duration=10.0, robot=0)
    b = Event(family="outage", start=50.0, duration=30.0, robot=1)
    out = repair([a, b], space)
    assert [round(e.duration, 6) for e in out] == [2.5, 7.5]
