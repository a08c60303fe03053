"""A literal, slow reference of the rules, written straight from DESIGN.md section 3.

One world, plain Python lists and loops, no numpy tricks. It consumes the same
episode draws (``testbed.world.state.draw_episode``) as the batched world: those are
the seed-to-numbers mapping, not rules. Everything else is re-derived here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from testbed.world.scenario import Scenario
from testbed.world.state import EpisodeDraws

MOVES = {1: (-1, 0), 2: (1, 0), 3: (0, -1), 4: (0, 1)}
LIFT = 5
LIFT_ORDER = [(-1, 0), (1, 0), (0, -1), (0, 1)]  # up, down, left, right
# Rule 2's absolute tolerance: lifted when the summed capacity >= weight - 1e-9, so that
# float sums of decimal capacities (0.7 + 0.1 + 0.1 + 0.1 < 1.0) lift what they should.
# Restated here, not imported, like every other rule of this reference.
LIFT_TOLERANCE = 1e-9


@dataclass
class RefBox:
    row: int
    col: int
    weight: float


@dataclass
class RefWorld:
    scenario: Scenario
    draws: EpisodeDraws
    robots: list[tuple[int, int]] = field(default_factory=list)
    alive: list[bool] = field(default_factory=list)
    capacity: list[float] = field(default_factory=list)
    slots: list[RefBox | None] = field(default_factory=list)
    spawned: int = 0
    lifted: int = 0
    t: int = 0

    def __post_init__(self) -> None:
        sc = self.scenario
        self.capacity = [float(c) for c in sc.team.capacities]
        for i in range(sc.n_robots):
            self.robots.append(self._pick_free(float(self.draws.robot_u[i])))
            self.alive.append(True)
        for _ in range(sc.boxes_on_grid):
            self.slots.append(self._next_box())

    # -- placement: the floor(u * n_free)-th free cell in row-major order --
    def _occupied(self) -> set[tuple[int, int]]:
        cells = set(self.robots)
        cells |= {(b.row, b.col) for b in self.slots if b is not None}
        return cells

    def _pick_free(self, u: float) -> tuple[int, int]:
        g = self.scenario.grid_size
        taken = self._occupied()
        free = [(r, c) for r in range(g) for c in range(g) if (r, c) not in taken]
        return free[min(int(u * len(free)), len(free) - 1)]

    def _next_box(self) -> RefBox:
        k = self.spawned
        r, c = self._pick_free(float(self.draws.box_u[k]))
        self.spawned += 1
        return RefBox(r, c, float(self.draws.box_weight[k]))

    def kill(self, robot: int) -> None:
        self.alive[robot] = False

    def step(self, actions: list[int]) -> tuple[list[float], bool, bool]:
        sc = self.scenario
        g = sc.grid_size
        n = sc.n_robots
        acts = [a if self.alive[i] else 0 for i, a in enumerate(actions)]
        box_at = {(b.row, b.col): s for s, b in enumerate(self.slots) if b is not None}

        # lifts, on start-of-step positions
        gripped: dict[int, int] = {}
        for i in range(n):
            if acts[i] != LIFT:
                continue
            r, c = self.robots[i]
            for dr, dc in LIFT_ORDER:
                if (r + dr, c + dc) in box_at:
                    gripped[i] = box_at[(r + dr, c + dc)]
                    break
        lifted_slots = set()
        for s, box in enumerate(self.slots):
            if box is None:
                continue
            helpers = [i for i in gripped if gripped[i] == s]
            total = 0.0
            for i in helpers:
                total += self.capacity[i]
            if helpers and total >= box.weight - LIFT_TOLERANCE:
                lifted_slots.add(s)

        # moves, on start-of-step positions
        targets: dict[int, tuple[int, int]] = {}
        for i in range(n):
            if acts[i] in MOVES:
                dr, dc = MOVES[acts[i]]
                targets[i] = (self.robots[i][0] + dr, self.robots[i][1] + dc)
        occupied = self._occupied()
        new_robots = list(self.robots)
        for i, (r, c) in targets.items():
            inside = 0 <= r < g and 0 <= c < g
            contested = any(j != i and targets[j] == (r, c) for j in targets)
            if inside and (r, c) not in occupied and not contested:
                new_robots[i] = (r, c)

        # rewards
        rewards = []
        for i in range(n):
            if not self.alive[i]:
                rewards.append(0.0)
                continue
            reward = 0.0
            if i in gripped and gripped[i] in lifted_slots:
                helpers = sum(1 for j in gripped if gripped[j] == gripped[i])
                reward += sc.rewards.lift / helpers
            elif acts[i] == LIFT:
                reward -= sc.rewards.failed_lift
            reward -= sc.rewards.step_cost
            rewards.append(reward)

        # apply: robots move, lifted boxes leave, new boxes spawn slot by slot
        self.robots = new_robots
        for s in sorted(lifted_slots):
            self.slots[s] = None
            self.lifted += 1
        for s in range(len(self.slots)):
            if self.slots[s] is None and self.spawned < sc.task_size:
                self.slots[s] = self._next_box()
        self.t += 1
        terminated = self.lifted >= sc.task_size
        truncated = not terminated and self.t >= sc.horizon
        return rewards, terminated, truncated

    def observe(self, i: int) -> list[float]:
        sc = self.scenario
        g, rad = sc.grid_size, sc.sight_radius
        if not self.alive[i]:
            return [0.0] * (3 * (2 * rad + 1) ** 2 + 3)
        r0, c0 = self.robots[i]
        kind_sight = getattr(sc.team, f"{sc.team.kinds[i]}_sight")
        sight = rad if kind_sight is None else kind_sight
        box_w = {(b.row, b.col): b.weight for b in self.slots if b is not None}
        boxes, robots, obstacles = [], [], []
        for dr in range(-rad, rad + 1):
            for dc in range(-rad, rad + 1):
                if max(abs(dr), abs(dc)) > sight:  # beyond this robot's sight: all 0
                    boxes.append(0.0)
                    robots.append(0.0)
                    obstacles.append(0.0)
                    continue
                r, c = r0 + dr, c0 + dc
                inside = 0 <= r < g and 0 <= c < g
                boxes.append(box_w.get((r, c), 0.0))
                robot_here = [j for j in range(sc.n_robots) if self.robots[j] == (r, c)]
                cap = 0.0
                obstacle = 0.0 if inside else 1.0
                for j in robot_here:
                    if j == i:
                        continue
                    if self.alive[j]:
                        cap = self.capacity[j]
                    else:
                        obstacle = 1.0
                robots.append(cap)
                obstacles.append(obstacle)
        scale = max(g - 1, 1)
        return boxes + robots + obstacles + [r0 / scale, c0 / scale, self.capacity[i]]
