"""The worst-case search, top to bottom: train what is missing, play the fault-free run,
ask the optimiser for schedules a batch at a time, shrink the worst, check it on fresh
episodes, trace one.

The optimiser is optuna's TPE (or, for comparison, its random sampler) over the
define-by-run space of :func:`testbed.search.space.suggest`: TPE copes with what this
space is, a conditional mix of counts, categories (which robot) and continuous times,
which CMA-ES and most evolution strategies do not. Determinism: the sampler of batch
``b`` is seeded from ``(seed, b)`` and sees the stored history of the batches before, so
the same seed gives the same history, and a search killed and resumed rebuilds the
study from its store and asks what the uninterrupted search would have asked.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna

from testbed.campaign.policies import train_policy, trained_on_disk
from testbed.campaign.schema import Cell
from testbed.campaign.training import training_key
from testbed.search.harm import Damage, EpisodeResult, RunJobs, assess, play
from testbed.search.shrink import ShrinkLog, shrink
from testbed.search.space import Schedule, Space, suggest
from testbed.search.spec import BreakSpec
from testbed.search.store import SearchStore, TrialRow

Progress = Callable[[str, int, int], None]  # (phase, done, total)
TOP = 5  # when the worst trial does not break the policy, the next best tried before giving up


@dataclass
class SearchResult:
    """Everything a search found, for the report."""

    base: list[EpisodeResult]
    trials: list[TrialRow]
    worst: TrialRow | None
    worst_damage: Damage | None  # on the search episodes
    minimal: Schedule | None
    minimal_damage: Damage | None
    local_minimum: bool
    shrink_log: ShrinkLog = field(default_factory=ShrinkLog)
    check_worst: Damage | None = None  # on fresh episodes
    check_minimal: Damage | None = None
    check_base_success: float | None = None


class Search:
    """One search folder: its spec, store, executor and cached evaluations."""

    def __init__(self, spec: BreakSpec, out: Path, run: RunJobs, progress: Progress | None = None):
        self.spec, self.out, self.run = spec, out, run
        self.settings = spec.settings
        self.store = SearchStore(out, spec.digests())
        self.cells: list[Cell] = spec.cells()
        self.space: Space = spec.space()
        self.progress = progress or (lambda phase, done, total: None)
        self.checkpoints: dict[int, str | None] = {}

    # -- policies ---------------------------------------------------------------------------
    def prepare(self) -> None:
        """Each seed's checkpoint: the file's, or trained now into ``out/policies``."""
        folder = self.out / "policies"
        todo = [c for c in self.cells if training_key(c) is not None]
        for done, cell in enumerate(todo):  # reported only when there is something to train
            self.progress("training", done, len(todo))
            row = trained_on_disk(cell, folder) or train_policy(cell, folder)
            self.checkpoints[cell.seed] = str(self.out / row["checkpoint"])
        if todo:
            self.progress("training", len(todo), len(todo))
        for cell in self.cells:
            self.checkpoints.setdefault(cell.seed, cell.policy.checkpoint)

    # -- evaluations ------------------------------------------------------------------------
    def outcomes(
        self, schedules: Sequence[Schedule], episodes: tuple[int, int]
    ) -> list[list[EpisodeResult]]:
        """Each schedule played on ``episodes`` of every seed, from the store when known."""
        known = [self.store.evaluation(s, episodes) for s in schedules]
        missing = [i for i, k in enumerate(known) if k is None]
        if missing:
            fresh = play(
                [schedules[i] for i in missing], self.cells, self.checkpoints, episodes, self.run
            )
            self.store.put_evaluations(
                [(schedules[i], episodes, f) for i, f in zip(missing, fresh, strict=True)]
            )
            for i, f in zip(missing, fresh, strict=True):
                known[i] = f
        return [k for k in known if k is not None]

    @property
    def search_episodes(self) -> tuple[int, int]:
        return (0, self.spec.campaign.episodes)

    @property
    def check_episodes(self) -> tuple[int, int]:
        first = self.spec.campaign.episodes
        return (first, first + self.settings.check_episodes)

    def damage_of(self, schedule: Schedule, episodes: tuple[int, int] | None = None) -> Damage:
        episodes = episodes or self.search_episodes
        base, faulty = self.outcomes([(), schedule], episodes)
        return assess(base, faulty, self.settings.objective)

    def breaks(self, schedule: Schedule) -> bool:
        return self.damage_of(schedule).breaks(self.settings.threshold)

    # -- the optimiser ------------------------------------------------------------------------
    def sampler(self, batch: int) -> optuna.samplers.BaseSampler:
        seed = int(np.random.SeedSequence([self.settings.seed, batch]).generate_state(1)[0])
        if self.settings.sampler == "random":
            return optuna.samplers.RandomSampler(seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.TPESampler(
                seed=seed, n_startup_trials=self.settings.startup, constant_liar=True
            )

    def study(self, history: list[TrialRow]) -> optuna.Study:
        """A study holding ``history``, as if it had asked those trials itself."""
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study = optuna.create_study(direction="maximize", sampler=self.sampler(0))
        for row in history:
            distributions = {
                k: optuna.distributions.json_to_distribution(v)
                for k, v in row.distributions.items()
            }
            study.add_trial(
                optuna.trial.create_trial(
                    params=row.params, distributions=distributions, value=row.value
                )
            )
        return study

    def search(self) -> list[TrialRow]:
        """Run the optimiser until ``evaluations`` trials are stored; returns all of them."""
        history = self.store.trials()
        study = self.study(history)
        total = self.settings.evaluations
        self.outcomes([()], self.search_episodes)  # the fault-free run every trial is paired with
        while len(history) < total:
            self.progress("search", len(history), total)
            batch = history[-1].batch + 1 if history else 0
            study.sampler = self.sampler(batch)
            asked = [study.ask() for _ in range(min(self.settings.batch, total - len(history)))]
            schedules = [suggest(trial, self.space) for trial in asked]
            base, *played = self.outcomes([(), *schedules], self.search_episodes)
            rows = []
            for trial, schedule, faulty in zip(asked, schedules, played, strict=True):
                value = float(assess(base, faulty, self.settings.objective).mean)
                study.tell(trial, value)
                rows.append(
                    TrialRow(
                        trial.number,
                        batch,
                        dict(trial.params),
                        {
                            k: optuna.distributions.distribution_to_json(d)
                            for k, d in trial.distributions.items()
                        },
                        schedule,
                        value,
                    )
                )
            self.store.put_evaluations([], rows)
            history.extend(rows)
        self.progress("search", len(history), total)
        return history

    # -- the whole job ----------------------------------------------------------------------------
    def searched(self) -> SearchResult:
        """Run the search (policies already prepared) and report its worst schedule."""
        trials = self.search()
        base = self.outcomes([()], self.search_episodes)[0]
        result = SearchResult(base, trials, None, None, None, None, False)
        if trials:
            result.worst = max(trials, key=lambda t: (t.value, -t.number))
            result.worst_damage = self.damage_of(result.worst.schedule)
        return result

    def compared(self) -> SearchResult:
        """The search as a baseline for another sampler's: searched, and its worst schedule
        checked on the fresh episodes (policies already prepared)."""
        result = self.searched()
        if result.worst is not None:
            result.check_worst = self.damage_of(result.worst.schedule, self.check_episodes)
        return result

    def run_all(self) -> SearchResult:
        """Prepare, search, shrink the worst schedule if it breaks, check on fresh episodes."""
        self.prepare()
        result = self.searched()
        worst = result.worst
        if worst is None or result.worst_damage is None:
            return result
        fresh = self.check_episodes
        if not result.worst_damage.breaks(self.settings.threshold):
            # the highest mean need not have the tightest interval: try the next few
            ranked = sorted(result.trials, key=lambda t: (-t.value, t.number))[1:TOP]
            breaking = next((t for t in ranked if self.breaks(t.schedule)), None)
            if breaking is None:
                result.check_worst = self.damage_of(worst.schedule, fresh)
                return result  # nothing broke the policy: nothing to shrink, the worst checked
            worst = result.worst = breaking
            result.worst_damage = self.damage_of(worst.schedule)

        minimal, log, local = shrink(
            worst.schedule, self._counted_breaks(), self.space, self.settings.shrink_evaluations
        )
        result.minimal, result.shrink_log, result.local_minimum = minimal, log, local
        self.progress("shrink", log.evaluations, log.evaluations)
        result.minimal_damage = self.damage_of(minimal)
        self.progress("check", 0, 1)
        result.check_worst = self.damage_of(worst.schedule, fresh)
        result.check_minimal = self.damage_of(minimal, fresh)
        base_fresh = self.outcomes([()], fresh)[0]
        result.check_base_success = float(np.mean([o.completed for o in base_fresh]))
        self.progress("check", 1, 1)
        return result

    def _counted_breaks(self) -> Callable[[Schedule], bool]:
        count = [0]

        def breaks(schedule: Schedule) -> bool:
            count[0] += 1
            self.progress("shrink", count[0], max(count[0], self.settings.shrink_evaluations))
            return self.breaks(schedule)

        return breaks

    def trace_episode(self, schedule: Schedule) -> dict[str, Any]:
        """One fresh episode the schedule damages most, traced with and without it: the
        episode's seeds, both records and both traces (the same seeds replay it:
        ``testbed.search.harm.with_schedule`` and ``testbed.campaign.run.episode_runtime``)."""
        from testbed.campaign.run import episode_runtime
        from testbed.search.harm import with_schedule

        fresh = self.check_episodes
        base, faulty = self.outcomes([(), schedule], fresh)
        diffs = [
            (
                float(b.completed) - float(f.completed),
                f.time - b.time,
                -f.episode,
                f.seed,
                f.episode,
            )
            for b, f in zip(base, faulty, strict=True)
        ]
        _, _, _, seed, episode = max(diffs)
        cell = next(c for c in self.cells if c.seed == seed)
        runs = {}
        for name, sched in (("fault_free", ()), ("with_schedule", schedule)):
            if cell.env is not None:  # a foreign env: traced by its runner, tick by tick
                runs[name] = _env_traced(with_schedule(cell, sched, episode + 1), episode)
                continue
            played = with_schedule(cell, sched, episode + 1)
            runtime = episode_runtime(played, self.checkpoints[seed], episode, trace=True)
            record = runtime.run()
            assert runtime.trace is not None
            runs[name] = {"record": record.as_row(), "trace": runtime.trace.events}
        return {
            "policy_seed": seed,
            "episode": episode,
            "episode_seed": cell.episode_seed(episode),
            "schedule": [e.model_dump(mode="json") for e in schedule],
            **runs,
        }


def _env_traced(cell: Cell, episode: int) -> dict[str, Any]:
    """Episode ``episode`` of a foreign env's cell played again with ``trace = True``: its
    record and its ticks (who decided, who was down, the actions applied)."""
    import dataclasses

    from testbed.campaign.envs import env_runner

    assert cell.env is not None
    traced = cell.env.model_copy(update={"run": cell.env.run.model_copy(update={"trace": True})})
    runner = env_runner(traced, cell.policy)
    try:
        played = runner.episode(
            cell.episode_seed(episode), cell.faults if cell.faults.faults else None
        )
    finally:
        runner.close()
    ticks = [dataclasses.asdict(t) for t in played.trace or ()]
    return {"record": played.record(traced.run.horizon).as_row(), "trace": ticks}
