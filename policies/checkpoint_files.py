"""A checkpoint's two files, read and checked without building a network (no torch).

``policies.checkpoint`` writes checkpoints and loads them into policies; everything it
checks before it builds the network lives here, so that ``testbed campaign plan`` and
``testbed evaluate`` refuse a damaged, foreign or mismatched checkpoint in a fraction of
a second: the metadata (format, kind, scenario, observation and memory layouts, config),
the weights' SHA-256 against the metadata (and the zoo index), and the tensors the
weights file declares (names and shapes, read from its safetensors header) against those
the stored config builds (:func:`tensor_shapes`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ValidationError

from policies import zoo
from policies.memory_layout import memory_layout, memory_size
from policies.message_layout import integrated_size
from policies.train.config import TrainConfig
from testbed.world.errors import UnreadableFile, one_line, read_bounded
from testbed.world.observation_layout import observation_layout, observation_size
from testbed.world.presets import world_of
from testbed.world.scenario import N_ACTIONS, Scenario

FORMAT = 1
Kind = Literal["dqn", "cedqn"]
KINDS: tuple[Kind, ...] = ("dqn", "cedqn")
M = TypeVar("M", bound=BaseModel)
# fields a checkpoint predates take the value it was trained (and acts) with
BEFORE_FIELDS = {
    "memory": "none",
    "eval_epsilon": 0.0,
    "team_reward": 0.0,
    "message_model": "legacy",
}


def paths(path: str | Path) -> tuple[Path, Path]:
    """The weights and metadata files of a checkpoint named by either file or its stem."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in {".safetensors", ".json"} else path
    return stem.with_suffix(".safetensors"), stem.with_suffix(".json")


MAX_WEIGHTS_BYTES = 1 << 30  # far above any checkpoint's weights (the zoo's: 0.1-0.4 MB)


def sha256(path: Path) -> str:
    """The weights file's SHA-256 (a regular file of at most ``MAX_WEIGHTS_BYTES``)."""
    return hashlib.sha256(read_bounded(path, MAX_WEIGHTS_BYTES)).hexdigest()


def q_input_size(kind: str, scenario: Scenario, config: TrainConfig) -> int:
    """Q's input: the observation, the memory block, (CE-DQN) ``b``, (shared) the robot
    one-hot."""
    size = observation_size(scenario) + memory_size(config.memory)
    if kind == "cedqn":
        size += integrated_size(scenario)
    return size + (scenario.n_robots if config.shared else 0)


def gate_input_size(scenario: Scenario, config: TrainConfig) -> int:
    """CE-DQN's gate input: the observation and (shared) the robot one-hot."""
    return observation_size(scenario) + (scenario.n_robots if config.shared else 0)


def layer_shapes(
    members: int, sizes: list[int]
) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """Each layer's weight [E, in, out] and bias [E, 1, out] shapes of an ensemble of
    ``members`` MLPs ``sizes[0] -> ... -> sizes[-1]`` (``policies.nets.EnsembleMLP``)."""
    return [((members, a, b), (members, 1, b)) for a, b in itertools.pairwise(sizes)]


def tensor_shapes(kind: str, scenario: Scenario, config: TrainConfig) -> dict[str, tuple[int, ...]]:
    """The tensors a ``kind`` policy of ``config`` on ``scenario`` stores, by name:
    ``q.weights.<l>`` [E, in, out] and ``q.biases.<l>`` [E, 1, out] per layer (E = 1
    when shared, else the robots), and for CE-DQN the gate's likewise."""
    members = 1 if config.shared else scenario.n_robots
    nets = [("q", q_input_size(kind, scenario, config), config.hidden, N_ACTIONS)]
    if kind == "cedqn":
        nets.append(("gate", gate_input_size(scenario, config), config.gate_hidden, 1))
    shapes: dict[str, tuple[int, ...]] = {}
    for name, in_size, hidden, out_size in nets:
        for layer, (weight, bias) in enumerate(layer_shapes(members, [in_size, *hidden, out_size])):
            shapes[f"{name}.weights.{layer}"] = weight
            shapes[f"{name}.biases.{layer}"] = bias
    return shapes


def _validated(model: type[M], data: object, meta_path: Path, field: str) -> M:
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ValueError(f"{meta_path}: {field}.{one_line(err)}") from None


# what a checkpoint's JSON says about its network, vouched for by ``metadata_sha256``
# (not the package version or the training summary, which describe the run)
VOUCHED = (
    "format",
    "kind",
    "observation_layout",
    "memory_layout",
    "n_robots",
    "scenario",
    "config",
    "seed",
    "weights_sha256",
)


