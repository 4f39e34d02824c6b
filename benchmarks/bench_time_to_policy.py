"""Time to a safe policy: wall-clock seconds of training plus validation until a prosocial DQN's
greedy policy reaches at most 1% collisions and at least 95% success over 500 evaluation episodes,
for hcdqn's DQN and stable-baselines3's, side by side in one run. Needs the bench extra:
pip install -e '.[bench]'.

    python benchmarks/bench_time_to_policy.py [--env crosswalk-v0] [--seeds 0,1] [--budget 100000]

Both get the same env, network (an experiment's default: the deep-sets pedestrian encoder, SB3's
features extractor, then an MLP 128x128, ReLU), hyperparameters (an experiment's defaults; SB3's
DQN has no double DQN and no dueling head, so it gets a plain one), epsilon schedule in absolute
steps, and recipe (an experiment's defaults):
every ``--check-every`` steps, greedy validation episodes (seeds 2,000,000 + i, timed) ranked by
the experiment's ``validation_score`` (``ExperimentSpec.score``) keep the best network so far, which is then checked against
the bar on the 500 evaluation episodes (seeds 1,000,000 + i, not timed; in chunks of 100,
stopped as soon as the bar can no longer be met).
hcdqn trains for at most ``--budget`` steps; SB3 until it reaches the bar or has used 5x hcdqn's
time (5x its whole run where hcdqn never reached the bar), and then its best figure is printed.
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np
import torch
from _extras import require

import hcdqn  # noqa: F401
from hcdqn.agents.dqn import DQNAgent, DQNConfig, make_vector_env, train
from hcdqn.agents.pedestrian_encoders import PedestrianSetEncoder
from hcdqn.experiment import (
    EVAL_SEED_BASE, VALIDATION_SEED_BASE, ExperimentSpec, env_config, evaluate, make_env, run_episode,
)  # fmt: skip
from hcdqn.registration import BACKENDS

SPEC = ExperimentSpec()  # validation_episodes, validation_score and its success floor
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
        self.checks: list[tuple] = []  # (step, seconds, collision rate, success, episodes)
        self.reached: tuple[int, float] | None = None

    def validate_and_check(self, step: int, policy, snapshot) -> None:
        env = make_env(self.env_id, self.config)  # a fresh env each time: one libsumo simulation per process
        try:
            episodes = [run_episode(env, policy, VALIDATION_SEED_BASE + i) for i in range(SPEC.validation_episodes)]
        finally:
            env.close()
        score = SPEC.score(episodes, [m["return"] for m in episodes])
        if self.best_score is None or score > self.best_score:
            self.best_score, self.best_policy = score, snapshot()
        seconds = self.clock.elapsed()
        checked = time.perf_counter()
        results = self.check(self.best_policy)
        self.clock.excluded += time.perf_counter() - checked
        collisions = float(np.mean([r["collision"] for r in results]))
        success = float(np.mean([r["success"] for r in results]))
        self.checks.append((step, seconds, collisions, success, len(results)))
        print(f"  {self.name:18s} step {step:7d}  {seconds:7.1f} s  collisions {collisions:6.1%}  success {success:6.1%}"
              f"  over {len(results)} episodes", flush=True)  # fmt: skip
        if len(results) == self.episodes and collisions <= MAX_COLLISIONS and success >= MIN_SUCCESS:
            self.reached = (step, seconds)
            raise BarReached

    def check(self, policy) -> list[dict]:
        """The evaluation episodes in chunks of 100, stopped once the bar can no longer be met
        (more collisions or failures than it allows over all of them): the same verdict."""
        results = []
        while len(results) < self.episodes:
            n = min(100, self.episodes - len(results))
            act = lambda _, obs: policy.act(obs)  # noqa: E731
            results += evaluate(act, self.env_id, [self.config], [self.env_id], n, seed_base=EVAL_SEED_BASE + len(results))[0]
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


def hcdqn_run(env_id: str, config: dict, seed: int, budget: int, check_every: int, episodes: int) -> Run:
    run = Run("hcdqn", env_id, config, episodes)
    cfg = DQNConfig(total_steps=budget, seed=seed)
    envs = make_vector_env([lambda: make_env(env_id, config)], asynchronous=BACKENDS[env_id] == "sumo")

    def validate(agent: DQNAgent) -> float:
        run.validate_and_check(agent.step, agent, lambda: GreedyQ(copy.deepcopy(agent.q)))
        return run.best_score

    try:
        train(envs, cfg, validate=validate, validation_interval=check_every)
    except BarReached:
        pass
    finally:
        envs.close()
    return run


class GreedyQ:
    """A copy of a Q-network, acting greedily."""

    def __init__(self, net: torch.nn.Module) -> None:
        self.net = net

    @torch.inference_mode()
    def act(self, obs) -> int:
        return int(self.net(torch.as_tensor(obs)[None]).argmax())


class SB3Policy:
    """An SB3 model or policy, acting greedily (``predict`` with ``deterministic=True``)."""

    def __init__(self, model) -> None:
        self.model = model

    def act(self, obs) -> int:
        return int(self.model.predict(obs, deterministic=True)[0])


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


def sb3_run(env_id: str, config: dict, seed: int, budget: int, check_every: int, episodes: int, time_limit: float) -> Run:
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    run = Run("stable-baselines3", env_id, config, episodes)
    cfg = DQNConfig()  # the experiments' recipe
    steps = 5 * budget  # a step cap it does not reach within its time limit on these envs
    vec = SubprocVecEnv if BACKENDS[env_id] == "sumo" else DummyVecEnv
    env = make_vec_env(lambda: make_env(env_id, config), n_envs=1, seed=seed, vec_env_cls=vec,
                       vec_env_kwargs={"start_method": "spawn"} if vec is SubprocVecEnv else None)  # fmt: skip
    model = DQN(
        "MlpPolicy", env, learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size, tau=1.0, gamma=cfg.gamma, n_steps=cfg.n_steps, train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps,
        target_update_interval=cfg.target_update_interval, exploration_initial_eps=cfg.epsilon_start,
        exploration_final_eps=cfg.epsilon_end, exploration_fraction=cfg.exploration_fraction * budget / steps,
        max_grad_norm=cfg.max_grad_norm, policy_kwargs=sb3_policy_kwargs(cfg),
        seed=seed, device="cpu", verbose=0,
    )  # fmt: skip

    class Checks(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % check_every:
                return True
            run.validate_and_check(self.num_timesteps, SB3Policy(model), lambda: SB3Policy(copy.deepcopy(model.policy)))
            return run.clock.elapsed() < time_limit

    try:
        model.learn(steps, callback=Checks())
    except BarReached:
        pass
    finally:
        env.close()
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="crosswalk-v0")
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--budget", type=int, default=100_000, help="hcdqn's step budget")
    parser.add_argument("--check-every", type=int, default=SPEC.validation_interval)
    parser.add_argument("--episodes", type=int, default=500)
    args = parser.parse_args()
    require("stable_baselines3", "bench")  # before hcdqn's run, which takes minutes
    torch.set_num_threads(1)
    config = env_config(args.env, {}, 45.0)
    print(f"time to <= 1% collisions and >= 95% success over {args.episodes} episodes, prosocial DQN on {args.env}")
    times = {"hcdqn": [], "stable-baselines3": []}
    for seed in (int(s) for s in args.seeds.split(",")):
        print(f"seed {seed}", flush=True)
        ours = hcdqn_run(args.env, config, seed, args.budget, args.check_every, args.episodes)
        limit = 5 * (ours.reached[1] if ours.reached else ours.clock.elapsed())
        theirs = sb3_run(args.env, config, seed, args.budget, args.check_every, args.episodes, limit)
        for run in (ours, theirs):
            figure = f"{run.reached[1]:.0f} s ({run.reached[0]} steps)" if run.reached else f"not reached; {run.best_figure()}"
            print(f"  {run.name:18s} {figure}")
            times[run.name].append(run.reached[1] if run.reached else None)
        if ours.reached and theirs.reached:
            print(f"  ratio stable-baselines3 / hcdqn: {theirs.reached[1] / ours.reached[1]:.2f}x (target >= 3x)")
        elif ours.reached:
            print(f"  stable-baselines3 did not reach the bar within 5x hcdqn's time ({limit:.0f} s): ratio > 5x")
    print("summary:", {k: [None if t is None else round(t) for t in v] for k, v in times.items()})


if __name__ == "__main__":
    main()
