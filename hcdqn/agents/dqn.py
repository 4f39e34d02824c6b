"""DQN with the SVO reward, in the style of CleanRL's dqn.py.

The env supplies the (SVO-mixed) reward; this module knows only gymnasium
spaces. Hyperparameters live in ``DQNConfig``; ``train`` reads top to bottom:
act epsilon-greedily, store, sample, compute the TD target, step the optimizer,
update the target network.
"""

from __future__ import annotations

import math
import os
import random
import tempfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Callable

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from hcdqn.agents.flat_adam import FlatAdam
from hcdqn.agents.training import EpisodeLog, OnEpisode, linear_epsilon
from hcdqn.errors import ConfigError
from hcdqn.scenario import Settings, schema_of, setting

CHECKPOINT_FORMAT = "hcdqn-dqn-2"  # 2: one flat parameter per network, FlatAdam state
CHECKPOINT_KEYS = ("obs_shape", "n_actions", "config", "q", "target", "optimizer", "step", "updates", "episodes", "rng", "buffer")
ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh, "sigmoid": torch.sigmoid}
# each activation's derivative, written with its output h
ACTIVATION_SLOPES = {"relu": lambda h: h > 0, "tanh": lambda h: 1.0 - h * h, "sigmoid": lambda h: h * (1.0 - h)}


BIG = 10**12


@dataclass
class DQNConfig(Settings):
    """DQN hyperparameters; each is checked on construction (``hcdqn.scenario.setting``)."""

    SECTION = "dqn"
    total_steps: int = setting(30_000, "int", 1, BIG, help="env steps, summed over vector envs")
    learning_rate: float = setting(5e-4, "float", 1e-12, 10.0)
    gamma: float = setting(0.99, "float", 0.0, 1.0)
    hidden_sizes: tuple[int, ...] = setting((128, 128), "ints", 1, 65_536)
    activation: str = setting("relu", "str", choices=tuple(ACTIVATIONS), help="sigmoid is the seed paper's")
    optimizer: str = setting("adam", "str", choices=("adam", "sgd"))
    adam_beta1: float = setting(0.9, "float", 0.0, 0.999999, help="the seed paper's momentum")
    adam_beta2: float = setting(0.999, "float", 0.0, 0.999999)
    adam_eps: float = setting(1e-8, "float", 0.0, 1.0)
    sgd_momentum: float = setting(0.9, "float", 0.0, 1.0)
    loss: str = setting("huber", "str", choices=("huber", "mse"))
    buffer_size: int = setting(100_000, "int", 1, 10**9)
    batch_size: int = setting(64, "int", 1, 10**6)
    learning_starts: int = setting(1_000, "int", 0, BIG)
    train_freq: int = setting(1, "int", 1, 10**6, help="env steps (per env) between training rounds")
    gradient_steps: int = setting(1, "int", 1, 10**4, help="updates per training round")
    target_update: str = setting("hard", "str", choices=("hard", "polyak"))
    target_update_interval: int = setting(500, "int", 1, BIG, help="env steps between hard updates")
    tau: float = setting(0.005, "float", 0.0, 1.0, help="polyak rate")
    double_dqn: bool = setting(True, "bool")
    epsilon_schedule: str = setting("linear", "str", choices=("linear", "exponential"))
    epsilon_start: float = setting(1.0, "float", 0.0, 1.0)
    epsilon_end: float = setting(0.05, "float", 0.0, 1.0)
    exploration_fraction: float = setting(0.3, "float", 0.0, 1.0, help="linear: share of total_steps to reach epsilon_end")
    epsilon_decay: float = setting(1e-4, "float", 0.0, 1e3, help="exponential: eps = end + (start - end) exp(-decay * step)")
    max_grad_norm: float = setting(10.0, "float", 1e-9, 1e9)
    seed: int = setting(0, "int", 0, 2**32 - 1)
    device: str = setting("cpu", "str", choices=("cpu", "cuda", "auto"))
    torch_threads: int = setting(1, "int", 1, 1024)
    checkpoint_interval: int = setting(0, "int", 0, BIG, help="env steps between checkpoints; 0 = only at the end")
    save_buffer: bool = setting(False, "bool", help="include the replay buffer in checkpoints (for exact resume)")
    validation_interval: int = setting(0, "int", 0, BIG, help="env steps between greedy validations; 0 = none")

    def check(self) -> None:
        if self.batch_size > self.buffer_size:
            raise ConfigError(
                f"dqn.batch_size = {self.batch_size} is invalid; allowed: at most dqn.buffer_size ({self.buffer_size})"
            )


