"""How a policy's episodes fail: each episode that is not a success, classed by how it ended, with
the episode seeds of each class, to replay.

    python benchmarks/failures.py POLICY [POLICY ...] [--env crosswalk-v0] [--scene default]
        [--episodes 500] [--episode-seeds validation] [--show 5]

POLICY is anything ``hcdqn benchmark`` takes (a cell folder, an SB3 .zip, a TorchScript file such
as ``bench_time_to_policy.py --save`` writes, ``rule:NAME``, ...), played as ``hcdqn benchmark``
plays it, one episode after another. The classes:

- ``collision``: the car touched a pedestrian;
- ``ran a red light``: a red-light run, without a collision;
- ``timed out before / on / after the crosswalk``: where the car was when the time ran out, against
  the first crosswalk of its route that its rear had not cleared (on it: the front bumper beyond
  the near edge; on a route with several, "crosswalk 2 of 2" and "after the last crosswalk"),
  ``standing`` below 0.1 m/s, and ``no pedestrian in view`` where its last observation held none.

The episodes are the recipe-search seeds 3,000,000 + i (``--episode-seeds validation``), or the
evaluation seeds 1,000,000 + i (``evaluation``: the bar's episodes of ``bench_time_to_policy.py``,
to look at, never to choose a recipe on). An edge case (``--scene edge:NAME``) plays its grid.
"""

from __future__ import annotations

import argparse
import collections

import torch

from hcdqn.errors import ConfigError
from hcdqn.experiment import make_env
from hcdqn.experiment.benchmark import Pair, lockstep_actor, pair_config, pair_scene
from hcdqn.experiment.configs import crossing_env, resolved_env_config
from hcdqn.experiment.evaluation import EPISODE_SEED_BASES
from hcdqn.experiment.policies import BenchmarkPolicy, load_policy
from hcdqn.experiment.edge_cases import EDGE_CASES, EDGE_PREFIX
from hcdqn.interface import ObservationLayout
from hcdqn.registration import BACKENDS

STANDING_MPS = 0.1


def failure(metrics: dict, truncated: bool, snapshot, seen: int) -> str | None:
    """How an episode ended if it was not a success (None if it was): its class."""
    if metrics["success"]:
        return None
    if metrics["collision"]:
        return "collision"
    if metrics["red_light_runs"]:
        return "ran a red light"
    if not truncated or not snapshot.crosswalks:
        return "other"
    crosswalks, rear = snapshot.crosswalks, snapshot.ego.s - snapshot.ego.length
    ahead = [i for i, (_, far) in enumerate(crosswalks) if far > rear]  # not cleared (``interface.next_crosswalk``)
    if not ahead:
        where = "after the crosswalk" if len(crosswalks) == 1 else "after the last crosswalk"
    else:
        name = "the crosswalk" if len(crosswalks) == 1 else f"crosswalk {ahead[0] + 1} of {len(crosswalks)}"
        where = f"{'on' if snapshot.ego.s > crosswalks[ahead[0]][0] else 'before'} {name}"
    notes = [note for note, holds in (("standing", snapshot.ego.speed < STANDING_MPS), ("no pedestrian in view", not seen)) if holds]
    return f"timed out {where}" + (f", {', '.join(notes)}" if notes else "")


def failures(policy: BenchmarkPolicy, text: str, env_id: str, scene: str, episodes: int, seed_base: int) -> tuple[dict, int]:
    """The seeds of `policy`'s (POLICY `text`) failed episodes by class, and how many it played."""
    pair = Pair(text, None, None, env_id, scene, episodes, seed_base, 45.0)
    config = pair_config(policy, pair)
    options = pair_scene(pair, config)[1]
    resolved = resolved_env_config(env_id, config)
    layout = ObservationLayout(resolved)
    actor = lockstep_actor(policy, resolved)
    played = len(options) if options is not None else episodes
    classes = collections.defaultdict(list)
    env = make_env(env_id, config)
    try:
        for i in range(played):
            obs, _ = env.reset(seed=seed_base + i, options=options[i] if options is not None else None)
            terminated = truncated = False
            while not (terminated or truncated):
                obs, _, terminated, truncated, info = env.step(int(actor(obs[None])[0]))
            seen = len(layout.decode(obs).pedestrians)
            kind = failure(info["metrics"], truncated and not terminated, crossing_env(env).last_snapshot, seen)
            if kind is not None:
                classes[kind].append(seed_base + i)
    finally:
        env.close()
    return classes, played


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policies", nargs="+", metavar="POLICY")
    parser.add_argument("--env", default="crosswalk-v0")
    parser.add_argument("--scene", default="default")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--episode-seeds", default="validation", choices=tuple(EPISODE_SEED_BASES))
    parser.add_argument("--show", type=int, default=5, help="seeds shown per class")
    args = parser.parse_args()
    if args.env not in BACKENDS:
        raise ConfigError(f"--env {args.env!r} is invalid; allowed: {', '.join(BACKENDS)}")
    for flag, value, least in (("--episodes", args.episodes, 1), ("--show", args.show, 0)):
        if value < least:
            raise ConfigError(f"{flag} = {value} is invalid; allowed: an integer >= {least}")
    if args.scene.startswith(EDGE_PREFIX) and args.scene.removeprefix(EDGE_PREFIX) not in EDGE_CASES:
        raise ConfigError(f"--scene {args.scene!r} is invalid; allowed: a scene, or {', '.join(EDGE_PREFIX + c for c in EDGE_CASES)}")
    torch.set_num_threads(1)
    policies = {text: load_policy(text) for text in args.policies}  # every one checked before any plays
    for text, policy in policies.items():
        if BACKENDS[args.env] not in policy.backends:
            raise ConfigError(f"POLICY {text}: does not run on {args.env}; allowed: an env of its backends ({', '.join(policy.backends)})")
    for text, policy in policies.items():
        classes, played = failures(policy, text, args.env, args.scene, args.episodes, EPISODE_SEED_BASES[args.episode_seeds])
        failed = sum(len(seeds) for seeds in classes.values())
        print(f"{text} {args.env} {args.scene}: {failed} of {played} episodes failed", flush=True)
        for kind, seeds in sorted(classes.items(), key=lambda item: -len(item[1])):
            shown = ", ".join(map(str, seeds[: args.show])) + (", ..." if len(seeds) > args.show else "")
            print(f"  {len(seeds):4d} {kind}" + (f" (seeds {shown})" if args.show else ""), flush=True)


if __name__ == "__main__":
    try:
        main()
    except ConfigError as exc:
        raise SystemExit(f"failures.py: error: {exc}") from None
