"""When in the red a policy runs red lights: its episodes of the signalised scenes, played as
``hcdqn benchmark`` plays them but on the recipe-search seeds (3,000,000 + i), each red-light run
(``hcdqn.traffic_signal.ran_red_light``) classed by the red left when its policy step began.

    python benchmarks/red_light_runs.py POLICY [POLICY ...] [--envs crosswalk-v0,sumo-crosswalk-v0] [--episodes 200]

POLICY is anything ``hcdqn benchmark`` takes (a cell folder, an SB3 .zip, ...); an env that is not
of its backend is left out, as ``hcdqn benchmark`` leaves it out. A run is counted,
as the metric counts it, in a policy step that began with the cars' light red; "after the change"
marks those in which the bumper crossed the line (linearly between the two snapshots) only after
the light had turned green within that step; "first 4 s of red" and "last 2 s of red" are measured
in the scene's red (``signal``: all-red, WALK and clearance).
"""

from __future__ import annotations

import argparse
import collections

import numpy as np
import torch

from hcdqn.errors import ConfigError
from hcdqn.experiment import make_env
from hcdqn.experiment.benchmark import Pair, lockstep_actor, pair_config
from hcdqn.experiment.configs import crossing_env, resolved_env_config
from hcdqn.experiment.evaluation import RECIPE_SEED_BASE
from hcdqn.experiment.policies import BenchmarkPolicy, load_policy
from hcdqn.registration import BACKENDS
from hcdqn.traffic_signal import ran_red_light, stop_line

SCENES = ("signalised", "signalised_violators")
SIGNAL_ENVS = ("crosswalk-v0", "sumo-crosswalk-v0")  # the envs these scenes run on
CLASSES = ("first 4 s of red", "mid red", "last 2 s of red", "after the change")


def red_class(previous, current, red_s: float) -> str:
    """When in the cars' red of `red_s` seconds the run of this policy step happened."""
    left = previous.signal.to_change_s
    into = (stop_line(current) - previous.ego.s) / (current.ego.s - previous.ego.s) * (current.time_s - previous.time_s)
    if into > left:
        return "after the change"
    return "last 2 s of red" if left <= 2.0 else "first 4 s of red" if left >= red_s - 4.0 else "mid red"


def red_light_runs(policy: BenchmarkPolicy, text: str, env_id: str, scene: str, episodes: int,
                   seed_base: int) -> tuple[collections.Counter, list[float]]:  # fmt: skip
    """The classes of `policy`'s (POLICY `text`) red-light runs in `episodes` episodes, and its speeds when each step began."""
    config = pair_config(policy, Pair(text, None, None, env_id, scene, episodes, seed_base, 45.0))
    resolved = resolved_env_config(env_id, config)
    actor = lockstep_actor(policy, resolved)
    red_s = sum(resolved["signal"][key] for key in ("all_red_s", "walk_s", "clearance_s"))  # the cars' red
    env = make_env(env_id, config)
    classes, speeds = collections.Counter(), []
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed_base + i)
            done = False
            while not done:
                previous = crossing_env(env).last_snapshot
                obs, _, terminated, truncated, _ = env.step(int(actor(obs[None])[0]))
                current, done = crossing_env(env).last_snapshot, terminated or truncated
                if ran_red_light(previous, current):
                    classes[red_class(previous, current, red_s)] += 1
                    speeds.append(previous.ego.speed)
    finally:
        env.close()
    return classes, speeds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policies", nargs="+", metavar="POLICY")
    parser.add_argument("--envs", default="crosswalk-v0,sumo-crosswalk-v0")
    parser.add_argument("--episodes", type=int, default=200)
    args = parser.parse_args()
    envs = [e.strip() for e in args.envs.split(",") if e.strip()]
    for env_id in envs:
        if env_id not in SIGNAL_ENVS or envs.count(env_id) > 1:
            raise ConfigError(f"--envs: {env_id!r} is invalid; allowed: distinct envs of {', '.join(SIGNAL_ENVS)} (the signalised scenes' envs)")
    if not envs:
        raise ConfigError(f"--envs: {args.envs!r} is invalid; allowed: distinct envs of {', '.join(SIGNAL_ENVS)} (the signalised scenes' envs)")
    if args.episodes < 1:
        raise ConfigError(f"--episodes = {args.episodes} is invalid; allowed: an integer >= 1")
    torch.set_num_threads(1)
    total = collections.Counter()
    runs = played = 0
    for text in args.policies:
        policy = load_policy(text)  # once per policy, for every env and scene
        if not any(BACKENDS[env_id] in policy.backends for env_id in envs):
            raise ConfigError(f"POLICY {text}: runs on no env of --envs ({', '.join(envs)}); allowed: --envs of its backends")
        for env_id in envs:
            if BACKENDS[env_id] not in policy.backends:
                print(f"{text} {env_id}: left out (not its backend)", flush=True)
                continue
            for scene in SCENES:
                classes, speeds = red_light_runs(policy, text, env_id, scene, args.episodes, RECIPE_SEED_BASE)
                n = sum(classes.values())
                runs, played = runs + n, played + args.episodes
                total.update(classes)
                shown = ", ".join(f"{c} {classes[c]}" for c in CLASSES if classes[c])
                speed = f"; median speed {np.median(speeds):.1f} m/s" if speeds else ""
                print(f"{text} {env_id} {scene}: {n} runs in {args.episodes} episodes ({shown or 'none'}){speed}", flush=True)
    print(f"all: {runs} runs in {played} episodes: " + ", ".join(f"{c} {total[c] / max(runs, 1):.0%}" for c in CLASSES))


if __name__ == "__main__":
    try:
        main()
    except ConfigError as exc:
        raise SystemExit(f"red_light_runs.py: error: {exc}") from None
