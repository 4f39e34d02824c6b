"""A Q-network compiled for acting: a frozen TorchScript copy, traced once.

Greedy episodes (validation, evaluation) call the network on a few rows per step, where
PyTorch's per-operator overhead is most of the cost; the frozen copy skips it (2-4x faster on
one row here) and gives the same Q-values, bit for bit (``tests/test_inference.py``).
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import torch


def frozen_copy(net: torch.nn.Module, obs_dim: int) -> torch.jit.ScriptModule:
    """A frozen, traced copy of `net` (taking a batch of observations of `obs_dim` entries, any
    number of rows); `net` itself is left as it is, training mode included."""
    module = copy.deepcopy(net).eval()
    example = torch.zeros(2, obs_dim, device=next(module.parameters()).device)
    with warnings.catch_warnings():  # TorchScript is deprecated in favour of torch.export; attention's shape checks warn when traced
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        with torch.no_grad():
            return torch.jit.freeze(torch.jit.trace(module, example))


class GreedyQ:
    """A frozen copy of a Q-network (``frozen_copy``), acting greedily."""

    def __init__(self, net: torch.nn.Module, obs_dim: int) -> None:
        self.net, self.obs_dim = frozen_copy(net, obs_dim), obs_dim
        self.device = next(net.parameters()).device

    @torch.inference_mode()
    def act(self, obs: np.ndarray) -> np.ndarray | int:
        """Actions for a batch of observations, or one action for one."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim), device=self.device)
        actions = self.net(x).argmax(dim=1).cpu().numpy()
        return actions if np.ndim(obs) > 1 else int(actions[0])
