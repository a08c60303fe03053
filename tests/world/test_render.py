"""Rendering: the ASCII picture shows what is on the grid; the matplotlib frame draws."""

from __future__ import annotations

import io

import numpy as np

from testbed.world.batched import BatchedWorld
from testbed.world.render import ascii_grid, draw_frame
from testbed.world.scenario import paper_team


def test_ascii_grid_marks_robots_and_boxes() -> None:
    scenario = paper_team(4)
    world = BatchedWorld(scenario, 1)
    world.reset(0)
    world.kill(np.array([[True, False, False, False, False, False]]))
    text = ascii_grid(world.state, scenario)
    rows = text.splitlines()[:-1]
    assert len(rows) == scenario.grid_size
    flat = "".join(rows)
    assert flat.count("S") == 2 and flat.count("x") == 1 and flat.count("d") == 3
    assert flat.count("b") + flat.count("B") == 3
    r, c = world.state.robot_pos[0, 0]
    assert rows[r].split(" ")[c] == "x"
    assert "lifted=0/20" in text.splitlines()[-1]


def test_matplotlib_frame_is_a_png() -> None:
    import matplotlib.pyplot as plt

    scenario = paper_team(2)
    world = BatchedWorld(scenario, 1)
    world.reset(1)
    fig = draw_frame(world.state, scenario)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    assert buffer.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(buffer.getvalue()) > 2000
