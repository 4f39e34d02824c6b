"""Time to a safe policy: wall-clock seconds of training plus validation until a prosocial agent's
greedy policy reaches at most 1% collisions and at least 95% success over 500 evaluation episodes,
for hcdqn's PQN (``--agent dqn``: its DQN) and stable-baselines3's DQN, side by side in one run. Needs the bench extra: pip install -e '.[bench]'.

    python benchmarks/bench_time_to_policy.py [--env crosswalk-v0] [--seeds 0,1,2,3,4] [--budget 100000]

hcdqn's agent runs its default recipe (``PQNConfig()`` or ``DQNConfig()``). SB3's DQN gets hcdqn's
DQN recipe (its hyperparameters, envs and epsilon schedule in absolute steps), twice: with hcdqn's
network (the deep-sets pedestrian encoder as SB3's features extractor, then an MLP 128x128, ReLU;
SB3's DQN has no double DQN and no dueling head, so it gets a plain one) and with SB3's default
``MlpPolicy``. All get the same env and recipe of selection:
every ``--check-every`` steps, greedy validation episodes (timed) ranked by the experiment's
``validation_score`` (``ExperimentSpec.score``) keep the best network so far, as the experiments'
``validation_selection`` does (paired: the network and the best one so far on the same fresh
episodes, ``hcdqn.agents.dqn.keep_if_best``; ``--validation-selection fixed``: seeds
2,000,000 + i every time, against the best score so far). Both libraries' networks act there, and
in the bar's episodes, through the same code: a traced TorchScript copy of the Q-network
(``hcdqn.agents.inference.GreedyQ``; SB3's ``policy.q_net``, whose greedy action is what
``predict(deterministic=True)`` gives). The best network is then checked against
the bar on the 500 evaluation episodes (seeds 1,000,000 + i, not timed; in chunks of 100,
stopped as soon as the bar can no longer be met; played as the validation is: on highway-env
16 envs in lockstep, so a network acts on batches of up to 16 rows, whose last bits can differ
from one row's; on SUMO shared out over a process per core, each with its own env,
``hcdqn.experiment.parallel_play``).
hcdqn trains for at most ``--budget`` steps; SB3 until it reaches the bar or has used 5x hcdqn's
time (``--limit``; 5x its whole run where hcdqn never reached the bar), and then its best figure
is printed.
The summary gives the median and the worst ratio of SB3's time to hcdqn's over the seeds.
``--save DIR`` writes hcdqn's best network of each seed as TorchScript, a POLICY of
``hcdqn benchmark`` and of ``benchmarks/failures.py`` (which classes its failed episodes).
"""

from __future__ import annotations

import argparse
import functools
import os
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from _extras import require

import hcdqn  # noqa: F401
from hcdqn.agents.dqn import DQNAgent, DQNConfig, make_vector_env, train
from hcdqn.agents.inference import GreedyQ
from hcdqn.agents.pedestrian_encoders import PedestrianSetEncoder
from hcdqn.agents.pqn import PQNConfig
from hcdqn.agents.pqn import train as train_pqn
from hcdqn.cli import key_values
from hcdqn.errors import ConfigError
from hcdqn.experiment import EVAL_SEED_BASE, ExperimentSpec, env_config, make_env, play_episodes
from hcdqn.experiment.evaluation import EPISODE_SEED_BASES, validation_seed_base
from hcdqn.experiment.kinds import VALIDATION_ENVS
from hcdqn.experiment.parallel_play import ParallelPlayer
from hcdqn.experiment.spec import VALIDATION_SELECTIONS
from hcdqn.registration import BACKENDS
from hcdqn.results import ensure_writable
from hcdqn.subprocess_env import worker_start_method

SPEC = ExperimentSpec()  # validation_episodes, validation_score and its success floor
BAR_SEED_BASE = EVAL_SEED_BASE  # the bar's episodes; --episode-seeds validation: recipe searches' own
MAX_COLLISIONS, MIN_SUCCESS = 0.01, 0.95


class BarReached(Exception):
    """Ends a run once its best network meets the bar."""


class Clock:
    """Wall time of a run, less the bar checks (which a user would not run)."""

    def __init__(self) -> None:
        self.start, self.excluded = time.perf_counter(), 0.0

    def elapsed(self) -> float:
        return time.perf_counter() - self.start - self.excluded


