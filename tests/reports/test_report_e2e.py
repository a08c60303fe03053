"""Every figure function writes a real PNG, and `testbed report` runs end to end on a campaign."""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess
import tomllib
from html.parser import HTMLParser
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from reports import figures
from testbed.campaign.load import load_campaign
from testbed.campaign.run import run_campaign
from testbed.campaign.store import Store
from testbed.cli.main import app
from tests.support.toml_writer import dumps

ROOT = Path(__file__).parents[2]
PNG = b"\x89PNG\r\n\x1a\n"


def is_png(path: Path) -> bool:
    return path.exists() and path.read_bytes()[:8] == PNG and path.stat().st_size > 5000


def tiny_quick(tmp_path: Path) -> Path:
    """campaigns/quick.toml (the main job) with fewer, smaller episodes, and its learned
    policies trained here on tiny budgets instead of loaded from the zoo: the same
    structure, with a training phase to test. Its fault family becomes a sweep axis (the
    base's MTBF, then the family's), so the report's sweep sections are tested here and
    its family section by test_fault_families_section."""
    data = tomllib.loads((ROOT / "campaigns" / "quick.toml").read_text())
    (family,) = data.pop("families")
    ((path, levels),) = family["set"].items()
    data["sweep"][path] = [1e9, *levels]
    data["episodes"] = 2
    data["scenario"]["task_size"] = 4
    data["scenario"]["horizon"] = 80
    for policy in data["policies"]:
        if "train" in policy or "checkpoint" in policy:
            policy.pop("checkpoint", None)
            policy["train"] = {
                "total_steps": 800,
                "n_worlds": 4,
                "learning_starts": 50,
                "batch_size": 16,
            }
    file = tmp_path / "tiny_quick.toml"
    file.write_text(dumps(data))
    return file


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("campaign")
    out = tmp / "out"
    run_campaign(load_campaign(tiny_quick(tmp)), out, executor="serial")
    return out


def test_report_command_end_to_end(campaign: Path) -> None:
    result = CliRunner().invoke(app, ["report", str(campaign)])
    assert result.exit_code == 0, result.output
    text = (campaign / "report.md").read_text()
    for heading in (
        "## Learning curves",
        "## Completion time",
        "## Robustness",
        "## CE-DQN against DQN",
        "## Replay",
    ):
        assert heading in text
    html = (campaign / "report.html").read_text()
    # the page links the figures the folder holds; --self-contained embeds the same ones
    linked = re.findall(r'<img src="(figures/[^"]+\.png)">', html)
    assert {"figures/learning_curves.png", "figures/replay.png"} <= set(linked)
    assert all((campaign / src).is_file() for src in linked)
    assert "base64" not in html  # embedded only with --self-contained (tested below)
    for figure in ("learning_curves", "robustness_0_mtbf", "replay"):
        assert is_png(campaign / "figures" / f"{figure}.png"), figure
    # every figure the markdown links exists
    for line in text.splitlines():
        if line.startswith("!["):
            assert (campaign / line.split("](")[1].rstrip(")")).exists()
    completion = pd.read_csv(campaign / "tables" / "completion.csv")
    assert set(completion["policy"]) == {"dqn", "cedqn", "greedy", "random"}
    assert (
        completion["episodes"].sum() == 4 * 2 * 4 * 2 * 2
    )  # policies x teams x crash rates x seeds x episodes
    # common random numbers (the default pairing): every policy and every crash rate of a
    # team play the same episodes, so every comparison pairs
    head = pd.read_csv(campaign / "tables" / "cedqn_vs_dqn.csv")
    assert {"P(CE-DQN faster than DQN)", "all pairs (unpaired)", "width ratio"} <= set(head)
    assert head["paired"].all() and (head["pairs"] == 2 * 2).all()  # seeds x episodes
    assert "Pairing on matched episodes" in text
    assert 'Common random numbers (`pairing = "policy_and_faults"`)' in text
    vs_base = pd.read_csv(campaign / "tables" / "robustness_0_mtbf_paired.csv")
    assert set(vs_base["policy"]) == {"dqn", "cedqn", "greedy", "random"}
    assert sorted(set(vs_base["faults.0.mtbf"])) == [20.0, 40.0, 100.0]
    # teams pooled, each paired within its team: teams x seeds x episodes
    assert vs_base["paired"].all() and (vs_base["pairs"] == 2 * 2 * 2).all()
    per_level = pd.read_csv(campaign / "tables" / "robustness_0_mtbf_cedqn_vs_dqn.csv")
    assert sorted(per_level["faults.0.mtbf"]) == [20.0, 40.0, 100.0, 1e9]
    assert per_level["paired"].all()


