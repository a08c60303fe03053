"""A hand-written communicating heuristic: robots say what they see and plan lifts on it.

:class:`SharingGreedyPolicy` talks CE-DQN's message format (``policies.messages``: the
sender's cell and capacity, and the boxes in its sight) and sends at every decision,
so set beside CE-DQN on the same channel it tells what the protocol carries from what
a learner makes of it. Each robot, at each decision:

1. knows the boxes in its own sight and what the latest message of each teammate
   reports (``messages.decode_integrated``): the teammate's cell and the boxes it saw;
2. if it cannot lift the lightest box alone, it is a *scout*: it walks to a vantage
   point and stays there, the k-th scout (by robot index) to the k-th cell of a greedy
   cover of the grid by its sight window, so the scouts' windows together see most of
   the grid;
3. otherwise it plans lifts with the oracle's rule (``baselines.plan_lifts``) on what it
   knows, over itself and the lifters it has heard from (at their last reported cell),
   walks to its side of its box and lifts once there: a robot keeps lifting while it
   waits for its partner, for at most ``max_wait`` decisions, then walks away at random
   for ``cooldown`` decisions, as the greedy baseline does;
4. a lifter with no box to go to walks at random.

Everything it uses is in its own observation and its messages, so with every message
lost it is a lone greedy robot that sees only its own sight.
"""

from __future__ import annotations

import numpy as np

from policies.base import Decision
from policies.baselines import MOVES, Cell, moves_towards, plan_lifts
from policies.messages import MessageFormat, decode_integrated
from testbed.world.observe import window_offsets
from testbed.world.rules import LIFT_TOLERANCE
from testbed.world.scenario import ACTION_DELTAS, Action, Scenario


