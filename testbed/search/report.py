"""A search folder's outputs: the history, the schedules as TOML, a traced episode, two
figures and a Markdown summary.

- ``history.csv``: every trial, its degradation, the best so far and its schedule;
- ``worst.toml`` / ``minimal.toml``: the worst schedule found and its shrunk form, in the
  campaign fault syntax (paste into a campaign's ``[[faults]]``);
- ``episode.json.gz``: one fresh episode with and without the minimal schedule, with both
  records and full traces (the same seeds replay it exactly), gzip-compressed (traces
  compress tenfold; ``zcat`` or ``gzip.open`` reads it);
- ``figures/search_curve.png``: best degradation against evaluations (with the random
  sampler's curve when one ran beside it);
- ``figures/timeline.png``: the minimal schedule on a time axis above the boxes lifted
  in the traced episode, with and without it;
- ``report.md``.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from testbed.runtime.record import plain_json
from testbed.search.harm import Damage
from testbed.search.run import SearchResult
from testbed.search.space import FAMILIES, Schedule, to_toml
from testbed.search.spec import BreakSpec

EPISODE_FILE = "episode.json.gz"  # the traced episode, gzip-compressed

COLOURS = {family: plt.get_cmap("tab10")(i) for i, family in enumerate(FAMILIES)}


def history_frame(result: SearchResult, who: str = "robot") -> pd.DataFrame:
    rows = [
        {
            "trial": t.number,
            "batch": t.batch,
            "degradation": t.value,
            "events": len(t.schedule),
            "schedule": "; ".join(e.label(who) for e in t.schedule) or "(none)",
        }
        for t in result.trials
    ]
    frame = pd.DataFrame(rows, columns=["trial", "batch", "degradation", "events", "schedule"])
    frame.insert(3, "best_so_far", frame["degradation"].cummax())
    return frame


def _scale(spec: BreakSpec) -> float:
    """Degradations are stored as fractions of success or time units; success is shown in
    points."""
    return 100.0 if spec.settings.objective == "success" else 1.0


def _unit(spec: BreakSpec) -> str:
    return "success points" if spec.settings.objective == "success" else "time units"


def fmt(d: Damage | None, spec: BreakSpec) -> str:
    if d is None:
        return "-"
    scale = _scale(spec)
    return (
        f"{d.mean * scale:+.1f} [{d.low * scale:+.1f}, {d.high * scale:+.1f}] "
        f"{_unit(spec)} ({d.episodes} episodes)"
    )


def write_schedule(path: Path, schedule: Schedule, spec: BreakSpec, note: str) -> None:
    n = spec.team_size()
    header = "".join(f"# {line}\n" for line in note.splitlines())
    path.write_text(header + to_toml(schedule, n), encoding="utf-8")


def search_curve(curves: dict[str, pd.DataFrame], spec: BreakSpec, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    scale = _scale(spec)
    for name, frame in curves.items():
        x = np.arange(1, len(frame) + 1)
        ax.step(x, frame["best_so_far"] * scale, where="post", label=name)
        ax.plot(x, frame["degradation"] * scale, ".", alpha=0.25, color=ax.lines[-1].get_color())
    ax.axhline(spec.settings.threshold * scale, color="grey", lw=0.8, ls="--", label="threshold")
    ax.set_xlabel("evaluations")
    ax.set_ylabel(f"degradation ({_unit(spec)})")
    ax.set_title("Best degradation found (line) and each trial (dots)")
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _lifted_over_time(trace: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    times = [0.0]
    for event in trace:
        if event.get("event") == "lift":
            slots = event.get("slots")
            count = len(slots) if isinstance(slots, list) else 1
            times.extend([float(event["t"])] * count)
    return np.array(times), np.arange(len(times))


def _setting(spec: BreakSpec) -> str:
    """The setting in a few words: the box world's team, task and horizon, or the env."""
    cell = spec.cells()[0]
    if cell.env is not None:
        return (
            f"env {cell.env.spec.label} ({spec.team_size()} agents), "
            f"horizon {cell.env.run.horizon} ticks"
        )
    scenario = cell.scenario
    return (
        f"team {scenario.team.standard}/{scenario.team.disturbance}, K = "
        f"{scenario.task_size}, horizon {scenario.horizon}"
    )


