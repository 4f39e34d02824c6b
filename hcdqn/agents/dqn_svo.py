"""An SVO-conditioned DQN: one network Q(s, (cos phi, sin phi), a) for every angle phi.

Why relabelling is exact. The env's reward is r_phi = cos(phi) r_ego + sin(phi) r_ped, and
neither the dynamics nor termination depend on phi (``hcdqn.reward``, ``hcdqn.task``). So a
stored transition (s, a, r_ego, r_ped, s', terminated) is a transition of the env at every
angle: at phi its reward is cos(phi) r_ego + sin(phi) r_ped, the number the env would have
returned had it run at phi. Each update draws an angle per sampled transition from
``svo_range_deg``, relabels the reward at that angle and bootstraps from Q(s', phi, .) at the
same angle, so the target is exactly the DQN target of the env at phi. Only the behaviour
policy differs, which Q-learning allows (it is off-policy). With ``n_steps`` > 1 the stored
terms are the n-step sums of r_ego and r_ped, and relabelling them is exact for the same
reason (the sum is linear); the n-step return itself then follows the behaviour policy's
actions, as n-step DQN always does.

The env's observations and spaces are unchanged: the angle is this agent's input. In training
each env acts at an angle drawn per episode; ``at_angle`` gives the greedy policy at one angle.
Angles are drawn uniformly from the range, except a share ``svo_range_ends`` put on its two ends
(half on each), where a uniform draw has neighbours on one side only.

``svo_q = "per-term"`` learns a Q-value per reward term instead (the conditioned network of
Abels et al. 2019, "Dynamic weights in multi-objective deep RL"): Q_ego(s, phi, a) and
Q_ped(s, phi, a), each with its own target r_term + gamma Q_term(s', phi, a*), where a* is greedy
for Q = cos phi Q_ego + sin phi Q_ped. Mixing the two targets at phi gives the mixed target
above, so this is exact too; the network gets two error signals per transition instead of one.
"""

from __future__ import annotations

import copy
import math

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn

from hcdqn.agents.dqn import DQNAgent, DQNConfig, make_q_network
from hcdqn.errors import ConfigError


def angle_condition(angles_deg) -> np.ndarray:
    """(cos phi, sin phi) rows for angles in degrees."""
    phi = np.radians(np.asarray(angles_deg, dtype=np.float64))
    return np.stack((np.cos(phi), np.sin(phi)), axis=-1).astype(np.float32)


def return_at(metrics: dict, angle_deg: float) -> float:
    """An episode's return at `angle_deg`, from its ``return_ego`` and ``return_ped``."""
    phi = math.radians(angle_deg)
    return math.cos(phi) * metrics["return_ego"] + math.sin(phi) * metrics["return_ped"]


def step_reward_terms(infos: dict, done: np.ndarray) -> np.ndarray:
    """(r_ego, r_ped) of each env's last step, from a SAME_STEP-autoreset vector env's ``info``
    (an env that just ended reports them in ``final_info``; its ``info`` is the reset one)."""
    if "r_ego" not in infos or "r_ped" not in infos:
        raise ConfigError("agent = 'dqn-svo' needs info['r_ego'] and info['r_ped'] from its env; allowed: an hcdqn env")
    terms = np.stack((np.asarray(infos["r_ego"], dtype=np.float64), np.asarray(infos["r_ped"], dtype=np.float64)), axis=1)
    if done.any():
        final = infos["final_info"]
        for i in np.flatnonzero(done):
            terms[i] = (final["r_ego"][i], final["r_ped"][i])
    return terms