def test_report_says_partial(tmp_path: Path) -> None:
    from testbed.campaign.run import open_store
    from testbed.campaign.sweep import expand

    spec = load_campaign(ROOT / "campaigns" / "smoke.toml")
    out = tmp_path / "p"
    run_campaign(spec.model_copy(update={"seeds": [0]}), out, executor="serial")
    store = open_store(spec, out, extend=True)
    store.register_cells(expand(spec))
    store.close()
    CliRunner().invoke(app, ["report", str(out)])
    text = (out / "report.md").read_text()
    assert "8 of 16 cells done" in text and "partial" in text


def test_completion_vs_and_learning_curve_figures(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    rows = []
    for policy in ("dqn", "cedqn"):
        for team in (1, 4):
            for k in (20, 40):
                for seed in range(3):
                    t = rng.exponential(k, size=5)
                    rows += [
                        {
                            "policy": policy,
                            "team": team,
                            "scenario.task_size": k,
                            "cell_seed": seed,
                            "completed": bool(x < 2 * k),
                            "completion_time": x,
                            "horizon": 2.0 * k,
                        }
                        for x in t
                    ]
    frame = pd.DataFrame(rows)
    path = figures.completion_vs(frame, "scenario.task_size", tmp_path / "c.png", facet="team")
    assert is_png(path)
    curves = pd.DataFrame(
        [
            {
                "policy": p,
                "team": 1,
                "seed": s,
                "episode": e,
                "return": rng.normal(),
                "success": rng.random() < 0.5,
            }
            for p in ("dqn", "cedqn")
            for s in range(3)
            for e in range(200)
        ]
    )
    assert is_png(figures.learning_curves(curves, tmp_path / "l.png"))


def test_the_learning_sentences_say_what_they_compare(tmp_path: Path) -> None:
    """Early learning is compared over the episodes that exist (64 here, not "1000"), and
    not at all when CE-DQN starts as the DQN (a warm start's phase-0 episodes)."""
    from reports.document.report import Report, _learning

    rows = [
        {"policy": p, "team": 1, "seed": s, "episode": e, "return": float(e), "success": 1.0}
        for p in ("dqn", "cedqn")
        for s in (0, 1)
        for e in range(64 + 20 * s)  # seed 1 trains for more episodes than seed 0
    ]
    curves = pd.DataFrame(rows)
    report = Report(tmp_path)
    _learning(report, curves)
    said = " ".join(str(i) for i in dict(report.sections)["Learning curves"])
    assert "first 64 training episodes" in said and "1000" not in said
    # every seed's own last 10 % counts: both seeds, not only the longer one
    assert "over 2/2 seeds" in said
    warm = curves.assign(phase=np.where(curves["episode"] < 40, 0, 1))
    report = Report(tmp_path)
    _learning(report, warm)
    said = " ".join(str(i) for i in dict(report.sections)["Learning curves"])
    assert "warm-started from this DQN" in said and "first 64" not in said


def test_every_policy_gets_its_own_colour(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A user-named policy never takes a baseline's colour (it once drew greedy's green)."""
    import matplotlib.axes
    import matplotlib.colors

    drawn: dict[str, tuple[float, ...]] = {}
    real = matplotlib.axes.Axes.plot

    def recording(self: matplotlib.axes.Axes, *args: object, **kwargs: object) -> object:
        label = str(kwargs.get("label", "")).split(" (")[0]
        if label and "color" in kwargs:
            drawn[label] = matplotlib.colors.to_rgb(kwargs["color"])  # type: ignore[arg-type]
        return real(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "plot", recording)
    names = ["greedy", "mine", "dqn", "theirs", "cedqn", "random"]
    rows = [
        {"policy": p, "team": 1, "seed": 0, "episode": e, "return": 1.0, "success": 1.0}
        for p in names
        for e in range(50)
    ]
    figures.learning_curves(pd.DataFrame(rows), tmp_path / "c.png")
    assert set(drawn) == set(names)
    assert len(set(drawn.values())) == len(names)


class _Page(HTMLParser):
    """The text a reader sees in report.html (outside <pre>), and every image source."""

    def __init__(self) -> None:
        super().__init__()
        self.text: list[str] = []
        self.images: list[str] = []
        self.code = 0
        self._pre = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self._pre += tag == "pre"
        self.code += tag == "code"
        if tag == "img":
            self.images.append(dict(attrs).get("src") or "")

    def handle_endtag(self, tag: str) -> None:
        self._pre -= tag == "pre"

    def handle_data(self, data: str) -> None:
        if not self._pre:
            self.text.append(data)


def test_html_report_renders_its_prose_and_embeds_every_figure(campaign: Path) -> None:
    """report.html shows the sentences' Markdown rendered (no '**' or backticks left in
    what a reader sees), and with --self-contained each figure is an embedded PNG that
    decodes."""
    result = CliRunner().invoke(app, ["report", str(campaign), "--self-contained"])
    assert result.exit_code == 0, result.output
    markdown = (campaign / "report.md").read_text()
    assert "`" in markdown  # there is Markdown to render
    page = _Page()
    page.feed((campaign / "report.html").read_text())
    seen = "".join(page.text)
    assert "**" not in seen and "`" not in seen
    assert page.code > 0
    figures_in_md = [line for line in markdown.splitlines() if line.startswith("![")]
    assert len(page.images) == len(figures_in_md) >= 3
    for source in page.images:
        assert source.startswith("data:image/png;base64,")
        image = plt.imread(io.BytesIO(base64.b64decode(source.split(",", 1)[1])), format="png")
        assert image.shape[0] > 100 and image.shape[1] > 100 and image.std() > 0


def test_html_report_in_a_headless_browser(campaign: Path) -> None:
    """The page as Chromium renders it in a 1280-pixel window: every table-of-contents
    link lands on a section, every figure loads (linked from figures/), nothing is wider
    than the window, and no raw Markdown shows. Skipped only where no Chromium is
    installed (``scripts/test.sh`` installs it where the machine lets it: as root with
    apt-get, as in CI)."""
    browser = next(
        (b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None
    )
    if browser is None:
        pytest.skip(
            "no headless Chromium here (Debian: apt install chromium; as root, "
            "scripts/test.sh installs it)"
        )
    CliRunner().invoke(app, ["report", str(campaign)])
    page = (campaign / "report.html").read_text()
    probe = (
        "<script>window.addEventListener('load', () => {"
        "const bad = [...document.images].filter(i => !i.complete || i.naturalWidth === 0);"
        "const links = [...document.querySelectorAll('nav a')];"
        "const dead = links.filter(a => !document.getElementById(a.hash.slice(1)));"
        "const md = /\\*\\*|`/.test(document.body.innerText);"
        "document.title = 'images:' + document.images.length + ' broken:' + bad.length"
        " + ' toc:' + links.length + ' dead:' + dead.length"
        " + ' width:' + document.documentElement.scrollWidth + ' raw-md:' + md; });"
        "</script>"
    )
    probed = campaign / "probed.html"  # beside report.html: its figure links resolve
    probed.write_text(page.replace("</body>", probe + "</body>"))
    dom = subprocess.run(
        [
            browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--window-size=1280,900",
            "--virtual-time-budget=5000",
            "--dump-dom",
            probed.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    probed.unlink()
    said = re.search(
        r"<title>images:(\d+) broken:(\d+) toc:(\d+) dead:(\d+) width:(\d+) raw-md:(\w+)</title>",
        dom,
    )
    assert said is not None, dom[:300]
    images, broken, toc, dead, width, raw = said.groups()
    sections = (campaign / "report.md").read_text().count("\n## ")
    assert int(images) >= 3 and int(broken) == 0
    assert int(toc) == sections and int(dead) == 0
    assert int(width) <= 1280, f"the page is {width} px wide in a 1280 px window"
    assert raw == "false"


def test_the_replay_shows_the_users_policy_whatever_its_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The replay figure is chosen by kind (the user's imported policy first, baselines
    last), not by the names 'dqn'/'cedqn': here the user's policy sorts last by name and
    cell key order is arbitrary."""
    monkeypatch.chdir(ROOT)
    data = {
        "name": "names",
        "seeds": [0],
        "episodes": 1,
        "scenario": {"task_size": 3, "horizon": 30},
        "policies": [
            {"name": "aaa_greedy", "kind": "greedy"},
            {"name": "zzz_mine", "kind": "import", "target": "examples.wall_follower:policy"},
            {"name": "bbb_random", "kind": "random"},
        ],
        "executor": {"kind": "serial"},
    }
    file = tmp_path / "names.toml"
    file.write_text(dumps(data))
    out = tmp_path / "out"
    run_campaign(load_campaign(file), out, executor="serial")
    assert len(list((out / "replays").glob("*.jsonl"))) == 3
    CliRunner().invoke(app, ["report", str(out)])
    text = (out / "report.md").read_text()
    replay = text[text.index("## Replay") :]
    assert "stored episode of `zzz_mine`" in replay and is_png(out / "figures" / "replay.png")


