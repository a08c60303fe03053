"""Reading a campaign file: its TOML parsed and validated, its checkpoints, models and
imported policies found and checked, and every cell resolved once, before anything is
written; every user error as one line (:class:`CampaignError`)."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from testbed.campaign.envs import check_env_cell, check_env_code, env_policy, with_roots
from testbed.campaign.imports import (
    import_policy,
    import_root,
    locate_target,
    sb3_class,
    sb3_options,
    sb3_policy,
)
from testbed.campaign.schema import CampaignError, CampaignSpec, Cell
from testbed.campaign.sweep import check_distinct, iter_cells
from testbed.world.errors import UnreadableFile, one_line, read_bounded
from testbed.world.scenario import Scenario


def load_campaign(path: str | Path, import_targets: bool = True) -> CampaignSpec:
    """Read and validate a campaign TOML file; raise CampaignError with a one-line message.

    Everything is checked before anything is written: every cell is resolved, each
    checkpoint is loaded for every scenario it is evaluated in (format, checksum, layout,
    team size, kind), and each imported policy's module is imported and its attribute
    looked up. With ``import_targets = False`` (``campaign plan``, which runs nothing)
    imported modules are only located on the path, never executed.
    """
    path = Path(path)
    return campaign_from_data(read_toml(path, "campaign file"), path, import_targets)


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """The tables of the TOML file ``path`` (a ``what``), or a one-line CampaignError."""
    try:
        return tomllib.loads(read_bounded(path, what=what).decode("utf-8"))
    except FileNotFoundError:
        raise CampaignError(f"{path}: no such file") from None
    except UnreadableFile as err:
        raise CampaignError(str(err)) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise CampaignError(f"{path}: not valid TOML: {err}") from None
    except RecursionError:
        raise CampaignError(f"{path}: nested too deeply") from None


def campaign_from_data(
    data: dict[str, Any], path: Path, import_targets: bool = True
) -> CampaignSpec:
    """:func:`load_campaign` on a file's parsed tables (``path`` names it in errors and
    anchors relative checkpoint paths): for files that hold a campaign among other tables."""
    try:
        spec = _with_checkpoints_found(CampaignSpec.model_validate(data), path)
        _check_imports(spec, import_targets)
        # resolves every cell, so a bad value anywhere is reported now (one at a time: a
        # large campaign is never held whole)
        check_distinct(_check_checkpoints(iter_cells(spec), import_targets))
    except ValidationError as err:
        raise CampaignError(f"{path}: {one_line(err)}") from None
    except RecursionError:
        raise CampaignError(f"{path}: nested too deeply") from None
    except (ValueError, TypeError, KeyError) as err:
        raise CampaignError(f"{path}: {err}") from None
    return spec


def _check_checkpoints(cells: Iterable[Cell], execute: bool = True) -> list[str]:
    """Check each checkpoint once per scenario it will play (its files, checksum, layouts
    and tensor shapes, without building a network), so a damaged, foreign or mismatched
    checkpoint is refused before a store exists; with ``execute``, each ``kind = "sb3"``
    model is loaded for every scenario too (its spaces must be the scenario's). Returns
    the cells' keys (the cells themselves are not kept)."""
    from policies.checkpoint_files import check

    keys: list[str] = []
    seen: set[tuple[str, str]] = set()
    for cell in cells:
        keys.append(cell.key)
        if cell.env is not None:
            code = ("env", json.dumps([cell.env.model_dump(mode="json"), cell.policy.name]))
            if code not in seen:
                seen.add(code)
                check_env_code(cell.env, execute)
                if execute:  # built once per env and policy: its setting against its spaces
                    check_env_cell(cell)
            continue
        if cell.policy.path is not None and execute:  # kind "sb3": its spaces are the cell's
            model = (cell.policy.path, cell.scenario.model_dump_json())
            if model not in seen:
                seen.add(model)
                try:
                    sb3_policy(cell.policy.path, cell.scenario, cell.policy.kwargs)
                except ValueError as err:
                    raise ValueError(f"policies.{cell.policy.name}.path: {err}") from None
        checkpoint = cell.policy.checkpoint
        if checkpoint is None:
            continue
        key = (checkpoint, cell.scenario.model_dump_json())
        if key in seen:
            continue
        seen.add(key)
        try:
            found = check(checkpoint, cell.scenario).kind
        except ValueError as err:
            raise ValueError(f"policies.{cell.policy.name}.checkpoint: {err}") from None
        if found != cell.policy.kind:
            raise ValueError(
                f"policies.{cell.policy.name}.checkpoint: {checkpoint} holds a {found!r} "
                f"policy, the campaign names kind {cell.policy.kind!r}"
            )
    return keys


def _with_checkpoints_found(spec: CampaignSpec, file: Path) -> CampaignSpec:
    """Resolve checkpoint paths against the campaign file's folder; refuse missing ones and
    unknown zoo names. Import targets (and the env's factory and success predicate) are
    looked up in that folder first, their import roots set to where they were found."""
    from policies import zoo
    from policies.checkpoint_files import sha256

    policies = []
    for policy in spec.policies:
        if policy.checkpoint is not None and zoo.is_zoo(policy.checkpoint):
            # kept as the name: resolved per scenario when loaded, and portable in keys
            try:
                zoo.check_name(policy.checkpoint)
            except ValueError as err:
                raise ValueError(f"policies.{policy.name}.checkpoint: {err}") from None
        elif policy.checkpoint is not None:
            weights = Path(policy.checkpoint)
            if not weights.is_absolute():
                weights = file.parent / weights
            for needed in (weights, weights.with_suffix(".json")):
                if not needed.exists():
                    raise ValueError(f"policies.{policy.name}.checkpoint: no such file {needed}")
            policy = policy.model_copy(update={"checkpoint": str(weights)})
        if policy.kind == "import" and policy.import_root is None:
            found = import_root(policy.target or "", str(file.parent.resolve()))
            policy = policy.model_copy(update={"import_root": found})
        if policy.path is not None:
            model = Path(policy.path)
            model = (model if model.is_absolute() else file.parent / model).resolve()
            if not model.is_file():
                what = "not a regular file" if model.exists() else "no such file"
                raise ValueError(f"policies.{policy.name}.path: {what} {model}")
            located = {"path": str(model), "model_sha256": sha256(model)}
            policy = policy.model_copy(update=located)
        policies.append(policy)
    env = None if spec.env is None else with_roots(spec.env, str(file.parent.resolve()))
    return spec.model_copy(update={"policies": policies, "env": env})


def _check_imports(spec: CampaignSpec, execute: bool) -> None:
    """Check every ``kind = "import"`` target now, so a typo fails before anything runs:
    import it and build it with its arguments (``execute``), or only find its module on
    the path. A ``kind = "sb3"`` model is loaded (``execute``; the extra is needed either
    way); its spaces are checked against each cell's scenario with the checkpoints."""
    for policy in spec.policies:
        try:
            if spec.env is not None and policy.kind in ("import", "sb3") and execute:
                env_policy(policy)
            elif spec.env is not None and policy.kind == "sb3":
                sb3_options(policy.kwargs)
                sb3_class()
            elif policy.kind == "import" and execute:
                target = policy.target or ""
                import_policy(target, Scenario(), policy.import_root, policy.args, policy.kwargs)
            elif policy.kind == "import":
                locate_target(policy.target or "", policy.import_root)
            elif policy.kind == "sb3" and execute:
                sb3_policy(policy.path or "", None, policy.kwargs)
            elif policy.kind == "sb3":
                sb3_class()
        except (ValueError, TypeError) as err:
            raise ValueError(f"policies.{policy.name}.{err}") from None
