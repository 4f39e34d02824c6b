"""Tabular Q-learning with the SVO reward (the seed paper's third method).

The table's states are ``hcdqn.discretiser.StateDiscretiser``'s (bins configurable);
``visits`` counts state-action visits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hcdqn.agents.training import EpisodeLog, OnEpisode, linear_epsilon
from hcdqn.discretiser import StateDiscretiser
from hcdqn.scenario import Settings, schema_of, setting


@dataclass
class QLearningConfig(Settings):
    """Q-learning hyperparameters; each is checked on construction (``hcdqn.scenario.setting``)."""

    SECTION = "qlearning"
    total_steps: int = setting(30_000, "int", 1, 10**12)
    learning_rate: float = setting(0.1, "float", 1e-12, 1.0)
    gamma: float = setting(0.99, "float", 0.0, 1.0)
    epsilon_start: float = setting(1.0, "float", 0.0, 1.0)
    epsilon_end: float = setting(0.05, "float", 0.0, 1.0)
    exploration_fraction: float = setting(0.5, "float", 0.0, 1.0)
    speed_bins: int = setting(6, "int", 1, 1000)
    distance_bins: int = setting(8, "int", 1, 1000)
    lateral_bins: int = setting(5, "int", 1, 1000)
    tta_bins: int = setting(5, "int", 1, 1000)
    seed: int = setting(0, "int", 0, 2**32 - 1)


QLEARNING_SCHEMA = schema_of(QLearningConfig)


class TabularQAgent:
    def __init__(self, config: dict, n_actions: int, cfg: QLearningConfig) -> None:
        self.cfg, self.n_actions = cfg, n_actions
        self.discretiser = StateDiscretiser(config, cfg.speed_bins, cfg.distance_bins, cfg.lateral_bins, cfg.tta_bins)
        self.n_states = self.discretiser.n_states
        self.q = np.zeros((self.n_states, n_actions))
        self.visits = np.zeros((self.n_states, n_actions), dtype=np.int64)
        self.rng = np.random.default_rng(cfg.seed)
        self.step = 0

    def state(self, obs: np.ndarray) -> int:
        return self.discretiser.state(obs)

    @property
    def epsilon(self) -> float:
        cfg = self.cfg
        return linear_epsilon(cfg.epsilon_start, cfg.epsilon_end, cfg.exploration_fraction, cfg.total_steps, self.step)

    def act(self, obs: np.ndarray, epsilon: float = 0.0):
        obs = np.asarray(obs)
        if obs.ndim > 1:
            return np.array([self.act(o, epsilon) for o in obs])
        if epsilon > 0 and self.rng.random() < epsilon:
            return int(self.rng.integers(self.n_actions))
        row = self.q[self.state(obs)]
        return int(self.rng.choice(np.flatnonzero(row == row.max())))

    def learn(self, obs, action: int, reward: float, next_obs, terminated: bool) -> None:
        s, s2 = self.state(obs), self.state(next_obs)
        target = reward + (0.0 if terminated else self.cfg.gamma * self.q[s2].max())
        self.q[s, action] += self.cfg.learning_rate * (target - self.q[s, action])
        self.visits[s, action] += 1


def train_qlearning(env, config: dict, cfg: QLearningConfig, on_episode: OnEpisode | None = None) -> TabularQAgent:
    """Train on a single env; `on_episode` receives an ``EpisodeLog`` per finished episode."""
    agent = TabularQAgent(config, int(env.action_space.n), cfg)
    obs, _ = env.reset(seed=cfg.seed)
    ret, length, episode = 0.0, 0, 0
    while agent.step < cfg.total_steps:
        action = agent.act(obs, agent.epsilon)
        next_obs, reward, terminated, truncated, info = env.step(action)
        agent.learn(obs, action, reward, next_obs, terminated)
        agent.step += 1
        ret, length, obs = ret + reward, length + 1, next_obs
        if terminated or truncated:
            episode += 1
            if on_episode:
                metrics = info.get("metrics", {})
                collision = int(metrics.get("collision", info.get("collision", 0)))
                on_episode(EpisodeLog(agent.step, episode, ret, collision, length, agent.epsilon, math.nan, math.nan, metrics))
            obs, _ = env.reset()
            ret, length = 0.0, 0
    return agent
