"""PQN: parallel Q-learning with neither a replay buffer nor a target network (Gallici et al.,
"Simplifying Deep Temporal Difference Learning", ICLR 2025), on standard PyTorch.

``train`` reads top to bottom, one rollout per round:

1. step ``num_envs`` envs in lockstep for ``rollout_steps`` steps, acting epsilon-greedily (epsilon
   falling linearly from ``epsilon_start`` to ``epsilon_end`` over ``exploration_fraction`` of the
   steps), keeping each step's observation, action, reward, ``terminated``, whether the episode
   ended, and the observation it led to (an ended episode's true final one);
2. compute lambda-returns with the current network, backwards through the rollout: an episode
   that ended bootstraps from its final observation (0 where it terminated), the last step from
   max_a Q(s', a), every other step from (1 - lambda) max_a Q(s', a) + lambda G';
3. ``epochs`` passes over the rollout in ``minibatches`` shuffled minibatches, each one Adam step
   on the squared error between Q(s, a) and its lambda-return, gradient norm clipped;
4. log finished episodes, validate (keeping the best network) and checkpoint, as DQN does.

The network is DQN's (``hcdqn.agents.dqn.make_q_network``) with LayerNorm in its head, which
PQN needs instead of a target network for stable bootstrapping. Many envs and few updates per
env step make it fast in wall time where the env is cheap to step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hcdqn.agents.dqn import ACTIVATIONS, BIG, DQNAgent, keep_if_best, log_episodes, start_training, true_next_obs
from hcdqn.agents.pedestrian_encoders import ENCODERS
from hcdqn.agents.training import OnEpisode, Validate
from hcdqn.errors import ConfigError
from hcdqn.scenario import Settings, setting


@dataclass
class PQNConfig(Settings):
    """PQN hyperparameters; each is checked on construction (``hcdqn.scenario.setting``)."""

    SECTION = "pqn"
    total_steps: int = setting(30_000, "int", 1, BIG, help="env steps, summed over the envs")
    num_envs: int = setting(16, "int", 1, 1024, help="envs stepped in lockstep")
    rollout_steps: int = setting(32, "int", 1, 100_000, help="steps per env between learning phases")
    epochs: int = setting(4, "int", 1, 1000, help="passes over each rollout (docs/history.md)")
    minibatches: int = setting(8, "int", 1, 100_000, help="minibatches per pass")
    learning_rate: float = setting(5e-4, "float", 1e-12, 10.0)
    gamma: float = setting(0.99, "float", 0.0, 1.0)
    td_lambda: float = setting(0.65, "float", 0.0, 1.0, help="lambda of the returns (0: one-step Q-learning targets)")
    hidden_sizes: tuple[int, ...] = setting((128, 128), "ints", 1, 65_536)
    activation: str = setting("relu", "str", choices=tuple(ACTIVATIONS))
    layer_norm: bool = setting(True, "bool", help="LayerNorm in the head's hidden layers (PQN's stabiliser)")
    dueling: bool = setting(False, "bool", help="a value and an advantage head (Wang et al. 2016)")
    encoder: str = setting("deep-sets", "str", choices=ENCODERS, help="as dqn.encoder")
    encoder_width: int = setting(64, "int", 1, 65_536)
    attention_heads: int = setting(2, "int", 1, 64)
    adam_beta1: float = setting(0.9, "float", 0.0, 0.999999)
    adam_beta2: float = setting(0.999, "float", 0.0, 0.999999)
    adam_eps: float = setting(1e-8, "float", 0.0, 1.0)
    epsilon_start: float = setting(1.0, "float", 0.0, 1.0)
    epsilon_end: float = setting(0.01, "float", 0.0, 1.0, help="low: exploratory actions bias the lambda-returns (docs/history.md)")
    exploration_fraction: float = setting(0.1, "float", 0.0, 1.0, help="share of total_steps to reach epsilon_end (docs/history.md)")
    max_grad_norm: float = setting(10.0, "float", 1e-9, 1e9)
    seed: int = setting(0, "int", 0, 2**32 - 1)

    def check(self) -> None:
        if self.minibatches > self.num_envs * self.rollout_steps:
            raise ConfigError(
                f"pqn.minibatches = {self.minibatches} is invalid; allowed: at most pqn.num_envs * pqn.rollout_steps "
                f"({self.num_envs * self.rollout_steps}), the transitions of a rollout"
            )


class Rollout:
    """One rollout's transitions, ``rollout_steps`` x ``num_envs``, in preallocated arrays."""

    def __init__(self, steps: int, n_envs: int, obs_dim: int) -> None:
        self.obs = np.zeros((steps, n_envs, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros_like(self.obs)  # an ended episode's final observation
        self.actions = np.zeros((steps, n_envs), dtype=np.int64)
        self.rewards = np.zeros((steps, n_envs), dtype=np.float32)
        self.terminated = np.zeros((steps, n_envs), dtype=np.float32)
        self.done = np.zeros((steps, n_envs), dtype=bool)

    def put(self, t: int, obs, actions, rewards, terminated, done, next_obs) -> None:
        self.obs[t], self.actions[t], self.rewards[t] = obs, actions, rewards
        self.terminated[t], self.done[t], self.next_obs[t] = terminated, done, next_obs


def lambda_returns(rewards, terminated, done, next_value, gamma: float, lam: float) -> torch.Tensor:
    """Lambda-returns of a rollout (tensors of shape steps x envs), backwards from its last step."""
    returns = torch.empty_like(rewards)
    following = next_value[-1]  # the last step bootstraps from its next state alone
    for t in range(len(rewards) - 1, -1, -1):
        bootstrap = torch.where(done[t], next_value[t], (1 - lam) * next_value[t] + lam * following)
        following = returns[t] = rewards[t] + gamma * (1 - terminated[t]) * bootstrap
    return returns


class PQNAgent(DQNAgent):
    """DQN's network, optimizer, acting and checkpoints, without a target network or a replay
    buffer; ``learn`` is one learning phase on a rollout."""

    KIND = "pqn"
    CONFIG = PQNConfig
    REPLAY = False

    def begin(self, n_envs: int) -> None:
        raise ConfigError("a PQN agent is trained by hcdqn.agents.pqn.train; allowed: that trainer (it has no replay buffer)")

    def learn(self, rollout: Rollout) -> tuple[float, float]:
        """Lambda-returns, then ``epochs`` passes of minibatch updates; (mean loss, mean Q taken)."""
        cfg, dev = self.cfg, self.device
        steps, n_envs, _ = rollout.obs.shape
        with torch.no_grad():
            next_value = self.q(torch.as_tensor(rollout.next_obs, device=dev).flatten(0, 1)).amax(1).view(steps, n_envs)
            targets = lambda_returns(
                torch.as_tensor(rollout.rewards, device=dev), torch.as_tensor(rollout.terminated, device=dev),
                torch.as_tensor(rollout.done, device=dev), next_value, cfg.gamma, cfg.td_lambda,
            ).flatten()  # fmt: skip
        obs = torch.as_tensor(rollout.obs, device=dev).flatten(0, 1)
        actions = torch.as_tensor(rollout.actions, device=dev).flatten()
        losses, qs = [], []
        for _ in range(cfg.epochs):
            for rows in np.array_split(self.rng.permutation(len(obs)), cfg.minibatches):
                index = torch.as_tensor(rows, device=dev)
                q_taken = self.q(obs[index]).gather(1, actions[index].unsqueeze(1)).squeeze(1)
                loss = F.mse_loss(q_taken, targets[index])
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(self.q_params, cfg.max_grad_norm, foreach=True)
                self.optimizer.step()
                self.updates += 1
                losses.append(loss.detach())
                qs.append(q_taken.detach().mean())
        return float(torch.stack(losses).mean()), float(torch.stack(qs).mean())


def train(
    envs: gym.vector.VectorEnv,
    cfg: PQNConfig,
    agent: PQNAgent | None = None,
    on_episode: OnEpisode | None = None,
    checkpoint_path: str | Path | None = None,
    checkpoint_interval: int = 0,
    progress: Callable[[int], None] | None = None,
    validate: Validate | None = None,
    validation_interval: int = 0,
    paired_validation: bool = True,
) -> PQNAgent:
    """Train on a vector env created with ``autoreset_mode=SAME_STEP``; the arguments are
    ``hcdqn.agents.dqn.train``'s. It runs whole rollouts, so it may run past ``total_steps`` by up
    to one rollout; checkpoints are written between rollouts."""
    if agent is None:
        agent = PQNAgent(envs.single_observation_space, envs.single_action_space, cfg)
    n_envs = envs.num_envs
    obs, returns, lengths = start_training(envs, agent)
    rollout = Rollout(cfg.rollout_steps, n_envs, agent.obs_dim)
    stats = (float("nan"), float("nan"))  # the last learning phase's mean loss and Q
    last_checkpoint = agent.step
    validated_at = None  # agent.updates at the last validation
    while agent.step < cfg.total_steps:
        # 1. a rollout, epsilon-greedy
        for t in range(cfg.rollout_steps):
            actions = agent.act(obs, agent.epsilon)
            next_obs, rewards, terminated, truncated, infos = envs.step(actions)
            done = terminated | truncated
            rollout.put(t, obs, actions, rewards, terminated, done, true_next_obs(next_obs, infos))
            obs = next_obs
            returns += rewards
            lengths += 1
            agent.step += n_envs
            log_episodes(agent, infos, done, returns, lengths, stats, on_episode)
            if progress:
                progress(n_envs)
            if validate and validation_interval and agent.step % validation_interval < n_envs:
                keep_if_best(agent, validate, checkpoint_path, paired_validation)
                validated_at = agent.updates
        # 2-3. lambda-returns and the updates
        stats = agent.learn(rollout)
        # 4. checkpoint between rollouts, where the agent's state is whole
        if checkpoint_path and checkpoint_interval and agent.step - last_checkpoint >= checkpoint_interval:
            agent.save(checkpoint_path)
            last_checkpoint = agent.step
    if validate and validation_interval and validated_at != agent.updates:  # the final network, once
        keep_if_best(agent, validate, checkpoint_path, paired_validation)
    if checkpoint_path:
        agent.save(checkpoint_path)
    return agent
