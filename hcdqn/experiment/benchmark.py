"""``hcdqn benchmark POLICY``: any policy on a named, versioned suite of scenes, into a results folder.

A suite lists (env, scene) pairs, the episodes of each (evaluation seeds 1,000,000 + i, the
same for every policy), its scripted edge cases (``hcdqn.experiment.edge_cases``: scenes named
``edge:<case>``, on the env's default scene) and the SVO angle of the ``return`` column. A
policy sees each scene with its own observation and action sections (an hcdqn cell's; the env's
defaults otherwise). Each pair's episodes are one evaluation of the store, committed when the
pair finishes: a kill keeps the pairs done, and a rerun into the same folder skips them (they are
the same by content: the policy's files, its name and seed, the suite, the env, the scene and
the episodes).
"""

from __future__ import annotations

import concurrent.futures
import functools
import multiprocessing
from dataclasses import asdict, dataclass, replace

import pandas as pd
import torch

from hcdqn.errors import ConfigError
from hcdqn.experiment.configs import (
    env_config,
    make_env,
    merge_tables,
    resolved_env_config,
    scene_identity,
    with_scene,
)
from hcdqn.experiment.edge_cases import EDGE_CASES, EDGE_PREFIX, EdgeCase
from hcdqn.experiment.evaluation import (
    EVAL_SEED_BASE,
    act_in_blocks,
    play_episodes,
    with_source,
)
from hcdqn.experiment.policies import BenchmarkPolicy, load_policy
from hcdqn.registration import BACKENDS
from hcdqn.results import ensure_writable
from hcdqn.store import ResultsStore, content_key
from hcdqn.svo import svo_mix

CROSSWALK_SCENES = ("default", "crowd", "runners", "distracted", "near_crosswalk", "far_crosswalk", "jaywalkers", "oncoming")
INTERSECTION_SCENES = ("route_straight", "route_left", "route_right", "route_straight_traffic", "route_left_traffic",
                       "route_right_traffic", "crowd", "runners", "distracted")  # fmt: skip
LOCKSTEP_ENVS = 16  # highway-env episodes played at once, the policy acting for all in one call (SUMO: one)


@dataclass(frozen=True)
class Suite:
    name: str  # with its version: a changed suite is a new name
    pairs: tuple[tuple[str, str], ...]  # (env id, scene)
    episodes: int = 500
    svo_deg: float = 45.0  # the angle of the rows' return (collisions and success do not depend on it)
    seed_base: int = EVAL_SEED_BASE
    edge_cases: tuple[tuple[str, str], ...] = ()  # (env id, case name): played in full whatever --episodes says


RANDOM_PAIRS = tuple(
    [(env, scene) for env in ("crosswalk-v0", "sumo-crosswalk-v0") for scene in CROSSWALK_SCENES]
    + [("sumo-intersection-v0", scene) for scene in INTERSECTION_SCENES]
)
# last_moment not on SUMO: its pedestrian walks in to the crossing first, and SUMO holds it there while the car is close
V2_EDGE_CASES = tuple((env, case) for env in ("crosswalk-v0", "sumo-crosswalk-v0") for case in ("steps_out", "last_moment", "from_the_left")
                      if not (env == "sumo-crosswalk-v0" and case == "last_moment"))  # fmt: skip
REALISM_PAIRS = tuple((env, scene) for env in ("crosswalk-v0", "sumo-crosswalk-v0", "sumo-intersection-v0")
                      for scene in ("occluded", "noisy", "groups"))  # fmt: skip
SIGNAL_PAIRS = tuple((env, scene) for env in ("crosswalk-v0", "sumo-crosswalk-v0") for scene in ("signalised", "signalised_violators"))
SUITES = {
    "suite-v1": Suite("suite-v1", RANDOM_PAIRS),
    "suite-v2": Suite("suite-v2", RANDOM_PAIRS, edge_cases=V2_EDGE_CASES),
    "suite-v3": Suite("suite-v3", RANDOM_PAIRS + REALISM_PAIRS, edge_cases=(  # parked cars, perception, groups
        *V2_EDGE_CASES, ("crosswalk-v0", "occluded"), ("sumo-crosswalk-v0", "occluded"))),
}
SUITES["suite-v4"] = Suite("suite-v4", SUITES["suite-v3"].pairs + SIGNAL_PAIRS, edge_cases=SUITES["suite-v3"].edge_cases)  # and signals
DEFAULT_SUITE = "suite-v2"  # the leaderboard's (docs/leaderboard.md)


def suite_pairs(suite: Suite) -> list[tuple[str, str]]:
    """Every (env, scene) of `suite`: its random scenes, then its edge cases (``edge:<case>``)."""
    return [*suite.pairs, *((env, EDGE_PREFIX + case) for env, case in suite.edge_cases)]