DQN_SCHEMA = schema_of(DQNConfig)


class QNetwork(nn.Module):
    """An MLP from observations to one Q-value per action.

    Every weight and bias is a view into one flat parameter, so gradient clipping and the
    optimizer step each touch a single tensor. ``td_gradient`` runs the backward pass by hand
    (a few matrix products): for networks this small, autograd's bookkeeping costs more on a
    CPU than the arithmetic. Tests check it against autograd."""

    def __init__(self, obs_dim: int, n_actions: int, hidden_sizes=(128, 128), activation: str = "relu") -> None:
        super().__init__()
        self.activation = activation
        widths = [obs_dim, *hidden_sizes, n_actions]
        self.shapes = list(zip(widths[1:], widths[:-1]))  # (out, in) of each layer
        self.flat = nn.Parameter(torch.empty(sum(out * inp + out for out, inp in self.shapes)))
        self._views = {}  # data_ptr -> layer views, see `layers`
        with torch.no_grad():  # nn.Linear's initialisation, layer by layer
            for (weight, bias), (_, inp) in zip(self.split(self.flat), self.shapes):
                nn.init.kaiming_uniform_(weight, a=math.sqrt(5))
                nn.init.uniform_(bias, -1 / math.sqrt(inp), 1 / math.sqrt(inp))

    def split(self, flat: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(weight, bias) of each layer as views into `flat` (the parameter or its gradient)."""
        views, k = [], 0
        for out, inp in self.shapes:
            views.append((flat[k : k + out * inp].view(out, inp), flat[k + out * inp : k + out * inp + out]))
            k += out * inp + out
        return views

    def layers(self, flat: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
        """(weight, weight transposed, bias) views into `flat` outside autograd; cached, since
        slicing and transposing cost as much as a small matmul."""
        key = flat.data_ptr()
        if key not in self._views:
            if len(self._views) >= 2:  # the parameter and its gradient; a new gradient replaced the old
                self._views.clear()
            self._views[key] = [(weight, weight.t(), bias) for weight, bias in self.split(flat.detach())]
        return self._views[key]

    def _apply(self, fn, *args, **kwargs):  # .to(device) and friends move the storage
        self._views = {}
        return super()._apply(fn, *args, **kwargs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.flat.requires_grad and torch.is_grad_enabled():  # autograd: fresh views in the graph
            return self._run([(w, w.t(), b) for w, b in self.split(self.flat)], x)
        return self._run(self.layers(self.flat), x)

    def _run(self, layers, x: torch.Tensor, inputs: list | None = None) -> torch.Tensor:
        """The forward pass; with `inputs`, keep each layer's input for the backward pass."""
        last = len(layers) - 1
        for j, (_, weight_t, bias) in enumerate(layers):
            if inputs is not None:
                inputs.append(x)
            x = torch.addmm(bias, x, weight_t)
            if j < last:
                x = ACTIVATIONS[self.activation](x)
        return x

    def td_gradient(self, obs, actions, target, loss: str = "huber") -> tuple[torch.Tensor, torch.Tensor]:
        """Set ``flat.grad`` to the gradient of the mean TD loss between Q(obs, actions) and
        `target`; return (loss, Q(obs, actions)). Detached views: autograd records nothing."""
        layers, inputs = self.layers(self.flat), []
        q = self._run(layers, obs, inputs)
        q_taken = q.gather(1, actions.unsqueeze(1)).squeeze(1)
        error = q_taken - target
        if loss == "huber":  # smooth L1 with beta = 1
            value, d_q = F.smooth_l1_loss(q_taken, target), error.clamp(-1.0, 1.0)
        else:
            value, d_q = F.mse_loss(q_taken, target), 2.0 * error
        # backward: d(loss)/d(q) is nonzero only at the taken actions
        d_out = torch.zeros_like(q).scatter_(1, actions.unsqueeze(1), d_q.div_(len(obs)).unsqueeze(1))
        if self.flat.grad is None:
            self.flat.grad = torch.zeros_like(self.flat)
        grads = self.layers(self.flat.grad)
        for j in range(len(layers) - 1, -1, -1):
            torch.mm(d_out.t(), inputs[j], out=grads[j][0])
            torch.sum(d_out, 0, out=grads[j][2])
            if j:  # through the weights, then the activation, written with its output
                d_out = d_out @ layers[j][0]
                d_out *= ACTIVATION_SLOPES[self.activation](inputs[j])
        return value, q_taken


class ReplayBuffer:
    """A preallocated numpy ring of transitions. ``terminated`` excludes truncation,
    so truncated transitions still bootstrap from their next observation."""

    def __init__(self, capacity: int, obs_dim: int, seed: int = 0) -> None:
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0
        self.rng = np.random.default_rng(seed)

    def add(self, obs, next_obs, actions, rewards, terminated) -> None:
        """Add a batch of transitions (one per env)."""
        for i in range(len(actions)):
            j = self.pos
            self.obs[j], self.next_obs[j] = obs[i], next_obs[i]
            self.actions[j], self.rewards[j], self.terminated[j] = actions[i], rewards[i], terminated[i]
            self.pos = (self.pos + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> tuple[np.ndarray, ...]:
        idx = (self.rng.random(batch_size) * self.size).astype(np.intp)  # uniform; faster than integers()
        return self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.terminated[idx]

    def state_dict(self) -> dict:
        n = self.size
        return {
            **{name: getattr(self, name)[:n].copy() for name in ("obs", "next_obs", "actions", "rewards", "terminated")},
            "pos": self.pos,
            "size": self.size,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        n = state["size"]
        for name in ("obs", "next_obs", "actions", "rewards", "terminated"):
            getattr(self, name)[:n] = state[name][:n]
        self.pos, self.size = state["pos"], n
        self.rng.bit_generator.state = state["rng"]


def td_targets(rewards, next_q_target, terminated, gamma, next_q_online=None) -> torch.Tensor:
    """r + gamma * (1 - terminated) * Q_target(s', a*), a* = argmax of the online net (double DQN) or the target."""
    if next_q_online is not None:
        best = next_q_online.argmax(dim=1, keepdim=True)
        next_value = next_q_target.gather(1, best).squeeze(1)
    else:
        next_value = next_q_target.amax(dim=1)
    return torch.addcmul(rewards, 1.0 - terminated, next_value, value=gamma)


def clip_grad_norm(grad: torch.Tensor, max_norm: float) -> None:
    """Scale `grad` in place to norm at most `max_norm` (torch's clip_grad_norm_ formula, for one tensor)."""
    grad.mul_(torch.clamp(max_norm / (torch.linalg.vector_norm(grad) + 1e-6), max=1.0))


def epsilon_at(cfg: DQNConfig, step: int) -> float:
    if cfg.epsilon_schedule == "exponential":
        return cfg.epsilon_end + (cfg.epsilon_start - cfg.epsilon_end) * math.exp(-cfg.epsilon_decay * step)
    return linear_epsilon(cfg.epsilon_start, cfg.epsilon_end, cfg.exploration_fraction, cfg.total_steps, step)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("dqn.device = 'cuda' is invalid here; allowed: cpu or auto (no CUDA device is available)")
    return torch.device(name)


class DQNAgent:
    """Networks, optimizer and counters; ``act`` is what evaluation calls."""

    def __init__(self, observation_space: gym.spaces.Box, action_space: gym.spaces.Discrete, cfg: DQNConfig) -> None:
        cfg.validate()
        torch.set_num_threads(cfg.torch_threads)
        self.cfg = cfg
        self.observation_space, self.action_space = observation_space, action_space
        self.obs_dim, self.n_actions = int(np.prod(observation_space.shape)), int(action_space.n)
        self.device = resolve_device(cfg.device)
        seed_everything(cfg.seed)
        self.q = QNetwork(self.obs_dim, self.n_actions, cfg.hidden_sizes, cfg.activation).to(self.device)
        self.target = QNetwork(self.obs_dim, self.n_actions, cfg.hidden_sizes, cfg.activation).to(self.device)
        self.target.load_state_dict(self.q.state_dict())
        if cfg.optimizer == "adam":
            self.optimizer = FlatAdam(self.q.flat, cfg.learning_rate, (cfg.adam_beta1, cfg.adam_beta2), cfg.adam_eps)
        else:
            self.optimizer = torch.optim.SGD([self.q.flat], lr=cfg.learning_rate, momentum=cfg.sgd_momentum)
        self.buffer = ReplayBuffer(cfg.buffer_size, self.obs_dim, cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.step = 0  # env steps so far
        self.updates = 0
        self.episodes = 0
        self.best_score = -math.inf  # the best validation score so far

    @property
    def epsilon(self) -> float:
        return epsilon_at(self.cfg, self.step)

    @torch.no_grad()
    def q_values(self, obs: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)).to(self.device)
        return self.q(x).cpu().numpy()

    def act(self, obs: np.ndarray, epsilon: float = 0.0) -> np.ndarray | int:
        """Greedy (epsilon = 0) or epsilon-greedy actions for one observation or a batch."""
        actions = self.q_values(obs).argmax(axis=1)
        if epsilon > 0:
            explore = self.rng.random(len(actions)) < epsilon
            if explore.any():
                actions[explore] = self.rng.integers(0, self.n_actions, int(explore.sum()))
        return actions if np.ndim(obs) > 1 else int(actions[0])

    def update(self) -> tuple[torch.Tensor, torch.Tensor]:
        """One gradient step on a sampled batch; returns (loss, Q of the taken actions) as tensors."""
        cfg, dev = self.cfg, self.device
        obs, actions, rewards, next_obs, terminated = self.buffer.sample(cfg.batch_size)
        obs_t, actions_t, rewards_t, next_obs_t, terminated_t = (
            torch.from_numpy(a).to(dev) for a in (obs, actions, rewards, next_obs, terminated)
        )
        with torch.no_grad():
            online_next = self.q(next_obs_t) if cfg.double_dqn else None
            target = td_targets(rewards_t, self.target(next_obs_t), terminated_t, cfg.gamma, online_next)
        loss, q_taken = self.q.td_gradient(obs_t, actions_t, target, cfg.loss)
        if cfg.max_grad_norm > 0:
            clip_grad_norm(self.q.flat.grad, cfg.max_grad_norm)
        self.optimizer.step()
        self.updates += 1
        return loss, q_taken

    def update_target(self) -> None:
        if self.cfg.target_update == "hard":
            self.target.load_state_dict(self.q.state_dict())
            return
        with torch.no_grad():
            for p, tp in zip(self.q.parameters(), self.target.parameters()):
                tp.mul_(1.0 - self.cfg.tau).add_(p, alpha=self.cfg.tau)

    # -- checkpoints ---------------------------------------------------------
    def save(self, path: str | Path, include_buffer: bool | None = None) -> None:
        """Write a checkpoint atomically (temporary file, then rename)."""
        include_buffer = self.cfg.save_buffer if include_buffer is None else include_buffer
        state = {
            "format": CHECKPOINT_FORMAT,
            "config": asdict(self.cfg),
            "obs_shape": tuple(self.observation_space.shape),
            "n_actions": self.n_actions,
            "q": self.q.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "step": self.step,
            "updates": self.updates,
            "episodes": self.episodes,
            "epsilon": self.epsilon,
            "best_score": self.best_score,
            "rng": {
                "agent": self.rng.bit_generator.state,
                "python": random.getstate(),
                "numpy": np.random.get_state(),
                "torch": torch.get_rng_state(),
            },
            "buffer": self.buffer.state_dict() if include_buffer else None,
        }
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        os.close(fd)
        torch.save(state, tmp)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | Path, observation_space=None, action_space=None) -> DQNAgent:
        """Load a checkpoint; with spaces given, check they match the checkpoint's."""
        try:
            state = torch.load(path, map_location="cpu", weights_only=False)
            if not isinstance(state, dict) or not str(state.get("format", "")).startswith("hcdqn-dqn-"):
                raise ValueError("not an hcdqn DQN checkpoint")
        except FileNotFoundError:
            raise ConfigError(f"checkpoint {path}: file not found") from None
        except Exception as exc:  # torch raises many kinds for a corrupt file
            raise ConfigError(f"checkpoint {path}: corrupt or unreadable ({type(exc).__name__}: {exc})"[:300]) from None
        if state["format"] != CHECKPOINT_FORMAT:
            raise ConfigError(
                f"checkpoint {path}: format {state['format']} is from another hcdqn version; allowed: {CHECKPOINT_FORMAT} (retrain)"
            )
        missing = [key for key in CHECKPOINT_KEYS if key not in state]
        if missing:
            raise ConfigError(f"checkpoint {path}: damaged, no {', '.join(missing)}; allowed: a checkpoint written by hcdqn")
        try:
            return cls._from_state(state, path, observation_space, action_space)
        except ConfigError:
            raise
        except Exception as exc:  # a tensor of the wrong shape, a mangled RNG state, ...
            raise ConfigError(f"checkpoint {path}: damaged ({type(exc).__name__}: {exc})".splitlines()[0][:300]) from None

    @classmethod
    def _from_state(cls, state: dict, path, observation_space, action_space) -> DQNAgent:
        obs_shape, n_actions = tuple(state["obs_shape"]), state["n_actions"]
        if observation_space is not None and tuple(observation_space.shape) != obs_shape:
            raise ConfigError(
                f"checkpoint {path}: observation shape {obs_shape} does not match the env's {tuple(observation_space.shape)}"
            )
        if action_space is not None and int(action_space.n) != n_actions:
            raise ConfigError(f"checkpoint {path}: {n_actions} actions do not match the env's {int(action_space.n)}")
        cfg = DQNConfig.from_dict({k: v for k, v in state["config"].items()})
        obs_space = observation_space or gym.spaces.Box(-1.0, 1.0, shape=obs_shape, dtype=np.float32)
        agent = cls(obs_space, action_space or gym.spaces.Discrete(n_actions), cfg)
        agent.q.load_state_dict(state["q"])
        agent.target.load_state_dict(state["target"])
        agent.optimizer.load_state_dict(state["optimizer"])
        agent.step, agent.updates, agent.episodes = state["step"], state["updates"], state["episodes"]
        agent.best_score = state.get("best_score", -math.inf)
        agent.rng.bit_generator.state = state["rng"]["agent"]
        random.setstate(state["rng"]["python"])
        np.random.set_state(state["rng"]["numpy"])
        torch.set_rng_state(state["rng"]["torch"])
        if state["buffer"] is not None:
            agent.buffer.load_state_dict(state["buffer"])
        return agent


def finished_episodes(infos: dict, done: np.ndarray) -> list[tuple[int, dict]]:
    """(env index, final info) for each env that ended this step (gymnasium SAME_STEP autoreset)."""
    final = infos.get("final_info")
    out = []
    for i in np.flatnonzero(done):
        if final is None:
            out.append((int(i), {}))
            continue
        out.append((int(i), {k: _pick(v, i) for k, v in final.items() if not k.startswith("_")}))
    return out


def _pick(value, i):
    if isinstance(value, dict):
        return {k: _pick(v, i) for k, v in value.items() if not k.startswith("_")}
    return value[i].item() if hasattr(value[i], "item") else value[i]


def train(
    envs: gym.vector.VectorEnv,
    cfg: DQNConfig,
    agent: DQNAgent | None = None,
    on_episode: OnEpisode | None = None,
    checkpoint_path: str | Path | None = None,
    progress: Callable[[int], None] | None = None,
    validate: Callable[[DQNAgent], float] | None = None,
) -> DQNAgent:
    """Train on a vector env created with ``autoreset_mode=SAME_STEP``. Pass `agent` to resume.

    With `validate` (greedy episodes on seeds the final evaluation does not use, returning a
    score such as the mean return) and ``validation_interval``, the best-scoring network so far
    is saved next to the checkpoint as ``<name>_best.pt``; ``best_checkpoint`` finds it."""
    if agent is None:
        agent = DQNAgent(envs.single_observation_space, envs.single_action_space, cfg)
    n_envs = envs.num_envs
    obs, _ = envs.reset(seed=[cfg.seed + agent.episodes * 7919 + i for i in range(n_envs)])
    returns, lengths = np.zeros(n_envs), np.zeros(n_envs, dtype=int)
    losses, qs = [], []
    last_checkpoint = agent.step
    rounds = 0
    while agent.step < cfg.total_steps:
        # 1. act: uniformly at random until learning starts, then epsilon-greedily
        if agent.step < cfg.learning_starts:
            actions = agent.rng.integers(0, agent.n_actions, n_envs)
        else:
            actions = agent.act(obs, agent.epsilon)
        next_obs, rewards, terminated, truncated, infos = envs.step(actions)
        done = terminated | truncated
        # 2. store, with the true final observation of an episode that ended (not the reset one)
        real_next = next_obs.copy()
        if "final_obs" in infos:
            for i in np.flatnonzero(infos["_final_obs"]):
                real_next[i] = infos["final_obs"][i]
        agent.buffer.add(obs, real_next, actions, rewards, terminated)
        obs = next_obs
        returns += rewards
        lengths += 1
        agent.step += n_envs
        rounds += 1
        # 3. learn
        if agent.step >= cfg.learning_starts and rounds % cfg.train_freq == 0:
            for _ in range(cfg.gradient_steps):
                loss, q_taken = agent.update()
                losses.append(loss)
                qs.append(q_taken)
            if cfg.target_update == "polyak":
                agent.update_target()
        if cfg.target_update == "hard" and agent.step % cfg.target_update_interval < n_envs:
            agent.update_target()  # the step count just crossed a multiple of the interval
        # 4. log finished episodes
        for i, info in finished_episodes(infos, done):
            agent.episodes += 1
            metrics = info.get("metrics", {})
            log = EpisodeLog(
                step=agent.step,
                episode=agent.episodes,
                ret=float(returns[i]),
                collision=int(metrics.get("collision", info.get("collision", 0))),
                length=int(lengths[i]),
                epsilon=agent.epsilon,
                loss=float(torch.stack(losses).mean()) if losses else math.nan,
                q_mean=float(torch.cat(qs).mean()) if qs else math.nan,
                metrics=metrics,
            )
            losses, qs = [], []
            returns[i], lengths[i] = 0.0, 0
            if on_episode:
                on_episode(log)
        if progress:
            progress(n_envs)
        # 5. validate, keeping the best network
        if validate and cfg.validation_interval and agent.step % cfg.validation_interval < n_envs:
            _validate(agent, validate, checkpoint_path)
        if checkpoint_path and cfg.checkpoint_interval and agent.step - last_checkpoint >= cfg.checkpoint_interval:
            agent.save(checkpoint_path)
            last_checkpoint = agent.step
    if validate and cfg.validation_interval:
        _validate(agent, validate, checkpoint_path)
    if checkpoint_path:
        agent.save(checkpoint_path)
    return agent


def best_checkpoint(checkpoint_path: str | Path) -> Path:
    """The best-validated checkpoint next to `checkpoint_path`, else `checkpoint_path` itself."""
    path = Path(checkpoint_path)
    best = path.with_name(path.stem + "_best" + path.suffix)
    return best if best.exists() else path


def _validate(agent: DQNAgent, validate: Callable[[DQNAgent], float], checkpoint_path) -> None:
    score = float(validate(agent))
    if score > agent.best_score:
        agent.best_score = score
        if checkpoint_path:
            path = Path(checkpoint_path)
            agent.save(path.with_name(path.stem + "_best" + path.suffix), include_buffer=False)


def make_vector_env(env_fns: list[Callable[[], gym.Env]], asynchronous: bool = False) -> gym.vector.VectorEnv:
    """A vector env with SAME_STEP autoreset; use ``asynchronous=True`` (subprocesses) for libsumo."""
    kwargs = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
    if asynchronous:
        return gym.vector.AsyncVectorEnv(env_fns, context="spawn", **kwargs)
    return gym.vector.SyncVectorEnv(env_fns, **kwargs)