class Run:
    """One library's run: validation, best network, bar checks and the figures they gave."""

    def __init__(self, name: str, env_id: str, config: dict, episodes: int) -> None:
        self.name, self.env_id, self.config, self.episodes = name, env_id, config, episodes
        self.clock, self.best_score, self.best_policy = Clock(), None, None
        self.validations = 0
        self.checks: list[tuple] = []  # (step, seconds, collision rate, success, episodes)
        self.reached: tuple[int, float] | None = None
        self.sumo = BACKENDS[env_id] == "sumo"
        # validation as the experiments run it: 16 envs in lockstep; on SUMO (one libsumo simulation per
        # process) one env in each of a process per core, each playing its share of the episodes
        self.validation_envs = [] if self.sumo else [make_env(env_id, config) for _ in range(VALIDATION_ENVS)]
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        self.players = ParallelPlayer(functools.partial(make_env, env_id, config), cores) if self.sumo else None

    def close(self) -> None:
        for env in self.validation_envs:
            env.close()
        if self.players is not None:
            self.players.close()

    def play(self, policy: GreedyQ, episodes: int, seed_base: int) -> list[dict]:
        """`policy`'s greedy episodes seed_base + i: on highway-env in lockstep on the validation
        envs, on SUMO shared out over the players' processes."""
        if self.sumo:
            return self.players.play(policy.net, episodes, seed_base)
        return play_episodes(lambda _, obs: policy.act(obs), self.validation_envs, episodes, seed_base)

    def validate(self, policy, episode_set: int) -> tuple[tuple, str]:
        """`policy`'s validation score on episode set `episode_set`, and its figures as text."""
        episodes = self.play(policy, SPEC.validation_episodes, validation_seed_base(episode_set, SPEC.validation_episodes))
        text = (f"{np.mean([m['collision'] for m in episodes]):4.0%} collisions {np.mean([m['success'] for m in episodes]):4.0%} "
                f"success return {np.mean([m['return'] for m in episodes]):6.2f}")  # fmt: skip
        return SPEC.score(episodes, [m["return"] for m in episodes]), text

    def validate_and_check(self, step: int, snapshot) -> None:
        """Validate the network now (`snapshot()`: a ``GreedyQ`` of it), keep it if it is the best so
        far, and check the best one against the bar."""
        paired = SPEC.validation_selection == "paired"
        episode_set = self.validations if paired else 0
        self.validations += 1
        candidate = snapshot()
        score, validation = self.validate(candidate, episode_set)
        if paired and self.best_policy is not None:
            self.best_score, best = self.validate(self.best_policy, episode_set)
            validation += f"; best so far {best}"
        if self.best_score is None or score > self.best_score:
            self.best_score, self.best_policy = score, candidate
        validation = f"validation {validation}"
        seconds = self.clock.elapsed()
        checked = time.perf_counter()
        results = self.check(self.best_policy)
        self.clock.excluded += time.perf_counter() - checked
        collisions = float(np.mean([r["collision"] for r in results]))
        success = float(np.mean([r["success"] for r in results]))
        self.checks.append((step, seconds, collisions, success, len(results)))
        print(f"  {self.name:18s} step {step:7d}  {seconds:7.1f} s  collisions {collisions:6.1%}  success {success:6.1%}"
              f"  over {len(results)} episodes  ({validation})", flush=True)  # fmt: skip
        if len(results) == self.episodes and collisions <= MAX_COLLISIONS and success >= MIN_SUCCESS:
            self.reached = (step, seconds)
            raise BarReached

    def check(self, policy) -> list[dict]:
        """The evaluation episodes in chunks of 100, stopped once the bar can no longer be met
        (more collisions or failures than it allows over all of them): the same verdict."""
        results = []
        while len(results) < self.episodes:
            results += self.play(policy, min(100, self.episodes - len(results)), BAR_SEED_BASE + len(results))
            if sum(r["collision"] for r in results) > MAX_COLLISIONS * self.episodes:
                break
            if sum(1 - r["success"] for r in results) > (1 - MIN_SUCCESS) * self.episodes:
                break
        return results

    def best_figure(self) -> str:
        def distance_to_bar(c) -> tuple:
            return (-c[4], max(0.0, c[2] - MAX_COLLISIONS) + max(0.0, MIN_SUCCESS - c[3]))

        step, seconds, collisions, success, n = min(self.checks, key=distance_to_bar)
        return f"best {collisions:.1%} collisions, {success:.1%} success over {n} episodes (step {step}, {seconds:.0f} s)"


