"""Keep torch on one thread in policy tests (the machine is shared)."""

from __future__ import annotations

import torch

torch.set_num_threads(1)
