"""The rulebook: one pure transition for B worlds at once.

``step(state, actions, scenario) -> (state, outcome)``. Within a step, every
rule reads the positions at the start of the step:

1. Dead robots act as ``stay``. They keep their cell as an obstacle.
2. Lifts: a lifting robot grips the first box 4-adjacent to it in the order
   up, down, left, right. A box is lifted when the summed capacity of the
   robots gripping it is at least its weight, up to ``LIFT_TOLERANCE``:
   lifted when ``capacity >= weight - LIFT_TOLERANCE``, so a float sum of
   decimal capacities (0.7 + 0.1 + 0.1 + 0.1 = 0.9999999999999999) lifts a
   box of weight 1.0. A lift that lifts nothing fails.
3. Moves: a move succeeds only if its target is inside the grid, holds no
   box and no robot now, and no other robot targets the same cell;
   otherwise the robot stays (a blocked move, counted as a collision).
4. Lifted boxes leave the grid. Each empty box slot, in slot order, gets the
   next box of the episode's queue on a free cell (after moves), while fewer
   than K boxes have been spawned.
5. Rewards per live robot: an equal share of ``rewards.lift`` for each box
   it helped lift, minus ``step_cost``, minus ``failed_lift`` for a failed
   lift. Message costs are charged by whoever sends messages.
6. The main task is done (terminated) when K boxes are lifted; otherwise the
   episode is truncated when ``t`` reaches the horizon.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from testbed.world.scenario import ACTION_DELTAS, LIFT_SEARCH_ORDER, Action, Rewards, Scenario
from testbed.world.state import WorldState, take_free_cell


@dataclass(frozen=True)
class Outcome:
    """What happened in one step, per world and per robot."""

    rewards: np.ndarray  # float64 [B, N]
    lifted_now: np.ndarray  # int64 [B]; boxes lifted this step
    lift_success: np.ndarray  # bool [B, N]; robot took part in a lift that succeeded
    lift_failed: np.ndarray  # bool [B, N]; robot tried to lift and nothing was lifted
    lift_capacity: np.ndarray  # float64 [B, M]; summed capacity gripping each slot
    lifted_slots: np.ndarray  # bool [B, M]; slots whose box was lifted this step
    lifted_weight: np.ndarray  # float64 [B, M]; weight of each lifted box, else 0
    collided: np.ndarray  # bool [B, N]; a move was blocked
    terminated: np.ndarray  # bool [B]; K boxes lifted
    truncated: np.ndarray  # bool [B]; horizon reached first


# ---------------------------------------------------------------- compiled rules
#
# The rules below are plain loops over worlds and robots, compiled by numba
# (``NUMBA_DISABLE_JIT=1`` runs the very same code as Python, for debugging).
# They follow the numbered rules of the module docstring one by one.
# ``tests/world/test_rules_reference.py`` holds them equal, step by step, to a
# literal reference written straight from DESIGN.md.

_OK, _BAD_ACTION, _NO_FREE_CELL = 0, 1, 2
_STAY, _RIGHT, _LIFT = int(Action.STAY), int(Action.RIGHT), int(Action.LIFT)
_STAYS, _OUTSIDE, _BLOCKED = -1, -2, -3  # no move / a target off the grid / a held target
_LIFT_ORDER = LIFT_SEARCH_ORDER  # up, down, left, right
_MOVES = ACTION_DELTAS

#: Absolute tolerance of rule 2: a box is lifted when the summed capacity of its
#: grippers is ``>= weight - LIFT_TOLERANCE``. Capacities are summed as floats, and
#: decimal capacities are not exact in binary (0.7 + 0.1 + 0.1 + 0.1 is
#: 0.9999999999999999, short of 1.0 by one ulp). Capacities and weights are at most
#: ~1e3 (``Scenario`` caps them at 100), where float64 rounding error of a sum of a few
#: terms is ~1e-13, so 1e-9 absorbs it while staying far below any meaningful
#: difference of capacity. A rule constant, not a ``Scenario`` field: scenarios are
#: hashed into training-cache keys. The compiled kernel reads it as a global (numba
#: freezes it at compile time; the cache is keyed on this file, so editing it recompiles).
LIFT_TOLERANCE = 1e-9


@njit(cache=True)
def _target(robot_pos: np.ndarray, b: int, i: int, action: int, g: int) -> int:
    """The flat cell robot ``i`` of world ``b`` moves toward, ``_STAYS`` or ``_OUTSIDE``."""
    if action == _STAY or action > _RIGHT:
        return _STAYS
    r = robot_pos[b, i, 0] + _MOVES[action, 0]
    c = robot_pos[b, i, 1] + _MOVES[action, 1]
    return r * g + c if 0 <= r < g and 0 <= c < g else _OUTSIDE


@njit(cache=True)
def _box_at(box_pos: np.ndarray, box_active: np.ndarray, b: int, r: int, c: int) -> int:
    """The active slot whose box is on cell (r, c) of world ``b``, or -1."""
    for slot in range(box_active.shape[1]):
        if box_active[b, slot] and box_pos[b, slot, 0] == r and box_pos[b, slot, 1] == c:
            return slot
    return -1


@njit(cache=True)
def transition_scratch(n: int, m: int, g: int) -> tuple[np.ndarray, ...]:
    """The per-world working arrays of :func:`_transition_worlds` for N robots, M slots
    and a G x G grid: allocated per call by :func:`step`, once per loop by a caller that
    steps many times (``BatchedWorld.rollout``)."""
    return (
        np.empty(n, dtype=np.int64),  # actions, dead robots' as stay
        np.empty(n, dtype=np.int64),  # the slot each robot grips, or -1
        np.empty(m, dtype=np.int64),  # robots gripping each slot
        np.empty(n, dtype=np.int64),  # each robot's target cell
        np.empty(g * g, dtype=np.bool_),  # cells held
    )


@njit(cache=True)
def _transition_worlds(
    robot_pos: np.ndarray,
    alive: np.ndarray,
    capacity: np.ndarray,
    box_pos: np.ndarray,
    box_weight: np.ndarray,
    box_active: np.ndarray,
    spawned: np.ndarray,
    lifted: np.ndarray,
    t: np.ndarray,
    queue_weight: np.ndarray,
    queue_u: np.ndarray,
    actions: np.ndarray,
    g: int,
    horizon: int,
    lift_reward: float,
    step_cost: float,
    failed_lift: float,
    tick: bool,
    new_robot_pos: np.ndarray,
    new_box_pos: np.ndarray,
    new_box_weight: np.ndarray,
    new_box_active: np.ndarray,
    new_spawned: np.ndarray,
    new_lifted: np.ndarray,
    new_t: np.ndarray,
    rewards: np.ndarray,
    lifted_now: np.ndarray,
    lift_success: np.ndarray,
    lift_failed: np.ndarray,
    lift_capacity: np.ndarray,
    lifted_slots: np.ndarray,
    lifted_weight: np.ndarray,
    collided: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    scratch: tuple[np.ndarray, ...],
) -> int:
    """One step of every world, written into the ``new_*`` and outcome arrays; 0 if fine.
    ``scratch`` holds the working arrays (``transition_scratch``)."""
    n_worlds, n = alive.shape
    m = box_active.shape[1]
    k = queue_u.shape[1]
    acts, gripped, helpers, target, occupied = scratch
    for b in range(n_worlds):
        # 1. dead robots act as stay
        for i in range(n):
            a = actions[b, i]
            if a < 0 or a > 5:
                return _BAD_ACTION
            acts[i] = a if alive[b, i] else _STAY

        # 2. lifts: grip the first adjacent box in search order, sum capacities per box
        for slot in range(m):
            lift_capacity[b, slot] = 0.0
            helpers[slot] = 0
        for i in range(n):
            gripped[i] = -1
            if acts[i] == _LIFT:
                for d in range(4):
                    slot = _box_at(
                        box_pos,
                        box_active,
                        b,
                        robot_pos[b, i, 0] + _LIFT_ORDER[d, 0],
                        robot_pos[b, i, 1] + _LIFT_ORDER[d, 1],
                    )
                    if slot >= 0:
                        gripped[i] = slot
                        lift_capacity[b, slot] += capacity[b, i]
                        helpers[slot] += 1
                        break
        count = 0
        for slot in range(m):
            up = (
                box_active[b, slot]
                and helpers[slot] > 0
                and lift_capacity[b, slot] >= box_weight[b, slot] - LIFT_TOLERANCE
            )
            lifted_slots[b, slot] = up
            count += up

        # 3. moves, against the cells held at the start of the step
        occupied[:] = False
        for i in range(n):
            occupied[robot_pos[b, i, 0] * g + robot_pos[b, i, 1]] = True
        for slot in range(m):
            if box_active[b, slot]:
                occupied[box_pos[b, slot, 0] * g + box_pos[b, slot, 1]] = True
        for i in range(n):
            target[i] = _target(robot_pos, b, i, acts[i], g)
        for i in range(n):
            new_robot_pos[b, i, 0] = robot_pos[b, i, 0]
            new_robot_pos[b, i, 1] = robot_pos[b, i, 1]
            collided[b, i] = False
            if target[i] == _STAYS:
                continue
            ok = target[i] >= 0 and not occupied[target[i]]
            for j in range(n):
                if ok and j != i and target[j] == target[i]:
                    ok = False
            if ok:
                new_robot_pos[b, i, 0] = target[i] // g
                new_robot_pos[b, i, 1] = target[i] % g
            else:
                collided[b, i] = True

        # 5. rewards of live robots
        for i in range(n):
            slot = gripped[i]
            success = acts[i] == _LIFT and slot >= 0 and lifted_slots[b, slot]
            failed = acts[i] == _LIFT and not success
            lift_success[b, i] = success
            lift_failed[b, i] = failed
            share = lift_reward / max(helpers[slot], 1) if success else 0.0
            cost = step_cost if tick else 0.0
            reward = share - cost - (failed_lift if failed else 0.0)
            rewards[b, i] = reward if alive[b, i] else 0.0

        # 4. lifted boxes leave; empty slots refill in slot order on free cells
        occupied[:] = False
        for i in range(n):
            occupied[new_robot_pos[b, i, 0] * g + new_robot_pos[b, i, 1]] = True
        free = g * g - n
        for slot in range(m):
            lifted_weight[b, slot] = box_weight[b, slot] if lifted_slots[b, slot] else 0.0
            on = box_active[b, slot] and not lifted_slots[b, slot]
            new_box_active[b, slot] = on
            new_box_pos[b, slot, 0] = box_pos[b, slot, 0] if on else -1
            new_box_pos[b, slot, 1] = box_pos[b, slot, 1] if on else -1
            new_box_weight[b, slot] = box_weight[b, slot] if on else 0.0
            if on:
                occupied[box_pos[b, slot, 0] * g + box_pos[b, slot, 1]] = True
                free -= 1
        placed = spawned[b]
        for slot in range(m):
            if new_box_active[b, slot] or placed >= k:
                continue
            cell = take_free_cell(occupied, queue_u[b, placed], free)
            if cell < 0:
                return _NO_FREE_CELL
            free -= 1
            new_box_pos[b, slot, 0] = cell // g
            new_box_pos[b, slot, 1] = cell % g
            new_box_weight[b, slot] = queue_weight[b, placed]
            new_box_active[b, slot] = True
            placed += 1
        new_spawned[b] = placed

        # 6. done when K boxes are lifted; truncated at the horizon
        lifted_now[b] = count
        new_lifted[b] = lifted[b] + count
        new_t[b] = t[b] + 1 if tick else t[b]
        terminated[b] = new_lifted[b] >= k
        truncated[b] = tick and not terminated[b] and new_t[b] >= horizon
    return _OK


def message_costs(send: np.ndarray, rewards: Rewards) -> np.ndarray:
    """What broadcasting costs each sender: ``rewards.message_cost`` per message sent.

    Charged by whoever sends (the trainer per step, the runtime per broadcast),
    always through this function, so the cost is one formula.
    """
    return float(rewards.message_cost) * np.asarray(send, dtype=float)


def step(state: WorldState, actions: np.ndarray, scenario: Scenario) -> tuple[WorldState, Outcome]:
    """Advance every world by one step of the rules; ``actions`` is int [B, N]."""
    return _transition(state, actions, scenario, tick=True)


def act(state: WorldState, actions: np.ndarray, scenario: Scenario) -> tuple[WorldState, Outcome]:
    """Apply actions at one instant of continuous time: the same rules as :func:`step`
    but no clock tick, no step cost and no truncation (the asynchronous runtime keeps
    time and the horizon itself). Robots meant to do nothing pass ``stay``."""
    return _transition(state, actions, scenario, tick=False)


def _transition(
    state: WorldState, actions: np.ndarray, scenario: Scenario, tick: bool
) -> tuple[WorldState, Outcome]:
    acts = np.ascontiguousarray(actions, dtype=np.int64)
    if acts.shape != state.alive.shape:
        raise ValueError(f"actions must have shape {state.alive.shape}, got {acts.shape}")
    if scenario.task_size != state.queue_u.shape[1]:
        raise ValueError("state: its box queue does not match the scenario's task_size")
    b, n, m = state.batch_size, state.alive.shape[1], state.box_active.shape[1]
    new = WorldState(
        robot_pos=np.empty((b, n, 2), dtype=np.int64),
        alive=state.alive,
        capacity=state.capacity,
        box_pos=np.empty((b, m, 2), dtype=np.int64),
        box_weight=np.empty((b, m)),
        box_active=np.empty((b, m), dtype=bool),
        spawned=np.empty(b, dtype=np.int64),
        lifted=np.empty(b, dtype=np.int64),
        t=np.empty(b, dtype=np.int64),
        queue_weight=state.queue_weight,
        queue_u=state.queue_u,
    )
    out = Outcome(
        rewards=np.empty((b, n)),
        lifted_now=np.empty(b, dtype=np.int64),
        lift_success=np.empty((b, n), dtype=bool),
        lift_failed=np.empty((b, n), dtype=bool),
        lift_capacity=np.empty((b, m)),
        lifted_slots=np.empty((b, m), dtype=bool),
        lifted_weight=np.empty((b, m)),
        collided=np.empty((b, n), dtype=bool),
        terminated=np.empty(b, dtype=bool),
        truncated=np.empty(b, dtype=bool),
    )
    rewards = scenario.rewards
    status = _transition_worlds(
        state.robot_pos,
        state.alive,
        state.capacity,
        state.box_pos,
        state.box_weight,
        state.box_active,
        state.spawned,
        state.lifted,
        state.t,
        state.queue_weight,
        state.queue_u,
        acts,
        scenario.grid_size,
        scenario.horizon,
        float(rewards.lift),
        float(rewards.step_cost),
        float(rewards.failed_lift),
        tick,
        new.robot_pos,
        new.box_pos,
        new.box_weight,
        new.box_active,
        new.spawned,
        new.lifted,
        new.t,
        out.rewards,
        out.lifted_now,
        out.lift_success,
        out.lift_failed,
        out.lift_capacity,
        out.lifted_slots,
        out.lifted_weight,
        out.collided,
        out.terminated,
        out.truncated,
        transition_scratch(n, m, scenario.grid_size),
    )
    if status == _BAD_ACTION:
        raise ValueError("actions must be integers in [0, 5]")
    if status == _NO_FREE_CELL:
        raise ValueError("no free cell left to place on")
    return new, out


def move_one(
    state: WorldState, world: int, robot: int, action: int, scenario: Scenario
) -> tuple[WorldState, bool]:
    """One robot's move (or stay) in one world while nobody else acts: :func:`act`'s result
    for an action vector that is ``stay`` everywhere else.

    The asynchronous runtime applies a single robot's move at an instant; with nobody
    else moving, the conflict rule cannot bite and the move rule is a few comparisons.
    A Hypothesis test holds this specialisation equal to :func:`act`. Returns the new
    state and whether the move was blocked.
    """
    if not _STAY <= action < _LIFT:
        raise ValueError(f"move_one handles stay and moves only, got action {action}")
    if action == _STAY:
        return state, False
    cell = _move_one_kernel(
        state.robot_pos,
        state.alive,
        state.box_pos,
        state.box_active,
        world,
        robot,
        action,
        scenario.grid_size,
    )
    if cell == _STAYS:
        return state, False
    if cell in (_OUTSIDE, _BLOCKED):
        return state, True
    robot_pos = state.robot_pos.copy()
    robot_pos[world, robot, 0], robot_pos[world, robot, 1] = divmod(cell, scenario.grid_size)
    return state.with_robot_pos(robot_pos), False


@njit(cache=True)
def _move_one_kernel(
    robot_pos: np.ndarray,
    alive: np.ndarray,
    box_pos: np.ndarray,
    box_active: np.ndarray,
    b: int,
    i: int,
    action: int,
    g: int,
) -> int:
    """The flat cell robot ``i`` of world ``b`` moves to, or ``_STAYS`` / ``_OUTSIDE`` /
    ``_BLOCKED``: the move rule with nobody else moving, so no conflicts."""
    if not alive[b, i]:
        return _STAYS  # dead robots act as stay
    cell = _target(robot_pos, b, i, action, g)
    if cell < 0:
        return cell
    r, c = cell // g, cell % g
    for j in range(alive.shape[1]):
        if robot_pos[b, j, 0] == r and robot_pos[b, j, 1] == c:
            return _BLOCKED
    if _box_at(box_pos, box_active, b, r, c) >= 0:
        return _BLOCKED
    return cell
