"""Rendering one world for humans: ASCII for terminals and tests, matplotlib frames for replays.

ASCII legend: ``.`` empty, ``S`` standard robot, ``d`` disturbance robot,
``x`` dead robot, ``b`` light box, ``B`` heavy box (weight above the light
weight). Robot ids can be shown instead of letters with ``ids=True``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from testbed.world.scenario import Scenario
from testbed.world.state import WorldState

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def ascii_grid(state: WorldState, scenario: Scenario, world: int = 0, ids: bool = False) -> str:
    """A text picture of world ``world``, one line per grid row, with a status line."""
    g = scenario.grid_size
    cells = [["." for _ in range(g)] for _ in range(g)]
    for slot in np.nonzero(state.box_active[world])[0]:
        r, c = state.box_pos[world, slot]
        heavy = state.box_weight[world, slot] > scenario.boxes.light_weight
        cells[r][c] = "B" if heavy else "b"
    kinds = scenario.team.kinds
    for i, (r, c) in enumerate(state.robot_pos[world]):
        if not state.alive[world, i]:
            mark = "x"
        elif ids:
            mark = str(i % 10)
        else:
            mark = "S" if kinds[i] == "standard" else "d"
        cells[r][c] = mark
    status = (
        f"t={int(state.t[world])} lifted={int(state.lifted[world])}/{scenario.task_size} "
        f"spawned={int(state.spawned[world])}"
    )
    return "\n".join(" ".join(row) for row in cells) + "\n" + status


LABEL_PX = 12  # robot ids and box weights are drawn at least this many pixels high


def label_points(dpi: float) -> float:
    """The font size, in points, of a label ``LABEL_PX`` pixels high at ``dpi``."""
    return LABEL_PX * 72 / dpi


def draw_frame(
    state: WorldState, scenario: Scenario, world: int = 0, ax: Axes | None = None
) -> Figure:
    """Draw world ``world`` on a matplotlib axes (a new figure if none): boxes with their
    weights, robots with their ids (labels ``LABEL_PX`` pixels high at the figure's
    resolution), crashed robots as grey crosses."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    g = scenario.grid_size
    if ax is None:
        fig, ax = plt.subplots(figsize=(4, 4))
    else:
        fig = ax.figure  # type: ignore[assignment]
    ax.set_xlim(-0.5, g - 0.5)
    ax.set_ylim(g - 0.5, -0.5)
    ax.set_xticks(range(g))
    ax.set_yticks(range(g))
    ax.grid(True, color="0.9", linewidth=0.5)
    ax.set_aspect("equal")
    label = label_points(float(fig.dpi))
    for slot in np.nonzero(state.box_active[world])[0]:
        r, c = state.box_pos[world, slot]
        w = state.box_weight[world, slot]
        heavy = w > scenario.boxes.light_weight
        ax.add_patch(
            Rectangle((c - 0.4, r - 0.4), 0.8, 0.8, color="saddlebrown" if heavy else "burlywood")
        )
        ink = "white" if heavy else "black"  # legible on the dark box and on the light one
        ax.text(c, r, f"{w:g}", ha="center", va="center", fontsize=label, color=ink)
    kinds = scenario.team.kinds
    for i, (r, c) in enumerate(state.robot_pos[world]):
        alive = state.alive[world, i]
        color = "tab:blue" if kinds[i] == "standard" else "tab:orange"
        # a disc about two labels across, so the id fits inside it
        size = (2.2 * label) ** 2
        ax.scatter([c], [r], s=size, color=color if alive else "0.6", marker="o" if alive else "X")
        ax.text(c, r, str(i), ha="center", va="center", fontsize=label, color="white")
    ax.set_title(
        f"t={int(state.t[world])}  lifted {int(state.lifted[world])}/{scenario.task_size}",
        fontsize=9,
    )
    return fig
