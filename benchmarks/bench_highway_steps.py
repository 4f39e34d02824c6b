"""Policy steps/s of crosswalk-v0 (random actions, resets included) against the same scene
observed through highway-env's stock pandas-based Kinematics observation, in one run.

    python benchmarks/bench_highway_steps.py [--steps 3000] [--pedestrians 1]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from highway_env.envs.common.observation import observation_factory

import hcdqn  # noqa: F401
from hcdqn.backends.highway_crosswalk import CrosswalkEnv


class StockKinematicsCrosswalk(CrosswalkEnv):
    """The same scene and reward; the observation is highway-env's Kinematics (pedestrians included)."""

    def define_spaces(self) -> None:
        super().define_spaces()
        k = self.config["observation"]["pedestrians"]
        # the reward and metrics still read the env's snapshot, taken at the end of each step
        self.observation_type = observation_factory(self, {"type": "Kinematics", "vehicles_count": 1 + k, "see_behind": True})
        self.observation_space = self.observation_type.space()


def steps_per_second(env: gym.Env, steps: int, seed: int = 0) -> float:
    env.reset(seed=seed)
    env.action_space.seed(seed)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--pedestrians", type=int, default=1, help="pedestrians per episode")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = {"pedestrians": {"count": [args.pedestrians, args.pedestrians], "arrival_window_s": [0.0, 5.0]}}
    ours = gym.make("crosswalk-v0", config=config).unwrapped
    stock = StockKinematicsCrosswalk(config=config)
    intersection = gym.make("intersection-v1").unwrapped
    results = {"crosswalk-v0 (numpy snapshot obs)": [], "same scene, stock Kinematics obs": [], "highway-env intersection-v1": []}
    for _ in range(args.repeats):  # interleaved, so machine noise hits all alike
        results["crosswalk-v0 (numpy snapshot obs)"].append(steps_per_second(ours, args.steps))
        results["same scene, stock Kinematics obs"].append(steps_per_second(stock, args.steps))
        results["highway-env intersection-v1"].append(steps_per_second(intersection, max(50, args.steps // 50)))
    print(f"policy steps/s, random actions, resets included, {args.pedestrians} pedestrian(s), median of {args.repeats}")
    medians = {name: float(np.median(v)) for name, v in results.items()}
    for name, value in medians.items():
        print(f"  {name:38s} {value:9.1f}")
    ratio = medians["crosswalk-v0 (numpy snapshot obs)"] / medians["same scene, stock Kinematics obs"]
    print(f"ratio crosswalk-v0 / stock Kinematics: {ratio:.1f}x (target >= 10x)")


if __name__ == "__main__":
    main()
