"""An MLP ensemble: one network per robot, evaluated together by batched matmul.

Independent learners (one network per robot, as in the source paper) cost
about as much as one network when their weights are stacked on a leading
member axis ``E``: a layer is ``x @ W + b`` with ``x`` [E, B, in] and ``W``
[E, in, out], one batched matmul for all robots. A shared network is the
same code with ``E = 1``, broadcast over any leading axis.

Acting at batch 1 (the SimPy runtime calls ``act`` one robot at a time) is
cheaper in numpy than in torch, so :meth:`EnsembleMLP.numpy_forward` runs
the same weights in numpy. It reads numpy *views* of the torch parameters,
so it always sees the current weights (optimizer steps and
``load_state_dict`` update them in place); a test checks both paths agree.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch
from torch import nn


class EnsembleMLP(nn.Module):
    """``members`` independent MLPs ``in_size -> hidden... -> out_size`` with ReLU."""

    def __init__(
        self,
        members: int,
        in_size: int,
        hidden: tuple[int, ...],
        out_size: int,
        generator: torch.Generator,
    ) -> None:
        super().__init__()
        self.members, self.in_size, self.out_size = members, in_size, out_size
        self.hidden = tuple(hidden)
        sizes = [in_size, *hidden, out_size]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in itertools.pairwise(sizes):
            # torch.nn.Linear's default init: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for both.
            bound = 1.0 / math.sqrt(fan_in)
            w = (torch.rand(members, fan_in, fan_out, generator=generator) * 2 - 1) * bound
            b = (torch.rand(members, 1, fan_out, generator=generator) * 2 - 1) * bound
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))
        self._numpy: list[tuple[np.ndarray, np.ndarray]] | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` [E, B, in] (or [B, in] when E = 1) -> [E, B, out]."""
        last = len(self.weights) - 1
        for layer, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w) if x.dim() == 3 and x.shape[0] == w.shape[0] else x @ w + b
            if layer < last:
                x = torch.relu(x)
        return x

    def numpy_params(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Numpy views (no copy) of the weights, cached; valid while parameters update in place."""
        if self._numpy is None:
            self._numpy = [
                (w.detach().numpy(), b.detach().numpy())
                for w, b in zip(self.weights, self.biases, strict=True)
            ]
        return self._numpy

    def numpy_forward(self, x: np.ndarray) -> np.ndarray:
        """The same map as :meth:`forward` in numpy: ``x`` [E, B, in] or [B, in] -> [E, B, out]."""
        params = self.numpy_params()
        last = len(params) - 1
        for layer, (w, b) in enumerate(params):
            x = np.matmul(x, w) + b
            if layer < last:
                np.maximum(x, 0.0, out=x)
        return x

    def numpy_forward_members(self, x: np.ndarray, member: np.ndarray) -> np.ndarray:
        """Row ``k`` of ``x`` [B, in] through member ``member[k]``: -> [B, out].

        Rows are grouped by member, so the cost is one small matmul per distinct
        member (one at batch 1), never a [B, in, out] gather of weights.
        """
        x = np.asarray(x, dtype=np.float32)
        if self.members == 1:
            return self.numpy_forward(x)[0]
        if len(x) == 1:  # the runtime's batch of one: no grouping to pay for
            return self._member_forward(x, int(member[0]))
        out = np.empty((len(x), self.out_size), dtype=np.float32)
        for m in np.unique(member):
            rows = np.nonzero(member == m)[0]
            out[rows] = self._member_forward(x[rows], int(m))
        return out

    def _member_forward(self, h: np.ndarray, m: int) -> np.ndarray:
        """Rows ``h`` [B, in] through member ``m`` alone: [B, out]."""
        params = self.numpy_params()
        last = len(params) - 1
        for layer, (w, b) in enumerate(params):
            h = h @ w[m] + b[m]
            if layer < last:
                np.maximum(h, 0.0, out=h)
        return h

    def copy_from(self, other: EnsembleMLP) -> None:
        """Hard update (target network): copy ``other``'s weights in place."""
        with torch.no_grad():
            for mine, theirs in zip(self.parameters(), other.parameters(), strict=True):
                mine.copy_(theirs)
