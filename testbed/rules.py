"""The rulebook: one pure transition for B worlds at once.

``step(state, actions, scenario) -> (state, outcome)``. Within a step, every
rule reads the positions at the start of the step:

1. Dead robots act as ``stay``. They keep their cell as an obstacle.
2. Lifts: a lifting robot grips the first box 4-adjacent to it in the order
   up, down, left, right. A box is lifted when the summed capacity of the
   robots gripping it is at least its weight. A lift that lifts nothing fails.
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

from dataclasses import dataclass, replace

import numpy as np

from testbed.scenario import ACTION_DELTAS, LIFT_SEARCH_ORDER, Action, Scenario
from testbed.state import WorldState, nth_free_cell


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


def resolve_lifts(
    state: WorldState, lifting: np.ndarray, grid_size: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per robot the slot it grips (-1: none); per slot the capacity, grippers and lifted flag."""
    b, n = lifting.shape
    m = state.box_active.shape[1]
    gripped = np.full((b, n), -1, dtype=np.int64)
    lb, li = np.nonzero(lifting)
    if lb.size == 0:
        nothing = np.zeros((b, m), dtype=bool)
        return gripped, np.zeros((b, m)), np.zeros((b, m), dtype=np.int64), nothing
    side = grid_size + 2  # a one-cell border of "no box" avoids bounds checks
    slot_grid = np.full((b, side * side), -1, dtype=np.int8)
    bi, mi = np.nonzero(state.box_active)
    slot_grid[bi, (state.box_pos[bi, mi, 0] + 1) * side + state.box_pos[bi, mi, 1] + 1] = mi

    pos = state.robot_pos[lb, li]
    here = (pos[:, 0] + 1) * side + pos[:, 1] + 1
    offsets = LIFT_SEARCH_ORDER[:, 0] * side + LIFT_SEARCH_ORDER[:, 1]
    slot_at = slot_grid[lb[:, None], here[:, None] + offsets].astype(np.int64)
    grip = slot_at[:, -1]
    for direction in range(len(offsets) - 2, -1, -1):  # the first box in search order wins
        grip = np.where(slot_at[:, direction] >= 0, slot_at[:, direction], grip)
    gripped[lb, li] = grip

    # robots are summed in index order (np.nonzero is row-major), as a plain loop would
    held = grip >= 0
    flat = lb[held] * m + grip[held]
    weights = state.capacity[lb, li][held]
    capacity_on: np.ndarray = np.bincount(flat, weights=weights, minlength=b * m).reshape(b, m)
    helpers: np.ndarray = np.bincount(flat, minlength=b * m).reshape(b, m)
    lifted = state.box_active & (helpers > 0) & (capacity_on >= state.box_weight)
    return gripped, capacity_on, helpers, lifted


def resolve_moves(
    robot_pos: np.ndarray, moving: np.ndarray, delta: np.ndarray, occupied: np.ndarray, g: int
) -> tuple[np.ndarray, np.ndarray]:
    """New positions and blocked-move flags under the move rule."""
    b, n = moving.shape
    target_r = robot_pos[..., 0] + delta[..., 0]
    target_c = robot_pos[..., 1] + delta[..., 1]
    inside = (target_r >= 0) & (target_r < g) & (target_c >= 0) & (target_c < g)
    # Outside targets get distinct negative ids: they fail anyway and must not "conflict".
    target = np.where(inside, target_r * g + target_c, -1 - np.arange(n))
    held = occupied[np.arange(b)[:, None], np.maximum(target, 0)]
    claimed = np.where(moving, target, -1 - n - np.arange(n))
    claims = np.zeros((b, n), dtype=np.int64)
    for other in range(n):
        claims += claimed == claimed[:, other : other + 1]
    conflict = claims > 1
    ok = moving & inside & ~held & ~conflict
    new_pos = robot_pos.copy()
    new_pos[..., 0] = np.where(ok, target_r, robot_pos[..., 0])
    new_pos[..., 1] = np.where(ok, target_c, robot_pos[..., 1])
    return new_pos, moving & ~ok


def occupancy(state: WorldState, grid_size: int, worlds: np.ndarray | None = None) -> np.ndarray:
    """Flat [B, cells] mask of cells holding a robot (live or dead) or an active box.

    With ``worlds``, only those worlds' rows, in that order.
    """
    g = grid_size
    pos, box_pos, active = state.robot_pos, state.box_pos, state.box_active
    if worlds is not None:
        pos, box_pos, active = pos[worlds], box_pos[worlds], active[worlds]
    b = pos.shape[0]
    occupied = np.zeros((b, g * g), dtype=bool)
    occupied[np.arange(b)[:, None], pos[..., 0] * g + pos[..., 1]] = True
    bi, mi = np.nonzero(active)
    occupied[bi, box_pos[bi, mi, 0] * g + box_pos[bi, mi, 1]] = True
    return occupied