def metadata_sha256(meta: dict[str, Any]) -> str:
    """The SHA-256 of a checkpoint's vouched metadata (its ``VOUCHED`` fields, the weights'
    checksum among them): an edit of the configuration, which the weights' checksum does
    not cover, no longer passes for the checkpoint saved."""
    vouched = {key: meta.get(key) for key in VOUCHED}
    return hashlib.sha256(json.dumps(vouched, sort_keys=True).encode()).hexdigest()


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The checkpoint's JSON metadata; ValueError in one line if it is not a checkpoint's."""
    _, meta_path = paths(path)
    try:
        meta = json.loads(read_bounded(meta_path).decode("utf-8"))
    except UnreadableFile as err:
        raise ValueError(str(err)) from None
    except RecursionError:
        raise ValueError(f"{meta_path}: nested too deeply") from None
    except FileNotFoundError:
        raise ValueError(
            f"{meta_path}: no such file (a checkpoint is .safetensors + .json)"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{meta_path}: not JSON ({err})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{meta_path}: not checkpoint metadata (a JSON object)")
    if meta.get("format") != FORMAT:
        raise ValueError(f"{meta_path}: unsupported checkpoint format {meta.get('format')!r}")
    missing = sorted({"kind", "scenario", "config", "observation_layout", "n_robots"} - set(meta))
    if missing:
        raise ValueError(f"{meta_path}: checkpoint metadata without {', '.join(missing)}")
    if meta["kind"] not in KINDS:
        raise ValueError(f"{meta_path}: kind must be one of {KINDS}, got {meta['kind']!r}")
    return meta


@dataclass(frozen=True)
class Checked:
    """A checkpoint that passed every check: its files, kind, the scenario it plays and
    the config its network is built from."""

    weights: Path
    kind: Kind
    scenario: Scenario
    config: TrainConfig
    meta: dict[str, Any]


def check(path: str | Path, scenario: Scenario | None = None) -> Checked:
    """Every check of a checkpoint short of building its network, for ``scenario``
    (default: the stored one); a one-line ValueError names the first that fails.

    ``path`` may name a zoo checkpoint (``zoo:dqn-team3``, or ``zoo:dqn`` for the member
    trained on ``scenario``'s paper team; ``policies.zoo``)."""
    expected_zoo_sha = None
    if zoo.is_zoo(path):
        entry = zoo.resolve(str(path), scenario)
        path, expected_zoo_sha = entry.path, entry.sha256
    weights, meta_path = paths(path)
    meta = read_metadata(path)
    if expected_zoo_sha is not None and meta.get("weights_sha256") != expected_zoo_sha:
        raise ValueError(f"{meta_path}: not the checkpoint the zoo index lists (SHA-256 differs)")
    if not weights.exists():
        raise ValueError(f"{weights}: no such file (a checkpoint is .safetensors + .json)")
    expected_sha = meta.get("weights_sha256")  # checkpoints before checksums have none
    try:
        actual_sha = sha256(weights)
    except UnreadableFile as err:
        raise ValueError(str(err)) from None
    if expected_sha is not None and actual_sha != expected_sha:
        raise ValueError(
            f"{weights}: the weights do not match the checksum in {meta_path.name} "
            "(damaged or replaced file); restore the file or train the policy again"
        )
    vouched = meta.get("metadata_sha256")  # checkpoints saved before it have none
    if vouched is not None and vouched != metadata_sha256(meta):
        raise ValueError(
            f"{meta_path}: its configuration is not the one saved with the weights (the "
            "metadata checksum differs: edited by hand?); restore the file or train again"
        )
    stored = _validated(Scenario, meta["scenario"], meta_path, "scenario")
    scenario = scenario or stored
    trained_in, asked = world_of(stored), world_of(scenario)
    if trained_in != asked and None not in (trained_in, asked):
        raise ValueError(
            f"{meta_path}: trained in the {trained_in!r} scenario preset, asked to play in "
            f"{asked!r} (use --scenario {trained_in}, or a checkpoint trained in {asked!r})"
        )
    layout = observation_layout(scenario)
    if layout != meta["observation_layout"]:
        raise ValueError(
            f"{meta_path}: checkpoint observation layout does not match the scenario "
            f"(checkpoint: sight_radius={meta['observation_layout']['sight_radius']}, "
            f"grid_size={meta['observation_layout']['grid_size']}, "
            f"size={meta['observation_layout']['size']}; scenario: "
            f"sight_radius={layout['sight_radius']}, grid_size={layout['grid_size']}, "
            f"size={layout['size']})"
        )
    if scenario.n_robots != meta["n_robots"]:
        raise ValueError(
            f"{meta_path}: checkpoint was trained for {meta['n_robots']} robots, "
            f"the scenario has {scenario.n_robots}"
        )
    if meta["kind"] == "cedqn" and scenario.boxes_on_grid != stored.boxes_on_grid:
        raise ValueError(
            f"{meta_path}: CE-DQN message size depends on boxes.on_grid "
            f"({stored.boxes_on_grid} in the checkpoint, {scenario.boxes_on_grid} here)"
        )
    if not isinstance(meta["config"], dict):
        raise ValueError(f"{meta_path}: config: not a JSON object")
    config = _validated(TrainConfig, {**BEFORE_FIELDS, **meta["config"]}, meta_path, "config")
    stored_memory = meta.get("memory_layout", memory_layout("none", config.memory_horizon))
    if stored_memory != memory_layout(config.memory, config.memory_horizon):
        raise ValueError(
            f"{meta_path}: memory_layout {stored_memory} does not match the stored config "
            f"(memory={config.memory!r}, memory_horizon={config.memory_horizon})"
        )
    _check_tensors(weights, tensor_shapes(meta["kind"], scenario, config))
    return Checked(weights, meta["kind"], scenario, config, meta)


def _check_tensors(weights: Path, expected: dict[str, tuple[int, ...]]) -> None:
    """The weights file declares exactly the ``expected`` tensors (names and shapes), read
    from its safetensors header (no tensor is read)."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(weights), framework="numpy") as tensors:
            found = {name: tuple(tensors.get_slice(name).get_shape()) for name in tensors.keys()}  # noqa: SIM118
    except (OSError, SafetensorError) as err:
        raise ValueError(f"{weights}: not readable safetensors ({err})") from None
    if set(found) != set(expected):
        raise ValueError(f"{weights}: tensors {sorted(found)} != expected {sorted(expected)}")
    for name, shape in found.items():
        if shape != expected[name]:
            raise ValueError(f"{weights}: {name} has shape {shape}, expected {expected[name]}")
