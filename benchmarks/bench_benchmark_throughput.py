"""Evaluation throughput of ``hcdqn benchmark`` against ``hcdqn evaluate``'s loop, per env and
scene, side by side in one run: episodes per second of the same policy on the same episodes
(seeds 1,000,000 + i), in this one process.

    python benchmarks/bench_benchmark_throughput.py [--policy rule:yield] [--episodes 100]

``evaluate`` plays a scene's episodes one after another on one env, the policy acting for one
observation at a time; the benchmark plays 16 highway-env episodes at once, the policy acting for
all of them in one call (SUMO: one env, as libsumo runs one simulation per process). The
benchmark's episodes are checked to be the ones ``evaluate`` played.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import hcdqn  # noqa: F401
from hcdqn.experiment import EVAL_SEED_BASE, evaluate
from hcdqn.experiment.benchmark import SUITES, Pair, pair_config, play_pair
from hcdqn.experiment.configs import resolved_env_config
from hcdqn.experiment.policies import load_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="rule:yield")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--pairs", default="crosswalk-v0:default,crosswalk-v0:crowd,sumo-crosswalk-v0:default,sumo-intersection-v0:route_left",
                        help="env:scene pairs of suite-v1, comma-separated")  # fmt: skip
    args = parser.parse_args()
    torch.set_num_threads(1)
    suite = SUITES["suite-v1"]
    policy = load_policy(args.policy, svo_deg=suite.svo_deg)
    print(f"{args.policy}, {args.episodes} episodes per pair: episodes/s of hcdqn evaluate's loop and of hcdqn benchmark")
    ratios, differing = [], 0
    for text in args.pairs.split(","):
        env_id, scene = text.split(":")
        pair = Pair(args.policy, None, None, env_id, scene, args.episodes, EVAL_SEED_BASE, suite.svo_deg)
        config = pair_config(policy, pair)
        actor = policy.actor(resolved_env_config(env_id, config))
        start = time.perf_counter()
        one_by_one = evaluate(lambda _, obs, actor=actor: actor(obs), env_id, [config], [env_id], args.episodes)[0]
        evaluate_s = time.perf_counter() - start
        start = time.perf_counter()
        lockstep = play_pair(pair)
        benchmark_s = time.perf_counter() - start
        same = all(np.isclose(a["ego_travel_time_s"], b["ego_travel_time_s"], equal_nan=True) and a["collision"] == b["collision"]
                   for a, b in zip(one_by_one, lockstep))  # fmt: skip (a collision's travel time is NaN)
        differing += not same
        ratios.append(evaluate_s / benchmark_s)
        print(f"  {env_id:22s} {scene:16s} evaluate {args.episodes / evaluate_s:7.1f}/s  benchmark {args.episodes / benchmark_s:7.1f}/s"
              f"  ratio {ratios[-1]:5.2f}x  same episodes: {same}")  # fmt: skip
    print(f"median ratio {np.median(ratios):.2f}x over {len(ratios)} pairs")
    if differing:
        raise SystemExit(f"{differing} pairs played other episodes than evaluate did")


if __name__ == "__main__":
    main()