def test_fault_families_section(tmp_path: Path) -> None:
    """A campaign with two families: the report ranks the policies per family, draws the
    heat map and the curves, and reads each family in one sentence; the other sections
    read the clean base only."""
    data = {
        "name": "families",
        "seeds": [0, 1],
        "episodes": 3,
        "scenario": {"task_size": 3, "horizon": 60},
        "runtime": {"jitter": 0.1},
        "faults": [{"kind": "actuator_slip", "robots": {"fraction": 1.0}, "p": 0.0}],
        "families": [
            {
                "name": "slip",
                "title": "Actuator slip",
                "severity": [0.5, 0.95],
                "set": {"faults.0.p": [0.5, 0.95]},
            },
            {
                "name": "latency",
                "severity": [0.9],
                "base_severity": 0.0,
                "set": {"runtime.latency": [0.9]},
            },
        ],
        "policies": [{"name": "greedy", "kind": "greedy"}, {"name": "random", "kind": "random"}],
        "executor": {"kind": "serial"},
    }
    file = tmp_path / "families.toml"
    file.write_text(dumps(data))
    out = tmp_path / "out"
    run_campaign(load_campaign(file), out, executor="serial")
    result = CliRunner().invoke(app, ["report", str(out)])
    assert result.exit_code == 0, result.output
    text = (out / "report.md").read_text()
    section = text[text.index("## Fault families") :]
    assert "**slip** (Actuator slip; 0.5 to 0.95)" in section and "**latency**" in section
    ranking = pd.read_csv(out / "tables" / "robustness_ranking.csv")
    assert list(ranking["family"]) == ["slip", "latency"]
    assert {"greedy", "random"} <= set(ranking.columns)
    summary = pd.read_csv(out / "tables" / "robustness_summary.csv")
    assert set(summary["episodes"]) == {2 * 3}  # seeds x episodes, every level present
    for figure in ("robustness_heatmap", "family_success", "family_completion"):
        assert is_png(out / "figures" / f"{figure}.png"), figure
    completion = pd.read_csv(out / "tables" / "completion.csv")
    assert completion["episodes"].sum() == 2 * 2 * 3  # the base only: policies x seeds x eps


