"""A plain PyTorch module as a foreign team policy, without pickles.

:class:`TorchTeamPolicy` takes any ``torch.nn.Module`` that maps a batch of observations
``(n, *obs_shape)`` (float32) to one row of action scores per agent ``(n, n_actions)``:
Q-values or logits. Each tick, the deciding agents' observations go through it in one
batch under ``torch.no_grad()``, and each agent's action is the argmax of its row (ties
to the lowest action, as ``torch.argmax`` breaks them), so an episode is a function of its
seed. One module acts for every agent (parameter sharing); for one module per agent, give
the runner a dict of per-agent callables instead.

From a campaign file, :func:`torch_policy` builds it from an import target and a
``safetensors`` file of the module's ``state_dict`` (nothing pickled is loaded, so the
weights run no code; the module's own class does, as any ``kind = "import"`` target):

    [[policies]]
    name = "mlp"
    kind = "import"
    target = "testbed.foreign.torch_policy:torch_policy"

    [policies.kwargs]
    module = "mypackage.nets:QNet"
    weights = "runs/qnet.safetensors"
    kwargs = { hidden = 64 }

``weights`` is absolute or relative to the working directory the campaign runs from.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch
from gymnasium import spaces
from pydantic import JsonValue
from safetensors import SafetensorError
from safetensors.torch import load_file

from testbed.foreign.config import resolve_callable


class TorchTeamPolicy:
    """A ``torch.nn.Module`` from observations to action scores as a team policy (see the
    module docstring); its action spaces must be ``Discrete``, as wide as the module's
    rows (checked at the first call), and the chosen action is ``space.start`` plus the
    argmax."""

    def __init__(self, module: torch.nn.Module) -> None:
        self.module = module.eval()
        self.spaces: dict[str, spaces.Discrete] = {}

    def bind(self, action_spaces: Mapping[str, spaces.Space[object]]) -> None:
        for agent, space in action_spaces.items():
            if not isinstance(space, spaces.Discrete):
                raise ValueError(
                    f"agent {agent!r}: a torch policy's argmax needs Discrete, got {space}"
                )
            self.spaces[agent] = space

    def act(self, observations: Mapping[str, np.ndarray]) -> Mapping[str, int]:
        agents = list(observations)
        batch = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        with torch.no_grad():
            scores = self.module(torch.from_numpy(batch))
        if scores.ndim != 2 or scores.shape[0] != len(agents):
            raise ValueError(
                f"the module gave scores of shape {tuple(scores.shape)} for {len(agents)} "
                "observations; it must give one row of action scores per observation"
            )
        chosen = scores.argmax(dim=1).tolist()
        actions = {}
        for i, agent in enumerate(agents):
            space = self.spaces.get(agent)
            if space is None:
                actions[agent] = int(chosen[i])
                continue
            if scores.shape[1] != int(space.n):
                raise ValueError(
                    f"the module scores {scores.shape[1]} actions, agent {agent!r} has "
                    f"{int(space.n)} ({space})"
                )
            actions[agent] = int(space.start) + int(chosen[i])
        return actions


def torch_policy(
    module: str, weights: str | None = None, kwargs: Mapping[str, JsonValue] | None = None
) -> TorchTeamPolicy:
    """The module class (or factory) ``module`` (``package.module:Name``) built with
    ``kwargs``, its ``state_dict`` loaded from the ``safetensors`` file ``weights`` (strict:
    every tensor named and shaped as the module's), as a :class:`TorchTeamPolicy`."""
    if not module.partition(":")[2]:
        raise ValueError(f"module: {module!r} is not 'package.module:Name'")
    found = resolve_callable(module, f"module {module!r}")
    built = found(**dict(kwargs or {}))
    if not isinstance(built, torch.nn.Module):
        raise ValueError(
            f"module: {module!r} built a {type(built).__name__}, not a torch.nn.Module"
        )
    if weights is not None:
        file = Path(weights)
        if not file.is_file():
            raise ValueError(f"weights: {file}: no such file")
        try:
            built.load_state_dict(load_file(str(file)), strict=True)
        except (RuntimeError, OSError, SafetensorError) as err:
            first = str(err).splitlines()[0]
            raise ValueError(f"weights: {file}: not this module's state_dict ({first})") from None
    return TorchTeamPolicy(built)
