"""An SVO-conditioned DQN: one network Q(s, (cos phi, sin phi), a) for every angle phi.

Why relabelling is exact. The env's reward is r_phi = cos(phi) r_ego + sin(phi) r_ped, and
neither the dynamics nor termination depend on phi (``hcdqn.reward``, ``hcdqn.task``). So a
stored transition (s, a, r_ego, r_ped, s', terminated) is a transition of the env at every
angle: at phi its reward is ``svo_mix(r_ego, r_ped, phi)``, the number the env would have
returned had it run at phi. Each sampled batch draws an angle per transition from
``svo_range_deg``, relabels the reward at that angle and conditions both Q(s, phi, .) and the
bootstrap Q(s', phi, .) on it, so the target is exactly the DQN target of the env at phi. Only the
behaviour policy differs, which Q-learning allows (it is off-policy). With ``n_steps`` > 1 the
stored terms are the n-step sums of r_ego and r_ped, and relabelling them is exact for the same
reason (the sum is linear); the n-step return itself then follows the behaviour policy's
actions, as n-step DQN always does.

The env's observations and spaces are unchanged: the angle is this agent's input. In training
each env acts at an angle drawn per episode, and its logged return is the episode's return at
that angle; ``at_angle`` gives the greedy policy at one angle. Angles are drawn uniformly from the
range, except a share ``svo_range_ends`` put on its two ends (half on each), where a uniform draw
has neighbours on one side only.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

from hcdqn.agents.dqn import DQNAgent, DQNConfig
from hcdqn.agents.replay import Batch
from hcdqn.errors import ConfigError
from hcdqn.scenario import setting
from hcdqn.svo import svo_mix


@dataclass
class SvoDQNConfig(DQNConfig):
    """DQN hyperparameters and the angles dqn-svo learns."""

    SECTION = "dqn_svo"
    svo_range_deg: list[float] = setting([-45.0, 90.0], "range", -90.0, 90.0,
                                         help="the angles it learns, drawn per transition and per episode")  # fmt: skip
    svo_range_ends: float = setting(0.0, "float", 0.0, 1.0,
                                    help="the share of drawn angles put on the range's two ends (half on each); the rest uniform")  # fmt: skip


def angle_condition(angles_deg) -> np.ndarray:
    """(cos phi, sin phi) rows for angles in degrees."""
    phi = np.radians(np.asarray(angles_deg, dtype=np.float64))
    return np.stack((np.cos(phi), np.sin(phi)), axis=-1).astype(np.float32)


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


class SvoDQNAgent(DQNAgent):
    """A DQN whose input is the observation and (cos phi, sin phi); trained once for every angle
    in ``cfg.svo_range_deg`` with the ``hcdqn.agents.dqn.train`` loop."""

    KIND = "dqn-svo"
    CONFIG = SvoDQNConfig
    EXTRA_INPUTS = 2  # cos phi, sin phi
    REWARD_TERMS = 2  # the buffer stores (r_ego, r_ped)

    def __init__(
        self, observation_space: gym.spaces.Box, action_space: gym.spaces.Discrete, cfg: SvoDQNConfig, device: str = "cpu"
    ) -> None:
        super().__init__(observation_space, action_space, cfg, device)
        self.low_deg, self.high_deg = cfg.svo_range_deg
        self.angles_deg = np.array([self.low_deg], dtype=np.float64)  # the angle of each env's episode, or one

    def at_angle(self, angle_deg: float | np.ndarray) -> SvoDQNAgent:
        """The greedy policy at `angle_deg` (a view sharing this agent's networks); given an angle
        per row, it acts on a batch of observations, each at its own angle."""
        view = copy.copy(self)
        view.angles_deg = np.atleast_1d(np.asarray(angle_deg, dtype=np.float64))
        return view

    @torch.inference_mode()
    def q_values(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
        condition = np.broadcast_to(angle_condition(self.angles_deg), (len(obs), 2))
        return self.q(torch.as_tensor(np.concatenate((obs, condition), axis=1), device=self.device)).cpu().numpy()

    def _draw_angles(self, n: int) -> np.ndarray:
        u = self.rng.uniform(0.0, 1.0, n)
        if self.cfg.svo_range_ends:
            ends = self.rng.uniform(0.0, 1.0, n) < self.cfg.svo_range_ends
            u[ends] = self.rng.integers(0, 2, int(ends.sum()))
        return self.low_deg + (self.high_deg - self.low_deg) * u

    def begin(self, n_envs: int) -> None:
        super().begin(n_envs)
        self.angles_deg = self._draw_angles(n_envs)

    def remember(self, step: Batch, infos: dict, done: np.ndarray) -> None:
        super().remember(step._replace(rewards=step_reward_terms(infos, done)), infos, done)

    def end_episodes(self, ended: list[tuple[int, dict]], returns: np.ndarray) -> list[tuple[float, float | None]]:
        """Each episode's return at the angle it was played at, and that angle; then a new angle for
        each env's next episode."""
        try:
            logged = [
                (svo_mix(info["metrics"]["return_ego"], info["metrics"]["return_ped"], float(self.angles_deg[i])), float(self.angles_deg[i]))
                for i, info in ended
            ]
        except KeyError:
            raise ConfigError("agent = 'dqn-svo' needs info['metrics'] with 'return_ego' and 'return_ped' at an episode's end; "
                              "allowed: an hcdqn env") from None  # fmt: skip
        if ended:
            self.angles_deg[[i for i, _ in ended]] = self._draw_angles(len(ended))
        return logged

    def sample(self) -> Batch:
        """A batch relabelled at an angle drawn per transition: the mixed reward, and (cos phi,
        sin phi) appended to both observations."""
        obs, actions, terms, next_obs, terminated, horizon = super().sample()
        n, generator = len(actions), self.buffer.generator
        u = torch.rand(n, generator=generator, device=self.device)
        if self.cfg.svo_range_ends:
            ends = torch.rand(n, generator=generator, device=self.device) < self.cfg.svo_range_ends
            coin = torch.rand(n, generator=generator, device=self.device) < 0.5
            u = torch.where(ends, coin.to(u.dtype), u)
        angles_deg = self.low_deg + (self.high_deg - self.low_deg) * u
        phi = torch.deg2rad(angles_deg)
        condition = torch.stack((phi.cos(), phi.sin()), dim=1)
        rewards = svo_mix(terms[:, 0], terms[:, 1], angles_deg)
        return Batch(torch.cat((obs, condition), 1), actions, rewards, torch.cat((next_obs, condition), 1), terminated, horizon)
