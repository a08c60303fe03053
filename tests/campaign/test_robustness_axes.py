"""Every severity axis of the robustness campaign changes the fault process it names.

For each family of ``campaigns/robustness.toml``, a talkative random policy plays the same
episodes at the clean base and at the family's harshest level (team 1), and the counter
the family is about (drops for loss, delivery delays, crash events, slips, what robots
sense, decision instants ...) must move the stated way by a stated margin. An axis wired
to nothing, or to the wrong base fault, leaves its counter where the base has it. The
Gilbert-Elliott axis is checked at matched mean loss: its mildest and harshest levels
lose about as much, in longer bursts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from faults.schedule import FaultSchedule
from policies.base import Decision
from testbed.campaign.load import load_campaign
from testbed.campaign.schema import CampaignSpec, FamilySpec
from testbed.campaign.sweep import resolve
from testbed.runtime import Runtime, RuntimeConfig
from testbed.world.scenario import Scenario
from tests.runtime.test_faults_runtime import ChattyRandomPolicy

ROOT = Path(__file__).parents[2]
SPEC = load_campaign(ROOT / "campaigns" / "robustness.toml", import_targets=False)
SEEDS = (11, 12)
HORIZON = 120


class Probe(ChattyRandomPolicy):
    """The chatty random policy, keeping every observation it was handed."""

    def __init__(self, scenario: Scenario) -> None:
        super().__init__(scenario)
        self.seen: list[np.ndarray] = []

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        self.seen.append(np.array(obs, copy=True))
        return super().act(obs, robot, integrated, rng)


@dataclass
class Played:
    """What the episodes of one setting produced."""

    scenario: Scenario
    events: list[dict[str, Any]] = field(default_factory=list)
    seen: list[np.ndarray] = field(default_factory=list)
    byzantine: int = 0

    def count(self, event: str, **match: Any) -> int:
        return sum(
            1
            for e in self.events
            if e["event"] == event and all(e.get(k) == v for k, v in match.items())
        )

    def copies(self) -> int:
        return self.count("deliver") + self.count("drop")

    def delays(self) -> np.ndarray:
        return np.array([e["t"] - e["send_time"] for e in self.events if e["event"] == "deliver"])

    def decisions(self) -> dict[tuple[int, int], list[float]]:
        """Decision instants per (episode, robot)."""
        out: dict[tuple[int, int], list[float]] = {}
        for e in self.events:
            if e["event"] == "decide":
                out.setdefault((e["episode"], e["robot"]), []).append(e["t"])
        return out


def play(scenario: Scenario, runtime: RuntimeConfig, faults: FaultSchedule) -> Played:
    scenario = scenario.with_(horizon=HORIZON)
    config = runtime.model_copy(update={"trace": True})
    played = Played(scenario)
    for episode, seed in enumerate(SEEDS):
        probe = Probe(scenario)
        run = Runtime(scenario, probe, config, seed=seed, faults=faults)
        run.run()
        assert run.trace is not None
        played.events += [{**e, "episode": episode} for e in run.trace.events]
        played.seen += probe.seen
        played.byzantine += sum(c.byzantine for c in run.conditions)
    return played


def _family(name: str) -> FamilySpec:
    return next(f for f in SPEC.families if f.name == name)


def setting(spec: CampaignSpec, family: str | None, level: int) -> Played:
    """The team-1 sweep point at the base (``family`` None) or one family's level."""
    assignment: dict[str, Any] = {"team": 1}
    add: dict[str, float] = {}
    if family is not None:
        chosen = _family(family).levels()[level - 1]
        assignment |= chosen.set
        add = chosen.add
    return play(*resolve(spec, assignment, add))


def drop_share(reason: str) -> Callable[[Played], float]:
    return lambda p: p.count("drop", reason=reason) / max(p.copies(), 1)


def window(p: Played) -> int:
    return (2 * p.scenario.sight_radius + 1) ** 2


def noisy_share(p: Played) -> float:
    """Share of sensed box and robot entries that are not whole numbers (noise added)."""
    part = np.concatenate([o[:, : 2 * window(p)] for o in p.seen])
    return float(np.mean(np.abs(part - np.round(part)) > 1e-6))


