"""A Q-network compiled for acting: a TorchScript copy, traced once.

Greedy episodes (validation, evaluation) call the network on a few rows per step, where
PyTorch's per-operator overhead is most of the cost; the traced copy skips much of it (about 2x
faster on one row here) and runs the same kernels, so it gives the same Q-values bit for bit
(``tests/test_inference.py``). ``torch.jit.freeze`` would be faster still, but its constant
weights take other kernels on some batch sizes, and so other last bits.
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import torch


def traced_copy(net: torch.nn.Module, obs_dim: int) -> torch.jit.ScriptModule:
    """A traced copy of `net` (taking a batch of observations of `obs_dim` entries, any number of
    rows); `net` itself is left as it is, training mode included."""
    module = copy.deepcopy(net).eval()
    example = torch.zeros(2, obs_dim, device=next(module.parameters()).device)
    with warnings.catch_warnings():  # TorchScript is deprecated in favour of torch.export; attention's shape checks warn when traced
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        with torch.no_grad():
            return torch.jit.trace(module, example)


class GreedyQ:
    """A traced copy of a Q-network (``traced_copy``), acting greedily."""

    def __init__(self, net: torch.nn.Module, obs_dim: int) -> None:
        self.net, self.obs_dim = traced_copy(net, obs_dim), obs_dim
        self.device = next(net.parameters()).device

    @torch.inference_mode()
    def act(self, obs: np.ndarray) -> np.ndarray | int:
        """Actions for a batch of observations, or one action for one."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim), device=self.device)
        actions = self.net(x).argmax(dim=1).cpu().numpy()
        return actions if np.ndim(obs) > 1 else int(actions[0])
