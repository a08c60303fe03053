"""An episode as an animation: the world every frame, with what happened since the last.

Each frame draws the world (``testbed.world.render.draw_frame``: boxes by weight, robots by
kind, crashed robots as grey crosses, ids and weights at least 12 pixels high) and
overlays the events of its interval from the episode's trace: messages delivered (a line
from sender to receiver), boxes lifted (a star where the box stood) and robots that
crashed or recovered (named in the title). A legend under the grid says what each mark
is. GIF through Pillow (a matplotlib dependency), MP4 when ffmpeg is installed.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib import animation
from matplotlib.artist import Artist
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from testbed.runtime.kernel import from_snapshot
from testbed.world.events import TraceEvent
from testbed.world.render import draw_frame
from testbed.world.scenario import Scenario

FORMATS = (".gif", ".mp4")


def can_write(path: Path) -> str | None:
    """Why ``path`` cannot be written as an animation here, or None."""
    if path.suffix not in FORMATS:
        return f"{path}: the format is .gif or .mp4"
    if path.suffix == ".mp4" and not animation.writers.is_available("ffmpeg"):
        return f"{path}: writing .mp4 needs ffmpeg on the PATH; use .gif"
    return None


def legend_handles(scenario: Scenario) -> list[Artist]:
    """What each mark of a frame is: robot kinds, a crashed robot, box weights, a message
    delivered, a box lifted."""
    light, heavy = scenario.boxes.light_weight, scenario.boxes.heavy_weight

    def robot(color: str, marker: str, label: str) -> Line2D:
        return Line2D([], [], color=color, marker=marker, linestyle="", markersize=10, label=label)

    return [
        robot("tab:blue", "o", "standard robot (id)"),
        robot("tab:orange", "o", "disturbance robot"),
        robot("0.6", "X", "crashed"),
        Patch(color="burlywood", label=f"box, weight {light:g}"),
        Patch(color="saddlebrown", label=f"box, weight {heavy:g}"),
        Line2D([], [], color="tab:green", alpha=0.6, label="message delivered"),
        Line2D(
            [],
            [],
            marker="*",
            color="gold",
            markeredgecolor="k",
            markersize=14,
            linestyle="",
            label="box lifted",
        ),
    ]


def animate(
    snapshots: Sequence[dict[str, Any]],
    events: Sequence[TraceEvent],
    scenario: Scenario,
    path: Path,
    fps: int = 8,
    title: str = "",
    on_frame: Callable[[int, int], None] | None = None,
) -> Path:
    """Write the episode's frames (``Runtime.snapshots``) with the overlays of ``events``
    (its ``Trace.events``) to ``path`` (.gif or .mp4); ``on_frame(done, total)`` after
    each frame is drawn (a progress bar: rendering takes about a third of a second a
    frame)."""
    problem = can_write(path)
    if problem:
        raise ValueError(problem)
    fig, ax = plt.subplots(figsize=(5.6, 6.6))
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.16, top=0.9)
    fig.legend(handles=legend_handles(scenario), loc="lower center", ncol=3, fontsize=8)
    events = sorted(events, key=lambda e: e["t"])  # once, so each frame takes a slice
    times = [e["t"] for e in events]

    def draw(i: int) -> None:
        ax.clear()
        snap = snapshots[i]
        start = snapshots[i - 1]["t"] if i else float("-inf")
        draw_frame(from_snapshot(snap, scenario), scenario, ax=ax)
        here = events[bisect.bisect_right(times, start) : bisect.bisect_right(times, snap["t"])]
        pos = snap["robot_pos"]
        sent = [e for e in here if e["event"] == "deliver"]
        for e in sent:
            (r0, c0), (r1, c1) = pos[e["sender"]], pos[e["receiver"]]
            ax.plot([c0, c1], [r0, r1], color="tab:green", alpha=0.35, linewidth=1, zorder=0)
        before = snapshots[i - 1] if i else snap
        for slot in lifted_slots(here):
            r, c = before["box_pos"][slot]
            ax.scatter([c], [r], marker="*", s=320, color="gold", edgecolor="k", zorder=3)
        changes = [
            f"robot {e['robot']} {'down' if e['event'] == 'crash' else 'up'}"
            for e in here
            if e["event"] == "crash" or e["event"] == "recover"
        ]
        lines = [
            title,
            f"t = {snap['t']:.1f}   lifted {snap['lifted']}/{scenario.task_size}   "
            f"messages delivered {len(sent)}",
            ", ".join(changes),
        ]
        ax.set_title("\n".join(line for line in lines if line), fontsize=9)
        if on_frame is not None:
            on_frame(i + 1, len(snapshots))

    movie = animation.FuncAnimation(fig, draw, frames=len(snapshots), interval=1000 / fps)
    writer: animation.AbstractMovieWriter = (
        animation.PillowWriter(fps=fps)
        if path.suffix == ".gif"
        else animation.FFMpegWriter(fps=fps)
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    movie.save(str(path), writer=writer)
    plt.close(fig)
    return path


def lifted_slots(events: Sequence[TraceEvent]) -> list[int]:
    """The box slots that ``events`` lift: one per lift in continuous time, a tick's
    ``slots`` in lock-step."""
    slots: list[int] = []
    for e in events:
        if e["event"] == "lift":
            slots.extend([e["slot"]] if "slot" in e else [int(s) for s in e.get("slots", ())])
    return slots
