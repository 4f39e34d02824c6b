"""Policies from anywhere, for ``hcdqn benchmark``: an hcdqn cell folder, a stable-baselines3 model
``.zip``, a TorchScript file, ``module:callable`` or ``rule:NAME``, each loaded into a
``BenchmarkPolicy``: its name, what identifies it, and its greedy actions in an env config.

Every form sees what hcdqn's agents see: the env's observation, a flat ``float32`` vector (a batch
of them for SB3 and TorchScript), and answers with discrete actions. A wrong observation or
action space, a file that does not load or a policy that answers badly is refused in one line.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import inspect
import json
import os
import sys
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from hcdqn.agents.rules import RULES
from hcdqn.errors import ConfigError
from hcdqn.experiment.configs import agent_sections
from hcdqn.experiment.folder import CellFolder
from hcdqn.experiment.kinds import AGENT_KINDS, agent_kind
from hcdqn.interface import action_space, layout_of_size, layout_text, observation_space

TORCHSCRIPT_SUFFIXES = (".pt", ".pth", ".ts", ".jit")
INTERFACE_SECTIONS = ("policy_frequency", "observation", "action")  # what a policy brings to a scene
FORMS = "an hcdqn cell folder, an SB3 model .zip, a TorchScript file (.pt, .ts), module:callable or rule:NAME"
Actor = Callable[[np.ndarray], np.ndarray]  # a batch of observations -> their actions


@dataclass
class BenchmarkPolicy:
    """A policy to benchmark. ``actor(resolved)`` acts in the env config `resolved`; ``sections``
    are the observation and action sections it was made for (an hcdqn cell's own; {}: the env's)."""

    name: str
    identity: dict  # what defines it: its form (hcdqn, sb3, torchscript, callable or rule), the hash of its file(s) or source, its class
    make_actor: Callable[[dict], Actor]
    sections: dict = field(default_factory=dict)
    expected_spaces: tuple | None = None  # (observation shape, number of actions) it declares, if it does
    seed: int | None = None  # its training seed, where it knows it (an hcdqn cell)
    backends: tuple[str, ...] = ("highway", "sumo")  # the backends it runs on
    env_config: Callable[[dict], dict] = lambda config: config  # the env config it runs in, from the scene's
    in_blocks: bool = True  # a network: fed fixed blocks of rows, as its last bits depend on a batch's size

    def actor(self, resolved: dict) -> Actor:
        """Its actions in env config `resolved`, checked against the env's spaces."""
        obs_space, act_space = observation_space(resolved), action_space(resolved)
        if self.expected_spaces is not None:
            shape, n_actions = self.expected_spaces
            if tuple(shape) != obs_space.shape:
                raise ConfigError(f"policy {self.name}: observation shape {tuple(shape)} ({layout_text(tuple(shape))}) does not match "
                                  f"the env's {obs_space.shape} ({layout_text(obs_space.shape)}); "
                                  "allowed: a policy trained on this observation layout")  # fmt: skip
            if n_actions != act_space.n:
                raise ConfigError(f"policy {self.name}: {n_actions} actions do not match the env's Discrete({act_space.n}); "
                                  "allowed: a policy trained on this action space")  # fmt: skip
        act = self.make_actor(resolved)
        return checked(act, self.name, obs_space, int(act_space.n))


