"""The crossing task shared by every backend: snapshot in; observation, reward,
termination, ``info`` and episode metrics out. ``CrossingEnv`` declares what every
hcdqn env offers on top of gymnasium's API."""

from __future__ import annotations

import operator
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from hcdqn.errors import ConfigError
from hcdqn.interface import ObservationLayout, Snapshot, action_space, observation_space
from hcdqn.metrics import EpisodeMetrics
from hcdqn.perception import Perception
from hcdqn.reward import SvoReward
from hcdqn.risk import RiskParams
from hcdqn.traffic_signal import ran_red_light

INFO_KEYS = ("r_ego", "r_ped", "risk", "collision", "success", "time_s", "speed", "s")


@dataclass(slots=True)
class Outcome:
    reward: float
    terminated: bool
    truncated: bool
    info: dict


class CrossingTask:
    """One episode's bookkeeping. ``info`` of the final step carries ``metrics``."""

    def __init__(self, config: dict, perception_rng: np.random.Generator | None = None) -> None:
        """`perception_rng`: the episode's generator of its imperfect perception (``hcdqn.perception``), if any."""
        self.config = config
        self.accelerations = config["action"]["accelerations_mps2"]
        self.observation_space = observation_space(config)
        self.action_space = action_space(config)
        self.risk_params = RiskParams.from_config(config)
        self.dt = 1.0 / config["policy_frequency"]
        self.encode = ObservationLayout(config).encode
        self.perception = Perception(config, perception_rng) if perception_rng is not None else None
        self.observed: tuple[Snapshot | None, np.ndarray | None] = (None, None)  # the last snapshot and its observation
        self.svo_reward = SvoReward(config, self.risk_params, self.dt)
        self.previous: Snapshot | None = None
        self.metrics = EpisodeMetrics(self.risk_params.half_corridor_m, config["svo"]["angle_deg"])
        self.done = self.ran_red = False

    def acceleration(self, action) -> float:
        """The acceleration [m/s^2] of a discrete action, with a one-line error for a bad one."""
        try:
            index = operator.index(action)  # ints, numpy integers and 0-d integer arrays
        except TypeError:
            index = -1
        if not 0 <= index < len(self.accelerations) or action is True or action is False:
            raise ConfigError(f"action = {action!r} is invalid; allowed: an integer in [0, {len(self.accelerations) - 1}]")
        return self.accelerations[index]

    def observe(self, snapshot: Snapshot) -> np.ndarray:
        """The observation of `snapshot`: perceived once, however often it is asked for (the
        snapshot the env made; a snapshot read again is another, and is perceived anew)."""
        seen, obs = self.observed
        if snapshot is not seen:
            obs = self.encode(self.perception.perceive(snapshot) if self.perception else snapshot)
            self.observed = snapshot, obs
        return obs.copy()

    def begin(self, snapshot: Snapshot) -> dict:
        """Start an episode at `snapshot`; returns the reset ``info``."""
        self.previous = snapshot
        self.metrics = EpisodeMetrics(self.risk_params.half_corridor_m, self.config["svo"]["angle_deg"])
        self.metrics.update(snapshot)
        self.done = self.ran_red = False
        self.observe(snapshot)  # the first snapshot the perception holds
        return self._info(snapshot, 0.0, 0.0, 0.0, False)

    def transition(self, snapshot: Snapshot) -> Outcome:
        ran_red = ran_red_light(self.previous, snapshot)
        self.ran_red |= ran_red
        arrived = snapshot.ego.s >= snapshot.route_length and not snapshot.collision
        success = arrived and not self.ran_red  # a red light run is no success
        terms = self.svo_reward(self.previous, snapshot, success, ran_red)
        self.previous = snapshot
        self.observe(snapshot)  # each snapshot perceived in order, whether or not the observation is read
        self.metrics.update(snapshot, terms.risk, terms.r_ego, terms.r_ped, ran_red)
        terminated = arrived or snapshot.collision or (ran_red and self.config["signal"]["end_on_red_light_run"])
        truncated = not terminated and snapshot.time_s >= self.config["duration_s"] - 1e-9
        info = self._info(snapshot, terms.r_ego, terms.r_ped, terms.risk, success)
        if terminated or truncated:
            info["metrics"] = self.metrics.result(success)
            self.done = True
        return Outcome(terms.reward, terminated, truncated, info)

    def reset(self, snapshot: Snapshot) -> tuple[np.ndarray, dict]:
        info = self.begin(snapshot)
        return self.observe(snapshot), info

    def step(self, snapshot: Snapshot) -> tuple[np.ndarray, float, bool, bool, dict]:
        out = self.transition(snapshot)
        return self.observe(snapshot), out.reward, out.terminated, out.truncated, out.info

    @staticmethod
    def _info(snap: Snapshot, r_ego: float, r_ped: float, risk: float, success: bool) -> dict:
        return {
            "r_ego": r_ego,
            "r_ped": r_ped,
            "risk": risk,
            "collision": snap.collision,
            "success": success,
            "time_s": snap.time_s,
            "speed": snap.ego.speed,
            "s": snap.ego.s,
        }


@runtime_checkable
class CrossingEnv(Protocol):
    """What every hcdqn env (``env.unwrapped``) offers beyond a ``gymnasium.Env``."""

    config: dict  # the resolved scenario config (``hcdqn.scenario.SCHEMA``, plus backend keys)
    task: CrossingTask  # observation, reward and metrics of the current episode
    last_snapshot: Snapshot | None  # the scene after the last reset or step

    @classmethod
    def resolved_config(cls, config: dict | None = None, scene: str | None = None) -> dict:
        """The config an env made with these arguments would have, checked, without building it."""
        ...
