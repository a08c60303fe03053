"""Shrinking a breaking schedule to a locally minimal one.

Given a schedule that breaks a policy and a test ``breaks(schedule) -> bool``, shrinking
removes events (delta debugging: chunks of halving size, then single events) and weakens
the ones that stay (a window halved, keeping either half; a level halved towards its
lowest allowed value) for as long as the test holds, until no single removal and no single
weakening keeps the schedule breaking. Every accepted step makes the schedule strictly
smaller (fewer events, a shorter window or a lower level, each bounded below), so it ends.

Pure logic over the test: the caller decides what "breaks" means (a paired interval above
a threshold) and caches evaluations, so a resumed shrink replays the same steps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from testbed.search.space import MIN_WINDOW, Event, Schedule, Space, canonical


@dataclass
class ShrinkLog:
    """What shrinking tried, in order: each candidate and whether it still broke."""

    steps: list[tuple[str, Schedule, bool]] = field(default_factory=list)

    @property
    def evaluations(self) -> int:
        return len(self.steps)


class OutOfEvaluations(Exception):
    """The shrink's evaluation cap was reached."""


def shrink(
    schedule: Schedule,
    breaks: Callable[[Schedule], bool],
    space: Space,
    cap: int = 300,
) -> tuple[Schedule, ShrinkLog, bool]:
    """The locally minimal schedule reached from ``schedule`` (which must break), the log
    of what was tried, and whether the end is a true local minimum (False: ``cap``
    evaluations were spent first, and the schedule is the smallest found by then)."""
    log = ShrinkLog()

    def test(what: str, candidate: Schedule) -> bool:
        if log.evaluations >= cap:
            raise OutOfEvaluations
        ok = breaks(candidate)
        log.steps.append((what, candidate, ok))
        return ok

    current = schedule
    try:
        changed = True
        while changed:
            current, removed = _remove(current, test)
            current, weakened = _weaken(current, test, space)
            changed = removed or weakened
    except OutOfEvaluations:
        return current, log, False
    return current, log, True


def _remove(schedule: Schedule, test: Callable[[str, Schedule], bool]) -> tuple[Schedule, bool]:
    """Delta debugging over events: drop chunks of n/2, n/4, ..., 1 events while the rest
    still breaks (the empty schedule breaks nothing, so it is never tried)."""
    changed = False
    size = max(1, len(schedule) // 2)
    while True:
        i = 0
        while i < len(schedule):
            candidate = schedule[:i] + schedule[i + size :]
            if candidate and test(f"remove {size} event(s) at {i}", candidate):
                schedule, changed = candidate, True  # the next chunk now starts at i
            else:
                i += size
        if size == 1:
            return schedule, changed
        size //= 2


def weaker(event: Event, space: Space) -> list[Event]:
    """The weaker versions of ``event`` shrinking tries, most reduced first: each half of
    its window (when at least the family's shortest window), then its level halved towards
    the family's lowest level."""
    budget = space.families[event.family]
    out: list[Event] = []
    half = event.duration / 2
    if half >= max(budget.duration[0], MIN_WINDOW):
        out.append(event.model_copy(update={"duration": half}))
        out.append(event.model_copy(update={"start": event.start + half, "duration": half}))
    if event.level is not None and budget.level is not None:
        lowest = budget.level[0]
        lower = max(lowest, event.level / 2)
        if event.level - lower > 1e-6 * max(1.0, event.level):
            out.append(event.model_copy(update={"level": lower}))
    return [canonical((e,))[0] for e in out]


def _weaken(
    schedule: Schedule, test: Callable[[str, Schedule], bool], space: Space
) -> tuple[Schedule, bool]:
    changed = False
    for i in range(len(schedule)):
        progress = True
        while progress:  # weaken this event as far as it goes before the next
            progress = False
            for candidate_event in weaker(schedule[i], space):
                candidate = (*schedule[:i], candidate_event, *schedule[i + 1 :])
                if test(f"weaken {schedule[i].label()} to {candidate_event.label()}", candidate):
                    schedule, changed, progress = candidate, True, True
                    break
        schedule = canonical(schedule)  # a later half may start after the next event
    return schedule, changed