def _down_over_time(trace: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """A foreign env's traced ticks as (tick, agents down)."""
    ticks = [float(t["tick"]) for t in trace] or [0.0]
    down = [len(t["down"]) for t in trace] or [0]
    return np.array(ticks), np.array(down)


def timeline(
    schedule: Schedule, episode: dict[str, Any] | None, spec: BreakSpec, path: Path
) -> None:
    cell = spec.cells()[0]
    n, horizon = spec.team_size(), spec.horizon()
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(7.2, 4.8), sharex=True, gridspec_kw={"height_ratios": [1.2, 1]}
    )
    if cell.env is None:
        kinds = cell.scenario.team.kinds
        rows = [f"robot {i} ({kinds[i]})" for i in range(n)] + ["network"]
    else:  # a foreign env: agents, no network
        rows = [f"agent {i}" for i in range(n)]
    for event in schedule:
        y = event.robot if event.robot is not None else n
        top.barh(y, event.duration, left=event.start, height=0.6, color=COLOURS[event.family])
        top.text(event.start, y - 0.35, event.family, fontsize=7, va="bottom")
    top.set_yticks(range(len(rows)), rows)
    top.set_ylim(-0.7, len(rows) - 0.2)
    top.invert_yaxis()
    top.set_title("Minimal breaking schedule")
    end = horizon
    if episode is not None:
        for name, style in (("fault_free", "-"), ("with_schedule", "--")):
            lifted = cell.env is None
            t, k = (_lifted_over_time if lifted else _down_over_time)(episode[name]["trace"])
            done = episode[name]["record"]
            stop = done["completion_time"] if done["completed"] else done["horizon"]
            bottom.step(
                np.append(t, stop),
                np.append(k, k[-1]),
                where="post",
                ls=style,
                label=name.replace("_", " "),
            )
        end = max(
            episode[name]["record"]["completion_time"] or episode[name]["record"]["horizon"]
            for name in ("fault_free", "with_schedule")
        )
        if cell.env is None:
            bottom.axhline(cell.scenario.task_size, color="grey", lw=0.8, ls=":")
        bottom.set_ylabel("boxes lifted" if cell.env is None else "agents down")
        bottom.legend(frameon=False, loc="upper left")
        bottom.set_title(f"Episode {episode['episode']} (policy seed {episode['policy_seed']})")
    bottom.set_xlabel("time")
    top.set_xlim(0, min(horizon, max(end, max((e.end for e in schedule), default=0.0)) * 1.05))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_outputs(
    folder: Path,
    spec: BreakSpec,
    result: SearchResult,
    episode: dict[str, Any] | None,
    command: str,
    compare: SearchResult | None = None,
    others: dict[str, Damage] | None = None,
) -> Path:
    """Write every output of a finished search into ``folder``; returns the report path.
    ``others``: further schedules (by file name) played on the same fresh episodes."""
    figures = folder / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    history = history_frame(result, spec.who())
    history.to_csv(folder / "history.csv", index=False)
    curves: dict[str, pd.DataFrame] = {spec.settings.sampler: history}
    if compare is not None:
        other = history_frame(compare, spec.who())
        other.to_csv(folder / "random" / "history.csv", index=False)
        curves["random"] = other
    search_curve(curves, spec, figures / "search_curve.png")
    if result.worst is not None:
        write_schedule(
            folder / "worst.toml", result.worst.schedule, spec, "the worst schedule found"
        )
    if result.minimal is not None:
        write_schedule(
            folder / "minimal.toml",
            result.minimal,
            spec,
            f"minimal breaking schedule; on fresh episodes: {fmt(result.check_minimal, spec)}",
        )
        timeline(result.minimal, episode, spec, figures / "timeline.png")
    if episode is not None:
        text = json.dumps(episode, default=plain_json) + "\n"
        # mtime=0: the same episode gives the same bytes (a gzip header holds a time stamp)
        (folder / EPISODE_FILE).write_bytes(gzip.compress(text.encode(), mtime=0))
    path = folder / "report.md"
    path.write_text(markdown(spec, result, command, compare, others or {}), encoding="utf-8")
    return path


def _verdict(result: SearchResult, spec: BreakSpec) -> str:
    """What the fresh-episode interval says, against the threshold and against no effect."""
    check, threshold = result.check_minimal, spec.settings.threshold
    if check is None:
        return "not checked"
    if check.breaks(threshold):
        return "it still breaks the policy (interval above the threshold)"
    if check.low > 0:
        return (
            "harmful (interval above 0) but not beyond the threshold: part of the search "
            "episodes' figure was the luck of those episodes"
        )
    return "no clear effect on fresh episodes: the search episodes' figure did not generalise"


def _sampler_row(name: str, result: SearchResult, spec: BreakSpec) -> str:
    values = np.array([t.value for t in result.trials])
    best = values.max()
    scale = _scale(spec)
    reached = int(np.argmax(values >= 0.9 * best)) + 1 if best > 0 else 0
    return (
        f"| {name} | {best * scale:+.1f} {_unit(spec)} | evaluation {reached} | "
        f"{fmt(result.check_worst, spec)} |"
    )