def checked(act: Actor, name: str, obs_space: gym.spaces.Box, n_actions: int) -> Actor:
    """`act`, its answers checked: one action per observation, each in 0..n_actions-1."""

    def checked_act(obs: np.ndarray) -> np.ndarray:
        try:
            actions = np.asarray(act(obs))
        except ConfigError:
            raise
        except Exception as exc:  # noqa: BLE001 (the user's code may raise anything)
            raise ConfigError(f"policy {name}: raised {type(exc).__name__} on observations of shape {obs.shape}: {exc}"
                              .splitlines()[0][:300]) from None  # fmt: skip
        if actions.shape != (len(obs),) or not np.issubdtype(actions.dtype, np.integer) and not _whole(actions):
            raise ConfigError(f"policy {name}: answered {actions.shape} {actions.dtype} for {len(obs)} observations; "
                              f"allowed: one integer action per observation")  # fmt: skip
        actions = actions.astype(np.int64)
        if actions.min() < 0 or actions.max() >= n_actions:
            raise ConfigError(f"policy {name}: action {int(actions.max() if actions.max() >= n_actions else actions.min())} "
                              f"is out of range; allowed: 0 to {n_actions - 1} (the env's Discrete({n_actions}))")  # fmt: skip
        return actions

    checked_act(np.zeros((2, *obs_space.shape), dtype=np.float32))  # a bad answer shows before any episode runs
    return checked_act


def _whole(values: np.ndarray) -> bool:
    return np.issubdtype(values.dtype, np.floating) and bool(np.all(values == np.round(values)))


def file_hash(*paths: Path) -> str:
    digest = hashlib.sha256()
    for path in paths:
        digest.update(path.read_bytes())
    return digest.hexdigest()


def load_policy(text: str, name: str | None = None, sb3_class: str | None = None, svo_deg: float = 45.0) -> BenchmarkPolicy:
    """The policy `text` names (``FORMS``); `name` labels its rows (default: from `text`)."""
    path = Path(text)
    if text.startswith("rule:"):
        policy = rule_policy(text[5:])
    elif ":" in text and not path.exists():
        policy = callable_policy(text)
    elif not path.exists():
        raise ConfigError(f"POLICY {text!r}: no such file or folder; allowed: {FORMS}")
    elif path.is_dir():
        policy = cell_policy(path, svo_deg)
    elif path.suffix == ".zip":
        policy = sb3_policy(path, sb3_class)
    elif path.suffix in TORCHSCRIPT_SUFFIXES:
        policy = torchscript_policy(path)
    else:
        raise ConfigError(f"POLICY {text!r}: unknown form ({path.suffix or 'no suffix'}); allowed: {FORMS}")
    if name:
        policy.name = name
    return policy


def rule_policy(rule: str) -> BenchmarkPolicy:
    if rule not in RULES:
        raise ConfigError(f"POLICY rule:{rule} is invalid; allowed: rule:{', rule:'.join(RULES)}")
    classes = [c for c in RULES[rule].__mro__ if c is not object]
    source = hashlib.sha256("".join(map(inspect.getsource, classes)).encode()).hexdigest()  # a changed rule is another policy
    return BenchmarkPolicy(rule, {"form": "rule", "rule": rule, "source": source}, lambda resolved: RULES[rule](resolved).act, in_blocks=False)


def cell_policy(path: Path, svo_deg: float) -> BenchmarkPolicy:
    """A cell folder of hcdqn train, compare or run, acting at `svo_deg` where its agent takes an angle."""
    folder = CellFolder(path)
    if not folder.run_json.exists():
        raise ConfigError(f"POLICY {path}: a folder without run.json; allowed: {FORMS}")
    info = folder.info(tuple(AGENT_KINDS))
    kind = agent_kind(info["cell"]["agent"])
    if kind.learns and not kind.saved_files(folder):
        raise ConfigError(f"POLICY {path}: the cell has no trained network or table; allowed: a cell that finished training")
    # its interface (the suite's world, reward and risk are every policy's)
    sections = {k: v for k, v in agent_sections(info.get("config", info["task_config"])).items() if k in INTERFACE_SECTIONS}
    saved = kind.load(folder, info)
    files = [folder.run_json, *kind.saved_files(folder)]

    def make_actor(resolved: dict) -> Actor:
        policy = kind.policy_in(saved, resolved)
        return lambda obs: kind.act(policy, obs, np.full(len(obs), svo_deg))

    identity = {"form": "hcdqn", "agent": kind.name, "files": file_hash(*files), "svo_deg": svo_deg}
    shape = tuple(saved.observation_space.shape) if hasattr(saved, "observation_space") else None
    spaces = (shape, int(saved.n_actions)) if shape is not None else None
    return BenchmarkPolicy(info["run_id"], identity, make_actor, sections, spaces, int(info["cell"]["seed"]),
                           kind.backends, kind.env_config, kind.q_network)  # fmt: skip