def blank_share(p: Played) -> float:
    """Share of senses whose whole window is empty (a failed sense)."""
    part = np.concatenate([o[:, : 3 * window(p)] for o in p.seen])
    return float(np.mean(~part.any(axis=1)))


def interval_spread(p: Played) -> float:
    """Standard deviation of the time between one robot's successive decisions."""
    return float(np.std(np.concatenate([np.diff(t) for t in p.decisions().values()])))


def decision_count_spread(p: Played) -> float:
    """Spread of the number of decisions per robot (equal periods: nearly equal counts)."""
    return float(np.std([len(t) for t in p.decisions().values()]))


def first_decision(p: Played) -> float:
    """Mean time of each robot's first decision: its phase plus the decision latency."""
    return float(np.mean([t[0] for t in p.decisions().values()]))


def burst_length(p: Played) -> float:
    """Mean length of runs of consecutive lost copies on one link."""
    runs: list[int] = []
    current: dict[tuple[int, int, int], int] = {}
    for e in p.events:
        if e["event"] not in ("deliver", "drop") or e.get("duplicate"):
            continue
        link = (e["episode"], e["sender"], e["receiver"])
        if e["event"] == "drop" and e["reason"] == "loss":
            current[link] = current.get(link, 0) + 1
        elif current.get(link):
            runs.append(current.pop(link))
    runs += [n for n in current.values() if n]
    return float(np.mean(runs)) if runs else 0.0


def capacity(p: Played) -> float:
    return float(p.scenario.team.capacities.sum())


# family -> (measurement, how much it must rise from the base to the harshest level;
# a negative margin: how much it must fall)
MEASURES: dict[str, tuple[Callable[[Played], float], float]] = {
    "loss": (drop_share("loss"), 0.5),
    "delay": (lambda p: float(p.delays().mean()), 5.0),
    "delay_spread": (lambda p: float(p.delays().std()), 1.0),
    "duplication": (lambda p: p.count("deliver", duplicate=True) / max(p.copies(), 1), 0.3),
    "bandwidth": (drop_share("queue_full"), 0.3),
    "comm_range": (drop_share("out_of_range"), 0.3),
    "partition": (drop_share("partition"), 0.2),
    "crash_stop": (lambda p: float(p.count("crash", cause="crash_stop")), 1.0),
    "crash_recover": (lambda p: float(p.count("crash", cause="crash_recover")), 10.0),
    "sensor_noise": (noisy_share, 0.3),
    "sensor_dropout": (blank_share, 0.5),
    "actuator_slip": (lambda p: float(p.count("slip")), 100.0),
    "byzantine": (lambda p: float(p.byzantine), 2.0 * len(SEEDS)),
    "clock_jitter": (interval_spread, 0.2),
    "periods": (decision_count_spread, 10.0),
    "latency": (first_decision, 0.7),
    "disturbance": (capacity, -2.0),
}


@pytest.fixture(scope="module")
def base() -> Played:
    return setting(SPEC, None, 0)


def test_every_family_is_measured() -> None:
    assert {f.name for f in SPEC.families} == {*MEASURES, "loss_burst"}


@pytest.mark.parametrize("name", sorted(MEASURES))
def test_harshest_level_moves_its_counter(name: str, base: Played) -> None:
    measure, margin = MEASURES[name]
    harsh = setting(SPEC, name, len(_family(name).severity))
    before, after = measure(base), measure(harsh)
    if margin > 0:
        assert after >= before + margin, (name, before, after)
    else:
        assert after <= before + margin, (name, before, after)


def test_loss_bursts_grow_at_matched_mean_loss() -> None:
    levels = len(_family("loss_burst").severity)
    mild, harsh = setting(SPEC, "loss_burst", 1), setting(SPEC, "loss_burst", levels)
    lost = drop_share("loss")
    assert abs(lost(mild) - 0.5) < 0.06 and abs(lost(harsh) - 0.5) < 0.15
    assert burst_length(harsh) > 4 * burst_length(mild)
