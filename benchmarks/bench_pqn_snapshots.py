"""How steady PQN's greedy policy is along training: its network every ``--every`` steps, each
played on the same ``--episodes`` episodes of the recipe-search seeds (3,000,000 + i, neither the
validation's nor the evaluation's), with the step at which one first meets the bar of
``bench_time_to_policy.py`` (at most 1% collisions, at least 95% success). Training seeds
100, 101, ... keep recipe choices off the benchmark's seeds 0-4.

    python benchmarks/bench_pqn_snapshots.py [--env crosswalk-v0] [--seeds 100,101,102,103,104] [--recipe KEY=VALUE,...]
"""

from __future__ import annotations

import argparse
import copy

import numpy as np
import torch

import hcdqn  # noqa: F401
from hcdqn.agents.dqn import make_vector_env
from hcdqn.agents.pqn import PQNConfig, train
from hcdqn.cli import key_values
from hcdqn.errors import ConfigError
from hcdqn.experiment import env_config, make_env, play_episodes
from hcdqn.experiment.evaluation import RECIPE_SEED_BASE
from hcdqn.registration import BACKENDS

MAX_COLLISIONS, MIN_SUCCESS = 0.01, 0.95


def snapshots(env_id: str, config: dict, cfg: PQNConfig, every: int) -> list[tuple[int, torch.nn.Module]]:
    """(step, a copy of the network) every `every` steps and at the end."""
    envs = make_vector_env([lambda: make_env(env_id, config)] * cfg.num_envs, asynchronous=BACKENDS[env_id] == "sumo")
    kept = []
    try:
        train(envs, cfg, validate=lambda agent, _: kept.append((agent.step, copy.deepcopy(agent.q))) or 0.0,
              validation_interval=every, paired_validation=False)  # fmt: skip
    finally:
        envs.close()
    return kept


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="crosswalk-v0")
    parser.add_argument("--seeds", default="100,101,102,103,104")
    parser.add_argument("--budget", type=int, default=60_000)
    parser.add_argument("--every", type=int, default=5_000)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--recipe", default=None, metavar="KEY=VALUE,...", help="keys over PQN's default recipe")
    args = parser.parse_args()
    torch.set_num_threads(1)
    recipe = key_values(args.recipe, "--recipe")
    config = env_config(args.env, {}, 45.0)
    print(f"PQN on {args.env} ({args.recipe or 'default recipe'}): each network over {args.episodes} episodes (seeds {RECIPE_SEED_BASE:,} + i)")
    for seed in (int(s) for s in args.seeds.split(",")):
        cfg = PQNConfig.from_dict({**recipe, "total_steps": args.budget, "seed": seed})
        envs = [make_env(args.env, config) for _ in range(1 if BACKENDS[args.env] == "sumo" else 16)]
        figures, first = [], None
        for step, net in snapshots(args.env, config, cfg, args.every):
            with torch.inference_mode():
                episodes = play_episodes(lambda _, obs, net=net: net(torch.as_tensor(obs)).argmax(1).numpy(), envs, args.episodes, RECIPE_SEED_BASE)
            collisions, success = np.mean([m["collision"] for m in episodes]), np.mean([m["success"] for m in episodes])
            figures.append(f"{step // 1000}k {collisions:.1%}/{success:.1%}")
            if first is None and collisions <= MAX_COLLISIONS and success >= MIN_SUCCESS:
                first = step
        for env in envs:
            env.close()
        print(f"seed {seed}: first at the bar {first if first is not None else 'none'}; collisions/success: {', '.join(figures)}", flush=True)


if __name__ == "__main__":
    try:
        main()
    except ConfigError as exc:
        raise SystemExit(f"bench_pqn_snapshots.py: error: {exc}") from None