def test_a_folder_moved_without_its_replays_rebuilds_them(campaign: Path, tmp_path: Path) -> None:
    """``replays/`` is not committed: the report of a folder moved without it replays the
    preferred cell's episode 0 from the store and draws it, writing the very snapshots
    the run wrote; its "Regenerate with" line names the folder being reported."""
    moved = tmp_path / "moved"
    shutil.copytree(campaign, moved, ignore=shutil.ignore_patterns("replays"))
    with Store.open(moved) as store:  # as a run from the command line stores it
        store.set_meta({"command": f"testbed campaign run tiny_quick.toml --out {campaign}"})
    result = CliRunner().invoke(app, ["report", str(moved)])
    assert result.exit_code == 0, result.output
    text = (moved / "report.md").read_text()
    assert "## Replay" in text and "figures/replay.png" in text.split("## Replay")[1]
    rebuilt = list((moved / "replays").glob("*.jsonl"))
    assert len(rebuilt) == 1
    assert rebuilt[0].read_bytes() == (campaign / "replays" / rebuilt[0].name).read_bytes()
    regenerate = next(line for line in text.splitlines() if line.startswith("Regenerate with"))
    assert "run tiny_quick.toml" in regenerate
    assert f"--out {moved}" in regenerate and f"testbed report {moved}`" in regenerate
    assert f"{campaign} " not in regenerate and not regenerate.endswith(f"{campaign}`")