def hcdqn_run(env_id: str, config: dict, seed: int, budget: int, check_every: int, episodes: int, agent: str, overrides: dict) -> Run:
    run = Run(f"hcdqn {agent}", env_id, config, episodes)
    config_class, trainer = (PQNConfig, train_pqn) if agent == "pqn" else (DQNConfig, train)
    cfg = config_class.from_dict({**overrides, "total_steps": budget, "seed": seed})
    envs = make_vector_env([lambda: make_env(env_id, config)] * cfg.num_envs, asynchronous=BACKENDS[env_id] == "sumo")
    obs_dim = envs.single_observation_space.shape[0]

    def validate(agent: DQNAgent, episode_set: int) -> tuple:  # the run selects; the trainer's own best is unused
        run.validate_and_check(agent.step, lambda: GreedyQ(agent.q, obs_dim))
        return run.best_score

    try:
        trainer(envs, cfg, validate=validate, validation_interval=check_every, paired_validation=False)
    except BarReached:
        pass
    finally:
        envs.close()
        run.close()
    return run


def save_network(run: Run, path: Path) -> None:
    """`run`'s best network as TorchScript (traced: it takes a batch of any size)."""
    with warnings.catch_warnings():  # TorchScript is deprecated in favour of torch.export; it still saves
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.save(run.best_policy.net, str(path))


def sb3_policy_kwargs(cfg: DQNConfig) -> dict:
    """SB3's ``policy_kwargs`` for hcdqn's network of `cfg`: its MLP, and a set encoder as SB3's
    features extractor (SB3's Q-net puts the MLP on top of it). No dueling head: SB3 has none."""
    kwargs = {"net_arch": list(cfg.hidden_sizes), "activation_fn": torch.nn.ReLU}
    if cfg.encoder == "mlp":
        return kwargs
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class SetFeatures(BaseFeaturesExtractor):
        def __init__(self, observation_space, cfg: DQNConfig) -> None:
            n = int(np.prod(observation_space.shape))
            encoder = PedestrianSetEncoder(n, n, cfg.encoder, cfg.encoder_width, cfg.attention_heads)
            super().__init__(observation_space, encoder.width)
            self.encoder = encoder

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return self.encoder(obs)

    return kwargs | {"features_extractor_class": SetFeatures, "features_extractor_kwargs": {"cfg": cfg}}


