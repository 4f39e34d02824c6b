"""Greedy episodes of a traced Q-network, shared out over processes that each keep an env.

libsumo runs one simulation per process, so SUMO's validation and evaluation episodes would
otherwise run one after another on one core. Each worker here builds its env once and plays a
contiguous share of the episodes in its own process, one row at a time, so every episode is the
one ``play_episodes`` gives on one env in this process (``tests/test_inference.py``).
"""

from __future__ import annotations

import concurrent.futures
import io
import multiprocessing
import warnings
from typing import Callable

import gymnasium as gym
import numpy as np
import torch

from hcdqn.experiment.evaluation import play_episodes, split
from hcdqn.subprocess_env import worker_start_method

_env: gym.Env | None = None  # a worker's env, built at its first share


def _play(env_fn: Callable[[], gym.Env], network: bytes, episodes: int, seed_base: int) -> list[dict]:
    global _env
    torch.set_num_threads(1)
    if _env is None:  # here rather than in an initializer, whose error the pool would not pass on
        _env = env_fn()
    with warnings.catch_warnings():  # TorchScript is deprecated in favour of torch.export
        warnings.simplefilter("ignore", DeprecationWarning)
        net = torch.jit.load(io.BytesIO(network), map_location="cpu")

    @torch.inference_mode()
    def act(_, obs: np.ndarray) -> np.ndarray:
        return net(torch.as_tensor(obs, dtype=torch.float32)).argmax(dim=1).numpy()

    return play_episodes(act, [_env], episodes, seed_base)


class ParallelPlayer:
    """`workers` processes, each with its own env ``env_fn()``, playing a network's greedy episodes."""

    def __init__(self, env_fn: Callable[[], gym.Env], workers: int = 2) -> None:
        self.workers, self.env_fn = workers, env_fn
        self.pool = concurrent.futures.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(worker_start_method(env_fn)))

    def play(self, net: torch.jit.ScriptModule, episodes: int, seed_base: int) -> list[dict]:
        """The metrics of episodes seed_base + i, i < `episodes`, in order, `net` (a TorchScript
        Q-network, ``hcdqn.agents.inference.traced_copy``) acting greedily."""
        buffer = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.jit.save(net, buffer)
        shares = split(episodes, self.workers)
        starts = np.cumsum([0, *shares[:-1]])
        futures = [self.pool.submit(_play, self.env_fn, buffer.getvalue(), n, seed_base + int(s)) for s, n in zip(starts, shares) if n]
        return [m for future in futures for m in future.result()]

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)
