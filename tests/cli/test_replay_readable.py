"""A replay a person can read: ids and weights at least ``LABEL_PX`` pixels high whatever
the resolution, a legend that names every mark a frame draws, and progress while the
frames render."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.patches import Patch
from PIL import Image

from policies.base import RandomPolicy
from reports.animation import animate, legend_handles
from testbed.runtime.config import RuntimeConfig
from testbed.runtime.kernel import Runtime
from testbed.world.batched import BatchedWorld
from testbed.world.render import LABEL_PX, draw_frame
from testbed.world.scenario import paper_team


def _world(team: int = 4) -> BatchedWorld:
    world = BatchedWorld(paper_team(team), 1)
    world.reset(3)
    world.kill(np.array([[True, False, False, False, False, False]]))  # one crashed robot
    return world


@pytest.mark.parametrize("dpi", [60, 100, 200])
def test_ids_and_weights_are_readable_at_any_resolution(dpi: int) -> None:
    world = _world()
    fig, ax = plt.subplots(figsize=(5.6, 6.6), dpi=dpi)
    draw_frame(world.state, world.scenario, ax=ax)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    labels = [t for t in ax.texts if t.get_text().replace(".", "").isdigit()]
    assert len(labels) == world.scenario.n_robots + int(world.state.box_active[0].sum())
    heights = [t.get_window_extent(renderer).height for t in labels]
    plt.close(fig)
    assert min(heights) >= LABEL_PX, (dpi, min(heights))


def test_the_legend_names_every_mark_a_frame_draws() -> None:
    """Every colour a frame fills (robots of both kinds, a crashed robot, boxes of both
    weights) is a legend entry's colour."""
    world = _world()
    fig, ax = plt.subplots()
    draw_frame(world.state, world.scenario, ax=ax)
    drawn = {tuple(np.round(c, 3)) for col in ax.collections for c in col.get_facecolors()}
    drawn |= {tuple(np.round(p.get_facecolor(), 3)) for p in ax.patches}
    plt.close(fig)
    legend = set()
    for handle in legend_handles(world.scenario):
        colours = (
            [handle.get_facecolor()]
            if isinstance(handle, Patch)
            else [handle.get_color(), handle.get_markerfacecolor()]  # type: ignore[attr-defined]
        )
        legend |= {tuple(np.round(to_rgba(c), 3)) for c in colours}
    assert len(drawn) >= 5  # standard, disturbance, crashed, light and heavy boxes
    assert drawn <= legend, drawn - legend


def test_the_animation_reports_progress_and_has_its_legend(tmp_path: Path) -> None:
    scenario = paper_team(3).model_copy(update={"task_size": 3, "horizon": 20})
    runtime = Runtime(
        scenario, RandomPolicy(), RuntimeConfig(trace=True), seed=1, snapshot_every=2.0
    )
    runtime.run()
    seen: list[tuple[int, int]] = []
    out = animate(
        runtime.snapshots,
        runtime.trace.events,
        scenario,
        tmp_path / "ep.gif",
        on_frame=lambda done, total: seen.append((done, total)),
    )
    total = len(runtime.snapshots)
    assert seen[-1] == (total, total)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)  # never goes back
    with Image.open(out) as image:
        assert image.n_frames == total
        image.seek(0)
        frame = np.asarray(image.convert("RGB"))
    # the legend's band under the grid holds the legend's colours (the standard robot's blue)
    band = frame[int(frame.shape[0] * 0.82) :]
    blue = np.array(to_rgba("tab:blue")[:3]) * 255
    assert (np.abs(band.astype(float) - blue).sum(axis=-1) < 30).any()