def spawn_boxes(state: WorldState, grid_size: int) -> WorldState:
    """Fill empty slots, in slot order, with the next queued boxes while fewer than K spawned."""
    g = grid_size
    k = state.queue_u.shape[1]
    box_pos = state.box_pos.copy()
    box_weight = state.box_weight.copy()
    box_active = state.box_active.copy()
    spawned = state.spawned.copy()
    needs = ~box_active & (spawned < k)[:, None]
    spawning = np.nonzero(needs.any(axis=1))[0]
    if spawning.size == 0:
        return state
    occupied = np.zeros((state.batch_size, g * g), dtype=bool)
    occupied[spawning] = occupancy(state, g, spawning)
    for slot in range(box_active.shape[1]):
        worlds = np.nonzero(~box_active[:, slot] & (spawned < k))[0]
        if worlds.size == 0:
            continue
        nxt = spawned[worlds]
        cell = nth_free_cell(~occupied[worlds], state.queue_u[worlds, nxt])
        occupied[worlds, cell] = True
        box_pos[worlds, slot] = np.stack(np.divmod(cell, g), axis=-1)
        box_weight[worlds, slot] = state.queue_weight[worlds, nxt]
        box_active[worlds, slot] = True
        spawned[worlds] += 1
    return WorldState(
        robot_pos=state.robot_pos,
        alive=state.alive,
        capacity=state.capacity,
        box_pos=box_pos,
        box_weight=box_weight,
        box_active=box_active,
        spawned=spawned,
        lifted=state.lifted,
        t=state.t,
        queue_weight=state.queue_weight,
        queue_u=state.queue_u,
    )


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
    g = scenario.grid_size
    acts = np.asarray(actions, dtype=np.int64)
    if acts.shape != state.alive.shape:
        raise ValueError(f"actions must have shape {state.alive.shape}, got {acts.shape}")
    if np.any((acts < 0) | (acts > Action.LIFT)):
        raise ValueError("actions must be integers in [0, 5]")
    acts = np.where(state.alive, acts, Action.STAY)

    lifting = acts == Action.LIFT
    gripped, capacity_on, helpers, lifted_slots = resolve_lifts(state, lifting, g)
    moving = (acts >= Action.UP) & (acts <= Action.RIGHT)
    new_pos, collided = resolve_moves(
        state.robot_pos, moving, ACTION_DELTAS[acts], occupancy(state, g), g
    )

    b = state.batch_size
    safe_slot = np.maximum(gripped, 0)
    success = lifting & (gripped >= 0) & lifted_slots[np.arange(b)[:, None], safe_slot]
    failed = lifting & ~success
    share = np.where(lifted_slots, scenario.rewards.lift / np.maximum(helpers, 1), 0.0)
    r = np.where(success, share[np.arange(b)[:, None], safe_slot], 0.0)
    step_cost = scenario.rewards.step_cost if tick else 0.0
    r = r - step_cost - scenario.rewards.failed_lift * failed
    rewards = np.where(state.alive, r, 0.0)

    lifted_now = lifted_slots.sum(axis=1)
    moved = WorldState(
        robot_pos=new_pos,
        alive=state.alive,
        capacity=state.capacity,
        box_pos=np.where(lifted_slots[..., None], -1, state.box_pos),
        box_weight=np.where(lifted_slots, 0.0, state.box_weight),
        box_active=state.box_active & ~lifted_slots,
        spawned=state.spawned,
        lifted=state.lifted + lifted_now,
        t=state.t + 1 if tick else state.t,
        queue_weight=state.queue_weight,
        queue_u=state.queue_u,
    )
    new_state = spawn_boxes(moved, g)
    terminated = new_state.lifted >= scenario.task_size
    truncated = ~terminated & (new_state.t >= scenario.horizon) & tick
    return new_state, Outcome(
        rewards=rewards,
        lifted_now=lifted_now,
        lift_success=success,
        lift_failed=failed,
        lift_capacity=capacity_on,
        lifted_slots=lifted_slots,
        lifted_weight=np.where(lifted_slots, state.box_weight, 0.0),
        collided=collided,
        terminated=terminated,
        truncated=truncated,
    )


_DELTAS = ACTION_DELTAS.tolist()


def move_one(
    state: WorldState, world: int, robot: int, action: int, scenario: Scenario
) -> tuple[WorldState, bool]:
    """One robot's move (or stay) in one world while nobody else acts: :func:`act`'s result
    for an action vector that is ``stay`` everywhere else, computed with scalar code.

    The asynchronous runtime applies a single robot's move at an instant, where the
    batched rule costs ~50 numpy calls for one answer. A Hypothesis test holds this
    specialisation equal to :func:`act`. Returns the new state and whether the move
    was blocked.
    """
    if not Action.STAY <= action < Action.LIFT:
        raise ValueError(f"move_one handles stay and moves only, got action {action}")
    if action == Action.STAY or not state.alive[world, robot]:
        return state, False
    g = scenario.grid_size
    positions = state.robot_pos[world].tolist()
    dr, dc = _DELTAS[action]
    r, c = positions[robot][0] + dr, positions[robot][1] + dc
    blocked = not (0 <= r < g and 0 <= c < g) or [r, c] in positions
    if not blocked:
        boxes = state.box_pos[world].tolist()
        active = state.box_active[world].tolist()
        blocked = any(on and box == [r, c] for box, on in zip(boxes, active, strict=True))
    if blocked:
        return state, True
    robot_pos = state.robot_pos.copy()
    robot_pos[world, robot] = (r, c)
    return replace(state, robot_pos=robot_pos), False