class SharingGreedyPolicy(MessageFormat):
    """Scouts that hold vantage points and lifters that plan on what they are told."""

    name = "sharing_greedy"
    communicates = True

    def __init__(self, scenario: Scenario, max_wait: int = 10, cooldown: int = 3) -> None:
        super().__init__(scenario)
        self.max_wait, self.cooldown = max_wait, cooldown
        self.g = scenario.grid_size
        self.side = 2 * scenario.sight_radius + 1
        self._dr, self._dc = window_offsets(scenario.sight_radius)
        capacities = scenario.team.capacities
        lightest = min(scenario.boxes.light_weight, scenario.boxes.heavy_weight)
        self.capacities = [float(c) for c in capacities]
        self.lifters = {i for i, c in enumerate(capacities) if c >= lightest - LIFT_TOLERANCE}
        sights = scenario.sights
        scouts = [i for i in range(scenario.n_robots) if i not in self.lifters]
        self.vantage: dict[int, Cell] = dict(
            zip(scouts, vantage_points(self.g, [int(sights[i]) for i in scouts]), strict=True)
        )
        self.waits: dict[tuple[int, int], int] = {}

    def reset(self, batch_rows: np.ndarray | None = None) -> None:
        """Forget the wait counters (of every row when ``batch_rows`` is None)."""
        if batch_rows is None:
            self.waits.clear()
            return
        rows = {int(k) for k in batch_rows}
        self.waits = {key: v for key, v in self.waits.items() if key[0] not in rows}

    def act(
        self,
        obs: np.ndarray,
        robot: np.ndarray,
        integrated: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> Decision:
        """Counters are keyed by (batch row, robot index): at batch 1, by robot index."""
        if rng is None:
            raise ValueError("SharingGreedyPolicy needs an explicit rng (random walk)")
        obs = np.asarray(obs, dtype=np.float32)
        heard = np.zeros((len(obs), self.integrated_size), dtype=np.float32)
        if integrated is not None:
            heard = np.asarray(integrated, dtype=np.float32)
        actions = np.empty(len(obs), dtype=np.int64)
        for k, (o, i) in enumerate(zip(obs, np.asarray(robot), strict=True)):
            actions[k] = self._one(o, heard[k], int(i), (k, int(i)), rng)
        alive = np.any(obs != 0, axis=-1)
        return Decision(actions=actions, send=alive, message=self.encode(obs))

    def _one(
        self,
        o: np.ndarray,
        heard_row: np.ndarray,
        i: int,
        key: tuple[int, int],
        rng: np.random.Generator,
    ) -> int:
        scale = max(self.g - 1, 1)
        here = (round(float(o[-3]) * scale), round(float(o[-2]) * scale))
        w = self.side * self.side
        seen_boxes = np.nonzero(o[:w] > 0)[0]
        seen_robots = np.nonzero(o[w : 2 * w] > 0)[0]
        heard = decode_integrated(heard_row, i, self.scenario)
        boxes = dict(heard.boxes)
        for x in seen_boxes:  # its own eyes win over what it was told
            boxes[(here[0] + int(self._dr[x]), here[1] + int(self._dc[x]))] = float(o[x])
        robots = {cell for _, cell, _ in heard.teammates.values()}
        robots |= {(here[0] + int(self._dr[x]), here[1] + int(self._dc[x])) for x in seen_robots}
        if i in self.vantage:
            goal = self.vantage[i]
            return (
                int(Action.STAY) if here == goal else step_towards(here, goal, boxes, robots, rng)
            )

        wait = self.waits.get(key, 0)
        if wait < 0:  # walking away after giving up on a heavy box
            self.waits[key] = wait + 1
            return int(rng.choice(MOVES))
        cells = {j: cell for j, (_, cell, _) in heard.teammates.items() if j in self.lifters}
        cells[i] = here
        order = sorted(cells)
        box_cells = sorted(boxes)
        plans = plan_lifts(
            [cells[j] for j in order],
            [self.capacities[j] for j in order],
            set(range(len(order))),
            box_cells,
            [boxes[c] for c in box_cells],
            self.g,
        )
        me = order.index(i)
        mine = next((plan for plan in plans if me in plan.team), None)
        if mine is None or me not in mine.goals:
            self.waits[key] = 0
            return int(rng.choice(MOVES))
        goal = mine.goals[me]
        if here != goal:
            self.waits[key] = 0
            return step_towards(here, goal, boxes, robots - {here}, rng)
        if boxes[mine.box] > self.capacities[i] + LIFT_TOLERANCE:  # waiting for help
            wait += 1
            if wait > self.max_wait:
                self.waits[key] = -self.cooldown
                return int(rng.choice(MOVES))
        self.waits[key] = wait
        return int(Action.LIFT)


def step_towards(
    here: Cell,
    goal: Cell,
    boxes: dict[Cell, float],
    robots: set[Cell],
    rng: np.random.Generator,
) -> int:
    """A move that shortens the Manhattan distance to ``goal`` onto a cell not known to
    hold a box or a robot (the longer axis first), else a random move."""
    for a in moves_towards(goal[0] - here[0], goal[1] - here[1]):
        mr, mc = ACTION_DELTAS[a]
        cell = (here[0] + int(mr), here[1] + int(mc))
        if cell not in boxes and cell not in robots:
            return int(a)
    return int(rng.choice(MOVES))


def vantage_points(g: int, sights: list[int]) -> list[Cell]:
    """One cell per scout, in order: each the cell whose window of that scout's sight
    covers the most grid cells not yet covered by the earlier scouts' (row-major first
    among equals)."""
    covered = np.zeros((g, g), dtype=bool)
    points: list[Cell] = []
    for s in sights:
        best, gain = (g // 2, g // 2), -1
        for r in range(g):
            for c in range(g):
                window = covered[max(r - s, 0) : r + s + 1, max(c - s, 0) : c + s + 1]
                new = window.size - int(window.sum())
                if new > gain and (r, c) not in points:
                    best, gain = (r, c), new
        points.append(best)
        r, c = best
        covered[max(r - s, 0) : r + s + 1, max(c - s, 0) : c + s + 1] = True
    return points