def suite_named(name: str) -> Suite:
    if name not in SUITES:
        raise ConfigError(f"--suite = {name!r} is invalid; allowed: one of {', '.join(SUITES)}")
    return SUITES[name]


@dataclass(frozen=True)
class Pair:
    """One (env, scene) of a suite for one policy: everything a worker needs to play it."""

    policy: str  # POLICY as given
    name: str | None
    sb3_class: str | None
    env_id: str
    scene: str
    episodes: int
    seed_base: int
    svo_deg: float
    identity: str = ""  # the content key of the policy's identity, checked where it is loaded again

    @property
    def edge_case(self) -> EdgeCase | None:
        return EDGE_CASES[self.scene.removeprefix(EDGE_PREFIX)] if self.scene.startswith(EDGE_PREFIX) else None


def pair_config(policy: BenchmarkPolicy, pair: Pair) -> dict:
    """The env config of `pair` for `policy`: its sections, the scene's keys over them (an edge
    case's: the default scene's, and its own), the angle."""
    scene = "default" if pair.edge_case else pair.scene
    config = with_scene(policy.sections, scene, pair.env_id)
    if pair.edge_case:
        config = merge_tables(config, pair.edge_case.scene_keys())
    return policy.env_config(env_config(pair.env_id, config, pair.svo_deg))


def pair_scene(pair: Pair, config: dict) -> tuple[dict, list[dict] | None]:
    """The scene identity of `pair` under `config`, and its episodes' reset options (edge cases;
    None for random episodes). An edge case's identity holds its scripted episodes."""
    scene = scene_identity(pair.env_id, pair.scene, config)
    if not pair.edge_case:
        return scene, None
    options = pair.edge_case.episodes(resolved_env_config(pair.env_id, config))
    keys = {**scene["keys"], "scripted_episodes": options}
    return {"name": pair.scene, "keys": keys, "scene_id": content_key({"env_id": pair.env_id, "keys": keys})}, options


def lockstep_actor(policy: BenchmarkPolicy, resolved: dict):
    """`policy`'s actor in env config `resolved`, a network's fed fixed blocks of ``LOCKSTEP_ENVS``
    rows (``act_in_blocks``): an episode's actions whatever is played beside it."""
    actor = policy.actor(resolved)
    return functools.partial(act_in_blocks, actor, LOCKSTEP_ENVS) if policy.in_blocks else actor


def play_pair(pair: Pair) -> list[dict]:
    """The metrics of `pair`'s episodes (a worker's job: the policy is loaded here)."""
    torch.set_num_threads(1)
    policy = load_policy(pair.policy, pair.name, pair.sb3_class, pair.svo_deg)
    if pair.identity and content_key(policy.identity) != pair.identity:
        raise ConfigError(f"POLICY {pair.policy}: changed on disk during the benchmark; allowed: a policy left as it is until the run ends")
    config = pair_config(policy, pair)
    actor = lockstep_actor(policy, resolved_env_config(pair.env_id, config))
    n_envs = 1 if BACKENDS[pair.env_id] == "sumo" else min(LOCKSTEP_ENVS, pair.episodes)  # one libsumo simulation per process
    envs = [make_env(pair.env_id, config) for _ in range(n_envs)]
    try:
        return play_episodes(lambda _, obs: actor(obs), envs, pair.episodes, pair.seed_base, pair_scene(pair, config)[1])
    finally:
        for env in envs:
            env.close()