def sb3_run(env_id: str, config: dict, seed: int, budget: int, check_every: int, episodes: int, time_limit: float,
            encoder: bool) -> Run:  # fmt: skip
    """SB3's DQN with hcdqn's DQN recipe (``DQNConfig()``); its network hcdqn's (`encoder`) or SB3's
    default ``MlpPolicy``, the one a user would pick."""
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    run = Run("sb3 hcdqn-encoder" if encoder else "sb3 MlpPolicy", env_id, config, episodes)
    cfg = DQNConfig(total_steps=budget)  # hcdqn's DQN recipe, its epsilon schedule over the same steps
    steps = 5 * budget  # a step cap it does not reach within its time limit on these envs
    vec = SubprocVecEnv if BACKENDS[env_id] == "sumo" else DummyVecEnv
    make = functools.partial(make_env, env_id, config)
    start = {"start_method": worker_start_method(make)} if vec is SubprocVecEnv else None  # hcdqn's workers' start method
    env = make_vec_env(make, n_envs=cfg.num_envs, seed=seed, vec_env_cls=vec, vec_env_kwargs=start)
    obs_dim = env.observation_space.shape[0]
    model = DQN(
        "MlpPolicy", env, learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size, tau=1.0, gamma=cfg.gamma, n_steps=cfg.n_steps, train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps,
        target_update_interval=cfg.target_update_interval, exploration_initial_eps=cfg.epsilon_start,
        exploration_final_eps=cfg.epsilon_end, exploration_fraction=cfg.exploration_fraction * budget / steps,
        max_grad_norm=cfg.max_grad_norm, policy_kwargs=sb3_policy_kwargs(cfg) if encoder else None,
        seed=seed, device="cpu", verbose=0,
    )  # fmt: skip

    class Checks(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % check_every:
                return True
            run.validate_and_check(self.num_timesteps, lambda: GreedyQ(model.policy.q_net, obs_dim))
            return run.clock.elapsed() < time_limit

    try:
        model.learn(steps, callback=Checks())
    except BarReached:
        pass
    finally:
        env.close()
        run.close()
    return run


def ratio(ours: Run, theirs: Run, limit: float) -> tuple[float, str]:
    """SB3's time to the bar over hcdqn's, and how to print it: where SB3 did not reach the bar
    within `limit`, a lower bound (limit / hcdqn's time); 0 where hcdqn did not reach it."""
    if not ours.reached:
        return 0.0, "hcdqn did not reach the bar"
    if not theirs.reached:
        return limit / ours.reached[1], f"> {limit / ours.reached[1]:.2f}x (not reached within {limit:.0f} s)"
    value = theirs.reached[1] / ours.reached[1]
    return value, f"{value:.2f}x"


def main() -> None:
    global SPEC, BAR_SEED_BASE  # the validation and the bar's episodes every run shares
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="crosswalk-v0")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--agent", default="pqn", choices=("pqn", "dqn"), help="hcdqn's agent, with its default recipe")
    parser.add_argument("--budget", type=int, default=100_000, help="hcdqn's step budget")
    parser.add_argument("--check-every", type=int, default=SPEC.validation_interval)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--limit", type=float, default=5.0, help="SB3's time limit, in multiples of hcdqn's time")
    parser.add_argument("--recipe", default=None, metavar="KEY=VALUE,...", help="hcdqn's agent: keys over its default recipe (a candidate)")
    parser.add_argument("--validation-episodes", type=int, default=SPEC.validation_episodes, help="at least 1")
    parser.add_argument("--validation-selection", default=SPEC.validation_selection, choices=VALIDATION_SELECTIONS)
    parser.add_argument("--hcdqn-only", action="store_true", help="no SB3 runs: hcdqn's time and steps to the bar (recipe searches)")
    parser.add_argument("--save", default=None, metavar="DIR", help="hcdqn's best network of each seed, as TorchScript, in DIR")
    parser.add_argument("--episode-seeds", default="evaluation", choices=tuple(EPISODE_SEED_BASES),
                        help="the bar's episodes: the evaluation seeds, or validation (3,000,000 + i) to choose a recipe")  # fmt: skip
    args = parser.parse_args()
    if args.validation_episodes < 1:
        parser.error(f"--validation-episodes = {args.validation_episodes} is invalid; allowed: at least 1")
    if not args.hcdqn_only:
        require("stable_baselines3", "bench")  # before hcdqn's run, which takes minutes
    save = ensure_writable(args.save, "--save") if args.save is not None else None
    torch.set_num_threads(1)
    SPEC = ExperimentSpec(validation_episodes=args.validation_episodes, validation_selection=args.validation_selection)
    BAR_SEED_BASE = EPISODE_SEED_BASES[args.episode_seeds]
    recipe = key_values(args.recipe, "--recipe")
    (PQNConfig if args.agent == "pqn" else DQNConfig).from_dict(recipe)  # a bad key or value: one line, before any run
    config = env_config(args.env, {}, 45.0)
    print(f"time to <= 1% collisions and >= 95% success over {args.episodes} episodes, prosocial agents on {args.env}")
    ratios: dict[str, list[float]] = {"sb3 hcdqn-encoder": [], "sb3 MlpPolicy": []}
    seeds = [int(s) for s in args.seeds.split(",")]
    for seed in seeds:
        print(f"seed {seed}", flush=True)
        ours = hcdqn_run(args.env, config, seed, args.budget, args.check_every, args.episodes, args.agent, recipe)
        if save is not None:
            path = save / f"{args.env}__hcdqn_{args.agent}__seed{seed}.pt"
            save_network(ours, path)
            print(f"  {ours.name:18s} best network saved: {path}", flush=True)
        limit = args.limit * (ours.reached[1] if ours.reached else ours.clock.elapsed())
        runs = [ours] + [sb3_run(args.env, config, seed, args.budget, args.check_every, args.episodes, limit, encoder)
                         for encoder in (True, False) if not args.hcdqn_only]  # fmt: skip
        for run in runs:
            figure = f"{run.reached[1]:.1f} s ({run.reached[0]} steps)" if run.reached else f"not reached; {run.best_figure()}"
            print(f"  {run.name:18s} {figure}")
        for theirs in runs[1:]:
            value, text = ratio(ours, theirs, limit)
            ratios[theirs.name].append(value)
            print(f"  ratio {theirs.name} / {ours.name}: {text}", flush=True)
    if args.hcdqn_only:
        return
    print(f"summary over seeds {args.seeds} (a ratio where SB3 did not reach the bar is its lower bound; 0: hcdqn did not):")
    for name, values in ratios.items():
        print(f"  {name:18s} / {ours.name}: median {np.median(values):.2f}x, worst {min(values):.2f}x "
              f"(targets >= 3x and >= 2x): {', '.join(f'{v:.2f}' for v in values)}")  # fmt: skip


if __name__ == "__main__":
    try:
        main()
    except ConfigError as exc:  # a bad --recipe key or value
        raise SystemExit(f"bench_time_to_policy.py: error: {exc}") from None
