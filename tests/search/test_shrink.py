"""Shrinking against known predicates: it keeps exactly what the predicate needs, ends at
a local minimum (no single removal or weakening still breaks) and honours its cap."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from testbed.search.shrink import shrink, weaker
from testbed.search.space import Budget, Event, Schedule, canonical

SPACE = Budget.model_validate(
    {
        "window": [0, 200],
        "outage": {"events": 4, "total": 400, "duration": [2, 100]},
        "loss": {"events": 2, "total": 200, "duration": [2, 100], "level": [0.1, 1.0]},
    }
).resolve(6, 200.0, has_network=True)


def outage_of_2_over_55(s: Schedule) -> bool:
    """Breaks iff robot 2 is down across t = 55."""
    return any(e.family == "outage" and e.robot == 2 and e.start <= 55 < e.end for e in s)


def needs_both(s: Schedule) -> bool:
    """Breaks iff robot 2 is down across t = 55 and links lose at least 40 % at t = 120."""
    lossy = any(e.family == "loss" and (e.level or 0) >= 0.4 and e.start <= 120 < e.end for e in s)
    return outage_of_2_over_55(s) and lossy


def local_minimum(s: Schedule, breaks: object) -> bool:
    assert callable(breaks)
    removals = [s[:i] + s[i + 1 :] for i in range(len(s))]
    weakenings = [(*s[:i], w, *s[i + 1 :]) for i in range(len(s)) for w in weaker(s[i], SPACE)]
    return not any(breaks(c) for c in [*removals, *weakenings] if c)


START: Schedule = (
    Event(family="outage", start=10, duration=90, robot=2),
    Event(family="outage", start=30, duration=40, robot=4),
    Event(family="outage", start=120, duration=60, robot=2),
    Event(family="loss", start=100, duration=80, level=0.9),
)


def test_one_needed_event_is_all_that_is_left() -> None:
    minimal, log, local = shrink(START, outage_of_2_over_55, SPACE)
    assert local and len(minimal) == 1
    (event,) = minimal
    assert (event.family, event.robot) == ("outage", 2) and event.start <= 55 < event.end
    assert event.duration < 4  # halved while it still covered t = 55, down to >= 2
    assert local_minimum(minimal, outage_of_2_over_55)
    assert all(ok == outage_of_2_over_55(s) for _, s, ok in log.steps)


def test_two_needed_events_both_stay_weakened() -> None:
    minimal, _, local = shrink(START, needs_both, SPACE)
    assert local and sorted(e.family for e in minimal) == ["loss", "outage"]
    loss = next(e for e in minimal if e.family == "loss")
    assert 0.4 <= loss.level < 0.9  # halved once (0.45); halving again would fall below 0.4
    assert local_minimum(minimal, needs_both)


def test_the_cap_stops_shrinking_and_says_so() -> None:
    minimal, log, local = shrink(START, outage_of_2_over_55, SPACE, cap=3)
    assert not local and log.evaluations == 3
    assert outage_of_2_over_55(minimal)  # whatever it returns still breaks


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 5), st.floats(0, 150), st.floats(2, 100)), min_size=1, max_size=4
    )
)
def test_any_start_shrinks_to_a_local_minimum_that_breaks(
    raw: list[tuple[int, float, float]],
) -> None:
    start = (*(Event(family="outage", start=s, duration=d, robot=r) for r, s, d in raw),)
    start = (*start, Event(family="outage", start=50, duration=20, robot=2))
    minimal, _log, local = shrink(start, outage_of_2_over_55, SPACE)
    assert local and outage_of_2_over_55(minimal) and len(minimal) == 1
    assert local_minimum(minimal, outage_of_2_over_55)
    assert minimal == canonical(minimal)


def test_weakening_keeps_the_one_order_events_are_played_in() -> None:
    """Keeping the later half of a window can move it past the next event: shrinking
    re-sorts, so what it returns (and writes) is the order its evaluation used."""

    def needs_r0(s: Schedule) -> bool:
        return any(e.robot == 0 and e.end > 8 for e in s) and any(e.robot == 1 for e in s)

    start = (
        Event(family="outage", start=0, duration=10, robot=0),
        Event(family="outage", start=3, duration=2, robot=1),
    )
    minimal, _log, _ = shrink(start, needs_r0, SPACE)
    assert minimal == canonical(minimal)
    assert [e.robot for e in minimal] == [1, 0]  # robot 0's window now starts at 5
