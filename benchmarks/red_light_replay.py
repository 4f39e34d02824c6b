"""The policy steps before a DQN or PQN cell's first red-light runs, with its Q-values: what the
network expected of each action as it came to the red. Episodes of a signalised scene as
``benchmarks/red_light_runs.py`` plays them (the recipe-search seeds, 3,000,000 + i).

    python benchmarks/red_light_replay.py CELL [--env crosswalk-v0] [--scene signalised] [--runs 3] [--steps 12] [--episodes 200]

Each row: the time at the start of the policy step, the distance from the front bumper to the
stop line, the speed, the cars' light and the seconds to its change, the Q-value of each action
(accelerations in m/s^2) and the acceleration taken.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from hcdqn.errors import ConfigError
from hcdqn.experiment import make_env
from hcdqn.experiment.benchmark import Pair, pair_config
from hcdqn.experiment.configs import crossing_env, resolved_env_config
from hcdqn.experiment.evaluation import RECIPE_SEED_BASE
from hcdqn.experiment.folder import CellFolder
from hcdqn.experiment.kinds import AGENT_KINDS, agent_kind
from hcdqn.experiment.policies import load_policy
from hcdqn.traffic_signal import ran_red_light, stop_line

SCENES = ("signalised", "signalised_violators")
ENVS = ("crosswalk-v0", "sumo-crosswalk-v0")
KINDS = ("dqn", "pqn")  # one network over the observation (dqn-svo's takes an angle too)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cell", metavar="CELL", help="a DQN or PQN cell folder (results/<name>/cells/<run_id>)")
    parser.add_argument("--env", default="crosswalk-v0", choices=ENVS)
    parser.add_argument("--scene", default="signalised", choices=SCENES)
    parser.add_argument("--runs", type=int, default=3, help="red-light runs to show")
    parser.add_argument("--steps", type=int, default=12, help="policy steps shown up to each run")
    parser.add_argument("--episodes", type=int, default=200, help="episodes searched for runs")
    args = parser.parse_args()
    for flag, value in (("--runs", args.runs), ("--steps", args.steps), ("--episodes", args.episodes)):
        if value < 1:
            raise ConfigError(f"{flag} = {value} is invalid; allowed: an integer >= 1")
    torch.set_num_threads(1)
    folder = CellFolder(Path(args.cell))
    policy = load_policy(args.cell)  # checks the folder, its spaces and backends as hcdqn benchmark does
    info = folder.info(tuple(AGENT_KINDS))
    if info["cell"]["agent"] not in KINDS:
        raise ConfigError(f"CELL {args.cell}: agent {info['cell']['agent']!r} is invalid; allowed: a cell of {', '.join(KINDS)}")
    network = agent_kind(info["cell"]["agent"]).load(folder, info)  # the network it is evaluated with
    config = pair_config(policy, Pair(args.cell, None, None, args.env, args.scene, args.episodes, RECIPE_SEED_BASE, 45.0))
    policy.actor(resolved_env_config(args.env, config))  # its spaces match the env's
    env = make_env(args.env, config)
    accelerations = crossing_env(env).task.accelerations
    print(f"{args.cell} on {args.env} {args.scene}; Q-values of the accelerations {accelerations} m/s^2")
    shown = 0
    try:
        for i in range(args.episodes):
            obs, _ = env.reset(seed=RECIPE_SEED_BASE + i)
            done, steps = False, []
            while not done and shown < args.runs:
                before = crossing_env(env).last_snapshot
                q = network.q_values(obs)[0]
                action = int(q.argmax())
                light = before.signal.car if before.signal is not None else "none"
                change = before.signal.to_change_s if before.signal is not None else float("nan")
                steps.append(f"  t {before.time_s:5.1f} s  to the line {stop_line(before) - before.ego.s:6.1f} m  "
                             f"v {before.ego.speed:5.2f} m/s  {light:6s} {change:4.1f} s  Q {np.round(q, 2)}  "
                             f"a {accelerations[action]:+.0f}")  # fmt: skip
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
                if ran_red_light(before, crossing_env(env).last_snapshot):
                    shown += 1
                    print(f"episode {i} (seed {RECIPE_SEED_BASE + i}): ran the red in the step from {before.time_s:.1f} s")
                    print("\n".join(steps[-args.steps:]))
            if shown >= args.runs:
                break
    finally:
        env.close()
    if not shown:
        print(f"no red-light run in {args.episodes} episodes")


if __name__ == "__main__":
    try:
        main()
    except ConfigError as exc:
        raise SystemExit(f"red_light_replay.py: error: {exc}") from None
