"""DQN with the SVO reward, in the style of CleanRL's dqn.py, on standard PyTorch.

The env supplies the (SVO-mixed) reward; this module knows only gymnasium spaces. ``train``
reads top to bottom, one vector step per round:

1. act: uniformly at random until ``learning_starts``, then epsilon-greedily, epsilon falling
   linearly from ``epsilon_start`` to ``epsilon_end`` over ``exploration_fraction`` of the steps;
2. store the step, a ``Batch`` (obs, actions, rewards, next_obs, terminated, horizon), in the
   replay buffer (``remember``), with the true final observation of an episode that ended and
   ``terminated`` without truncation (a truncated transition bootstraps); with ``n_steps`` > 1
   through an n-step window;
3. every ``train_freq`` rounds, ``gradient_steps`` updates (``DQNAgent.update``) on batches drawn
   uniformly: the target r + gamma^h (1 - terminated) Q_target(s', a*), a* = argmax_a Q(s', a)
   (double DQN; the target's own argmax without it), h the transition's horizon (1, or up to n);
   the Huber loss on Q(s, a); one Adam step with the gradient norm clipped to ``max_grad_norm``;
4. every ``target_update_interval`` env steps, copy the online network into the target;
5. log each finished episode (``end_episodes``: its return), validate (keeping the best network)
   and checkpoint.

The Q-network is an ``nn.Module``: a pedestrian set encoder (``hcdqn.agents.pedestrian_encoders``)
under an MLP or dueling head, or the MLP alone (``encoder = "mlp"``, for any Box observation).
``DQNConfig()`` is the recipe the experiments use: deep-sets encoder, dueling head.
"""

from __future__ import annotations

import copy
import functools
import math
import os
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hcdqn.agents.pedestrian_encoders import ENCODERS, PedestrianSetEncoder, SetQNetwork
from hcdqn.agents.replay import Batch, NStepWindow, ReplayBuffer
from hcdqn.agents.training import EpisodeLog, OnEpisode, Validate, linear_epsilon
from hcdqn.errors import ConfigError
from hcdqn.interface import layout_text
from hcdqn.scenario import Settings, schema_of, setting
from hcdqn.subprocess_env import info_of, worker_start_method

CHECKPOINT_FORMAT = "hcdqn-dqn-4"  # 4: no global RNG states, no removed options; 3: torch state_dicts
CHECKPOINT_KEYS = ("obs_shape", "n_actions", "config", "q", "target", "optimizer", "step", "updates", "episodes", "rng", "buffer")
ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "sigmoid": nn.Sigmoid}
BIG = 10**12


