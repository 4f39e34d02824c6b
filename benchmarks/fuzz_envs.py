"""Long fuzzing: random valid scenario configs (per-episode distributions and scene mixtures
among them) and random actions, on each backend.
Checks: no exception, no NaN or inf in observations, rewards or info, observations
inside observation_space. The short version runs in the tests (tests/test_reliability.py).

    python benchmarks/fuzz_envs.py [--steps 100000] [--env crosswalk-v0 sumo-crosswalk-v0 sumo-intersection-v0]
"""

from __future__ import annotations

import argparse
import math
import time

import gymnasium as gym
import numpy as np

import hcdqn  # noqa: F401
from hcdqn.scenario import scenario_overrides


def random_config(rng: np.random.Generator, env_id: str) -> dict:
    low, high = sorted(rng.integers(0, 6, size=2).tolist())
    a0, a1 = sorted(rng.uniform(0, 20, size=2).tolist())
    v0, v1 = sorted(rng.uniform(0, 13.8, size=2).tolist())
    config = {
        "pedestrians": {
            "count": [low, high] if rng.random() < 0.7 else {"choice": [[low, low], [high, high]]},
            "arrival_window_s": [a0, a1],
            "speed_mean_mps": float(rng.uniform(0.3, 3.0)) if rng.random() < 0.7 else {"uniform": [0.8, 2.5]},
            "speed_sd_mps": float(rng.uniform(0, 1)),
            "hesitation": bool(rng.random() < 0.5),
            "safe_step_off": bool(rng.random() < 0.5),
            "type_mix": {"cautious": float(rng.random()), "average": float(rng.random()), "distracted": float(rng.random()) + 0.01},
            "gap_model": "normal" if rng.random() < 0.3 else "types",
            "yield_cue": bool(rng.random() < 0.3),
        },
        "ego": {"initial_speed_mps": [v0, v1]},
        "svo": {"angle_deg": float(rng.uniform(-90, 90))},
        "observation": {"pedestrians": int(rng.integers(1, 11))},
        "action": {"accelerations_mps2": "paper" if rng.random() < 0.3 else "default"},
        "duration_s": float(rng.uniform(5, 60)),
        "traffic": {"oncoming_vehicles": int(rng.integers(0, 4))},
    }
    if env_id != "sumo-intersection-v0":
        config["pedestrians"]["jaywalker_fraction"] = float(rng.random() * 0.5)
        config["pedestrians"]["jaywalk_offset_m"] = [20.0, 20.0]
        positions = [60.0, 120.0, 160.0]
        config["crosswalk"] = {"position_m": positions[int(rng.integers(3))] if rng.random() < 0.7 else {"choice": positions}}
    else:
        config["sumo"] = {"route": {"choice": ["straight", "left", "right"]}, "background_vehicles": int(rng.integers(0, 4))}
    if rng.random() < 0.2:  # a scene mixture instead of the keys above
        mix = scenario_overrides("train_mix_intersection" if env_id == "sumo-intersection-v0" else "train_mix")
        config = {"scenes": mix["scenes"], "observation": config["observation"]}
    return config


def finite(value) -> bool:
    if isinstance(value, dict):
        return all(finite(v) or (isinstance(v, float) and math.isnan(v)) for v in value.values())
    if isinstance(value, (float, np.floating)):
        return math.isfinite(value)
    return True


def fuzz(env_id: str, steps: int, seed: int) -> tuple[int, int, float]:
    rng = np.random.default_rng(seed)
    done_steps = episodes = 0
    start = time.perf_counter()
    while done_steps < steps:
        env = gym.make(env_id, config=random_config(rng, env_id))
        try:
            obs, info = env.reset(seed=int(rng.integers(1 << 30)))
            for _ in range(int(rng.integers(1, 6))):  # a few episodes per config
                done = False
                while not done:
                    assert env.observation_space.contains(obs), (env_id, obs)
                    obs, reward, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
                    assert math.isfinite(reward) and np.all(np.isfinite(obs)) and finite(info), (env_id, reward, info)
                    done_steps += 1
                    done = terminated or truncated
                episodes += 1
                obs, info = env.reset()
        finally:
            env.close()
    return done_steps, episodes, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--env", nargs="+", default=["crosswalk-v0", "sumo-crosswalk-v0", "sumo-intersection-v0"])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for env_id in args.env:
        steps, episodes, wall = fuzz(env_id, args.steps, args.seed)
        print(f"{env_id}: {steps} steps, {episodes} episodes, {wall:.0f} s: no exception, no NaN/inf, observations in space")


if __name__ == "__main__":
    main()
