"""The network model's configuration as plain validated data: delay laws, loss models,
partition windows, and the whole network's settings (:class:`NetworkConfig`).

Kept apart from the model itself (``faults.network``), which compiles its per-copy work:
campaign files, runtime configs and the command line validate these without loading the
compiled code.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    model_serializer,
    model_validator,
)


class DelayModel(BaseModel):
    """Delay of one copy on a link: ``minimum + jitter offset + base draw``.

    - ``constant``: the base is ``mean``.
    - ``uniform``: the base is uniform on ``[low, high]``; ``mean`` is ignored.
    - ``exponential``: the base is exponential with mean ``mean``.
    - ``lognormal``: the base is lognormal with mean ``mean`` (the lognormal's
      own mean, not the underlying normal's) and shape ``sigma`` (the standard
      deviation of the underlying normal).

    ``jitter`` gives every directed link a constant offset, drawn once per link
    uniformly in ``[0, jitter]`` (the link keeps its draw, in units of
    ``jitter``, across :meth:`Network.set_delay`). ``minimum`` is a floor added
    to every delay, so no copy is delivered before ``send_time + minimum``.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    kind: Literal["constant", "uniform", "exponential", "lognormal"] = "constant"
    mean: float = Field(0.0, ge=0.0)
    low: float = Field(0.0, ge=0.0)
    high: float = Field(0.0, ge=0.0)
    sigma: float = Field(0.5, ge=0.0, le=10.0)
    jitter: float = Field(0.0, ge=0.0)
    minimum: float = Field(0.0, ge=0.0)

    @model_validator(mode="after")
    def _bounds(self) -> DelayModel:
        if self.high < self.low:
            raise ValueError(f"high: must be >= low ({self.low}), got {self.high}")
        return self

    def base_mean(self) -> float:
        """Analytic mean of the base draw (without floor and jitter)."""
        if self.kind == "uniform":
            return 0.5 * (self.low + self.high)
        return self.mean

    def expected(self) -> float:
        """Analytic mean delay over copies and links: floor + base + jitter / 2."""
        return self.minimum + self.base_mean() + 0.5 * self.jitter

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Independent delays of ``shape`` copies, vectorised (the law the network draws
        per link, for the trainer's channel). One difference: the network gives each
        link one jitter offset for the whole run, here every copy draws its own."""
        if self.kind == "constant":
            base = np.full(shape, self.mean)
        elif self.kind == "uniform":
            base = rng.uniform(self.low, self.high, size=shape)
        elif self.kind == "exponential":
            base = rng.exponential(self.mean, size=shape) if self.mean > 0 else np.zeros(shape)
        else:
            mu = math.log(self.mean) - 0.5 * self.sigma**2 if self.mean > 0 else -math.inf
            base = np.exp(mu + self.sigma * rng.standard_normal(shape))
        offset = rng.uniform(0.0, self.jitter, size=shape) if self.jitter else 0.0
        return self.minimum + offset + base


class LossModel(BaseModel):
    """Loss of one copy on a link.

    - ``none``: nothing is lost.
    - ``bernoulli``: each copy is lost with probability ``p``.
    - ``gilbert_elliott``: each directed link is a two-state Markov chain,
      starting in the good state. Per copy on the link, the copy is lost with
      probability ``loss_good`` or ``loss_bad`` of the current state, then the
      state moves good -> bad with ``p_good_to_bad`` and bad -> good with
      ``p_bad_to_good``. Only copies that reach the loss check (not already
      dropped for range, queue, partition) step the chain.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    kind: Literal["none", "bernoulli", "gilbert_elliott"] = "none"
    p: float = Field(0.0, ge=0.0, le=1.0)
    p_good_to_bad: float = Field(0.0, ge=0.0, le=1.0)
    p_bad_to_good: float = Field(1.0, ge=0.0, le=1.0)
    loss_good: float = Field(0.0, ge=0.0, le=1.0)
    loss_bad: float = Field(1.0, ge=0.0, le=1.0)

    def stationary_loss(self) -> float:
        """Analytic long-run loss rate: ``pi_bad * loss_bad + pi_good * loss_good``.

        With both transition probabilities 0 the chain never leaves its good
        starting state, so the rate is ``loss_good``.
        """
        if self.kind == "none":
            return 0.0
        if self.kind == "bernoulli":
            return self.p
        total = self.p_good_to_bad + self.p_bad_to_good
        pi_bad = self.p_good_to_bad / total if total > 0 else 0.0
        return pi_bad * self.loss_bad + (1.0 - pi_bad) * self.loss_good


class Partition(BaseModel):
    """During ``[start, end)``, robots in different ``groups`` cannot talk.

    With ``every``, the window repeats: it holds during ``[start + k * every, end + k *
    every)`` for every ``k >= 0``, so the team is split ``(end - start) / every`` of the
    time from ``start`` on (a robustness campaign's "fraction of time split").

    Robots listed in no group are unaffected: they talk to everyone. The check
    is made when a copy is put on the wire (its departure, which is the send
    time unless a bandwidth queue delayed it); copies already in flight when a
    partition starts are still delivered.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    start: float = Field(ge=0.0)
    end: float
    groups: list[list[int]]
    every: float | None = Field(None, gt=0.0)

    @model_validator(mode="after")
    def _check(self) -> Partition:
        if self.end < self.start:
            raise ValueError(f"end: must be >= start ({self.start}), got {self.end}")
        if self.every is not None and self.every < self.end - self.start:
            raise ValueError(
                f"every: must be >= the window's length ({self.end - self.start}), got {self.every}"
            )
        seen: set[int] = set()
        for group in self.groups:
            for robot in group:
                if robot < 0:
                    raise ValueError(f"groups: robot ids must be >= 0, got {robot}")
                if robot in seen:
                    raise ValueError(f"groups: robot {robot} is in more than one group")
                seen.add(robot)
        return self

    def active(self, t: float) -> bool:
        """Whether the partition holds at time ``t``."""
        if self.every is None:
            return self.start <= t < self.end
        return t >= self.start and (t - self.start) % self.every < self.end - self.start

    @model_serializer(mode="wrap")
    def _without_every(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """``every`` is left out at None: settings stored before it existed keep their keys."""
        dump: dict[str, Any] = handler(self)
        if dump.get("every") is None:
            dump.pop("every", None)
        return dump

    def group_of(self, n_robots: int) -> list[int]:
        """Group index of every robot, -1 for robots listed in no group."""
        out = [-1] * n_robots
        for g, group in enumerate(self.groups):
            for robot in group:
                out[robot] = g
        return out


class NetworkConfig(BaseModel):
    """Everything the network model needs, as plain validated data.

    ``duplication``: probability that a copy surviving loss is duplicated (the
    duplicate gets its own delay and is not subject to loss again).
    ``bandwidth``: messages per time unit a sender can put on the wire; excess
    messages wait in a FIFO send queue of ``queue_limit`` messages, and a
    message arriving at a full queue is dropped (each of its copies counts as
    ``queue_full``). ``None`` means no cap and no queue. ``comm_range``:
    Chebyshev distance in cells within which a broadcast reaches (``None`` =
    unlimited). ``partitions``: time windows of split groups.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    delay: DelayModel = DelayModel()
    loss: LossModel = LossModel()
    duplication: float = Field(0.0, ge=0.0, le=1.0)
    bandwidth: float | None = Field(None, gt=0.0)
    queue_limit: int = Field(16, ge=0)
    comm_range: float | None = Field(None, ge=0.0)
    partitions: list[Partition] = []

    def check_robots(self, n_robots: int) -> None:
        """Raise ``ValueError`` naming the field if a partition lists a robot >= n_robots."""
        for k, part in enumerate(self.partitions):
            for group in part.groups:
                for robot in group:
                    if robot >= n_robots:
                        raise ValueError(
                            f"partitions[{k}].groups: robot id {robot} out of range "
                            f"0..{n_robots - 1}"
                        )
