"""Experience replay: a preallocated ring of transitions on the learner's device, its
prioritised variant, and the n-step window that turns each env's one-step transitions into
multi-step ones."""

from __future__ import annotations

from collections import deque

import numpy as np
import torch


class ReplayBuffer:
    """A preallocated ring of transitions, as torch tensors on the learner's device (sampled
    there, with no copy to or from the host on cuda). ``terminated`` excludes truncation, so
    truncated transitions still bootstrap from their next observation. ``horizon`` is how many
    rewards a transition's reward sums (1, or up to n with n-step returns): the target
    bootstraps with gamma ** horizon. With `reward_terms` > 1, each reward is a row of that
    many terms (the SVO-conditioned DQN stores r_ego and r_ped)."""

    FIELDS = ("obs", "next_obs", "actions", "rewards", "terminated", "horizon")

    def __init__(
        self, capacity: int, obs_dim: int, seed: int = 0, device: str | torch.device = "cpu", reward_terms: int = 1
    ) -> None:
        self.capacity, self.device = capacity, torch.device(device)
        shapes = {"obs": (capacity, obs_dim), "next_obs": (capacity, obs_dim)}
        if reward_terms > 1:
            shapes["rewards"] = (capacity, reward_terms)
        dtypes = {"actions": torch.int64}
        for name in self.FIELDS:
            setattr(self, name, torch.zeros(shapes.get(name, (capacity,)), dtype=dtypes.get(name, torch.float32), device=self.device))
        # on the CPU, numpy views of the same memory: a transition is stored without a torch call
        self._host = {name: getattr(self, name).numpy() for name in self.FIELDS} if self.device.type == "cpu" else None
        self.pos = 0
        self.size = 0
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)

    def add(self, obs, next_obs, actions, rewards, terminated, horizon=1) -> None:
        """Add a batch of transitions (one per env, or the n-step window's output)."""
        n = len(actions)
        if n == 0:
            return
        slots = (self.pos + np.arange(n)) % self.capacity
        batch = {"obs": obs, "next_obs": next_obs, "actions": actions, "rewards": rewards, "terminated": terminated, "horizon": horizon}
        for name, values in batch.items():
            if self._host is not None:
                self._host[name][slots] = values
            else:
                getattr(self, name)[torch.as_tensor(slots, device=self.device)] = torch.as_tensor(
                    np.asarray(values), dtype=getattr(self, name).dtype
                ).to(self.device, non_blocking=True)
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample_indices(self, batch_size: int) -> torch.Tensor:
        """Slots drawn uniformly with replacement."""
        return torch.randint(0, self.size, (batch_size,), generator=self.generator, device=self.device)

    def gather(self, idx: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(obs, actions, rewards, next_obs, terminated, horizon) of the slots `idx`."""
        return tuple(getattr(self, name)[idx] for name in ("obs", "actions", "rewards", "next_obs", "terminated", "horizon"))

    def sample(self, batch_size: int) -> tuple[torch.Tensor, ...]:
        return self.gather(self.sample_indices(batch_size))

    def state_dict(self) -> dict:
        n = self.size
        return {
            **{name: getattr(self, name)[:n].cpu().clone() for name in self.FIELDS},
            "pos": self.pos,
            "size": n,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        n = state["size"]
        for name in self.FIELDS:
            if name == "horizon" and name not in state:  # a buffer saved before n-step returns
                self.horizon[:n] = 1.0
                continue
            getattr(self, name)[:n] = torch.as_tensor(state[name][:n]).to(self.device)
        self.pos, self.size = state["pos"], n
        self.generator.set_state(state["generator"])


class PrioritizedReplayBuffer(ReplayBuffer):
    """Proportional prioritised replay (Schaul et al. 2016): slot i is drawn with probability
    p_i / sum p, p_i = (|TD error| + eps) ** alpha from its last update, new transitions at the
    largest priority so far; importance weights (N P(i)) ** -beta, divided by the batch's
    largest, correct the bias. Drawn with ``torch.multinomial`` over the filled slots (linear in
    the buffer's size: about 60 us for 50,000 slots on this CPU, instead of a sum tree)."""

    def __init__(self, capacity: int, obs_dim: int, seed: int = 0, device="cpu", reward_terms: int = 1,
                 alpha: float = 0.6, eps: float = 1e-6) -> None:  # fmt: skip
        super().__init__(capacity, obs_dim, seed, device, reward_terms)
        self.alpha, self.eps = alpha, eps
        self.priorities = torch.zeros(capacity, device=self.device)
        self.max_priority = torch.ones((), device=self.device)

    def add(self, obs, next_obs, actions, rewards, terminated, horizon=1) -> None:
        n = len(actions)
        if n:
            slots = (self.pos + torch.arange(n, device=self.device)) % self.capacity
            self.priorities[slots] = self.max_priority
        super().add(obs, next_obs, actions, rewards, terminated, horizon)

    def sample_indices(self, batch_size: int) -> torch.Tensor:
        return torch.multinomial(self.priorities[: self.size], batch_size, replacement=True, generator=self.generator)

    def importance_weights(self, idx: torch.Tensor, beta: float) -> torch.Tensor:
        probabilities = self.priorities[idx] / self.priorities[: self.size].sum()
        weights = (self.size * probabilities) ** -beta
        return weights / weights.max()

    def update_priorities(self, idx: torch.Tensor, td_errors: torch.Tensor) -> None:
        priorities = (td_errors.abs() + self.eps) ** self.alpha
        self.priorities[idx] = priorities
        self.max_priority = torch.maximum(self.max_priority, priorities.max())

    def state_dict(self) -> dict:
        return {**super().state_dict(), "priorities": self.priorities[: self.size].cpu().clone(), "max_priority": self.max_priority.cpu()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        n = state["size"]
        if "priorities" in state:
            self.priorities[:n] = state["priorities"][:n].to(self.device)
            self.max_priority = state["max_priority"].to(self.device)
        else:  # a uniform buffer's transitions: every one at the same priority
            self.priorities[:n] = self.max_priority


class NStepWindow:
    """Each env's last n one-step transitions, released as n-step ones (Sutton 1988; Rainbow):
    reward r_t + gamma r_t+1 + ... + gamma^(m-1) r_t+m-1, next observation s_t+m, horizon m.
    m = n while the episode runs; when it ends, the transitions still in the window are
    released with the m steps left (terminated: no bootstrap; truncated: bootstrap from the
    final observation). With n = 1 every transition passes through as it came."""

    def __init__(self, n_envs: int, n: int, gamma: float) -> None:
        self.n = n
        self.discounts = gamma ** np.arange(n)
        self.pending = [deque() for _ in range(n_envs)]  # (obs, action, reward) per env

    def push(self, obs, next_obs, actions, rewards, terminated, done) -> tuple:
        """One vector step in; the transitions it completes out, as arrays for ``ReplayBuffer.add``."""
        out = []
        for i, window in enumerate(self.pending):
            window.append((obs[i], actions[i], rewards[i]))
            if done[i]:
                while window:
                    out.append(self._release(window, next_obs[i], bool(terminated[i])))
            elif len(window) == self.n:
                out.append(self._release(window, next_obs[i], False))
        if not out:
            return ()
        return tuple(np.asarray(column) for column in zip(*out))

    def _release(self, window: deque, next_obs, terminated: bool) -> tuple:
        m = len(window)
        rewards = np.asarray([reward for _, _, reward in window], dtype=np.float64)
        ret = np.tensordot(self.discounts[:m], rewards, axes=1)
        first_obs, action, _ = window.popleft()
        return first_obs, next_obs, action, ret, terminated, float(m)

    def clear(self) -> None:
        for window in self.pending:
            window.clear()
