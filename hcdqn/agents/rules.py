"""Rule-based baselines ("traditional decision-making"), acting on the shared observation.

They decode the observation with the scales of the scenario ``config`` (the
layout is ``hcdqn.interface``) and pick the discrete action whose acceleration
is closest to what the rule wants.

constant  keeps its speed (acceleration closest to 0) and never yields
ttc       brakes hardest when the time to collision with a pedestrian in or near
          the car's corridor ahead drops below ``ttc_threshold_s``; else drives
          toward the target speed
yield     stops before the crosswalk whenever a pedestrian is on it or waiting at
          its curb facing the road: it holds its speed until the deceleration needed
          reaches ``start_braking_mps2``, then brakes with the gentlest action that
          suffices (the hardest one if none does); then proceeds
"""

from __future__ import annotations

import math

import numpy as np

from hcdqn.interface import EGO_FEATURES, PEDESTRIAN_FEATURES
from hcdqn.pedestrian_model import REACTION_S
from hcdqn.scenario import speed_limit_mps


class RulePolicy:
    name = "rule"

    def __init__(self, config: dict) -> None:
        self.config = config
        obs = config["observation"]
        self.k = obs["pedestrians"]
        self.d_scale, self.lat_scale = obs["distance_scale_m"], obs["lateral_scale_m"]
        self.v_scale, self.ped_v_scale, self.t_scale = obs["speed_scale_mps"], obs["ped_speed_scale_mps"], obs["time_scale_s"]
        self.accels = np.asarray(config["action"]["accelerations_mps2"])
        self.target_speed = min(config["reward"]["target_speed_mps"], speed_limit_mps(config))
        self.half_corridor = config["ego"]["width_m"] / 2 + config["risk"]["corridor_margin_m"]
        self.policy_dt = 1.0 / config["policy_frequency"]

    def action_for(self, accel: float) -> int:
        return int(np.argmin(np.abs(self.accels - accel)))

    def cruise(self, speed: float) -> int:
        """Toward the target speed without overshooting it in one policy step."""
        wanted = (self.target_speed - speed) / self.policy_dt
        feasible = self.accels[self.accels <= max(wanted, self.accels.min())]
        return self.action_for(feasible.max() if wanted >= 0 else wanted)

    def pedestrians(self, obs: np.ndarray):
        """(lon, lat, v_lon, v_lat, sin_heading, in_crosswalk, tta) of the present pedestrians."""
        for i in range(self.k):
            f = obs[EGO_FEATURES + PEDESTRIAN_FEATURES * i : EGO_FEATURES + PEDESTRIAN_FEATURES * (i + 1)]
            if f[0] < 0.5:
                continue
            yield (
                f[1] * self.d_scale,
                f[2] * self.lat_scale,
                f[3] * self.ped_v_scale,
                f[4] * self.ped_v_scale,
                f[6],
                f[7] > 0.5,
                f[8] * self.t_scale,
            )

    def act(self, obs: np.ndarray, epsilon: float = 0.0):
        obs = np.asarray(obs)
        if obs.ndim > 1:
            return np.array([self.decide(o) for o in obs])
        return self.decide(obs)

    def decide(self, obs: np.ndarray) -> int:
        raise NotImplementedError


class ConstantSpeedPolicy(RulePolicy):
    name = "constant"

    def decide(self, obs: np.ndarray) -> int:
        return self.action_for(0.0)


class TTCPolicy(RulePolicy):
    name = "ttc"

    def __init__(self, config: dict, ttc_threshold_s: float = 3.0, near_m: float = 2.5) -> None:
        super().__init__(config)
        self.ttc_threshold_s, self.near_m = ttc_threshold_s, near_m

    def decide(self, obs: np.ndarray) -> int:
        speed = obs[0] * self.v_scale
        for lon, lat, _, v_lat, _, in_crosswalk, _ in self.pedestrians(obs):
            entering = abs(lat) <= self.half_corridor + self.near_m and -lat * v_lat > 0.2
            near = abs(lat) <= self.half_corridor or entering or in_crosswalk
            if near and lon > 0 and speed > 0.1 and lon / speed < self.ttc_threshold_s:
                return int(np.argmin(self.accels))
        return self.cruise(speed)


class YieldPolicy(RulePolicy):
    name = "yield"

    def __init__(self, config: dict, stop_margin_m: float = 1.0, start_braking_mps2: float = 1.0) -> None:
        super().__init__(config)
        self.stop_margin_m = stop_margin_m
        self.start_braking_mps2 = start_braking_mps2  # brakes once the deceleration needed reaches this
        self.curb_m = 1.5 * config["road"]["lane_width_m"] + 1.5  # farthest waiting spot from the path centre

    def must_yield(self, obs: np.ndarray, near_edge: float, speed: float) -> float | None:
        """Distance to stop within, or None if no pedestrian needs the car to yield.

        A pedestrian crossing in front always does; one waiting at the curb only while
        the car can still stop before the crosswalk (it will not step out in front of
        a car that cannot)."""
        max_brake = -self.accels.min()
        stop_at = None
        for lon, lat, v_lon, v_lat, sin_h, in_crosswalk, _ in self.pedestrians(obs):
            if lon <= 0:
                continue  # already beside or behind the bumper
            moving_away = abs(lat) > self.half_corridor and lat * v_lat > 0.05
            crossing = in_crosswalk and not moving_away
            waiting = (
                abs(lat) <= self.curb_m
                and math.hypot(v_lon, v_lat) < 0.1
                and abs(sin_h) > 0.7
                and abs(lon - near_edge) < 8.0
            )
            if waiting and not crossing:
                room = near_edge - self.stop_margin_m - speed * REACTION_S / 2
                if room <= 0 or speed * speed / (2.0 * room) > max_brake:
                    continue  # too late to stop for it: it keeps waiting, so drive on
            if crossing or waiting:
                target = min(near_edge, lon) - self.stop_margin_m
                stop_at = target if stop_at is None else min(stop_at, target)
        return stop_at

    def decide(self, obs: np.ndarray) -> int:
        speed = obs[0] * self.v_scale
        near_edge = obs[2] * self.d_scale
        stop_at = self.must_yield(obs, near_edge, speed) if obs[2] < 1.0 else None
        if stop_at is None:
            return self.cruise(speed)
        if stop_at <= 0.0:
            return int(np.argmin(self.accels)) if speed > 0 else self.action_for(0.0)
        # decelerate to stop at `stop_at`, allowing for one policy period of delay
        needed = speed * speed / (2.0 * max(0.1, stop_at - speed * REACTION_S / 2))
        if needed > -self.accels.min() * 1.05:
            return int(np.argmin(self.accels))  # cannot stop comfortably: brake hardest anyway
        if speed < 0.5 and stop_at > 3.0:
            return self.action_for(min(1.0, self.accels.max()))  # creep up to the line
        if needed < self.start_braking_mps2:
            return self.action_for(0.0)  # hold the speed until braking is due
        braking = self.accels[self.accels <= -needed]
        return self.action_for(braking.max() if braking.size else self.accels.min())


RULES = {"constant": ConstantSpeedPolicy, "ttc": TTCPolicy, "yield": YieldPolicy}