@dataclass
class DQNConfig(Settings):
    """DQN hyperparameters; each is checked on construction (``hcdqn.scenario.setting``)."""

    SECTION = "dqn"
    total_steps: int = setting(30_000, "int", 1, BIG, help="env steps, summed over vector envs")
    learning_rate: float = setting(5e-4, "float", 1e-12, 10.0)
    gamma: float = setting(0.99, "float", 0.0, 1.0)
    n_steps: int = setting(1, "int", 1, 1000, help="n-step returns: bootstrap after n rewards (1: one-step DQN)")
    hidden_sizes: tuple[int, ...] = setting((128, 128), "ints", 1, 65_536)
    activation: str = setting("relu", "str", choices=tuple(ACTIVATIONS), help="sigmoid is the seed paper's")
    dueling: bool = setting(True, "bool", help="a value and an advantage head (Wang et al. 2016); chosen on validation episodes")
    encoder: str = setting("deep-sets", "str", choices=ENCODERS,
                           help="deep-sets or ego-attention: one embedding per observed pedestrian, pooled (they read "
                                "hcdqn's observation layout); mlp: the flat observation")  # fmt: skip
    encoder_width: int = setting(64, "int", 1, 65_536, help="set encoders: the embedding width")
    attention_heads: int = setting(2, "int", 1, 64, help="ego-attention: heads (a divisor of encoder_width)")
    adam_beta1: float = setting(0.9, "float", 0.0, 0.999999, help="the seed paper's momentum")
    adam_beta2: float = setting(0.999, "float", 0.0, 0.999999)
    adam_eps: float = setting(1e-8, "float", 0.0, 1.0)
    buffer_size: int = setting(100_000, "int", 1, 10**9)
    batch_size: int = setting(64, "int", 1, 10**6)
    learning_starts: int = setting(1_000, "int", 0, BIG)
    train_freq: int = setting(
        2, "int", 1, 10**6, help="env steps per env between training rounds; 2 chosen on validation episodes"
    )
    gradient_steps: int = setting(1, "int", 1, 10**4, help="updates per training round")
    target_update_interval: int = setting(500, "int", 1, BIG, help="env steps between target-network copies")
    double_dqn: bool = setting(True, "bool")
    epsilon_start: float = setting(1.0, "float", 0.0, 1.0)
    epsilon_end: float = setting(0.05, "float", 0.0, 1.0)
    exploration_fraction: float = setting(0.3, "float", 0.0, 1.0, help="share of total_steps to reach epsilon_end")
    max_grad_norm: float = setting(10.0, "float", 1e-9, 1e9)
    seed: int = setting(0, "int", 0, 2**32 - 1)
    num_envs: int = setting(1, "int", 1, 256, help="envs per learner (experiments; train takes any vector env)")

    def check(self) -> None:
        if self.batch_size > self.buffer_size:
            raise ConfigError(
                f"{self.SECTION}.batch_size = {self.batch_size} is invalid; allowed: at most {self.SECTION}.buffer_size ({self.buffer_size})"
            )


DQN_SCHEMA = schema_of(DQNConfig)


class QNetwork(nn.Sequential):
    """An MLP from observations to one Q-value per action: Linear (and LayerNorm) and activation
    layers, so its ``state_dict`` loads into a plain ``nn.Sequential`` of the same layers."""

    def __init__(self, obs_dim: int, n_actions: int, hidden_sizes=(128, 128), activation: str = "relu", layer_norm: bool = False) -> None:
        layers, width = mlp_layers(obs_dim, hidden_sizes, activation, layer_norm)
        super().__init__(*layers, nn.Linear(width, n_actions))


class DuelingQNetwork(nn.Module):
    """Q(s, a) = V(s) + A(s, a) - mean_a A(s, a) over a shared MLP body (Wang et al. 2016)."""

    def __init__(self, obs_dim: int, n_actions: int, hidden_sizes=(128, 128), activation: str = "relu", layer_norm: bool = False) -> None:
        super().__init__()
        layers, width = mlp_layers(obs_dim, hidden_sizes, activation, layer_norm)
        self.body = nn.Sequential(*layers)
        self.value, self.advantage = nn.Linear(width, 1), nn.Linear(width, n_actions)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.body(x)
        advantage = self.advantage(h)
        return self.value(h) + advantage - advantage.mean(dim=1, keepdim=True)


def mlp_layers(obs_dim: int, hidden_sizes, activation: str, layer_norm: bool = False) -> tuple[list[nn.Module], int]:
    """Linear (then LayerNorm, with `layer_norm`) and activation layers, and the width of their output."""
    layers, width = [], obs_dim
    for size in hidden_sizes:
        layers += [nn.Linear(width, size), *([nn.LayerNorm(size)] if layer_norm else []), ACTIVATIONS[activation]()]
        width = size
    return layers, width


def make_q_network(input_dim: int, n_actions: int, cfg: DQNConfig, obs_dim: int | None = None) -> nn.Module:
    """The Q-network of `cfg` for inputs of `input_dim` entries, the first `obs_dim` of them the
    observation (a set encoder reads its layout). A config with ``layer_norm`` (PQN's) normalises
    the head's hidden layers."""
    head = functools.partial(
        DuelingQNetwork if cfg.dueling else QNetwork, hidden_sizes=cfg.hidden_sizes, activation=cfg.activation,
        layer_norm=getattr(cfg, "layer_norm", False),
    )  # fmt: skip
    if cfg.encoder == "mlp":
        return head(input_dim, n_actions)
    encoder = PedestrianSetEncoder(obs_dim or input_dim, input_dim, cfg.encoder, cfg.encoder_width, cfg.attention_heads)
    return SetQNetwork(encoder, head(encoder.width, n_actions))