def markdown(
    spec: BreakSpec,
    result: SearchResult,
    command: str,
    compare: SearchResult | None,
    others: dict[str, Damage] | None = None,
) -> str:
    s = spec.settings
    cell = spec.cells()[0]
    policy = cell.policy
    base = np.mean([o.completed for o in result.base]) if result.base else float("nan")
    objective = (
        "success lost" if s.objective == "success" else "restricted-mean completion time gained"
    )
    threshold = s.threshold * _scale(spec)
    lines = [
        f"# Worst-case fault search: {spec.campaign.name}",
        "",
        f"Policy `{policy.name}` ({policy.kind}), seeds {list(spec.campaign.seeds)}, "
        f"{_setting(spec)}. Objective: "
        f"{objective}"
        f" against the fault-free run on the same episodes; a schedule breaks the policy when "
        f"the lower end of its paired 95 % interval exceeds {threshold:g} {_unit(spec)}.",
        "",
        f"Search: {s.sampler}, {len(result.trials)} evaluations in batches of {s.batch}, seed "
        f"{s.seed}, each on {spec.campaign.episodes} paired episodes per seed (fault-free "
        f"success {base:.0%}). Budget: "
        + "; ".join(
            f"{family} <= {b.events} events, total {b.total:g}"
            for family, b in spec.settings.budget.families()
        )
        + ".",
        "",
        "![search curve](figures/search_curve.png)",
        "",
    ]
    if compare is not None and compare.trials:
        lines += [
            f"Against random search with the same {len(compare.trials)} evaluations (the "
            "search episodes' figure is the maximum over noisy trials, biased upwards; the "
            "fresh episodes tell which worst schedule is worse):",
            "",
            "| sampler | best on search episodes | first reached 90 % of it at | its worst "
            "schedule on fresh episodes |",
            "| --- | --- | --- | --- |",
            *(
                _sampler_row(name, r, spec)
                for name, r in ((s.sampler, result), ("random", compare))
            ),
            "",
        ]
    if result.worst is None:
        return "\n".join([*lines, "No trial was run.", "", f"Reproduce: `{command}`", ""])
    lines += [
        "| schedule | events | search episodes | fresh episodes |",
        "| --- | --- | --- | --- |",
        f"| worst found (trial {result.worst.number}) | {len(result.worst.schedule)} | "
        f"{fmt(result.worst_damage, spec)} | {fmt(result.check_worst, spec)} |",
    ]
    if result.minimal is not None:
        lines.append(
            f"| minimal | {len(result.minimal)} | {fmt(result.minimal_damage, spec)} | "
            f"{fmt(result.check_minimal, spec)} |"
        )
    lines.append("")
    if result.minimal is None:
        lines += [
            "**Nothing broke the policy within this budget**: the worst schedule's interval "
            f"on the search episodes does not clear the threshold {threshold:g} {_unit(spec)}, "
            "so there is nothing to shrink; on fresh episodes it costs "
            f"{fmt(result.check_worst, spec)}.",
            "",
            "Worst schedule found: "
            + ("; ".join(e.label(spec.who()) for e in result.worst.schedule) or "none"),
        ]
    else:
        state = (
            "a local minimum: no single removal or weakening still breaks it"
            if result.local_minimum
            else f"the smallest found before the cap of {s.shrink_evaluations} evaluations"
        )
        lines += [
            f"Shrinking took {result.shrink_log.evaluations} evaluations and ended at {state}:",
            "",
            *[f"- {e.label(spec.who())}" for e in result.minimal],
            "",
            "As campaign faults (`minimal.toml`):",
            "",
            "```toml",
            to_toml(result.minimal, spec.team_size()).strip(),
            "```",
            "",
            f"On {s.check_episodes} fresh episodes per seed (not seen by the search), the "
            f"fault-free run succeeds in {result.check_base_success:.0%}, and the minimal "
            f"schedule costs {fmt(result.check_minimal, spec)}: {_verdict(result, spec)}.",
            "",
            "![timeline](figures/timeline.png)",
            "",
            f"`{EPISODE_FILE}` holds one fresh episode with and without the schedule: seeds, "
            "records and traces.",
        ]
    if others:
        lines += [
            "",
            "Other schedules on the same fresh episodes (`--evaluate`):",
            "",
            "| schedule file | fresh episodes |",
            "| --- | --- |",
            *(f"| `{name}` | {fmt(d, spec)} |" for name, d in others.items()),
        ]
    lines += ["", f"Reproduce: `{command}`", ""]
    return "\n".join(lines)
