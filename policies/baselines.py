"""Baselines: a greedy heuristic on local observations, and a centralized oracle.

* :class:`GreedyPolicy` follows the policy protocol and sees only a robot's
  own observation: walk towards the nearest visible box, lift when 4-adjacent
  (keep lifting — that is how a robot waits for help on a heavy box — for at
  most ``max_wait`` steps, then walk away at random for ``cooldown`` steps),
  and random-walk when no box is in sight.
* :class:`OracleController` sees the full :class:`WorldState` and so cannot
  use the local-observation protocol; ``act_state(state, scenario)`` returns
  actions for every robot. It assigns robots to boxes (enough capacity per
  box, nearest robots first), sends each to a distinct free side of its box
  along a Manhattan-shortest path, avoiding collisions greedily, and lifts
  once all of a box's robots are in place. It is the upper bound any
  decentralized policy is measured against.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from policies.base import Decision
from testbed.world.observe import window_offsets
from testbed.world.rules import LIFT_TOLERANCE
from testbed.world.scenario import ACTION_DELTAS, LIFT_SEARCH_ORDER, Action, Scenario
from testbed.world.state import WorldState

MOVES = (Action.UP, Action.DOWN, Action.LEFT, Action.RIGHT)
Cell = tuple[int, int]


def moves_towards(dr: int, dc: int) -> list[Action]:
    """The moves that shorten an offset ``(dr, dc)`` to a target, the longer axis first
    (rows first among equals)."""
    options = []
    if dr:
        options.append(Action.DOWN if dr > 0 else Action.UP)
    if dc:
        options.append(Action.RIGHT if dc > 0 else Action.LEFT)
    if len(options) == 2 and abs(dc) > abs(dr):
        options.reverse()
    return options


class GreedyPolicy:
    """Nearest-box heuristic with bounded waiting; state per (batch row, robot)."""

    name = "greedy"
    communicates = False

    def __init__(self, scenario: Scenario, max_wait: int = 10, cooldown: int = 3) -> None:
        self.scenario = scenario
        self.max_wait, self.cooldown = max_wait, cooldown
        self.side = 2 * scenario.sight_radius + 1
        self._dr, self._dc = window_offsets(scenario.sight_radius)
        self.waits: dict[tuple[int, int], int] = {}

    def reset(self) -> None:
        """Forget all wait counters (call between episodes)."""
        self.waits.clear()

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        """Counters are keyed by (batch row, robot index): at batch 1, by robot index."""
        if rng is None:
            raise ValueError("GreedyPolicy needs an explicit rng (random walk)")
        actions = np.empty(len(obs), dtype=np.int64)
        for k, (o, i) in enumerate(zip(np.asarray(obs), np.asarray(robot), strict=True)):
            actions[k] = self._one(o, (k, int(i)), rng)
        return Decision(actions=actions)

    def _one(self, o: np.ndarray, key: tuple[int, int], rng: np.random.Generator) -> int:
        w = self.side * self.side
        boxes, robots, obstacles = o[:w], o[w : 2 * w], o[2 * w : 3 * w]
        wait = self.waits.get(key, 0)
        if wait < 0:  # walking away after giving up on a heavy box
            self.waits[key] = wait + 1
            return int(rng.choice(MOVES))
        seen = np.nonzero(boxes > 0)[0]
        if seen.size == 0:
            self.waits[key] = 0
            return int(rng.choice(MOVES))
        dist = np.abs(self._dr[seen]) + np.abs(self._dc[seen])
        nearest = seen[np.argmin(dist)]
        dr, dc = int(self._dr[nearest]), int(self._dc[nearest])
        if abs(dr) + abs(dc) == 1:
            if boxes[nearest] > o[-1]:  # too heavy alone: wait (keep lifting) for a while
                wait += 1
                if wait > self.max_wait:
                    self.waits[key] = -self.cooldown
                    return int(rng.choice(MOVES))
            self.waits[key] = wait
            return int(Action.LIFT)
        self.waits[key] = 0
        blocked = (boxes > 0) | (robots > 0) | (obstacles > 0)
        r = self.scenario.sight_radius
        for a in moves_towards(dr, dc):
            mr, mc = ACTION_DELTAS[a]
            if not blocked[(r + mr) * self.side + (r + mc)]:
                return int(a)
        return int(rng.choice(MOVES))


class OracleController:
    """Centralized controller on the full state: the upper bound. ``act_state`` -> [B, N]."""

    name = "oracle"

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(np.random.SeedSequence(seed))

    def act_state(self, state: WorldState, scenario: Scenario) -> np.ndarray:
        return np.stack([self._world(state, w, scenario) for w in range(state.batch_size)]).astype(
            np.int64
        )

    def _world(self, state: WorldState, w: int, scenario: Scenario) -> np.ndarray:
        g = scenario.grid_size
        n = state.robot_pos.shape[1]
        pos = state.robot_pos[w]
        alive = state.alive[w]
        cap = state.capacity[w]
        boxes = [int(m) for m in np.nonzero(state.box_active[w])[0]]
        box_cells = {tuple(state.box_pos[w, m]) for m in boxes}
        robot_cells = {tuple(p) for p in pos}
        actions = np.full(n, int(Action.STAY))
        plans = plan_lifts(
            [(int(pos[i, 0]), int(pos[i, 1])) for i in range(n)],
            [float(c) for c in cap],
            {i for i in range(n) if alive[i] and cap[i] > 0},
            [(int(state.box_pos[w, m, 0]), int(state.box_pos[w, m, 1])) for m in boxes],
            [float(state.box_weight[w, m]) for m in boxes],
            g,
        )
        claimed: set[tuple[int, int]] = set()
        for plan in plans:
            arrived = all(tuple(pos[i]) == plan.goals.get(i) for i in plan.team)
            arrived = arrived and len(plan.goals) == len(plan.team)
            for i in plan.team:
                here = (int(pos[i, 0]), int(pos[i, 1]))
                if arrived:
                    actions[i] = int(Action.LIFT)
                elif i in plan.goals and here != plan.goals[i]:
                    actions[i] = self._step_towards(
                        here, plan.goals[i], g, box_cells, robot_cells, claimed
                    )
        # idle robots wander (and always step off a box side) so they never block a lift
        busy = {i for plan in plans for i in plan.team}
        for i in range(n):
            here = (int(pos[i, 0]), int(pos[i, 1]))
            on_side = _first_box(here, box_cells) is not None
            if i not in busy and alive[i] and (on_side or self.rng.random() < 0.5):
                actions[i] = int(MOVES[int(self.rng.integers(len(MOVES)))])
        return actions

    def _step_towards(
        self,
        here: tuple[int, int],
        goal: tuple[int, int],
        g: int,
        box_cells: set[tuple[int, int]],
        robot_cells: set[tuple[int, int]],
        claimed: set[tuple[int, int]],
    ) -> int:
        dist = abs(goal[0] - here[0]) + abs(goal[1] - here[1])
        better: list[tuple[int, tuple[int, int]]] = []
        other: list[tuple[int, tuple[int, int]]] = []
        for move in MOVES:
            a = int(move)
            dr, dc = ACTION_DELTAS[a]
            cell = (here[0] + int(dr), here[1] + int(dc))
            if not (0 <= cell[0] < g and 0 <= cell[1] < g):
                continue
            if cell in box_cells or cell in robot_cells or cell in claimed:
                continue
            d = abs(goal[0] - cell[0]) + abs(goal[1] - cell[1])
            (better if d < dist else other).append((a, cell))
        if better:
            a, cell = better[0]
        elif other and self.rng.random() < 0.5:
            a, cell = other[int(self.rng.integers(len(other)))]
        else:
            return int(Action.STAY)
        claimed.add(cell)
        return int(a)


@dataclass(frozen=True)
class LiftPlan:
    """Who lifts one box, and the free side of the box each of them stands on."""

    box: Cell
    team: tuple[int, ...]
    goals: dict[int, Cell]


def plan_lifts(
    robot_cells: Sequence[Cell],
    capacities: Sequence[float],
    free: set[int],
    box_cells: Sequence[Cell],
    box_weights: Sequence[float],
    g: int,
) -> list[LiftPlan]:
    """Assign robots of ``free`` to boxes, cheapest box first: each box gets the strongest
    free robots (nearest among equals) until their capacity reaches its weight (rule 2's
    test, at most four: one per side), a box's cost being its farthest member's
    Manhattan distance; then each member, nearest first, takes the nearest free side of
    the box on which the lift rule grips that box (its first adjacent box). The oracle
    plans on the true state, the sharing heuristic on what it has been told."""
    free = set(free)
    occupied = set(box_cells)
    remaining = list(range(len(box_cells)))
    plans: list[LiftPlan] = []
    while remaining and free:
        best: tuple[float, int, list[int]] | None = None
        for m in remaining:
            br, bc = box_cells[m]
            dist = {i: abs(robot_cells[i][0] - br) + abs(robot_cells[i][1] - bc) for i in free}
            # strongest robots first (fewest helpers), nearest among equals
            order = sorted(free, key=lambda i: (-float(capacities[i]), dist[i]))
            team: list[int] = []
            total, cost = 0.0, 0.0
            for i in order:
                if total >= box_weights[m] - LIFT_TOLERANCE:  # rule 2's test
                    break
                team.append(i)
                total += capacities[i]
                cost = max(cost, float(dist[i]))
            enough = total >= box_weights[m] - LIFT_TOLERANCE and len(team) <= 4
            if enough and (best is None or cost < best[0]):
                best = (cost, m, team)
        if best is None:
            break
        _, m, team = best
        remaining.remove(m)
        free -= set(team)
        box = box_cells[m]
        sides = [
            (box[0] + int(dr), box[1] + int(dc))
            for dr, dc in LIFT_SEARCH_ORDER
            if 0 <= box[0] + dr < g and 0 <= box[1] + dc < g
        ]
        # a side is usable if the lift rule there grips this box (first adjacent box)
        sides = [s for s in sides if _first_box(s, occupied) == box and s not in occupied]
        goals: dict[int, Cell] = {}
        to_box = {
            i: abs(robot_cells[i][0] - box[0]) + abs(robot_cells[i][1] - box[1]) for i in team
        }
        for i in sorted(team, key=lambda i: to_box[i]):
            options = [s for s in sides if s not in goals.values()]
            if not options:
                break
            here = robot_cells[i]
            goals[i] = min(options, key=lambda s: abs(s[0] - here[0]) + abs(s[1] - here[1]))
        plans.append(LiftPlan(box, tuple(team), goals))
    return plans


def _first_box(cell: tuple[int, int], box_cells: set[tuple[int, int]]) -> tuple[int, int] | None:
    for dr, dc in LIFT_SEARCH_ORDER:
        c = (cell[0] + int(dr), cell[1] + int(dc))
        if c in box_cells:
            return c
    return None


def evaluate_oracle(
    scenario: Scenario, episodes: int = 100, seed: int = 0, n_worlds: int = 50
) -> list[dict[str, float]]:
    """Run the oracle for ``episodes`` episodes; rows like ``policies.lockstep``'s."""
    from testbed.world.batched import BatchedWorld

    b = min(episodes, n_worlds)
    world = BatchedWorld(scenario, b)
    world.reset(np.random.SeedSequence(seed).spawn(2)[0].spawn(b))
    oracle = OracleController(seed)
    rows: list[dict[str, float]] = []
    started, active = b, np.ones(b, dtype=bool)
    ret = np.zeros(b)
    while active.any():
        result = world.step(oracle.act_state(world.state, scenario))
        ret += result.rewards.sum(axis=1)
        done = result.info["done"] & active
        for w in np.nonzero(done)[0]:
            t = float(result.info["t"][w])
            ok = bool(result.terminated[w])
            rows.append(
                {
                    "success": float(ok),
                    "completion_time": t if ok else np.nan,
                    "length": t,
                    "return": float(ret[w]),
                    "messages_per_step": 0.0,
                }
            )
            if started < episodes:
                started += 1
            else:
                active[w] = False
        ret[done] = 0.0
    return rows[:episodes]
