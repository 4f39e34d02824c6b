"""sumo-crosswalk-v0 env steps/s against a raw libsumo loop doing the same work (the same
steps, reads and setSpeed, on the same scene), in one run; also through traci when
eclipse-sumo is installed, and the reset time.

    python benchmarks/bench_sumo_steps.py [--steps 5000]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import time

import gymnasium as gym
import numpy as np

import hcdqn  # noqa: F401
from hcdqn.backends.sumo_env import EGO_ID

HOLD = 3  # 0 m/s^2


def env_steps_per_second(env, steps: int) -> tuple[float, list[int]]:
    """Steps/s holding the speed, and the policy steps after which an episode ended."""
    env.reset(seed=0)
    ends = []
    start = time.perf_counter()
    for i in range(steps):
        _, _, terminated, truncated, _ = env.step(HOLD)
        if terminated or truncated:
            env.reset()
            ends.append(i)
    return steps / (time.perf_counter() - start), ends


def raw_steps_per_second(env, steps: int, ends: list[int]) -> tuple[float, int]:
    """The same work without the env: per policy step, `substeps` x (setSpeed, simulationStep,
    ego speed, distance, collisions, person ids and roads), then each person's position, speed
    and angle. It resets (through the env, so the scenes are the same) after exactly the policy
    steps where the env's episodes ended, so both loops pay for the same number of resets."""
    u = env.unwrapped
    sim, substeps = u.sim, u.substeps
    reset_after = set(ends)
    env.reset(seed=0)  # the same scene, set up by the env
    speed, resets = u.speed, 0
    alive = EGO_ID in sim.vehicle.getIDList()  # the ego is in the simulation (read after every step and reset)
    start = time.perf_counter()
    for i in range(steps):
        for _ in range(substeps):
            if alive:  # never setSpeed on a vehicle that has left (SUMO would raise)
                sim.vehicle.setSpeed(EGO_ID, speed)
            sim.simulationStep()
            alive = EGO_ID in sim.vehicle.getIDList()
            if alive:
                speed = sim.vehicle.getSpeed(EGO_ID)
                sim.vehicle.getDistance(EGO_ID)
            any(EGO_ID in (c.collider, c.victim) for c in sim.simulation.getCollisions())  # the env's collision check
            persons = sim.person.getIDList()
            for p in persons:
                sim.person.getRoadID(p)
            if not alive:
                break
        if alive:
            for p in persons:
                sim.person.getPosition(p)
                sim.person.getSpeed(p)
                sim.person.getAngle(p)
        if i in reset_after or not alive:
            env.reset()
            speed, resets = u.speed, resets + 1
            alive = EGO_ID in sim.vehicle.getIDList()
    return steps / (time.perf_counter() - start), resets


def reset_ms(env, n: int = 50) -> float:
    start = time.perf_counter()
    for i in range(n):
        env.reset(seed=i)
    return 1000 * (time.perf_counter() - start) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    config = {"pedestrians": {"count": [2, 2]}}
    env = gym.make("sumo-crosswalk-v0", config=config)
    ours, raw = [], []
    for _ in range(args.repeats):  # interleaved, so machine noise hits both alike
        rate, ends = env_steps_per_second(env, args.steps)
        ours.append(rate)
        raw_rate, raw_resets = raw_steps_per_second(env, args.steps, ends)
        raw.append(raw_rate)
        if raw_resets != len(ends):
            raise RuntimeError(f"the raw loop reset {raw_resets} times, the env {len(ends)}: not the same work")
    reset = reset_ms(env)
    env.close()
    ours_m, raw_m = float(np.median(ours)), float(np.median(raw))
    print(f"env steps/s (policy steps of {env.unwrapped.substeps} SUMO steps, 2 pedestrians, {len(ends)} resets"
          f" in {args.steps} steps in both loops), median of {args.repeats}")
    print(f"  libsumo raw loop, same work   {raw_m:9.1f}")
    print(f"  sumo-crosswalk-v0 (libsumo)   {ours_m:9.1f}")
    print(f"ratio env / raw libsumo: {ours_m / raw_m:.2f}x (target >= 0.5x)")
    print(f"reset (libsumo load + scene set-up): {reset:.1f} ms (target <= about 20 ms)")
    if importlib.util.find_spec("sumo") is None:
        print("traci: skipped (install the sumo extra: pip install 'hcdqn[sumo]')")
        return
    import sumo
    import traci

    os.environ["PATH"] = os.path.join(sumo.SUMO_HOME, "bin") + os.pathsep + os.environ["PATH"]  # traci runs the binary
    env = gym.make("sumo-crosswalk-v0", config=config)
    env.unwrapped.sim = traci
    steps = max(200, args.steps // 10)
    traci_env, ends = env_steps_per_second(env, steps)
    traci_raw = raw_steps_per_second(env, steps, ends)[0]
    env.close()
    print(f"  sumo-crosswalk-v0 over traci  {traci_env:9.1f}")
    print(f"  traci raw loop, same work     {traci_raw:9.1f}")
    print(f"ratio libsumo env / traci env: {ours_m / traci_env:.1f}x")


if __name__ == "__main__":
    main()
