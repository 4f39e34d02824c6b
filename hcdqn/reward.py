"""The SVO reward: r = cos(phi) * r_ego + sin(phi) * r_ped.

r_ego = progress_weight * min(1, ds / (target_speed * dt))
        - time_penalty + arrival_bonus * success - ego_collision_penalty * collision
r_ped = - risk_weight * sum_i w(heading_i) * risk_i
        - wait_weight * (pedestrian waiting added this step, s)
        - ped_collision_penalty * collision
w(h)  = heading_weight_min + (1 - heading_weight_min) * |sin h|

so a pedestrian crossing the car's path (h = +-90 deg) counts fully and one
walking along it counts `heading_weight_min`. A collision lowers both terms, so
the mixed collision penalty cos(phi) C_ego + sin(phi) C_ped is positive for
every angle in [0, 90] deg and, on the competitive side, down to
phi = -atan(C_ego / C_ped): -63.4 deg with the defaults C_ego = 10, C_ped = 5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hcdqn.interface import Snapshot
from hcdqn.risk import RiskParams, collision_risk


@dataclass(slots=True)
class RewardTerms:
    reward: float
    r_ego: float
    r_ped: float
    risk: float  # the largest pedestrian risk this step
    collision: bool


def svo_mix(r_ego: float, r_ped: float, phi_deg: float) -> float:
    phi = math.radians(phi_deg)
    return math.cos(phi) * r_ego + math.sin(phi) * r_ped


def heading_weight(heading_rel: float, weight_min: float) -> float:
    return weight_min + (1.0 - weight_min) * abs(math.sin(heading_rel))


def pedestrian_risks(snapshot: Snapshot, params: RiskParams) -> list[float]:
    """Risk of each pedestrian in `snapshot`, in its order."""
    ego = snapshot.ego
    risks = []
    for ped in snapshot.pedestrians:
        toward = -math.copysign(1.0, ped.lat) * ped.v_lat if ped.lat != 0.0 else abs(ped.v_lat)
        risks.append(collision_risk(ego.speed, ped.lon, ped.lat, toward, params))
    return risks


def added_waiting(previous: Snapshot, current: Snapshot) -> float:
    """Pedestrian waiting time [s] accumulated between two snapshots."""
    before = {p.id: p.wait_time_s for p in previous.pedestrians}
    return sum(max(0.0, p.wait_time_s - before.get(p.id, 0.0)) for p in current.pedestrians)


def compute_reward(
    previous: Snapshot, current: Snapshot, success: bool, config: dict, params: RiskParams, dt: float
) -> RewardTerms:
    w = config["reward"]
    collision = current.collision
    progress = (current.ego.s - previous.ego.s) / (w["target_speed_mps"] * dt)
    r_ego = (
        w["progress_weight"] * min(1.0, max(0.0, progress))
        - w["time_penalty"]
        + w["arrival_bonus"] * success
        - w["ego_collision_penalty"] * collision
    )
    risks = pedestrian_risks(current, params)
    w_min = w["heading_weight_min"]
    weighted = sum(r * (w_min + (1.0 - w_min) * abs(math.sin(p.heading_rel))) for r, p in zip(risks, current.pedestrians) if r)
    r_ped = (
        -w["risk_weight"] * weighted
        - w["wait_weight"] * added_waiting(previous, current)
        - w["ped_collision_penalty"] * collision
    )
    reward = svo_mix(r_ego, r_ped, config["svo"]["angle_deg"])
    return RewardTerms(reward, r_ego, r_ped, max(risks, default=0.0), collision)
