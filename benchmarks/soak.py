"""Soak: many episodes with resets on each backend, filling a replay ring on the way; reports
the process's resident memory (and its peak) early, halfway and at the end, to catch a leaking
libsumo handle, highway-env viewer or replay buffer.

    python benchmarks/soak.py [--episodes 1000] [--render-every 50]
"""

from __future__ import annotations

import argparse
import resource
import time

import gymnasium as gym
import numpy as np

import hcdqn  # noqa: F401
from hcdqn.agents.dqn import DQNAgent, DQNConfig


def max_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize() / 2**20


def soak(env_id: str, episodes: int, render_every: int) -> None:
    render = render_every > 0 and env_id == "crosswalk-v0"
    env = gym.make(env_id, render_mode="rgb_array" if render else None)
    agent = DQNAgent(env.observation_space, env.action_space, DQNConfig(buffer_size=50_000, hidden_sizes=(64, 64)))
    rng = np.random.default_rng(0)
    marks = {}
    start = time.perf_counter()
    obs, _ = env.reset(seed=0)
    steps = 0
    for episode in range(episodes):
        done = False
        while not done:
            action = int(rng.integers(env.action_space.n))
            next_obs, reward, terminated, truncated, _ = env.step(action)
            agent.buffer.add(obs[None], [action], [reward], next_obs[None], [terminated])
            obs, done, steps = next_obs, terminated or truncated, steps + 1
        if render and episode % render_every == 0:
            env.render()
        obs, _ = env.reset()
        if episode in (9, episodes // 2, episodes - 1):
            marks[episode + 1] = (rss_mb(), max_rss_mb())
    env.close()
    wall = time.perf_counter() - start
    trail = ", ".join(f"after {k}: {rss:.0f} MB (peak {peak:.0f})" for k, (rss, peak) in marks.items())
    print(f"{env_id}: {episodes} episodes, {steps} steps, {wall:.0f} s; RSS {trail}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--render-every", type=int, default=50)
    parser.add_argument("--env", nargs="+", default=["crosswalk-v0", "sumo-crosswalk-v0", "sumo-intersection-v0"])
    args = parser.parse_args()
    for env_id in args.env:
        soak(env_id, args.episodes, args.render_every)


if __name__ == "__main__":
    main()
