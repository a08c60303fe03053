"""``testbed report DIR``: tables, figures and a plain-language reading of a campaign folder.

Reads only what the campaign stored (the SQLite store, learning curves,
replays). Works on a partial campaign: it reports what is there and says how
much is missing. Writes ``report.md``, a self-contained ``report.html``
(images embedded), ``tables/*.csv|md`` and ``figures/*.png``.
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from policies.train.curves import curve_file, read_curve
from reports import figures
from reports.document import comparison_section, sweep_section
from reports.document.blocks import Figure, Report, TableBlock, write_document
from reports.document.family_section import add_families
from reports.document.return_section import add_env_returns
from reports.document.value_section import add_value_of_communication
from reports.stats import robustness
from reports.stats.claims import TASK, warm_started
from reports.stats.tables import (
    completion_table,
    format_ci,
    pretty,
)
from testbed.campaign.schema import CampaignError
from testbed.campaign.store import Store
from testbed.runtime.kernel import from_snapshot
from testbed.world.scenario import paper_team_of


def _team_of(scenario: dict[str, Any]) -> int | None:
    return paper_team_of(scenario["team"]["standard"], scenario["team"]["disturbance"])


def into(command: str, folder: Path) -> str:
    """A stored run command with its ``--out`` (or ``-o``) naming ``folder``, the folder
    being reported: the command that regenerates this folder, wherever it now is."""
    words = shlex.split(command)
    for flag in ("--out", "-o"):
        if flag in words[:-1]:
            words[words.index(flag) + 1] = str(folder)
    return shlex.join(words)


def load_curves(training: pd.DataFrame, folder: Path | None = None) -> tuple[pd.DataFrame, int]:
    """All learning curves with policy, team and seed columns, and how many of the
    trained policies' curves were not found.

    Curves are looked up where training wrote them, else under ``folder/policies``
    (a campaign folder copied or cloned elsewhere).
    """
    frames, missing = [], 0
    for row in training.itertuples():
        path = Path(row.curve)
        if not path.is_absolute() and folder is not None:  # stored relative to the folder
            path = folder / path
        if not path.exists() and folder is not None:
            path = curve_file(folder / "policies", str(row.key))
        if not path.exists():
            missing += 1
            continue
        curve = read_curve(path)
        curve["policy"] = row.policy
        curve["seed"] = row.seed
        curve["team"] = _team_of(json.loads(row.scenario))
        frames.append(curve)
    return (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()), missing


def write_report(folder: str | Path, self_contained: bool = False) -> Path:
    """Write the report of the campaign in ``folder``; returns the path of report.md.
    ``report.html`` links the figures, or embeds them with ``self_contained``."""
    folder = Path(folder)
    with Store.open(folder) as store:
        episodes = store.episodes_frame()
        training = store.training_frame()
        counts = store.counts()
        spec = json.loads(store.get_meta("spec") or "{}")
        command = store.get_meta("command")
        extensions = json.loads(store.get_meta("extensions") or "[]")
    report = Report(folder)
    done, pending = counts.get("done", 0), counts.get("pending", 0)
    status = f"{done} of {done + pending} cells done ({counts['episodes']} episodes)."
    if pending:
        status += " **This campaign is partial:** the numbers below cover the finished cells only."
    name = spec.get("name", folder.name)
    # the command stored by the run that made the folder; folders from before it was kept
    # name the campaign file by the campaign's name
    command = command or f"testbed campaign run campaigns/{name}.toml --out {folder}"
    regenerate = (
        f"Regenerate with `{into(command, folder)} && testbed report {folder}` "
        "(a rerun resumes: only missing cells run)."
    )
    added = [
        f"Extended with `{e['name']}`: {e.get('description', '')}"
        + (
            f" (`{into(e['command'], folder)}`, after the command above)"
            if e.get("command")
            else ""
        )
        for e in extensions
    ]
    env = spec.get("env")
    report.add(
        "Campaign",
        f"`{name}`: {spec.get('description', '')}",
        *added,
        *([_env_sentence(env)] if env else []),
        status,
        _pairing_mode_sentence(spec.get("pairing"), env is not None),
        regenerate,
    )
    if episodes.empty:
        report.add("Results", "No episodes stored yet.")
        return write_document(report, spec, self_contained)

    axes = [c for c in _swept(spec) if c in episodes.columns]
    if "team" not in episodes.columns:
        episodes["team"] = 0
    families = robustness.families_of(spec)
    every = episodes
    episodes = robustness.base_rows(episodes)  # the sections below read the clean base
    # read before anything is written; a foreign env's cells have no box world to draw
    replay = NO_ENV_REPLAY if env else _pick_replay(folder, episodes, spec)
    curves, missing = load_curves(training, folder)
    _learning(report, curves, missing, len(training))
    _main_table(report, episodes, axes, teams=env is None)
    if env:  # a foreign env's own reward: the measure every env has
        add_env_returns(report, every, families)
    if families and env and not every["completed"].any():
        report.add("Fault families", NO_ENV_SUCCESS)
    elif families:
        add_families(report, every, families)
        add_value_of_communication(report, every, families)
    bases = sweep_section.sweep_bases(spec)
    sweep_section.add_sweep_robustness(
        report, episodes, axes, spec.get("sweep_mode", "product"), bases
    )
    sweep_section.add_messages(report, episodes, axes, bases)
    comparison_section.add_head_to_head(report, episodes, axes)
    comparison_section.add_factors(report, episodes, axes, spec.get("factors", []))
    for cedqn, dqn, label, suffix in comparison_section.CLAIM_PAIRS:
        pair = comparison_section.as_pair(episodes, curves, cedqn, dqn)
        comparison_section.add_source_claims(report, *pair, axes, label, suffix)
    if isinstance(replay, str):
        report.add("Replay", replay)
    else:
        _replay(report, folder, episodes, *replay)
    return write_document(report, spec, self_contained)


_PAIRING = {
    "policy_and_faults": (
        "every policy, fault level and team of one size plays the same episodes (the same "
        "layout, box queue, clocks and fault draws), so differences are computed per episode"
    ),
    "policy": (
        "the policies of one setting play the same episodes; fault levels do not, so only "
        "comparisons between policies are paired"
    ),
    "none": "every cell has its own episodes: no comparison is paired",
}


_ENV_PAIRING = (
    "every policy and fault level plays the same episodes (the same env reset seed, "
    "clocks and fault draws), so differences are computed per episode"
)

NO_ENV_SUCCESS = (
    "No episode succeeded, under any policy or level (the env has no success predicate, "
    "or none met it), so the success-based family summary has nothing to compare: the "
    "returns above compare the policies and the levels."
)

NO_ENV_REPLAY = (
    "No replay is drawn: rendering needs the box world, and this campaign runs a foreign "
    "env (`testbed replay` refuses its cells; `testbed.campaign.replay.replay_episode` "
    "re-runs any stored episode and checks it against its record)."
)


def _pairing_mode_sentence(pairing: str | None, env: bool = False) -> str:
    """What the campaign's common random numbers make comparable (``env``: a foreign
    env's campaign, which has no layouts, boxes or teams)."""
    if pairing not in _PAIRING:
        return "Episodes are not paired (a campaign from before common random numbers)."
    said = _ENV_PAIRING if env and pairing == "policy_and_faults" else _PAIRING[pairing]
    return f'Common random numbers (`pairing = "{pairing}"`): {said}.'