def resolve_device(name: str) -> torch.device:
    """The torch device of "cpu", "cuda" or "auto" (cuda when there is one)."""
    if name not in ("cpu", "cuda", "auto"):
        raise ConfigError(f"device = {name!r} is invalid; allowed: one of 'cpu', 'cuda', 'auto'")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device = 'cuda' is invalid here; allowed: cpu or auto (no CUDA device is available)")
    return torch.device(name)


class DQNAgent:
    """Networks, optimizer, replay buffer and counters; ``act`` is what evaluation calls and
    ``update`` one gradient step. A subclass changes what is stored, sampled, fed to the network
    and logged through ``begin``, ``remember``, ``sample``, ``q_values`` and ``end_episodes``."""

    KIND = "dqn"  # checkpoints name the class that loads them
    CONFIG = DQNConfig  # the class of its cfg, which checkpoints load
    EXTRA_INPUTS = 0  # network inputs after the observation
    REWARD_TERMS = 1  # rewards per stored transition
    REPLAY = True  # a target network and a replay buffer (PQN has neither)

    def __init__(
        self, observation_space: gym.spaces.Box, action_space: gym.spaces.Discrete, cfg: DQNConfig, device: str = "cpu"
    ) -> None:
        cfg.validate()
        self.cfg = cfg
        self.observation_space, self.action_space = observation_space, action_space
        self.obs_dim, self.n_actions = int(np.prod(observation_space.shape)), int(action_space.n)
        self.device = resolve_device(device)
        with torch.random.fork_rng(devices=[]):  # initial weights from cfg.seed alone; torch's global RNG is left as it was
            torch.default_generator.manual_seed(cfg.seed)
            self.q = make_q_network(self.obs_dim + self.EXTRA_INPUTS, self.n_actions, cfg, self.obs_dim).to(self.device)
        self.target = copy.deepcopy(self.q).requires_grad_(False) if self.REPLAY else None
        self.q_params = list(self.q.parameters())
        self.optimizer = torch.optim.Adam(
            self.q_params, lr=cfg.learning_rate, betas=(cfg.adam_beta1, cfg.adam_beta2), eps=cfg.adam_eps, fused=True
        )
        self.buffer = ReplayBuffer(cfg.buffer_size, self.obs_dim, cfg.seed, self.device, self.REWARD_TERMS) if self.REPLAY else None
        self.window: NStepWindow | None = None  # n-step returns: each env's last n transitions
        self.rng = np.random.default_rng(cfg.seed)
        self.step = 0  # env steps so far
        self.updates = 0
        self.episodes = 0
        self.best_score: tuple | None = None  # the best network's score at its last validation
        self.best_q: nn.Module | None = None  # the best-validated network so far (a copy)
        self.validations = 0  # validations so far: the next one's episodes (``keep_if_best``)

    @property
    def epsilon(self) -> float:
        cfg = self.cfg
        return linear_epsilon(cfg.epsilon_start, cfg.epsilon_end, cfg.exploration_fraction, cfg.total_steps, self.step)

    def begin(self, n_envs: int) -> None:
        """``train`` starts (or resumes) on `n_envs` envs, each at the start of an episode."""
        self.window = NStepWindow(n_envs, self.cfg.n_steps, self.cfg.gamma) if self.cfg.n_steps > 1 else None

    def remember(self, step: Batch, infos: dict, done: np.ndarray) -> None:
        """Store one vector step (numpy arrays; ``next_obs``: the true final observations)."""
        if self.window is not None:
            step = self.window.push(step, done)
        if step is not None:
            self.buffer.add(*step)

    def sample(self) -> Batch:
        """A training batch from the replay buffer."""
        return self.buffer.sample(self.cfg.batch_size)

    def end_episodes(self, ended: list[tuple[int, dict]], returns: np.ndarray) -> list[tuple[float, float | None]]:
        """(logged return, the angle it was played at, None for the env's) of the episodes that just
        `ended` ((env, final info) pairs), from each env's summed rewards `returns`."""
        return [(float(returns[i]), None) for i, _ in ended]

    @torch.inference_mode()
    def q_values(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim), device=self.device)
        return self.q(x).cpu().numpy()

    def act(self, obs: np.ndarray, epsilon: float = 0.0) -> np.ndarray | int:
        """Greedy (epsilon = 0) or epsilon-greedy actions for one observation or a batch."""
        actions = self.q_values(obs).argmax(axis=1)
        if epsilon > 0:
            explore = self.rng.random(len(actions)) < epsilon
            if explore.any():
                actions[explore] = self.rng.integers(0, self.n_actions, int(explore.sum()))
        return actions if np.ndim(obs) > 1 else int(actions[0])

    def update(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """One gradient step on `batch`; returns (loss, Q of the taken actions) as tensors
        (nothing is copied to the host)."""
        obs, actions, rewards, next_obs, terminated, horizon = batch
        with torch.no_grad():
            next_q = self.target(next_obs)
            if self.cfg.double_dqn:  # the online network picks the action, the target values it
                next_value = next_q.gather(1, self.q(next_obs).argmax(dim=1, keepdim=True)).squeeze(1)
            else:
                next_value = next_q.amax(dim=1)
            discount = torch.pow(self.cfg.gamma, horizon) if self.cfg.n_steps > 1 else self.cfg.gamma
            target = torch.addcmul(rewards, (1.0 - terminated) * discount, next_value)
        q_taken = self.q(obs).gather(1, actions.unsqueeze(1)).squeeze(1)
        loss = F.smooth_l1_loss(q_taken, target)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(self.q_params, self.cfg.max_grad_norm, foreach=True)
        self.optimizer.step()
        self.updates += 1
        return loss.detach(), q_taken.detach()

    def update_target(self) -> None:
        self.target.load_state_dict(self.q.state_dict())

    def acting_with(self, q: nn.Module) -> DQNAgent:
        """This agent acting with the network `q` instead of its own (a shallow copy, to validate it)."""
        other = copy.copy(self)
        other.q = q
        return other

    # -- checkpoints ---------------------------------------------------------
    def save(self, path: str | Path, include_buffer: bool = True) -> None:
        """Write a checkpoint atomically (temporary file, then rename); with the replay buffer,
        the agent resumes from it exactly (its envs start new episodes)."""
        state = {
            "format": CHECKPOINT_FORMAT,
            "agent": self.KIND,
            "config": asdict(self.cfg),
            "obs_shape": tuple(self.observation_space.shape),
            "n_actions": self.n_actions,
            "q": self.q.state_dict(),
            "target": self.target.state_dict() if self.target is not None else None,
            "optimizer": self.optimizer.state_dict(),
            "step": self.step,
            "updates": self.updates,
            "episodes": self.episodes,
            "epsilon": self.epsilon,
            "best_score": self.best_score,
            "best_q": self.best_q.state_dict() if self.best_q is not None else None,
            "validations": self.validations,
            "rng": self.rng.bit_generator.state,
            "buffer": self.buffer.state_dict() if include_buffer and self.buffer is not None else None,  # with its generator's state
        }
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
        try:
            torch.save(state, tmp)
            os.replace(tmp, path)
        except (OSError, RuntimeError) as exc:  # torch reports a full disk as a RuntimeError of its zip writer
            raise OSError(
                getattr(exc, "errno", None) or 27, f"checkpoint not written ({str(exc).splitlines()[0][:120]})", str(path)
            ) from None
        finally:
            Path(tmp).unlink(missing_ok=True)

    @classmethod
    def load(cls, path: str | Path, observation_space=None, action_space=None, device: str = "cpu") -> DQNAgent:
        """Load a checkpoint; with spaces given, check they match the checkpoint's."""
        try:
            state = torch.load(path, map_location="cpu", weights_only=False)
            if not isinstance(state, dict) or not str(state.get("format", "")).startswith("hcdqn-dqn-"):
                raise ValueError("not an hcdqn DQN checkpoint")
        except FileNotFoundError:
            raise ConfigError(f"checkpoint {path}: file not found") from None
        except Exception as exc:  # torch raises many kinds for a corrupt file
            raise ConfigError(f"checkpoint {path}: corrupt or unreadable ({type(exc).__name__}: {exc})"[:300]) from None
        if state["format"] == "hcdqn-dqn-3":
            state = _from_format_3(state, cls.CONFIG, path)
        if state["format"] != CHECKPOINT_FORMAT:
            raise ConfigError(
                f"checkpoint {path}: format {state['format']} is from another hcdqn version; allowed: {CHECKPOINT_FORMAT} (retrain)"
            )
        missing = [key for key in CHECKPOINT_KEYS if key not in state]
        if missing:
            raise ConfigError(f"checkpoint {path}: damaged, no {', '.join(missing)}; allowed: a checkpoint written by hcdqn")
        if state.get("agent", "dqn") != cls.KIND:
            raise ConfigError(f"checkpoint {path}: holds a {state.get('agent')!r} agent; allowed: a {cls.KIND!r} checkpoint here")
        try:
            return cls._from_state(state, path, observation_space, action_space, device)
        except ConfigError:
            raise
        except Exception as exc:  # a tensor of the wrong shape, a mangled RNG state, ...
            raise ConfigError(f"checkpoint {path}: damaged ({type(exc).__name__}: {exc})".splitlines()[0][:300]) from None

    @classmethod
    def _from_state(cls, state: dict, path, observation_space, action_space, device: str) -> DQNAgent:
        obs_shape, n_actions = tuple(state["obs_shape"]), state["n_actions"]
        if observation_space is not None and tuple(observation_space.shape) != obs_shape:
            env_shape = tuple(observation_space.shape)
            raise ConfigError(
                f"checkpoint {path}: observation shape {obs_shape} ({layout_text(obs_shape)}) does not match the env's "
                f"{env_shape} ({layout_text(env_shape)}); allowed: an env with the checkpoint's observation section"
            )
        if action_space is not None and int(action_space.n) != n_actions:
            raise ConfigError(f"checkpoint {path}: {n_actions} actions do not match the env's {int(action_space.n)}")
        obs_space = observation_space or gym.spaces.Box(-1.0, 1.0, shape=obs_shape, dtype=np.float32)
        agent = cls(obs_space, action_space or gym.spaces.Discrete(n_actions), cls.CONFIG.from_dict(state["config"]), device)
        agent.q.load_state_dict(state["q"])
        if agent.target is not None:
            agent.target.load_state_dict(state["target"])
        if state["optimizer"] is not None:
            agent.optimizer.load_state_dict(state["optimizer"])
        agent.step, agent.updates, agent.episodes = state["step"], state["updates"], state["episodes"]
        agent.best_score = as_score(state["best_score"])
        if state.get("best_q") is not None:  # absent from checkpoints of versions before paired validation
            agent.best_q = copy.deepcopy(agent.q)
            agent.best_q.load_state_dict(state["best_q"])
        agent.validations = state.get("validations", 0)
        agent.rng.bit_generator.state = state["rng"]
        if state["buffer"] is not None:
            agent.buffer.load_state_dict(state["buffer"])
        return agent


def _from_format_3(state: dict, config_class: type[DQNConfig], path) -> dict:
    """A checkpoint of format hcdqn-dqn-3 in this format: its networks and counters as they are, the
    removed options dropped from its config (refused where they shaped the network), the optimizer's
    state only if it was Adam, and the agent's own generator (not the global RNG states it held)."""
    config = state.get("config")
    if not isinstance(config, dict) or not isinstance(state.get("rng"), dict):
        return state  # damaged: the checks that follow say so
    if config.get("svo_q", "mixed") != "mixed":
        raise ConfigError(f"checkpoint {path}: per-term Q-values (svo_q = {config['svo_q']!r}) were removed from hcdqn; allowed: retrain")
    known = schema_of(config_class)
    return {**state, "format": CHECKPOINT_FORMAT, "config": {k: v for k, v in config.items() if k in known},
            "optimizer": state["optimizer"] if config.get("optimizer", "adam") == "adam" else None,
            "rng": state["rng"].get("agent"), "best_score": state.get("best_score")}  # fmt: skip


def true_next_obs(next_obs: np.ndarray, infos: dict) -> np.ndarray:
    """The observations each env's action led to: an ended episode's final one, not the reset one
    that gymnasium's SAME_STEP autoreset returns in its place."""
    real_next = next_obs.copy()
    if "final_obs" in infos:
        for i in np.flatnonzero(infos["_final_obs"]):
            real_next[i] = infos["final_obs"][i]
    return real_next


def finished_episodes(infos: dict, done: np.ndarray) -> list[tuple[int, dict]]:
    """(env index, final info) for each env that ended this step (gymnasium SAME_STEP autoreset)."""
    final = infos.get("final_info")
    return [(int(i), {} if final is None else info_of(final, i)) for i in np.flatnonzero(done)]


def train(
    envs: gym.vector.VectorEnv,
    cfg: DQNConfig,
    agent: DQNAgent | None = None,
    on_episode: OnEpisode | None = None,
    checkpoint_path: str | Path | None = None,
    checkpoint_interval: int = 0,
    progress: Callable[[int], None] | None = None,
    validate: Validate | None = None,
    validation_interval: int = 0,
    paired_validation: bool = True,
) -> DQNAgent:
    """Train on a vector env created with ``autoreset_mode=SAME_STEP``. Pass `agent` to resume.

    With `checkpoint_path`, the agent and its replay buffer are saved there every
    `checkpoint_interval` env steps (0: only at the end), to resume from. With `validate` (greedy
    episodes on seeds the final evaluation does not use, returning a score: a number such as the
    mean return, or a tuple compared element by element) and `validation_interval`, the
    best-scoring network so far (``keep_if_best``; `paired_validation`: ranked against the best
    one on fresh episodes each time) is saved next to the checkpoint as ``<name>_best.pt``
    (``best_checkpoint`` finds it), without the buffer."""
    if agent is None:
        agent = DQNAgent(envs.single_observation_space, envs.single_action_space, cfg)
    n_envs = envs.num_envs
    obs, returns, lengths = start_training(envs, agent)
    agent.begin(n_envs)
    losses, qs = [], []
    last_checkpoint = last_validated = agent.step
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
        agent.remember(Batch(obs, actions, rewards, true_next_obs(next_obs, infos), terminated, 1.0), infos, done)
        obs = next_obs
        returns += rewards
        lengths += 1
        agent.step += n_envs
        rounds += 1
        # 3. learn
        if agent.step >= cfg.learning_starts and rounds % cfg.train_freq == 0:
            for _ in range(cfg.gradient_steps):
                loss, q_taken = agent.update(agent.sample())
                losses.append(loss)
                qs.append(q_taken)
        if agent.step % cfg.target_update_interval < n_envs:
            agent.update_target()  # the step count just crossed a multiple of the interval
        # 4. log finished episodes
        if done.any():
            stats = (float(torch.stack(losses).mean()), float(torch.cat(qs).mean())) if losses else (math.nan, math.nan)
            log_episodes(agent, infos, done, returns, lengths, stats, on_episode)
            losses, qs = [], []
        if progress:
            progress(n_envs)
        # 5. validate, keeping the best network; checkpoint
        if validate and validation_interval and agent.step % validation_interval < n_envs:
            keep_if_best(agent, validate, checkpoint_path, paired_validation)
            last_validated = agent.step
        if checkpoint_path and checkpoint_interval and agent.step - last_checkpoint >= checkpoint_interval:
            agent.save(checkpoint_path)
            last_checkpoint = agent.step
    if validate and validation_interval and last_validated != agent.step:  # the final network, once
        keep_if_best(agent, validate, checkpoint_path, paired_validation)
    if checkpoint_path:
        agent.save(checkpoint_path)
    return agent


def best_checkpoint(checkpoint_path: str | Path) -> Path:
    """The best-validated checkpoint next to `checkpoint_path`, else `checkpoint_path` itself."""
    path = Path(checkpoint_path)
    best = path.with_name(path.stem + "_best" + path.suffix)
    return best if best.exists() else path


def as_score(score) -> tuple | None:
    """A validation score as a tuple compared element by element (a number is a 1-tuple); None for none yet."""
    if score is None:
        return None
    return tuple(float(x) for x in score) if isinstance(score, (tuple, list)) else (float(score),)


def start_training(envs: gym.vector.VectorEnv, agent: DQNAgent) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reset `envs` for `agent` (seeds from its config and episode count, so a resumed run draws
    new episodes); (observations, each env's return and length so far)."""
    n_envs = envs.num_envs
    obs, _ = envs.reset(seed=[agent.cfg.seed + agent.episodes * 7919 + i for i in range(n_envs)])
    return obs, np.zeros(n_envs), np.zeros(n_envs, dtype=int)


def log_episodes(agent: DQNAgent, infos: dict, done: np.ndarray, returns: np.ndarray, lengths: np.ndarray,
                 stats: tuple[float, float], on_episode: OnEpisode | None) -> None:  # fmt: skip
    """Count and log the episodes that ended this step, with the learner's `stats` (its mean loss
    and Q of the taken actions: DQN's since the last log, PQN's of its last learning phase), and
    zero their envs' `returns` and `lengths`."""
    ended = finished_episodes(infos, done)
    for (i, info), (ret, angle) in zip(ended, agent.end_episodes(ended, returns)):
        agent.episodes += 1
        metrics = info.get("metrics", {})
        log = EpisodeLog(
            step=agent.step,
            episode=agent.episodes,
            ret=ret,
            collision=int(metrics.get("collision", info.get("collision", 0))),
            length=int(lengths[i]),
            epsilon=agent.epsilon,
            loss=stats[0],
            q_mean=stats[1],
            metrics=metrics,
            svo_deg=angle,
            env_index=int(i),
        )
        returns[i], lengths[i] = 0.0, 0
        if on_episode:
            on_episode(log)


def keep_if_best(agent: DQNAgent, validate: Validate, checkpoint_path, paired: bool = True) -> None:
    """Validate `agent` and keep the better of its network and the best one so far; a new best is
    saved as ``<name>_best.pt`` (no buffer).

    Paired (the default): both networks play the same episodes, fresh for each validation
    (``validate(agent, agent.validations)``), so a network that was lucky on one set of episodes
    does not stay best. Not paired: the same episodes every time, against the best score so far."""
    score = as_score(validate(agent, agent.validations if paired else 0))
    if paired:  # without a best network (a checkpoint from before paired validation), the selection starts again
        agent.best_score = as_score(validate(agent.acting_with(agent.best_q), agent.validations)) if agent.best_q is not None else None
    agent.validations += 1
    if agent.best_score is None or score > agent.best_score:
        agent.best_score, agent.best_q = score, copy.deepcopy(agent.q)
        if checkpoint_path:
            path = Path(checkpoint_path)
            agent.save(path.with_name(path.stem + "_best" + path.suffix), include_buffer=False)


def make_vector_env(env_fns: list[Callable[[], gym.Env]], asynchronous: bool = False) -> gym.vector.VectorEnv:
    """A vector env with SAME_STEP autoreset; use ``asynchronous=True`` (subprocesses) for libsumo."""
    kwargs = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
    if asynchronous:
        return gym.vector.AsyncVectorEnv(env_fns, context=worker_start_method(*env_fns), **kwargs)
    return gym.vector.SyncVectorEnv(env_fns, **kwargs)
