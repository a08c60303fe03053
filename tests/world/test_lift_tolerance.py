"""Rule 2 with decimal capacities: float sums must not decide a lift by one ulp.

Capacities and weights are drawn in tenths (``k / 10`` or ``k * 0.1``, which differ
in the last bit for some ``k``), so the exact answer is the integer comparison of
tenths. ``0.7 + 0.1 + 0.1 + 0.1`` is ``0.9999999999999999`` in float64, and must
lift a box of weight 1.0 exactly as ``0.7 + 0.3`` does; a real shortfall (0.9 of
1.0) must not. Checked through ``rules.step`` (the batched world), ``rules.act``
(the asynchronous runtime's path) and the literal reference, for every order of
the grippers around the box (the order in which capacities are summed).
"""

from __future__ import annotations

from itertools import permutations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from testbed.world import rules
from testbed.world.scenario import Action, Boxes, Scenario, Team
from testbed.world.state import EpisodeDraws, WorldState
from tests.support.reference_world import RefBox, RefWorld

GRID = 5
BOX = (2, 2)
SIDES = [(1, 2), (3, 2), (2, 1), (2, 3)]  # the four 4-adjacent cells of BOX
LIFT = int(Action.LIFT)


def tenths(k: int, divide: bool) -> float:
    """``k`` tenths as a Python float, in one of its two usual spellings."""
    return k / 10 if divide else k * 0.1


def scenario_for(n: int) -> Scenario:
    """One box slot, one box in the task, ``n`` robots; capacities come from the state."""
    return Scenario(
        grid_size=GRID,
        team=Team(standard=n, disturbance=0),
        boxes=Boxes(light_weight=1.0, heavy_weight=1.0, heavy_fraction=0.0, on_grid=1),
        task_size=1,
        horizon=100,
    )


def state_for(caps: list[float], sides: list[int], weight: float) -> WorldState:
    """One world: robot ``i`` with capacity ``caps[i]`` on side ``sides[i]`` of the only box."""
    n = len(caps)
    return WorldState(
        robot_pos=np.array([[SIDES[s] for s in sides[:n]]], dtype=np.int64),
        alive=np.ones((1, n), dtype=bool),
        capacity=np.array([caps], dtype=np.float64),
        box_pos=np.array([[BOX]], dtype=np.int64),
        box_weight=np.array([[weight]]),
        box_active=np.ones((1, 1), dtype=bool),
        spawned=np.ones(1, dtype=np.int64),
        lifted=np.zeros(1, dtype=np.int64),
        t=np.zeros(1, dtype=np.int64),
        queue_weight=np.array([[weight]]),
        queue_u=np.zeros((1, 1)),
    )


def reference_lifts(caps: list[float], sides: list[int], weight: float) -> bool:
    """The literal reference's answer for the same world, all robots lifting."""
    n = len(caps)
    draws = EpisodeDraws(robot_u=np.zeros(n), box_u=np.zeros(1), box_weight=np.array([weight]))
    ref = RefWorld(scenario_for(n), draws)
    ref.robots = [SIDES[s] for s in sides[:n]]
    ref.capacity = list(caps)
    ref.slots = [RefBox(BOX[0], BOX[1], weight)]
    _, terminated, _ = ref.step([LIFT] * n)
    assert terminated == (ref.lifted == 1)
    return ref.lifted == 1


def assert_lift(caps: list[float], sides: list[int], weight: float, expected: bool) -> None:
    """``rules.step``, ``rules.act`` and the reference all lift iff ``expected``."""
    n = len(caps)
    scenario = scenario_for(n)
    state = state_for(caps, sides, weight)
    actions = np.full((1, n), LIFT, dtype=np.int64)
    for name, transition in (("step", rules.step), ("act", rules.act)):
        new, outcome = transition(state, actions, scenario)
        context = f"{name}: caps={caps} sides={sides[:n]} weight={weight!r}"
        assert bool(outcome.lifted_slots[0, 0]) == expected, context
        assert int(outcome.lifted_now[0]) == int(expected), context
        assert outcome.lift_success[0].tolist() == [expected] * n, context
        assert outcome.lift_failed[0].tolist() == [not expected] * n, context
        assert bool(new.box_active[0, 0]) == (not expected), context
        assert bool(outcome.terminated[0]) == expected, context
    assert reference_lifts(caps, sides, weight) == expected


@settings(max_examples=300, deadline=None)
@given(
    cap_tenths=st.lists(st.integers(1, 10), min_size=1, max_size=4),
    cap_divide=st.lists(st.booleans(), min_size=4, max_size=4),
    weight_tenths=st.integers(1, 40),
    weight_divide=st.booleans(),
    sides=st.permutations(range(4)),
)
@example(
    cap_tenths=[7, 1, 1, 1],
    cap_divide=[True] * 4,
    weight_tenths=10,
    weight_divide=True,
    sides=[0, 1, 2, 3],
)
def test_lifted_iff_exact_sum_of_tenths_reaches_weight(
    cap_tenths: list[int],
    cap_divide: list[bool],
    weight_tenths: int,
    weight_divide: bool,
    sides: list[int],
) -> None:
    weight = tenths(weight_tenths, weight_divide)
    expected = sum(cap_tenths) >= weight_tenths
    caps = [tenths(k, d) for k, d in zip(cap_tenths, cap_divide, strict=False)]
    for order in set(permutations(range(len(caps)))):  # every summation order
        assert_lift([caps[j] for j in order], list(sides), weight, expected)


def test_regression_point_seven_and_three_tenths_lift_one() -> None:
    caps = [0.7, 0.1, 0.1, 0.1]
    assert 0.7 + 0.1 + 0.1 + 0.1 < 1.0  # the float fact the tolerance is for
    assert abs(0.7 + 0.1 + 0.1 + 0.1 - 1.0) < rules.LIFT_TOLERANCE
    for order in permutations(range(4)):
        for sides in ([0, 1, 2, 3], [3, 2, 1, 0]):
            assert_lift([caps[j] for j in order], sides, 1.0, expected=True)
    assert_lift([0.7, 0.3], [0, 1], 1.0, expected=True)  # the control it must match


def test_a_real_shortfall_does_not_lift() -> None:
    for caps in ([0.6, 0.1, 0.1, 0.1], [0.7, 0.1, 0.1], [0.9], [0.3, 0.3, 0.3]):
        for order in permutations(range(len(caps))):
            assert_lift([caps[j] for j in order], [0, 1, 2, 3], 1.0, expected=False)
    assert_lift([1.0, 1.0, 0.9], [0, 1, 2, 3], 3.0, expected=False)


def test_tolerance_is_tiny_next_to_a_tenth() -> None:
    assert 0.0 < rules.LIFT_TOLERANCE <= 1e-9