def _env_sentence(env: dict[str, Any]) -> str:
    """What a foreign env's campaign plays, and how its columns read."""
    kwargs = ", ".join(f"{k} = {json.dumps(v)}" for k, v in env.get("kwargs", {}).items())
    success = env.get("success")
    judged = f"success is `{success}`" if success else "success is every agent terminating"
    return (
        f"It runs the foreign PettingZoo env `{env.get('factory')}` ({kwargs or 'no kwargs'}) "
        "under the testbed's clocks and faults (docs/your-own-environment.md), not the box "
        f"world: it has no paper team (the team column reads 0), {judged}, and times are "
        f"ticks, censored at the horizon of {env.get('horizon')} ticks."
    )


def _swept(spec: dict[str, Any]) -> list[str]:
    axes: list[str] = []
    for name, value in spec.get("sweep", {}).items():
        if name == "zip":
            for group in value if isinstance(value, list) else [value]:
                axes += list(group)
        else:
            axes.append(name)
    return axes


def _learning(report: Report, curves: pd.DataFrame, missing: int = 0, trained: int = 0) -> None:
    gone = (
        [f"{missing} of the {trained} trained policies' learning curves are not in policies/."]
        if missing
        else []
    )
    if curves.empty:
        if gone:
            report.add("Learning curves", *gone)
        return
    fig = figures.learning_curves(curves, report.folder / "figures" / "learning_curves.png")
    items: list[Any] = [
        Figure(
            fig,
            "Learning curves: team return and success per training episode; mean over seeds, 95% "
            "band (1.96 SE across seeds).",
        ),
        *gone,
    ]
    early = curves[curves["episode"] < 1000]
    for team, group in curves.groupby("team"):
        means = {
            p: g.groupby("seed")["return"].mean()
            for p, g in early[early["team"] == team].groupby("policy")
        }
        finals = {}
        for policy, g in group.groupby("policy"):
            # each seed's own last 10 %: seeds end after different numbers of episodes
            last = g[g["episode"] >= g.groupby("seed")["episode"].transform("max") * 0.9]
            finals[policy] = last.groupby("seed")["return"].mean()
        if "dqn" in finals and "cedqn" in finals:
            items.append(
                _compare_sentence(
                    f"Team {team}, final return (last 10% of episodes, per-seed means)",
                    finals["cedqn"],
                    finals["dqn"],
                )
            )
        if "dqn" in means and "cedqn" in means:
            if warm_started(group[group["policy"] == "cedqn"]):
                items.append(
                    f"Team {team}: CE-DQN is warm-started from this DQN, so their early "
                    "training episodes are the same network's; early learning is not compared."
                )
            else:
                seen = int(min(early[early["team"] == team].groupby(["policy", "seed"]).size()))
                items.append(
                    _compare_sentence(
                        f"Team {team}, mean return over the first {seen} training episodes",
                        means["cedqn"],
                        means["dqn"],
                    )
                )
    report.add("Learning curves", *items)


