"""Playing schedules on paired episodes, and how much a schedule hurts.

Every schedule is played on the same episodes: a seed's episode ``e`` has the root seed of
the campaign cell's episode ``e`` (:meth:`Cell.episode_seed`), which the campaign's
pairing keeps independent of the faults. So the fault-free run and each schedule face
the same layouts, box queues and clocks, and the per-episode difference isolates what
the faults did (common random numbers).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from reports.stats.tables import bootstrap_ci
from testbed.campaign.executors import RunJobs
from testbed.campaign.run import run_cell
from testbed.campaign.schema import Cell
from testbed.search.space import Schedule, apply, canonical
from testbed.search.spec import Objective


@dataclass(frozen=True)
class EpisodeResult:
    """One episode's result: whether it completed and its restricted completion time
    (``min(T, horizon)``: a censored episode counts as its horizon)."""

    seed: int
    episode: int
    completed: bool
    time: float


def play_chunk(
    tag: int, cell: Cell, checkpoint: str | None, first: int
) -> tuple[int, list[EpisodeResult]]:
    """Episodes ``first .. cell.episodes - 1`` of ``cell`` (a worker job); ``tag`` says which
    request the outcomes answer."""
    _, records, _ = run_cell(cell, checkpoint, False, first)
    out = []
    for episode, _, record in records:
        time = record.completion_time
        if not record.completed or time is None:  # censored: it counts as its horizon
            time = record.horizon
        out.append(EpisodeResult(cell.seed, episode, record.completed, float(time)))
    return tag, out


def with_schedule(cell: Cell, schedule: Schedule, episodes: int) -> Cell:
    """``cell`` with ``schedule`` added to its base faults, holding ``episodes`` episodes.
    Its pairing key (hence its episodes) is the base cell's."""
    # one order, whatever the tuple's: each fault draws from a stream chosen by its position
    faults, runtime = apply(canonical(schedule), cell.runtime, cell.scenario.n_robots)
    return dataclasses.replace(
        cell, faults=cell.faults + faults, runtime=runtime, episodes=episodes
    )


def play(
    schedules: Sequence[Schedule],
    cells: Sequence[Cell],
    checkpoints: dict[int, str | None],
    episodes: tuple[int, int],
    run: RunJobs,
    chunk: int = 5,
) -> list[list[EpisodeResult]]:
    """Episodes ``episodes[0] .. episodes[1] - 1`` of every seed's cell under each schedule,
    as one batch of jobs of at most ``chunk`` episodes; outcomes sorted by (seed, episode)."""
    first, last = episodes
    jobs: list[tuple[Any, ...]] = []
    for tag, schedule in enumerate(schedules):
        for cell in cells:
            played = with_schedule(cell, schedule, last)  # once; chunks differ in range only
            for lo in range(first, last, chunk):
                hi = min(lo + chunk, last)
                chunk_cell = dataclasses.replace(played, episodes=hi)
                jobs.append((tag, chunk_cell, checkpoints[cell.seed], lo))
    results: list[list[EpisodeResult]] = [[] for _ in schedules]
    for tag, outcomes in run(play_chunk, jobs):
        results[tag].extend(outcomes)
    return [sorted(r, key=lambda o: (o.seed, o.episode)) for r in results]


def damage(
    base: Sequence[EpisodeResult], faulty: Sequence[EpisodeResult], objective: Objective
) -> np.ndarray:
    """Per-episode degradation of ``faulty`` against ``base`` on the same episodes: the
    success lost (1, 0 or -1) or the restricted completion time gained."""
    by_key = {(o.seed, o.episode): o for o in base}
    pairs = [(by_key[(o.seed, o.episode)], o) for o in faulty]
    if len(pairs) != len(base):
        raise ValueError("damage: the two runs did not play the same episodes")
    if objective == "success":
        return np.array([float(b.completed) - float(f.completed) for b, f in pairs])
    return np.array([f.time - b.time for b, f in pairs])


@dataclass(frozen=True)
class Damage:
    """A schedule's mean per-episode degradation with its paired 95 % bootstrap interval
    (resampling episodes within seeds)."""

    mean: float
    low: float
    high: float
    episodes: int

    def breaks(self, threshold: float) -> bool:
        """Significantly worse than ``threshold``: the interval lies above it."""
        return bool(np.isfinite(self.low) and self.low > threshold)


def paired_interval(diffs: np.ndarray, seeds: np.ndarray) -> Damage:
    mean, low, high = bootstrap_ci(diffs, np.mean, strata=seeds)
    return Damage(float(mean), float(low), float(high), len(diffs))


def assess(
    base: Sequence[EpisodeResult], faulty: Sequence[EpisodeResult], objective: Objective
) -> Damage:
    diffs = damage(base, faulty, objective)
    return paired_interval(diffs, np.array([o.seed for o in faulty]))
