"""Experience replay: ``Batch``, the one field order of a transition; a preallocated ring of
transitions on the learner's device; and the n-step window that turns each env's one-step
transitions into multi-step ones."""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    """Transitions, one per row, in the order ``ReplayBuffer.add`` takes and ``sample`` gives them
    (as torch tensors there; the n-step window releases numpy arrays). ``terminated`` excludes
    truncation, so a truncated transition still bootstraps from its next observation; ``horizon``
    is how many rewards its reward sums (1, or up to n with n-step returns): the target bootstraps
    with gamma ** horizon."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor  # one per row, or a row of reward terms (dqn-svo: r_ego, r_ped)
    next_obs: torch.Tensor
    terminated: torch.Tensor
    horizon: torch.Tensor


class ReplayBuffer:
    """A preallocated ring of transitions, as torch tensors on the learner's device (sampled
    there, with no copy to or from the host on cuda). With `reward_terms` > 1, each reward is a
    row of that many terms."""

    def __init__(
        self, capacity: int, obs_dim: int, seed: int = 0, device: str | torch.device = "cpu", reward_terms: int = 1
    ) -> None:
        self.capacity, self.device = capacity, torch.device(device)
        shapes = {"obs": (capacity, obs_dim), "next_obs": (capacity, obs_dim)}
        if reward_terms > 1:
            shapes["rewards"] = (capacity, reward_terms)
        dtypes = {"actions": torch.int64}
        for name in Batch._fields:
            setattr(
                self, name, torch.zeros(shapes.get(name, (capacity,)), dtype=dtypes.get(name, torch.float32), device=self.device)
            )
        # on the CPU, numpy views of the same memory: a transition is stored without a torch call
        self._host = {name: getattr(self, name).numpy() for name in Batch._fields} if self.device.type == "cpu" else None
        self.pos = 0
        self.size = 0
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)

    def add(self, obs, actions, rewards, next_obs, terminated, horizon=1.0) -> None:
        """Add a batch of transitions (one per env, or the n-step window's output), fields in
        ``Batch`` order."""
        n = len(actions)
        if n == 0:
            return
        slots = (self.pos + np.arange(n)) % self.capacity
        for name, values in zip(Batch._fields, (obs, actions, rewards, next_obs, terminated, horizon)):
            if self._host is not None:
                self._host[name][slots] = values
            else:
                getattr(self, name)[torch.as_tensor(slots, device=self.device)] = torch.as_tensor(
                    np.asarray(values), dtype=getattr(self, name).dtype
                ).to(self.device, non_blocking=True)
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """Transitions drawn uniformly with replacement."""
        idx = torch.randint(0, self.size, (batch_size,), generator=self.generator, device=self.device)
        return Batch(*(getattr(self, name)[idx] for name in Batch._fields))

    def state_dict(self) -> dict:
        n = self.size
        return {
            **{name: getattr(self, name)[:n].cpu().clone() for name in Batch._fields},
            "pos": self.pos,
            "size": n,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        n = state["size"]
        for name in Batch._fields:
            getattr(self, name)[:n] = torch.as_tensor(state[name][:n]).to(self.device)
        self.pos, self.size = state["pos"], n
        self.generator.set_state(state["generator"])


class NStepWindow:
    """Each env's last n one-step transitions, released as n-step ones (Sutton 1988; Rainbow):
    reward r_t + gamma r_t+1 + ... + gamma^(m-1) r_t+m-1, next observation s_t+m, horizon m.
    m = n while the episode runs; when it ends, the transitions still in the window are
    released with the m steps left (terminated: no bootstrap; truncated: bootstrap from the
    final observation)."""

    def __init__(self, n_envs: int, n: int, gamma: float) -> None:
        self.n = n
        self.discounts = gamma ** np.arange(n)
        self.pending = [deque() for _ in range(n_envs)]  # (obs, action, reward) per env

    def push(self, step: Batch, done) -> Batch | None:
        """One vector step in; the transitions it completes out (numpy arrays), or None."""
        out = []
        for i, window in enumerate(self.pending):
            window.append((step.obs[i], step.actions[i], step.rewards[i]))
            if done[i]:
                while window:
                    out.append(self._release(window, step.next_obs[i], bool(step.terminated[i])))
            elif len(window) == self.n:
                out.append(self._release(window, step.next_obs[i], False))
        if not out:
            return None
        return Batch(*(np.asarray(column) for column in zip(*out)))

    def _release(self, window: deque, next_obs, terminated: bool) -> tuple:
        m = len(window)
        rewards = np.asarray([reward for _, _, reward in window], dtype=np.float64)
        ret = np.tensordot(self.discounts[:m], rewards, axes=1)
        first_obs, action, _ = window.popleft()
        return first_obs, action, ret, next_obs, terminated, float(m)