def _compare_sentence(what: str, a: pd.Series, b: pd.Series) -> str:
    """CE-DQN (a) against DQN (b): means with 1.96 SE intervals and a plain verdict."""

    def ci(s: pd.Series) -> tuple[float, float, float]:
        half = 1.96 * s.std(ddof=1) / np.sqrt(len(s)) if len(s) > 1 else np.nan
        return float(s.mean()), float(s.mean() - half), float(s.mean() + half)

    ma, la, ha = ci(a)
    mb, lb, hb = ci(b)
    if np.isnan(la) or np.isnan(lb):
        verdict = "too few seeds to compare"
    elif la > hb:
        verdict = "CE-DQN is higher (intervals do not overlap)"
    elif lb > ha:
        verdict = "DQN is higher: CE-DQN does **not** beat DQN here (intervals do not overlap)"
    else:
        verdict = "no clear difference (intervals overlap)"
    return (
        f"{what}: CE-DQN {format_ci(ma, la, ha, 2)} vs DQN {format_ci(mb, lb, hb, 2)} "
        f"over {len(a)}/{len(b)} seeds: {verdict}."
    )


def _main_table(
    report: Report, episodes: pd.DataFrame, axes: list[str], teams: bool = True
) -> None:
    """The completion table (and figure against the task size); ``teams``: a team column
    even when no team is swept (a foreign env's campaign has none)."""
    setting = [a for a in ("team", TASK) if a in axes] or (["team"] if teams else [])
    others = [a for a in axes if a not in setting]
    table = completion_table(episodes, [*setting, *others, "policy"])
    items: list[Any] = [
        TableBlock(
            pretty(table),
            "completion",
            "Completion per setting and policy. Success with its 95% Wilson interval; "
            "completion times with 95% bootstrap intervals stratified by seed: the "
            "restricted mean up to the horizon (censored runs count as the "
            "horizon, i.e. censored, never as completions), Kaplan-Meier median ('not reached' "
            "when fewer than half complete) and the mean over completed runs only.",
        ),
    ]
    if TASK in axes:
        fig = figures.completion_vs(
            episodes,
            TASK,
            report.folder / "figures" / "completion_vs_task_size.png",
            facet="team",
            x_label="task size K (boxes)",
        )
        items.append(
            Figure(
                fig,
                "Completion time (restricted mean, 95% CI band) and success against task size, "
                "per team.",
            )
        )
    report.add("Completion time", *items)


# Which stored replay the report shows: the user's own policy first, then a learned one,
# then a baseline (by kind, never by the name a campaign gives it).
_REPLAY_PREFERENCE = (
    "import",
    "cedqn",
    "dqn",
    "dqn_shared",
    "sharing_greedy",
    "greedy",
    "random",
)


SNAPSHOT_KEYS = frozenset({"t", "robot_pos", "alive", "box_pos", "box_weight", "box_active"})