SB3_ALGORITHMS = {  # the policy class's module -> the algorithm
    "stable_baselines3.dqn.policies": "DQN",
    "sb3_contrib.qrdqn.policies": "QRDQN",
    "sb3_contrib.ppo_mask.policies": "MaskablePPO",
}
RECURRENT = ("RecurrentPPO",)  # its actions need the LSTM state carried through each episode


def sb3_algorithm(path: Path) -> str:
    """The algorithm that saved `path`, from its data: DQN, QRDQN by the policy's module; PPO or A2C
    (both with SB3's ActorCriticPolicy) by PPO's clip range."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise ConfigError(f"POLICY {path}: not a stable-baselines3 model ({type(exc).__name__}); allowed: a .zip saved by model.save") from None
    policy_class = data.get("policy_class") if isinstance(data, dict) else None
    module = policy_class.get("__module__", "") if isinstance(policy_class, dict) else ""
    if module == "sb3_contrib.ppo_recurrent.policies":
        return "RecurrentPPO"
    if module in SB3_ALGORITHMS:
        return SB3_ALGORITHMS[module]
    if module == "stable_baselines3.common.policies":
        return "PPO" if "clip_range" in data else "A2C"
    raise ConfigError(f"POLICY {path}: cannot tell its algorithm (policy from {module or 'unknown'}); allowed: --sb3-class NAME")


def sb3_class_named(name: str, path: Path, given: bool) -> type:
    for package in ("stable_baselines3", "sb3_contrib"):
        try:
            module = importlib.import_module(package)
        except ImportError:
            continue
        if isinstance(getattr(module, name, None), type):
            return getattr(module, name)
    if not given:  # found from the zip: its package is missing
        raise ConfigError(f"POLICY {path}: a {name} model needs sb3-contrib; allowed: pip install sb3-contrib")
    raise ConfigError(f"--sb3-class {name!r} is invalid; allowed: an algorithm class of stable_baselines3 or sb3_contrib "
                      "(PPO, A2C, DQN, QRDQN, ...)")  # fmt: skip


def sb3_policy(path: Path, sb3_class: str | None) -> BenchmarkPolicy:
    try:
        importlib.import_module("stable_baselines3")
    except ImportError:
        raise ConfigError(f"POLICY {path}: an SB3 model needs stable-baselines3; allowed: pip install -e '.[bench]'") from None
    algorithm = sb3_class or sb3_algorithm(path)
    if algorithm in RECURRENT:
        raise ConfigError(f"POLICY {path}: {algorithm} is recurrent; allowed: a feed-forward policy (hcdqn benchmark plays no LSTM state)")
    try:
        model = sb3_class_named(algorithm, path, sb3_class is not None).load(path, device="cpu")
    except ConfigError:
        raise
    except Exception as exc:
        raise ConfigError(f"POLICY {path}: {algorithm}.load failed ({type(exc).__name__}: {exc})".splitlines()[0][:300]) from None
    if not isinstance(model.action_space, gym.spaces.Discrete):
        raise ConfigError(f"POLICY {path}: action space {model.action_space}; allowed: Discrete (the env's actions)")
    if not isinstance(model.observation_space, gym.spaces.Box):
        raise ConfigError(f"POLICY {path}: observation space {model.observation_space}; allowed: a Box (the env's observation)")
    identity = {"form": "sb3", "class": algorithm, "file": file_hash(path)}
    spaces = (tuple(model.observation_space.shape), int(model.action_space.n))
    layout = layout_of_size(spaces[0][0]) if len(spaces[0]) == 1 else None  # a model of hcdqn's observation plays in its own
    sections = {"observation": {"layout": layout[0], "pedestrians": layout[1]}} if layout else {}
    return BenchmarkPolicy(f"sb3-{algorithm.lower()}:{path.stem}", identity,
                           lambda resolved: lambda obs: model.predict(obs, deterministic=True)[0], sections, expected_spaces=spaces)  # fmt: skip


def torchscript_policy(path: Path) -> BenchmarkPolicy:
    """A TorchScript module mapping a float32 batch (batch, *observation shape) to Q-values or
    logits (batch, actions; the greedy action is their argmax) or to actions (batch,)."""
    try:
        with warnings.catch_warnings():  # torch marks TorchScript as deprecated in favour of torch.export; it still loads
            warnings.simplefilter("ignore", DeprecationWarning)
            module = torch.jit.load(str(path), map_location="cpu")
    except Exception as exc:  # torch raises many kinds for a file that is not TorchScript
        hint = " (an hcdqn checkpoint: give its cell folder)" if path.suffix == ".pt" and path.stem.startswith("agent") else ""
        raise ConfigError(f"POLICY {path}: not a TorchScript file ({type(exc).__name__}){hint}; allowed: a file saved by torch.jit.save") from None
    module.eval()

    name = f"torchscript:{path.stem}"

    @torch.inference_mode()
    def act(obs: np.ndarray, n_actions: int) -> np.ndarray:
        try:
            out = module(torch.as_tensor(np.asarray(obs, dtype=np.float32)))
        except RuntimeError as exc:  # TorchScript's message ends with the Python error
            last = [line.strip() for line in str(exc).splitlines() if line.strip()][-1:] or [type(exc).__name__]
            raise ConfigError(f"policy {name}: fails on observations of shape {tuple(obs.shape)} ({last[0][:200]}); "
                              f"allowed: a module taking a float32 batch (batch, {', '.join(map(str, obs.shape[1:]))})") from None  # fmt: skip
        if not isinstance(out, torch.Tensor) or out.ndim not in (1, 2):
            shape = tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__
            raise ConfigError(f"policy {name}: returned {shape}; allowed: a tensor (batch, actions) of Q-values or logits, or (batch,) of actions")
        if out.ndim == 2 and out.shape[1] != n_actions:
            raise ConfigError(f"policy {name}: returned {out.shape[1]} values per observation for the env's Discrete({n_actions}); "
                              f"allowed: one Q-value or logit per action ({n_actions})")  # fmt: skip
        return (out.argmax(dim=1) if out.ndim == 2 else out).numpy()

    identity = {"form": "torchscript", "file": file_hash(path)}
    return BenchmarkPolicy(name, identity, lambda resolved: functools.partial(act, n_actions=int(action_space(resolved).n)))


def callable_policy(text: str) -> BenchmarkPolicy:
    """``module:callable``: a function from one observation to one action, imported from `module`
    (its source file is what identifies it)."""
    module_name, _, attribute = text.partition(":")
    if os.getcwd() not in sys.path:  # a module of the working folder, as python -m would find it (workers inherit the path)
        sys.path.insert(0, os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:
        raise ConfigError(f"POLICY {text}: module {module_name!r} cannot be imported ({type(exc).__name__}: {exc})".splitlines()[0][:300]) from None
    function = module
    for part in attribute.split("."):
        function = getattr(function, part, None)
    if not callable(function):
        raise ConfigError(f"POLICY {text}: {module_name} has no callable {attribute!r}; allowed: module:function, the function from an observation to an action")
    try:
        source = inspect.getsourcefile(module)
    except TypeError:  # a built-in module
        source = None
    identity = {"form": "callable", "name": text, "source": file_hash(Path(source)) if source else ""}
    return BenchmarkPolicy(text, identity, lambda resolved: lambda obs: np.array([function(o) for o in obs]), in_blocks=False)
