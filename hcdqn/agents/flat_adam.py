"""Adam on one flat parameter tensor, without torch.optim's per-step bookkeeping.

The same update as ``torch.optim.Adam`` (bias-corrected; no weight decay, no amsgrad),
checked against it in the tests. For the small Q-networks here, torch.optim's wrapper
(parameter groups, profiler hooks, a tensor step counter) costs a few times the five tensor
operations of the update itself.
"""

from __future__ import annotations

import math

import torch


class FlatAdam:
    def __init__(self, param: torch.Tensor, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        self.param, self.lr, self.betas, self.eps = param, lr, betas, eps
        self.exp_avg = torch.zeros_like(param)  # plain tensors: zeros_like does not copy requires_grad
        self.exp_avg_sq = torch.zeros_like(self.exp_avg)
        self.steps = 0

    def step(self) -> None:
        beta1, beta2 = self.betas
        grad = self.param.grad
        self.steps += 1
        self.exp_avg.lerp_(grad, 1.0 - beta1)
        self.exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
        denom = (self.exp_avg_sq.sqrt() / math.sqrt(1.0 - beta2**self.steps)).add_(self.eps)
        self.param.detach().addcdiv_(self.exp_avg, denom, value=-self.lr / (1.0 - beta1**self.steps))

    def state_dict(self) -> dict:
        return {
            "steps": self.steps,
            "exp_avg": self.exp_avg.clone(),
            "exp_avg_sq": self.exp_avg_sq.clone(),
            "lr": self.lr,
            "betas": self.betas,
            "eps": self.eps,
        }

    def load_state_dict(self, state: dict) -> None:
        self.steps, self.lr, self.betas, self.eps = state["steps"], state["lr"], tuple(state["betas"]), state["eps"]
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])
