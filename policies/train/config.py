"""Training configuration shared by DQN and CE-DQN, with documented defaults.

Budgets are counted in *world transitions* (one step of one world, all robots
at once): ``n_worlds`` worlds step together, so one loop iteration adds
``n_worlds`` transitions and ``n_worlds * N`` robot transitions to replay.
The default update ratio is ``updates_per_step = 1`` gradient update per loop
iteration (per ``n_worlds`` world transitions), on ``batch_size`` world-step
rows, i.e. ``batch_size * N`` robot transitions.

Defaults were picked so that team 1 with K = 20 learns within minutes on two
CPU cores: Double DQN and Huber loss on (as in most DQN baselines), a hard
target update every 250 gradient steps, gamma 0.95 (the sparse lift reward
is a few steps away once a box is seen), epsilon decaying linearly from 1 to
0.05 over the first 40 % of training.

Why the less usual defaults (measured in docs/experiments/defaults.md). A
memoryless policy that is frozen and greedy falls into move cycles on this
partially observed grid when no box is in view, and frozen independent
learners patrol fixed territories that never meet at a heavy box. So:

* ``memory = "search"``: the policy appends its previous action (one-hot),
  how often it stood on its current cell in its last ``memory_horizon = 16``
  positions, how long ago it last looked at the cells in each direction, and
  the nearest box it remembers seeing (``policies.memory``).
* ``team_reward = 1``: in training every robot is paid the team's lift
  reward (costs stay its own), the common reward of a cooperative task, so a
  robot that helps a teammate lift, or keeps out of its way, learns that it
  pays.
* ``eval_epsilon = 0.05``: the trained policy keeps acting epsilon-greedily
  with epsilon 0.05, the evaluation setting of Mnih et al. (2015).
  ``policy.epsilon`` starts at this value; campaign policy specs may
  override it.

``shared`` stays False (one network per robot, the paper's independent
learners; campaign kind ``dqn`` vs ``dqn_shared``); ``bench/learning.py``
trains shared networks (robot one-hot in the input) and gives team 4 400k
steps. ``profile = "source"`` (``PROFILES``) is the source paper's plainer
configuration.

One default depends on the learner (``KIND_DEFAULTS``, applied by
``default_config``): CE-DQN starts from the DQN of its config and seed and
trains on with messages for 100k transitions at lr 1e-4 (``WarmStart``). From
scratch it learns its 90 message inputs too slowly to match DQN on the teams
with disturbance robots (docs/experiments/cedqn.md); ``warm_start = false``
trains it from scratch.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    field_validator,
    model_serializer,
    model_validator,
)

from faults.network_config import NetworkConfig
from policies.memory_layout import MemoryKind

Profile = Literal["default", "source"]

# A profile is a set of defaults: ``TrainConfig(profile="source")`` takes these values for
# every field it is not given (given fields still win, so a checkpoint's spelled-out config
# round-trips). "source" is the configuration the source paper describes: plain per-robot
# DQN on the local observation (no search memory), individual rewards, and a budget of
# about 6000 training episodes (``total_episodes``; ``total_steps`` is then only a cap).
PROFILES: dict[str, dict[str, Any]] = {
    "default": {},
    "source": {
        "memory": "none",
        "team_reward": 0.0,
        "total_episodes": 6000,
        "total_steps": 5_000_000,
        "warm_start": None,  # the source's CE-DQN learns from scratch
    },
}

# Fields added after policies were first cached, at the value that reproduces the
# behaviour from before they existed: the training key leaves them out at that value, so
# adding such a field does not orphan every stored policy (``TrainConfig.key_fields``).
KEY_NEUTRAL: dict[str, Any] = {
    "profile": "default",
    "total_episodes": None,
    "warm_start": None,
    "fault_training": None,
    "message_frame": "absolute",
}


# Defaults of one learner kind where they differ from TrainConfig's own, as a function of
# the fields given; a profile and the given fields both win over them (``default_config``).
# CE-DQN's is the warm start that docs/experiments/cedqn.md found non-inferior to DQN on
# all four teams: 100k transitions on from the 200k-transition DQN, at lr 1e-4. It trains
# on for half the first phase's budget, so small budgets stay small. It applies when
# ``warm_start`` is not given: a given one (a table, false, or a profile's None) is used
# as it is, so campaign files that spell a warm start out keep their training keys. (No
# default message cost: the one tried, 0.01, cost teams 3 and 4 three to five points of
# success at five seeds; the scenario's cost, 0, is kept.)
def _cedqn_defaults(given: Mapping[str, Any]) -> dict[str, Any]:
    if "warm_start" in given:
        return {}
    total = given.get("total_steps", TrainConfig.model_fields["total_steps"].default)
    return {"warm_start": {"steps": max(1, int(total) // 2), "eps_start": 0.2, "lr": 1e-4}}


KIND_DEFAULTS: dict[str, Callable[[Mapping[str, Any]], dict[str, Any]]] = {
    "cedqn": _cedqn_defaults,
}


# Fields that only CE-DQN reads (its messages and gate); a DQN trains the same whatever
# they hold (tests/policies/test_warm_start.py checks it).
MESSAGING_FIELDS = (
    "gate_hidden",
    "message_model",
    "message_frame",
    "message_dropout",
    "message_delay",
    "network",
    "network_period",
    "gate_threshold",
    "gate_lr",
    "gate_batch",
    "message_cost",
)


class WarmStart(BaseModel):
    """Start from a DQN: train a DQN with the same config and seed first (the very policy a
    campaign's ``dqn`` with the same ``train`` table gets), then train on for ``steps`` more
    transitions, exploring from ``eps_start`` down to ``eps_end``. CE-DQN gets the DQN's Q
    with zero weights on the message block ``b`` (so it starts acting exactly as that DQN)
    and trains on with messages; DQN trains on as it is (the control)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    steps: int = Field(100_000, ge=1)
    eps_start: float = Field(0.2, ge=0.0, le=1.0)
    # the second phase's learning rate (None: the config's lr, as in the first phase)
    lr: float | None = Field(None, gt=0)

    @model_serializer(mode="wrap")
    def _without_neutral(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """``lr`` is left out at None: warm starts stored before it existed keep their keys."""
        dump: dict[str, Any] = handler(self)
        if dump.get("lr") is None:
            dump.pop("lr", None)
        return dump


Range = tuple[float, float]
# the faults FaultTraining draws, in the order they draw
FAULT_NAMES = (
    "message_loss",
    "message_delay",
    "robot_dropout",
    "sensor_noise",
    "sensor_dropout",
    "actuator_slip",
)


class FaultTraining(BaseModel):
    """Faults drawn afresh for every training episode: each world, whenever an episode
    starts in it, draws each fault's level uniformly from its ``(low, high)`` range, and
    keeps it for the episode (``policies.train.faults``). A range of ``(0, 0)`` leaves
    that fault out; the learning curve records each episode's levels.

    - ``message_loss``: each message copy is lost with this probability (CE-DQN; it
      replaces ``message_dropout``);
    - ``message_delay``: copies arrive up to this many ticks late, ``U{0..d}`` with ``d``
      the episode's draw rounded down (CE-DQN; it replaces ``message_delay``);
    - ``robot_dropout``: each robot's per-step death hazard;
    - ``sensor_noise``: std of the Gaussian noise on the box and robot channels;
    - ``sensor_dropout``: each sense fails (an empty window) with this probability;
    - ``actuator_slip``: each move fails (the robot stays) with this probability.

    ``active`` (None: all of them) is how many of the faults with a range are on in one
    episode, chosen at random per episode; the others are at 0 for it. With one, training
    meets faults as the robustness campaign's families vary them, one at a time; all six
    at once, at levels drawn up to the families' middle ones, leave most episodes
    impossible to complete (docs/robustness.md).

    The runtime's faults of the same names follow the same rules (``faults.robots``).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    message_loss: Range = (0.0, 0.0)
    message_delay: Range = (0.0, 0.0)
    robot_dropout: Range = (0.0, 0.0)
    sensor_noise: Range = (0.0, 0.0)
    sensor_dropout: Range = (0.0, 0.0)
    actuator_slip: Range = (0.0, 0.0)
    active: int | None = Field(None, ge=1, le=len(FAULT_NAMES))

    @model_serializer(mode="wrap")
    def _without_neutral(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """``active`` is left out at None: configs stored before it existed keep their keys."""
        dump: dict[str, Any] = handler(self)
        if dump.get("active") is None:
            dump.pop("active", None)
        return dump

    def ranges(self) -> dict[str, Range]:
        """Each fault's ``(low, high)`` range, by name."""
        return {name: getattr(self, name) for name in FAULT_NAMES}

    @model_validator(mode="after")
    def _ranges(self) -> FaultTraining:
        upper = {"message_delay": 64.0, "sensor_noise": 100.0}
        for name in FAULT_NAMES:
            low, high = getattr(self, name)
            top = upper.get(name, 1.0)
            if not 0.0 <= low <= high <= top:
                raise ValueError(f"{name}: need 0 <= low <= high <= {top:g}, got ({low}, {high})")
        return self


class TrainConfig(BaseModel):
    """Every knob of ``policies.train.loop.train``; stored in checkpoints as JSON."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # named defaults (PROFILES); "default" is the documented configuration of this module
    profile: Profile = "default"

    # networks
    shared: bool = False  # True: one network for all robots, robot one-hot in the input
    hidden: tuple[int, ...] = (128, 128)
    gate_hidden: tuple[int, ...] = (64,)
    # policy-side memory appended to the network input (policies.memory)
    memory: MemoryKind = "search"
    memory_horizon: int = Field(16, ge=1, le=1024)  # recent cells the visit count looks at
    # acting epsilon of the trained policy when evaluated (policy.epsilon after training)
    eval_epsilon: float = Field(0.05, ge=0.0, le=1.0)
    # budget and data
    total_steps: int = Field(200_000, ge=1)  # world transitions
    # an episode budget: training stops once this many episodes have ended (total_steps
    # still caps it) and epsilon decays over eps_fraction of these episodes
    total_episodes: int | None = Field(None, ge=1)
    n_worlds: int = Field(32, ge=1, le=4096)
    buffer_size: int = Field(50_000, ge=1)  # world-step rows
    batch_size: int = Field(128, ge=1)  # world-step rows per update
    learning_starts: int = Field(2_000, ge=0)  # world-step rows in replay before updating
    updates_per_step: int = Field(1, ge=0)  # gradient updates per loop iteration
    # DQN
    lr: float = Field(5e-4, gt=0)
    gamma: float = Field(0.95, ge=0.0, le=1.0)
    target_update: int = Field(250, ge=1)  # gradient steps between hard target copies
    double: bool = True  # Double DQN: online argmax, target evaluation
    huber: bool = True  # Huber (smooth L1) TD loss; False: squared error
    grad_clip: float = Field(10.0, gt=0)
    eps_start: float = Field(1.0, ge=0.0, le=1.0)
    eps_end: float = Field(0.05, ge=0.0, le=1.0)
    eps_fraction: float = Field(0.4, gt=0.0, le=1.0)  # share of total_steps to decay over
    # optional reward shaping, only through existing Scenario reward fields
    failed_lift: float | None = None  # overrides scenario.rewards.failed_lift in training
    # lift-reward sharing in training: r_i = (1 - w) * own lift share + w * the team's summed
    # lift reward (costs stay individual); 0 = the scenario's individual rewards
    team_reward: float = Field(1.0, ge=0.0, le=1.0)
    # training-time faults
    robot_dropout: float = Field(0.0, ge=0.0, le=1.0)  # per-robot per-step death hazard
    # CE-DQN messaging, in the communication model of testbed.world.comms: a copy sent at tick k
    # arrives at tick k + 1 + U{0..message_delay} unless lost (message_dropout), and its age
    # at use counts ticks since it was sent (1 at the next tick), as in the runtime, where
    # ages count the receiver's control periods. message_model = "legacy" keeps the ages of
    # the trainer before that model (0 at the next tick), for ablations; with
    # message_delay > 0 its copies arrive late rather than start older.
    # "async": arrival, with each world's robots on clocks out of phase for an episode
    # (testbed.world.comms.phase_offsets), so ages at use spread over (0, 1] periods as in the
    # asynchronous runtime's instant channel, not the lock-step 1
    message_model: Literal["arrival", "legacy", "async"] = "arrival"
    # how Q reads the cells its messages report: "absolute" as sent, "receiver" as offsets
    # from the receiver's own cell (messages.to_receiver_frame), so "the box is 3 rows down"
    # is one input rather than a difference of two the network must learn to take
    message_frame: Literal["absolute", "receiver"] = "absolute"
    message_dropout: float = Field(0.1, ge=0.0, le=1.0)  # each copy lost with this prob
    message_delay: int = Field(0, ge=0, le=64)  # extra ticks late, U{0..message_delay}
    # train under an evaluation network instead: losses at its long-run loss rate and delays
    # from its delay law, in periods of network_period (message_dropout and message_delay
    # are then unused); campaigns fill it from the cell's runtime (train_under_network)
    network: NetworkConfig | None = None
    network_period: float = Field(1.0, gt=0.0)
    gate_threshold: float = Field(0.5, gt=0.0, lt=1.0)
    gate_lr: float = Field(1e-3, gt=0)
    gate_batch: int = Field(32, ge=1)  # world-step rows per gate update (labels cost N*N passes)
    # overrides scenario.rewards.message_cost in training
    message_cost: float | None = Field(None, ge=0.0, allow_inf_nan=False)
    # start from a DQN trained first (WarmStart); ``false`` in a TOML table means None
    warm_start: WarmStart | None = None
    # faults drawn per training episode (FaultTraining); None: robot_dropout and the
    # message fields above are the only training-time faults
    fault_training: FaultTraining | None = None

    @model_validator(mode="after")
    def _one_channel(self) -> TrainConfig:
        if self.fault_training is not None and self.network is not None:
            raise ValueError(
                "fault_training: draws its own message loss and delay; leave network out"
            )
        if self.fault_training is not None and self.robot_dropout > 0.0:
            raise ValueError("fault_training: give robot_dropout as its range there")
        return self

    @field_validator("warm_start", mode="before")
    @classmethod
    def _false_is_none(cls, value: Any) -> Any:
        """TOML has no null: ``warm_start = false`` asks for no warm start."""
        return None if value is False else value

    @model_validator(mode="before")
    @classmethod
    def _profile_defaults(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("profile", "default") in PROFILES:
            return {**PROFILES[data.get("profile", "default")], **data}
        return data

    def dqn_phase(self) -> TrainConfig:
        """The config of a warm start's first phase: this one without the warm start, without
        training faults, and with the fields only CE-DQN reads (``MESSAGING_FIELDS``) at
        their defaults, so every warm start of one seed, whatever its message cost, channel
        or training faults, starts from the DQN a campaign's plain ``dqn`` with the same
        other fields trains. Training under faults is thus a second phase: a policy that
        already does the task learns to do it under faults (from scratch under every fault
        at once, no DQN learned the task: docs/robustness.md)."""
        reset = {name: TrainConfig.model_fields[name].default for name in MESSAGING_FIELDS}
        return self.model_copy(update={**reset, "warm_start": None, "fault_training": None})

    def key_fields(self) -> dict[str, Any]:
        """The config as JSON for cache keys: every field, except those of
        :data:`KEY_NEUTRAL` at their neutral value."""
        return neutral_dump(self, KEY_NEUTRAL)


def default_config(kind: str, fields: Mapping[str, Any] | None = None) -> TrainConfig:
    """The training config of a ``kind`` learner given ``fields``: the fields win over the
    profile's defaults, which win over the kind's (``KIND_DEFAULTS``), which win over
    TrainConfig's. Raises ``pydantic.ValidationError`` on bad fields."""
    given = dict(fields or {})
    profile = PROFILES.get(given.get("profile", "default"), {})
    kind_defaults = KIND_DEFAULTS.get(kind, lambda _: {})({**profile, **given})
    return TrainConfig.model_validate({**kind_defaults, **profile, **given})


def neutral_dump(model: BaseModel, neutral: dict[str, Any]) -> dict[str, Any]:
    """``model`` as JSON without the fields of ``neutral`` that hold their neutral value:
    what cache keys hash, so adding a field at its neutral value changes no key."""
    dump = model.model_dump(mode="json")
    return {k: v for k, v in dump.items() if k not in neutral or v != neutral[k]}