def _replay_rank(
    spec: dict[str, Any] | None, by_policy: pd.Series
) -> Callable[[str], tuple[int, int, str]]:
    """The order in which the report prefers a cell's replay (by key): the policy kind
    most worth watching first, then the campaign's order of policies."""
    policies = (spec or {}).get("policies", [])
    order = {p["name"]: i for i, p in enumerate(policies)}
    kinds = {p["name"]: p.get("kind", "") for p in policies}

    def rank(key: str) -> tuple[int, int, str]:
        name = str(by_policy.get(key, ""))
        kind = kinds.get(name, "")
        place = _REPLAY_PREFERENCE.index(kind) if kind in _REPLAY_PREFERENCE else 0
        return (place, order.get(name, len(order)), key)

    return rank


def _pick_replay(
    folder: Path, episodes: pd.DataFrame, spec: dict[str, Any] | None = None
) -> tuple[Path, list[dict[str, Any]]] | str:
    """The stored replay the report draws (of a cell reported on, the policy kind most
    worth watching first) and its snapshots. A folder without one (``replays/`` is not
    committed) gets it made again by replaying the episode (``_rebuild_replay``), or a
    sentence saying how. A file that is not a replay is refused in one line
    (CampaignError), before anything is written."""
    by_policy = episodes.drop_duplicates("cell").set_index("cell")["policy"]
    rank = _replay_rank(spec, by_policy)
    # replays of the cells reported on (a robustness campaign's: the clean base's)
    replays = [p for p in sorted((folder / "replays").glob("*.jsonl")) if p.stem in by_policy]
    if not replays:
        return _rebuild_replay(folder, episodes, rank)
    path = min(replays, key=lambda p: rank(p.stem))
    try:
        snaps = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]
    except (OSError, UnicodeDecodeError, ValueError) as err:
        why = "not UTF-8 JSON lines" if not isinstance(err, OSError) else err.strerror
        raise CampaignError(_not_a_replay(path, str(why))) from None
    if not snaps or not all(isinstance(s, dict) and SNAPSHOT_KEYS.issubset(s) for s in snaps):
        raise CampaignError(_not_a_replay(path, "its lines are not world snapshots"))
    return path, snaps


def _rebuild_replay(
    folder: Path, episodes: pd.DataFrame, rank: Callable[[str], tuple[int, int, str]]
) -> tuple[Path, list[dict[str, Any]]] | str:
    """The replay a run writes (episode 0 of a first-seed cell), made again from the
    store: the most preferred cell whose policy can be rebuilt here (a baseline, a zoo
    or given checkpoint, an import, or a trained policy whose checkpoint is in
    ``policies/``), replayed and checked against its stored record. When none can be, a
    sentence saying how to get one."""
    from testbed.campaign.replay import run_replay
    from testbed.campaign.run import write_replay

    first = episodes[episodes["cell_seed"] == episodes["cell_seed"].min()]
    for key in sorted(first["cell"].unique(), key=rank):
        try:
            runtime = run_replay(folder, str(key))
        except (CampaignError, ValueError, OSError):
            continue  # its policy cannot be rebuilt here (a checkpoint not committed)
        path = folder / "replays" / f"{key}.jsonl"
        write_replay(path, runtime.snapshots)
        return path, runtime.snapshots
    return (
        "No replay is drawn: this folder holds no stored replay (`replays/` is not "
        "committed) and no cell's policy can be rebuilt here (trained checkpoints are not "
        f"in `policies/`); rerun the campaign into `{folder}` to train them, then "
        f"`testbed replay {folder}` renders any episode."
    )


def _not_a_replay(path: Path, why: str) -> str:
    return f"{path}: not a replay file ({why}); remove it to report without it"


def _replay(
    report: Report, folder: Path, episodes: pd.DataFrame, path: Path, snaps: list[dict[str, Any]]
) -> None:
    cell = episodes[episodes["cell"] == path.stem].iloc[0]
    scenario = _scenario_of(folder, path.stem)
    picks = np.unique(np.linspace(0, len(snaps) - 1, min(8, len(snaps))).astype(int))
    frames = [(snaps[i]["t"], from_snapshot(snaps[i], scenario)) for i in picks]
    fig = figures.replay_strip(
        frames,
        scenario,
        folder / "figures" / "replay.png",
        title=f"{cell['policy']}, team {cell.get('team', '')}, cell {path.stem[:8]}, episode 0",
    )
    report.add(
        "Replay",
        Figure(
            fig,
            f"Eight frames of one stored episode of `{cell['policy']}` (robots: blue standard, "
            "orange disturbance, grey X crashed; boxes: light tan weight 1, dark brown "
            "weight 2).",
        ),
    )


def _scenario_of(folder: Path, key: str) -> Any:
    from testbed.world.scenario import Scenario

    with Store.open(folder) as store:
        config = store.stored_cell(key).config
    return Scenario.model_validate(config["scenario"])
