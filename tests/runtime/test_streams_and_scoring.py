"""Named streams that cannot desynchronise, and the asynchronous runtime's scoring."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from faults.network import NetworkConfig
from faults.schedule import CrashRecover, FaultSchedule, SensorDropout, Targets
from policies.base import Decision, ScriptedPolicy
from policies.dqn import explore
from testbed.runtime import Runtime, RuntimeConfig
from testbed.world.scenario import Action, Boxes, Rewards, Scenario, Team


class Chase:
    """A deterministic policy (lift when a box is adjacent, else a fixed move), optionally
    epsilon-greedy: the exploring twin draws from its rng at every decision."""

    communicates = False

    def __init__(self, epsilon: float) -> None:
        self.name = f"chase_{epsilon}"
        self.epsilon = epsilon

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        side = 5
        boxes = obs[:, : side * side].reshape(-1, side, side)
        near = boxes[:, [1, 3, 2, 2], [2, 2, 1, 3]].max(axis=1) > 0
        greedy = np.where(near, int(Action.LIFT), int(Action.RIGHT) - robot % 4).astype(np.int64)
        return Decision(actions=explore(greedy, self.epsilon, rng) if self.epsilon else greedy)


def clock_instants(runtime: Runtime) -> tuple[list[tuple[float, int]], float]:
    assert runtime.trace is not None
    events = runtime.trace.events
    decides = [(e["t"], e["robot"]) for e in events if e["event"] == "decide"]
    return decides, events[-1]["t"]


def test_exploration_draws_do_not_move_clocks_or_faults() -> None:
    """An epsilon-greedy policy and its greedy twin decide at the very same instants, and
    the faults strike at the very same instants, though their actions differ."""
    scenario = Scenario(task_size=30, horizon=150)
    config = RuntimeConfig(jitter=0.3, latency=0.05, trace=True, network=NetworkConfig())
    faults = FaultSchedule(
        faults=(
            CrashRecover(robots=Targets(count=2), mtbf=20.0, mttr=4.0),
            SensorDropout(robots=Targets(ids=(0, 1)), p=0.5),
        )
    )
    runs = []
    for epsilon in (0.0, 0.3):
        runtime = Runtime(scenario, Chase(epsilon), config, seed=11, faults=faults)
        runtime.run()
        runs.append(runtime)
    (a, end_a), (b, end_b) = (clock_instants(r) for r in runs)
    end = min(end_a, end_b)
    a = [x for x in a if x[0] < end]
    b = [x for x in b if x[0] < end]
    assert len(a) > 100 and a == b

    def crashes(runtime: Runtime) -> list[tuple[float, str, int]]:
        assert runtime.trace is not None
        return [
            (e["t"], e["event"], e["robot"])
            for e in runtime.trace.events
            if e["event"] in ("crash", "recover") and e["t"] < end
        ]

    assert crashes(runs[0]) and crashes(runs[0]) == crashes(runs[1])
    moves = [[e["to"].tolist() for e in r.trace.events if e["event"] == "move"] for r in runs]
    assert moves[0] != moves[1]  # exploration really changed what the robots did


# -- scoring ------------------------------------------------------------------------------------
def gripping_world(
    phases: tuple[float, ...], horizon: float, table: list[list[int]], failed_lift: float = 1.0
) -> Runtime:
    """One heavy box (weight 2) at the centre of a 5x5 grid with one standard (1.0) and two
    disturbance (0.25) robots on three of its sides: together they hold 1.5 and never lift."""
    scenario = Scenario(
        grid_size=5,
        team=Team(standard=1, disturbance=2),
        boxes=Boxes(heavy_fraction=1.0, on_grid=1),
        task_size=1,
        rewards=Rewards(step_cost=0.01, failed_lift=failed_lift),
        horizon=10,
    )
    config = RuntimeConfig(phase=phases, horizon=horizon, grip_window=0.5, trace=True)
    runtime = Runtime(scenario, ScriptedPolicy(np.array(table)), config, seed=0)
    state = runtime.state
    runtime.state = dataclasses.replace(
        state,
        robot_pos=np.array([[[1, 2], [3, 2], [2, 1]]]),
        box_pos=np.array([[[2, 2]]]),
        box_weight=np.array([[2.0]]),
        box_active=np.array([[True]]),
    )
    return runtime


def test_a_failed_grip_is_charged_once() -> None:
    """Three overlapping grips that never reach the weight: three failed lifts, and the
    return charges each once (re-applying the lift rule at every new grip charged the
    still-held grips again: 1 + 2 + 3 = 6)."""
    lift = int(Action.LIFT)
    runtime = gripping_world((0.0, 0.1, 0.2), horizon=0.9, table=[[lift, lift, lift]])
    record = runtime.run()
    assert record.decisions == 3
    assert record.failed_lifts == 3
    assert record.boxes_lifted == 0
    assert record.team_return == pytest.approx(-3 * 1.0 - 3 * 0.01)


def test_expired_grips_count_once_each_and_decisions_pay_the_step_cost() -> None:
    """Robot 0 lifts at t = 0, 1, 2 (each grip expires after 0.5 alone), then stays; the
    others stay throughout. Known count: 3 failed lifts, 3 x 2 + ... decisions."""
    lift, stay = int(Action.LIFT), int(Action.STAY)
    table = [[lift, stay, stay]] * 3 + [[stay, stay, stay]] * 2
    runtime = gripping_world((0.0, 0.0, 0.0), horizon=4.5, table=table, failed_lift=0.5)
    record = runtime.run()
    assert record.decisions == 3 * 5  # t = 0, 1, 2, 3, 4 for each robot
    assert record.failed_lifts == 3
    assert record.team_return == pytest.approx(-3 * 0.5 - 15 * 0.01)


def test_a_lift_pays_its_reward_and_no_failure() -> None:
    """The standard robot alone cannot lift the heavy box; with the box made light, its
    grip lifts it at once: one lift, no failed lift, reward minus one step cost."""
    lift = int(Action.LIFT)
    runtime = gripping_world((0.0, 0.5, 0.5), horizon=0.9, table=[[lift, 0, 0]])
    runtime.state = dataclasses.replace(runtime.state, box_weight=np.array([[1.0]]))
    record = runtime.run()
    assert record.completed and record.completion_time == 0.0
    assert record.failed_lifts == 0
    assert record.team_return == pytest.approx(1.0 - 0.01)


def test_no_decision_at_the_horizon_instant() -> None:
    """With zero phase and no jitter robots wake exactly at the horizon; the episode is
    over then: 10 decisions each over a horizon of 10 periods, as in the batched world."""
    scenario = Scenario(task_size=50, horizon=10)
    record = Runtime(scenario, ScriptedPolicy(np.zeros((20, 6))), RuntimeConfig(phase="zero")).run()
    assert record.decisions == 6 * 10


def test_lockstep_refuses_what_its_barrier_cannot_honour() -> None:
    """Periods other than the tick length are refused; a robot cannot stop under the
    barrier (it would wait for it forever)."""
    with pytest.raises(ValueError, match="periods must all equal period"):
        RuntimeConfig(lockstep=True, phase="zero", periods=(2.0,) * 6)
    runtime = Runtime(
        Scenario(), ScriptedPolicy(np.zeros((5, 6))), RuntimeConfig(lockstep=True, phase="zero")
    )
    with pytest.raises(RuntimeError, match="cannot stop"):
        runtime.crash(0, "test")
