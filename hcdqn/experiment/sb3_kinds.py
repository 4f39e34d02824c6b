"""stable-baselines3 agents as agent kinds: ``sb3-ppo``, ``sb3-dqn`` and ``sb3-qrdqn`` (sb3-contrib),
trained through the same runner and CLI as hcdqn's own, so comparisons share seeds, scenes and metrics.

Each trains SB3's ``MlpPolicy`` on the cell's env with the cell's seed, with SB3's defaults under
its own spec table (``sb3_ppo``, ``sb3_dqn``, ``sb3_qrdqn``: keyword arguments of the algorithm's
class), through SB3's ``learn(train_steps)`` (PPO finishes the rollout it is in: up to
``n_steps`` - 1 steps more, recorded as ``trained_steps`` in run.json). Every training episode is
logged like hcdqn's agents'; the final model is kept (``sb3_model.zip`` in the cell folder, which
``hcdqn benchmark`` also plays). A killed cell starts again on ``--resume``: SB3's replay buffer
and optimiser state are not checkpointed.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from hcdqn.agents.training import EpisodeLog
from hcdqn.errors import ConfigError, require_extra
from hcdqn.experiment.configs import env_config, resolved_env_config
from hcdqn.experiment.kinds import AgentKind, Training, register
from hcdqn.interface import action_space, observation_space

MODEL_FILE = "sb3_model.zip"
SET_BY_CELL = ("env", "policy", "seed", "device", "verbose", "_init_setup_model")


@dataclass
class SB3Policy:
    model: object

    @property
    def observation_space(self):
        return self.model.observation_space

    @property
    def n_actions(self) -> int:
        return int(self.model.action_space.n)

    def act(self, obs: np.ndarray, epsilon: float = 0.0):
        obs = np.asarray(obs, dtype=np.float32)
        return self.model.predict(obs, deterministic=True)[0]


class SpacesOnly(gym.Env):
    """An env with the cell's spaces and nothing behind them: the algorithm is built on it to
    check its keyword arguments before any cell runs, without starting a simulator."""

    def __init__(self, observation: gym.spaces.Space, actions: gym.spaces.Space) -> None:
        self.observation_space, self.action_space = observation, actions

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


class SB3Kind(AgentKind):
    learns = True

    def __init__(self, name: str, module: str, algorithm: str) -> None:
        self.name, self.module, self.algorithm = name, module, algorithm
        self.sections = (name.replace("-", "_"),)  # its own table: one algorithm's keys mean nothing to another

    def algorithm_class(self) -> type:
        return getattr(require_extra(self.module, "bench"), self.algorithm)

    def options(self, spec, cell) -> dict:
        return dict(spec.overrides(cell, self.sections[0]))

    def content(self, spec, cell) -> dict:
        versions = {package: require_extra(package, "bench").__version__ for package in dict.fromkeys(["stable_baselines3", self.module])}
        return {"sb3": {"class": self.algorithm, "versions": versions, "options": self.options(spec, cell)}}

    def check(self, spec, cell) -> None:
        super().check(spec, cell)
        table, options = self.sections[0], self.options(spec, cell)
        taken = next((key for key in options if key in SET_BY_CELL), None)
        if taken:
            raise ConfigError(f"{table}.{taken} is invalid; allowed: leave it out (set by the cell: its env, MlpPolicy, its seed, the CPU)")
        allowed = [p for p in inspect.signature(self.algorithm_class()).parameters if p not in SET_BY_CELL]
        unknown = next((key for key in options if key not in allowed), None)
        if unknown:
            raise ConfigError(f"{table}.{unknown} is invalid; allowed: {', '.join(allowed)} (keyword arguments of {self.algorithm})")
        resolved = resolved_env_config(cell.env_id, env_config(cell.env_id, spec.training_overrides(cell.variant), cell.svo_deg))
        self.build(SpacesOnly(observation_space(resolved), action_space(resolved)), cell.seed, table, options).get_env().close()

    def build(self, env: gym.Env, seed: int, table: str, options: dict):
        """The algorithm on `env`, or a one-line error naming the table for a value it refuses."""
        try:
            return self.algorithm_class()("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **options)
        except Exception as exc:  # noqa: BLE001  (SB3 refuses a user's values with asserts, type and arithmetic errors alike)
            env.close()
            first = f"{type(exc).__name__}: {str(exc).splitlines()[0]}" if str(exc) else type(exc).__name__
            raise ConfigError(f"{table} = {options!r} is invalid for {self.algorithm}: {first}; allowed: values {self.algorithm} accepts") from None

    def train(self, job: Training):
        from stable_baselines3.common.monitor import Monitor

        options = self.options(job.spec, job.cell)
        model = self.build(Monitor(job.env_factory()()), job.cell.seed, self.sections[0], options)
        log = job.folder.training_log(job.cell.run_id, job.cell.svo_deg, job.cell.train_envs)
        try:
            model.learn(total_timesteps=max(1, job.spec.train_steps), callback=self.episode_callback(log, job.progress))
        finally:
            model.get_env().close()
            log.close()
        model.save(job.folder.path / MODEL_FILE)
        job.run_info["sb3"] = {"class": self.algorithm, "options": options, "trained_steps": int(model.num_timesteps)}
        job.run_info["evaluated_checkpoint"] = MODEL_FILE
        return SB3Policy(model), log.rows

    @staticmethod
    def episode_callback(log, progress):
        from stable_baselines3.common.callbacks import BaseCallback

        class EpisodeLogger(BaseCallback):
            """Every finished training episode to the cell's training log; the step count to `progress`."""

            episodes = reported = 0

            def _on_step(self) -> bool:
                for info, done in zip(self.locals["infos"], self.locals["dones"]):
                    if done and "metrics" in info:
                        self.episodes += 1
                        metrics = info["metrics"]
                        log(EpisodeLog(self.num_timesteps, self.episodes, float(info["episode"]["r"]), int(metrics["collision"]),
                                       int(info["episode"]["l"]), math.nan, math.nan, math.nan, metrics))  # fmt: skip
                if progress and self.num_timesteps - self.reported >= 1000:  # progress takes the steps since its last call
                    progress(self.num_timesteps - self.reported)
                    self.reported = self.num_timesteps
                return True

            def _on_training_end(self) -> None:
                if progress and self.num_timesteps > self.reported:
                    progress(self.num_timesteps - self.reported)

        return EpisodeLogger()

    def saved_files(self, folder) -> list:
        return [f for f in (folder.path / MODEL_FILE,) if f.exists()]

    def load(self, folder, info, observation_space=None, action_space=None):
        path = folder.path / MODEL_FILE
        if not path.exists():
            raise ConfigError(f"run {folder.path}: no {MODEL_FILE}; allowed: an {self.name} cell folder that finished training")
        return SB3Policy(self.algorithm_class().load(path, device="cpu"))


SB3_KINDS = [
    register(SB3Kind("sb3-ppo", "stable_baselines3", "PPO")),
    register(SB3Kind("sb3-dqn", "stable_baselines3", "DQN")),
    register(SB3Kind("sb3-qrdqn", "sb3_contrib", "QRDQN")),
]