class PerTermQNetwork(nn.Module):
    """Q(x, a) = cos phi Q_ego(x, a) + sin phi Q_ped(x, a), where (cos phi, sin phi) are the last
    two inputs and `net` outputs both terms for every action (``terms``)."""

    def __init__(self, net: nn.Module, n_actions: int) -> None:
        super().__init__()
        self.net, self.n_actions = net, n_actions

    def terms(self, x: torch.Tensor) -> torch.Tensor:
        """(batch, 2, actions): Q_ego and Q_ped."""
        return self.net(x).unflatten(1, (2, self.n_actions))

    @staticmethod
    def mix(terms: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Q of every action from its `terms` at the angle in the inputs `x`."""
        return (terms * x[:, -2:, None]).sum(dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mix(self.terms(x), x)


class SvoDQNAgent(DQNAgent):
    """A DQN whose input is the observation and (cos phi, sin phi); trained once for every angle
    in ``cfg.svo_range_deg`` with the ``hcdqn.agents.dqn.train`` loop."""

    KIND = "dqn-svo"
    REWARD_TERMS = 2  # the buffer stores (r_ego, r_ped)

    def __init__(self, observation_space: gym.spaces.Box, action_space: gym.spaces.Discrete, cfg: DQNConfig) -> None:
        super().__init__(observation_space, action_space, cfg)
        self.low_deg, self.high_deg = cfg.svo_range_deg
        self.angles_deg = np.array([self.low_deg], dtype=np.float64)  # the angle of each env's episode, or one

    @property
    def input_dim(self) -> int:
        return self.obs_dim + 2

    def at_angle(self, angle_deg: float | np.ndarray) -> SvoDQNAgent:
        """The greedy policy at `angle_deg` (a view sharing this agent's networks); given an angle
        per row, it acts on a batch of observations, each at its own angle."""
        view = copy.copy(self)
        view.angles_deg = np.atleast_1d(np.asarray(angle_deg, dtype=np.float64))
        return view

    def inputs(self, obs: np.ndarray) -> np.ndarray:
        condition = np.broadcast_to(angle_condition(self.angles_deg), (len(obs), 2))
        return np.concatenate((obs, condition), axis=1)

    def make_network(self) -> nn.Module:
        if self.cfg.svo_q == "mixed":
            return super().make_network()
        return PerTermQNetwork(make_q_network(self.input_dim, 2 * self.n_actions, self.cfg, self.obs_dim), self.n_actions)

    def _draw_angles(self, n: int) -> np.ndarray:
        u = self.rng.uniform(0.0, 1.0, n)
        if self.cfg.svo_range_ends:
            ends = self.rng.uniform(0.0, 1.0, n) < self.cfg.svo_range_ends
            u[ends] = self.rng.integers(0, 2, int(ends.sum()))
        return self.low_deg + (self.high_deg - self.low_deg) * u

    def begin(self, n_envs: int) -> None:
        super().begin(n_envs)
        self.angles_deg = self._draw_angles(n_envs)

    def remember(self, obs, next_obs, actions, rewards, terminated, infos: dict, done: np.ndarray) -> None:
        self.store(obs, next_obs, actions, step_reward_terms(infos, done), terminated, done)
        if done.any():  # a new episode, a new angle
            self.angles_deg[done] = self._draw_angles(int(done.sum()))

    def batch(self, idx: torch.Tensor) -> tuple[torch.Tensor, ...]:
        obs, actions, terms, next_obs, terminated, horizon = self.buffer.gather(idx)
        u = torch.rand(len(actions), generator=self.buffer.generator, device=self.device)
        if self.cfg.svo_range_ends:
            ends = torch.rand(len(actions), generator=self.buffer.generator, device=self.device) < self.cfg.svo_range_ends
            coin = torch.rand(len(actions), generator=self.buffer.generator, device=self.device) < 0.5
            u = torch.where(ends, coin.to(u.dtype), u)
        phi = torch.deg2rad(self.low_deg + (self.high_deg - self.low_deg) * u)
        condition = torch.stack((phi.cos(), phi.sin()), dim=1)
        rewards = terms if self.cfg.svo_q == "per-term" else (terms * condition).sum(dim=1)
        return torch.cat((obs, condition), 1), actions, rewards, torch.cat((next_obs, condition), 1), terminated, horizon

    def td_loss(self, obs, actions, rewards, next_obs, terminated, horizon, weights=None) -> tuple[torch.Tensor, ...]:
        """svo_q = "per-term": `rewards` are (r_ego, r_ped), and each term has its own target."""
        if self.cfg.svo_q == "mixed":
            return super().td_loss(obs, actions, rewards, next_obs, terminated, horizon, weights)
        rows = torch.arange(len(actions), device=actions.device)
        with torch.no_grad():
            next_terms = self.target.terms(next_obs)  # one target pass: its terms, mixed for a* without double DQN
            best = (self.q(next_obs) if self.cfg.double_dqn else PerTermQNetwork.mix(next_terms, next_obs)).argmax(dim=1)
            target = torch.addcmul(rewards, ((1.0 - terminated) * self.discount(horizon)).unsqueeze(1), next_terms[rows, :, best])
        q_terms = self.q.terms(obs)[rows, :, actions]
        errors = self.loss_fn(q_terms, target, reduction="none").sum(dim=1)
        loss = errors.mean() if weights is None else (weights * errors).mean()
        condition = obs[:, -2:]
        q_taken = (q_terms * condition).sum(dim=1)
        return loss, q_taken, (target * condition).sum(dim=1) - q_taken
