"""The policy zoo: trained checkpoints shipped with the package, loadable by name.

``zoo:<name>`` is accepted wherever a checkpoint path is (``policies.checkpoint.load``,
a campaign's ``checkpoint = ...``). Two kinds of names:

* an entry, ``zoo:dqn-team3``: one checkpoint, whatever scenario it plays;
* a family, ``zoo:dqn``: the family's member trained on the scenario's paper team and
  scenario preset (``testbed.world.presets``; a world of its own picks the paper's), so one
  campaign policy plays every team, and ``zoo:cedqn`` with ``--scenario scouts`` the
  network trained in that world.

The index, ``policies/zoo/index.toml``, gives each entry its kind, paper team, the
SHA-256 of its weights (also checked on every load against the checkpoint's metadata)
and the command that regenerates it. ``docs/zoo.md`` says where the entries come from.
"""

from __future__ import annotations

import tomllib
from functools import cache
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from testbed.world.presets import DEFAULT, world_of
from testbed.world.scenario import Scenario, paper_team_of

PREFIX = "zoo:"
FOLDER = Path(__file__).with_name("zoo")


class ZooEntry(BaseModel):
    """One shipped checkpoint (``FOLDER / f"{name}.safetensors"`` and its ``.json``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=r"^[a-z0-9_]+-(?:[a-z0-9_]+-)?team[1-4]$")
    family: str = Field(pattern=r"^[a-z0-9_]+$")
    kind: str
    team: int = Field(ge=1, le=4)
    preset: str = DEFAULT  # the scenario preset it was trained in
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    regenerate: str  # the command that trains this very checkpoint again
    summary: str  # one line: how it was trained

    @property
    def path(self) -> Path:
        return FOLDER / f"{self.name}.safetensors"


def is_zoo(reference: str | Path) -> bool:
    return isinstance(reference, str) and reference.startswith(PREFIX)


@cache
def entries(index: Path = FOLDER / "index.toml") -> dict[str, ZooEntry]:
    """The zoo's entries by name (an empty zoo if the index is absent)."""
    if not index.exists():
        return {}
    data = tomllib.loads(index.read_text(encoding="utf-8"))
    found = [ZooEntry.model_validate(item) for item in data.get("policies", [])]
    return {entry.name: entry for entry in found}


def check_name(reference: str) -> None:
    """Refuse a ``zoo:`` name that is neither an entry nor a family, listing what there is."""
    name = reference.removeprefix(PREFIX)
    known = entries()
    if name in known or any(e.family == name for e in known.values()):
        return
    families = sorted({e.family for e in known.values()})
    raise ValueError(
        f"{reference}: no such zoo policy; the zoo has the families "
        f"{', '.join(families) or '(none)'} (zoo:<family> picks the scenario's paper team) "
        f"and the entries {', '.join(sorted(known)) or '(none)'}"
    )


def resolve(reference: str, scenario: Scenario | None = None) -> ZooEntry:
    """The entry a ``zoo:`` reference names for ``scenario`` (needed for a family name)."""
    check_name(reference)
    name = reference.removeprefix(PREFIX)
    known = entries()
    if name in known:
        return known[name]
    if scenario is None:
        raise ValueError(f"{reference}: a zoo family needs the scenario it plays to pick a team")
    team = paper_team_of(scenario.team.standard, scenario.team.disturbance)
    world = world_of(scenario) or DEFAULT
    members = [e for e in known.values() if e.family == name and e.preset == world]
    member = next((e for e in members if e.team == team), None)
    if member is None:
        counts = f"{scenario.team.standard}/{scenario.team.disturbance}"
        teams = ", ".join(str(e.team) for e in sorted(members, key=lambda e: e.team))
        raise ValueError(
            f"{reference}: picks the member trained on the scenario's paper team in its "
            f"preset ({world!r}), and the zoo has {name} for {world!r} on teams "
            f"{teams or '(none)'}, not on this {counts} standard/disturbance team; name an "
            "entry instead"
        )
    return member
