"""Stateful Hypothesis test: invariants of the batched world under random actions and deaths."""

from __future__ import annotations

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from testbed.world.batched import BatchedWorld
from testbed.world.scenario import Action, Boxes, Scenario, Team

B = 3


class WorldMachine(RuleBasedStateMachine):
    """Drives a BatchedWorld of B worlds; checks the rules' invariants after every step."""

    @initialize(
        standard=st.integers(0, 4),
        disturbance=st.integers(0, 3),
        grid=st.integers(3, 6),
        task=st.integers(1, 6),
        on_grid=st.integers(1, 3),
        horizon=st.integers(5, 30),
        seed=st.integers(0, 10_000),
    )
    def start(
        self,
        standard: int,
        disturbance: int,
        grid: int,
        task: int,
        on_grid: int,
        horizon: int,
        seed: int,
    ) -> None:
        if standard + disturbance == 0:
            standard = 1
        self.scenario = Scenario(
            grid_size=grid,
            team=Team(standard=standard, disturbance=disturbance),
            boxes=Boxes(on_grid=min(on_grid, grid * grid - standard - disturbance)),
            task_size=task,
            horizon=horizon,
        )
        self.world = BatchedWorld(self.scenario, B)
        self.world.reset(seed)
        self.lifted_before = np.zeros(B, dtype=np.int64)

    @rule(data=st.data())
    def step(self, data: st.DataObject) -> None:
        n = self.scenario.n_robots
        actions = np.array(
            data.draw(
                st.lists(
                    st.lists(st.sampled_from([0, 1, 2, 3, 4, 5, 5]), min_size=n, max_size=n),
                    min_size=B,
                    max_size=B,
                )
            )
        )
        before = self.world.state.copy()
        result = self.world.step(actions)
        info = result.info
        k = self.scenario.task_size

        # the lifted count never decreases within an episode, and done exactly at K
        assert np.all(info["lifted"] >= before.lifted)
        np.testing.assert_array_equal(result.terminated, info["lifted"] == k)
        assert not np.any(result.terminated & result.truncated)
        np.testing.assert_array_equal(
            result.truncated, (info["t"] >= self.scenario.horizon) & (info["lifted"] < k)
        )

        # every lifted box was backed by enough live capacity of robots lifting next to it
        kinds = np.array(self.scenario.team.kinds)
        for w in range(B):
            for slot in np.nonzero(before.box_active[w])[0]:
                if not info["lifted_slots"][w, slot]:
                    continue
                box = before.box_pos[w, slot]
                near = np.abs(before.robot_pos[w] - box).sum(axis=1) == 1
                lifting = near & (actions[w] == Action.LIFT) & before.alive[w]
                assert before.capacity[w, lifting].sum() >= before.box_weight[w, slot]
                # default capacities: a group of at most 3 disturbance robots lifts nothing
                assert np.any(kinds[lifting] == "standard")
        # dead robots never move
        stayed = before.robot_pos == info["final_robot_pos"]
        assert np.all(stayed[~before.alive])

    @rule(world=st.integers(0, B - 1), robot=st.integers(0, 9))
    def kill(self, world: int, robot: int) -> None:
        robot %= self.scenario.n_robots
        mask = np.zeros((B, self.scenario.n_robots), dtype=bool)
        mask[world, robot] = True
        self.world.kill(mask)

    @invariant()
    def robots_in_bounds_on_distinct_cells(self) -> None:
        s = self.world.state
        g = self.scenario.grid_size
        assert np.all((s.robot_pos >= 0) & (s.robot_pos < g))
        flat = s.robot_pos[..., 0] * g + s.robot_pos[..., 1]
        for w in range(B):
            assert len(set(flat[w].tolist())) == self.scenario.n_robots

    @invariant()
    def no_robot_on_a_box(self) -> None:
        s = self.world.state
        for w in range(B):
            robots = {tuple(p) for p in s.robot_pos[w].tolist()}
            boxes = {tuple(s.box_pos[w, m].tolist()) for m in np.nonzero(s.box_active[w])[0]}
            assert not robots & boxes
            assert len(boxes) == int(s.box_active[w].sum())

    @invariant()
    def box_accounting(self) -> None:
        s = self.world.state
        k = self.scenario.task_size
        on_grid = s.box_active.sum(axis=1)
        assert np.all(on_grid <= self.scenario.boxes.on_grid)
        assert np.all(s.lifted + on_grid + (k - s.spawned) == k)
        assert np.all(s.lifted < k)  # finished worlds were reset


TestWorldMachine = WorldMachine.TestCase
TestWorldMachine.settings = settings(max_examples=60, stateful_step_count=40, deadline=None)
