"""What a set encoder costs: DQN gradient updates/s with the MLP, deep-sets and ego-attention
encoders (``dqn.encoder``), interleaved in one run, on crosswalk-v0 with K observed pedestrians.

    python benchmarks/bench_encoders.py [--pedestrians 10] [--updates 2000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch

import hcdqn  # noqa: F401
from hcdqn.agents.dqn import DQNConfig, make_vector_env, train
from hcdqn.agents.pedestrian_encoders import ENCODERS


def updates_per_s(encoder: str, pedestrians: int, updates: int) -> float:
    envs = make_vector_env([lambda: gym.make("crosswalk-v0", config={"observation": {"pedestrians": pedestrians}})])
    agent = train(envs, DQNConfig(total_steps=2000, learning_starts=10**9, encoder=encoder, dueling=False))  # fills the buffer
    envs.close()
    agent.cfg.learning_starts = 0
    start = time.perf_counter()
    for _ in range(updates):
        agent.update(agent.sample())
    return updates / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pedestrians", type=int, default=10)
    parser.add_argument("--updates", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = {encoder: [] for encoder in ENCODERS}
    for _ in range(args.repeats):  # interleaved, so machine noise hits all alike
        for encoder in ENCODERS:
            rows[encoder].append(updates_per_s(encoder, args.pedestrians, args.updates))
    print(f"DQN updates/s, K = {args.pedestrians}, batch 64, 128x128 head, 1 torch thread, median of {args.repeats}")
    base = np.median(rows["mlp"])
    for encoder, values in rows.items():
        print(f"  {encoder:14s} {np.median(values):8.1f}   {np.median(values) / base:.2f}x the MLP")


if __name__ == "__main__":
    main()