def run_benchmark(
    policy_text: str, out, suite_name: str = DEFAULT_SUITE, envs: list[str] | None = None, episodes: int | None = None,
    name: str | None = None, seed: int | None = None, sb3_class: str | None = None, workers: int = 1, command: list[str] | None = None,
    progress=print,
) -> pd.DataFrame:  # fmt: skip
    """Benchmark `policy_text` on the suite (only `envs` of it, if given) into the folder `out`;
    its summary rows (one per env and scene). `seed`: the policy's training seed (default: an
    hcdqn cell's own, else 0)."""
    suite = suite_named(suite_name)
    if envs:
        unknown = [e for e in envs if e not in {env for env, _ in suite.pairs}]
        if unknown:
            allowed = ", ".join(dict.fromkeys(env for env, _ in suite.pairs))
            raise ConfigError(f"--envs {unknown[0]!r} is not in {suite.name}; allowed: {allowed}")
    if episodes is not None and episodes < 1:
        raise ConfigError(f"--episodes = {episodes} is invalid; allowed: an integer >= 1")
    if workers < 1:
        raise ConfigError(f"--workers = {workers} is invalid; allowed: an integer >= 1")
    torch.set_num_threads(1)
    policy = load_policy(policy_text, name, sb3_class, suite.svo_deg)
    seed = seed if seed is not None else policy.seed if policy.seed is not None else 0
    n = episodes or suite.episodes
    wanted = [(env, scene) for env, scene in suite_pairs(suite) if not envs or env in envs]
    left_out = sorted({env for env, _ in wanted if BACKENDS[env] not in policy.backends})
    if len(left_out) == len({env for env, _ in wanted}):
        raise ConfigError(f"POLICY {policy_text}: runs on no env of the benchmark ({', '.join(left_out)}); allowed: --envs of its backends")
    policy_key = content_key(policy.identity)
    pairs = [Pair(policy_text, name, sb3_class, env, scene, n, suite.seed_base, suite.svo_deg, policy_key)
             for env, scene in wanted if env not in left_out]  # fmt: skip
    pairs = [replace(p, episodes=p.edge_case.count) if p.edge_case else p for p in pairs]  # an edge case plays its whole grid
    identity = {"policy": policy.identity, "name": policy.name, "seed": seed}
    cell_key = content_key(identity)
    run_id = f"{suite.name}__{policy.name}__seed{seed}__{cell_key[:8]}"
    evaluations = {}
    for pair in pairs:  # every pair's config and spaces checked before any episode runs
        config = pair_config(policy, pair)
        policy.actor(resolved_env_config(pair.env_id, config))
        record = {"cell_key": cell_key, "run_id": run_id, "env_id": pair.env_id, "scene": pair_scene(pair, config)[0],
                  "episodes": pair.episodes, "seed_base": suite.seed_base, "angles": [suite.svo_deg], "rows": []}  # fmt: skip
        evaluations[pair] = with_source(record, suite.name)
    store = ResultsStore.open(ensure_writable(out), "evaluations")
    try:
        if store.meta()["kind"] == "experiment":
            raise ConfigError(f"--out {out}: holds an experiment's results (its agents' rows would pool with the policy's); allowed: another --out")
        others = {key: run for key, run in store.cells_named(policy.name, seed).items() if key != cell_key}
        if others:
            raise ConfigError(f"--out {out}: holds another policy named {policy.name!r} with seed {seed} ({next(iter(others.values()))}); "
                              "allowed: another --name, another --seed or another --out")  # fmt: skip
        done = store.evaluation_keys()
        todo = [p for p in pairs if evaluations[p]["eval_key"] not in done]
        for pair in todo:
            store.check_evaluation(evaluations[pair])
        store.begin_invocation({"benchmark": {"policy": policy_text, "name": policy.name, "seed": seed, "identity": identity,
                                              "suite": asdict(suite), "envs": envs or [], "episodes": n}}, command)  # fmt: skip
        progress(f"hcdqn benchmark: {policy.name} on {suite.name}, {len(pairs)} env-scene pairs x {n} episodes"
                 + (" (edge cases: their scripted ones)" if any(p.edge_case for p in pairs) else "")
                 + (f" ({len(pairs) - len(todo)} already in {out})" if len(todo) < len(pairs) else "")
                 + (f"; left out: {', '.join(left_out)} (not its backend)" if left_out else ""))  # fmt: skip
        for pair, metrics in played(todo, workers):
            rows = [{"run_id": run_id, "env_id": pair.env_id, "backend": BACKENDS[pair.env_id], "agent": policy.name,
                     "svo_deg": suite.svo_deg, "seed": seed, "scene": pair.scene, "episode": i,
                     **m, "return": svo_mix(m["return_ego"], m["return_ped"], suite.svo_deg)} for i, m in enumerate(metrics)]  # fmt: skip
            store.record_evaluation({**evaluations[pair], "rows": rows})
            store.export()  # the CSVs follow every commit
            collisions = sum(m["collision"] for m in metrics) / len(metrics)
            success = sum(m["success"] for m in metrics) / len(metrics)
            progress(f"  {pair.env_id:22s} {pair.scene:24s} collisions {collisions:6.1%}  success {success:6.1%}")
        summary = store.export()
    finally:
        store.close()
    return summary[summary["agent"] == policy.name]  # its rows, with its other seeds' (one name is one policy per seed)


def played(pairs: list[Pair], workers: int):
    """(pair, its episodes' metrics) as each finishes: in this process, or in `workers` spawned ones."""
    if workers == 1 or len(pairs) <= 1:
        for pair in pairs:
            yield pair, play_pair(pair)
        return
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context, max_tasks_per_child=1) as pool:
        futures = {pool.submit(play_pair, pair): pair for pair in pairs}
        try:
            for future in concurrent.futures.as_completed(futures):
                yield futures[future], future.result()
        except BaseException:
            for future in futures:
                future.cancel()
            raise
