"""Envs in their own processes: the processes' start method, and one env behind the
``gymnasium.Env`` API.

libsumo runs one simulation per process. A SUMO cell steps its training env in the worker
itself (several times faster than through a pipe) and keeps the rarely used validation env in
a subprocess, through gymnasium's ``AsyncVectorEnv`` with one env and no autoreset.
"""

from __future__ import annotations

import functools
import multiprocessing
from typing import Callable

import gymnasium as gym
import numpy as np


def worker_start_method(*fns: Callable) -> str:
    """The start method for processes that run `fns`: a fork server that has imported their
    modules and ``__main__`` once (where the platform has one; else "spawn"), so that each process
    forks from it in milliseconds instead of importing them afresh, as a spawned one does (seconds
    each: torch, pandas, highway-env). The server starts no simulation, so each process still
    starts its own. It starts at the first such process, once per process: later processes get
    the environment variables and preloaded modules of that moment."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"
    modules = {"__main__"}
    for fn in fns:
        while isinstance(fn, functools.partial):
            fn = fn.func
        modules.add(getattr(fn, "__module__", None) or "__main__")
    # read when the server starts (once per process): a module named later is imported by each process instead
    multiprocessing.set_forkserver_preload(sorted(modules))
    return "forkserver"


def info_of(infos: dict, i: int) -> dict:
    """Env `i`'s ``info`` from a vector env's batched one (masks dropped, nested dicts too)."""
    return {k: _pick(v, i) for k, v in infos.items() if not k.startswith("_")}


def _pick(value, i):
    if isinstance(value, dict):
        return info_of(value, i)
    return value[i].item() if hasattr(value[i], "item") else value[i]


class SubprocessEnv(gym.Env):
    """``env_fn()`` built and stepped in a spawned process; ``reset`` starts every episode."""

    def __init__(self, env_fn: Callable[[], gym.Env]) -> None:
        mode = gym.vector.AutoresetMode.DISABLED
        self.vector = gym.vector.AsyncVectorEnv([env_fn], context="spawn", autoreset_mode=mode)
        self.observation_space = self.vector.single_observation_space
        self.action_space = self.vector.single_action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, infos = self.vector.reset(seed=None if seed is None else [seed], options=options)
        return obs[0], info_of(infos, 0)

    def step(self, action):
        obs, rewards, terminated, truncated, infos = self.vector.step(np.array([action]))
        return obs[0], float(rewards[0]), bool(terminated[0]), bool(truncated[0]), info_of(infos, 0)

    def close(self) -> None:
        self.vector.close()
