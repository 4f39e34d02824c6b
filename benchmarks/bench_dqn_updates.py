"""DQN trainer throughput: gradient updates/s of hcdqn's DQN (standard torch modules, autograd and
torch.optim) against stable-baselines3's DQN, same network and hyperparameters, same env
(crosswalk-v0), same run. Needs the bench extra:
pip install -e '.[bench]'.

    python benchmarks/bench_dqn_updates.py [--updates 3000] [--hidden 64,64] [--batch 64] [--encoder deep-sets]

Two figures: (1) updates alone, on a buffer both filled with 2,000 random-action steps;
(2) the whole training loop (env steps + one update per step after learning_starts).
With ``--encoder deep-sets``, both put hcdqn's pedestrian set encoder under the MLP (SB3's
features extractor); the Q head is plain for both (SB3 has no dueling head).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from _extras import require

import hcdqn  # noqa: F401
from hcdqn.agents.dqn import DQNConfig, make_vector_env, train
from bench_time_to_policy import sb3_policy_kwargs


def ours(cfg: DQNConfig, updates: int) -> tuple[float, float]:
    envs = make_vector_env([lambda: gym.make("crosswalk-v0")])
    fill = DQNConfig(**{**cfg.__dict__, "total_steps": 2000, "learning_starts": 10**9})
    agent = train(envs, fill)
    start = time.perf_counter()
    for _ in range(updates):
        agent.update(agent.sample())
    updates_only = updates / (time.perf_counter() - start)
    loop_cfg = DQNConfig(**{**cfg.__dict__, "total_steps": cfg.learning_starts + updates})
    start = time.perf_counter()
    agent = train(envs, loop_cfg)
    loop = agent.updates / (time.perf_counter() - start)
    envs.close()
    return updates_only, loop


def sb3(cfg: DQNConfig, updates: int) -> tuple[float, float]:
    from stable_baselines3 import DQN

    def make(learning_starts: int, target_interval: int):
        return DQN(
            "MlpPolicy",
            gym.make("crosswalk-v0"),
            learning_rate=cfg.learning_rate,
            buffer_size=cfg.buffer_size,
            learning_starts=learning_starts,
            batch_size=cfg.batch_size,
            gamma=cfg.gamma,
            train_freq=cfg.train_freq,
            gradient_steps=cfg.gradient_steps,
            target_update_interval=target_interval,
            exploration_fraction=cfg.exploration_fraction,
            max_grad_norm=cfg.max_grad_norm,
            policy_kwargs=sb3_policy_kwargs(cfg),
            seed=cfg.seed,
            device="cpu",
            verbose=0,
        )

    model = make(10**9, cfg.target_update_interval)
    model.learn(2000)
    start = time.perf_counter()
    model.train(gradient_steps=updates, batch_size=cfg.batch_size)
    updates_only = updates / (time.perf_counter() - start)
    model = make(cfg.learning_starts, cfg.target_update_interval)
    start = time.perf_counter()
    model.learn(cfg.learning_starts + updates)
    loop = model._n_updates / (time.perf_counter() - start)
    return updates_only, loop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=3000)
    parser.add_argument("--hidden", default="64,64")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--encoder", default="mlp", choices=("mlp", "deep-sets"))
    args = parser.parse_args()
    require("stable_baselines3", "bench")
    torch.set_num_threads(1)
    cfg = DQNConfig(
        hidden_sizes=tuple(int(h) for h in args.hidden.split(",")),
        batch_size=args.batch,
        learning_starts=1000,
        double_dqn=False,  # SB3's DQN is vanilla
        target_update_interval=1000,
        buffer_size=50_000,
        encoder=args.encoder,
        dueling=False,  # SB3 has no dueling head
    )
    rows = {"hcdqn": [], "stable-baselines3": []}
    for _ in range(args.repeats):  # interleaved, so machine noise hits both alike
        rows["hcdqn"].append(ours(cfg, args.updates))
        rows["stable-baselines3"].append(sb3(cfg, args.updates))
    network = f"MLP {args.hidden}" if args.encoder == "mlp" else f"{args.encoder} encoder, MLP {args.hidden}"
    print(f"DQN gradient updates/s on crosswalk-v0, {network}, batch {args.batch}, 1 torch thread, median of {args.repeats}")
    print(f"  {'':20s} {'updates only':>14s} {'training loop':>14s}")
    med = {k: np.median(np.array(v), axis=0) for k, v in rows.items()}
    for name, (u, loop) in med.items():
        print(f"  {name:20s} {u:14.1f} {loop:14.1f}")
    print(f"ratio hcdqn / SB3: updates only {med['hcdqn'][0] / med['stable-baselines3'][0]:.2f}x, "
          f"training loop {med['hcdqn'][1] / med['stable-baselines3'][1]:.2f}x (target: updates only >= 1.5x)")


if __name__ == "__main__":
    main()
