"""The shared interface: a backend-neutral snapshot, the spaces, and the observation.

Every backend reads its simulator into a ``Snapshot`` and calls
``build_observation``; none builds observations its own way.

Frames and units
----------------
The route frame runs along the ego's path. ``s`` is the distance along the
route of the ego's *front bumper* [m]. A pedestrian's ``lon`` is its route
coordinate minus the ego's ``s`` (positive ahead of the bumper) [m]; ``lat``
is its offset from the path centre, positive to the ego's left [m]. Velocities
are the pedestrian's own, in the same frame [m/s]. ``heading_rel`` is the
pedestrian's walking direction minus the ego's heading [rad], so a pedestrian
crossing from the ego's right has +pi/2.

Observation (float32, every entry in [-1, 1]; values are clipped)
------------------------------------------------------------------
index        field                   scale
0            ego speed               / observation.speed_scale_mps (20 m/s)
1            ego acceleration        / observation.accel_scale_mps2 (8 m/s^2)
2            next crosswalk near edge minus s   / distance_scale_m (150 m); 1 if none is left
3            next crosswalk far edge minus s    / distance_scale_m; 1 if none is left
then, for each of the K nearest pedestrians (by distance to the bumper; absent ones all 0):
4 + 9k + 0   presence                1 or 0
       + 1   lon                     / distance_scale_m
       + 2   lat                     / lateral_scale_m (10 m)
       + 3   velocity along          / ped_speed_scale_mps (3 m/s)
       + 4   velocity left           / ped_speed_scale_mps
       + 5   cos(heading_rel)
       + 6   sin(heading_rel)
       + 7   in crosswalk            1 if crossing inside a crosswalk's extent, else 0
       + 8   time until the bumper reaches the pedestrian's crossing line
             / time_scale_s (10 s); 0 while the car is over that line,
             1 once passed or while the car stands still
The "next" crosswalk is the first whose far edge is still ahead of the ego's rear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from gymnasium import spaces

WAITING, CROSSING, DONE = 0, 1, 2
EGO_FEATURES = 4
PEDESTRIAN_FEATURES = 9
FIELD_NAMES = ["ego_speed", "ego_accel", "crosswalk_near", "crosswalk_far"]
PEDESTRIAN_FIELD_NAMES = ["present", "lon", "lat", "v_lon", "v_lat", "cos_heading", "sin_heading", "in_crosswalk", "tta"]


@dataclass(slots=True)
class EgoState:
    s: float  # front bumper along the route [m]
    speed: float  # [m/s]
    accel: float  # [m/s^2]
    heading: float  # world heading [rad]
    length: float  # [m]
    width: float  # [m]


@dataclass(slots=True)
class PedestrianState:
    id: str
    lon: float  # along the route, relative to the ego's front bumper [m]
    lat: float  # from the path centre, positive left [m]
    v_lon: float  # [m/s]
    v_lat: float  # [m/s]
    heading_rel: float  # walking direction minus ego heading [rad]
    state: int  # WAITING, CROSSING or DONE
    wait_time_s: float  # waiting accumulated so far [s]


@dataclass(slots=True)
class Snapshot:
    time_s: float
    ego: EgoState
    pedestrians: list[PedestrianState]
    crosswalks: list[tuple[float, float]]  # (near edge, far edge) along the route [m]
    route_length: float  # [m]
    collision: bool = False  # the ego touched a pedestrian
    bystander_collisions: int = 0  # pedestrians hit by other cars so far this episode
    info: dict = field(default_factory=dict)  # backend extras, not used by the interface


def observation_size(k: int) -> int:
    return EGO_FEATURES + PEDESTRIAN_FEATURES * k


def observation_space(config: dict) -> spaces.Box:
    n = observation_size(config["observation"]["pedestrians"])
    return spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)


def action_space(config: dict) -> spaces.Discrete:
    return spaces.Discrete(len(config["action"]["accelerations_mps2"]))


def next_crosswalk(snapshot: Snapshot) -> tuple[float, float] | None:
    rear = snapshot.ego.s - snapshot.ego.length
    for near, far in snapshot.crosswalks:
        if far > rear:
            return near, far
    return None


def in_crosswalk(ped: PedestrianState, snapshot: Snapshot) -> bool:
    if ped.state != CROSSING:
        return False
    s = snapshot.ego.s + ped.lon
    for near, far in snapshot.crosswalks:
        if near <= s <= far:
            return True
    return False


def time_to_arrival(lon: float, speed: float, length: float) -> float:
    """Seconds until the front bumper reaches a crossing line `lon` ahead; inf once passed or standing."""
    if lon < -length:
        return math.inf
    if lon <= 0.0:
        return 0.0
    return lon / speed if speed > 1e-3 else math.inf


def sorted_pedestrians(snapshot: Snapshot) -> list[PedestrianState]:
    peds = snapshot.pedestrians
    return peds if len(peds) < 2 else sorted(peds, key=lambda p: (math.hypot(p.lon, p.lat), p.id))


def _clip(x: float) -> float:
    return -1.0 if x < -1.0 else 1.0 if x > 1.0 else x


class ObservationBuilder:
    """Builds observations for one config, with its scales looked up once."""

    def __init__(self, config: dict) -> None:
        cfg = config["observation"]
        self.k = cfg["pedestrians"]
        self.d_scale, self.lat_scale = cfg["distance_scale_m"], cfg["lateral_scale_m"]
        self.speed_scale, self.accel_scale = cfg["speed_scale_mps"], cfg["accel_scale_mps2"]
        self.v_scale, self.t_scale = cfg["ped_speed_scale_mps"], cfg["time_scale_s"]

    def __call__(self, snapshot: Snapshot) -> np.ndarray:
        ego, d_scale, v_scale = snapshot.ego, self.d_scale, self.v_scale
        zone = next_crosswalk(snapshot)
        values = [
            _clip(ego.speed / self.speed_scale),
            _clip(ego.accel / self.accel_scale),
            1.0 if zone is None else _clip((zone[0] - ego.s) / d_scale),
            1.0 if zone is None else _clip((zone[1] - ego.s) / d_scale),
        ]
        nearest = sorted_pedestrians(snapshot)[: self.k]
        for ped in nearest:
            tta = time_to_arrival(ped.lon, ego.speed, ego.length)
            values += (
                1.0,
                _clip(ped.lon / d_scale),
                _clip(ped.lat / self.lat_scale),
                _clip(ped.v_lon / v_scale),
                _clip(ped.v_lat / v_scale),
                math.cos(ped.heading_rel),
                math.sin(ped.heading_rel),
                1.0 if in_crosswalk(ped, snapshot) else 0.0,
                1.0 if tta == math.inf else _clip(tta / self.t_scale),
            )
        values += [0.0] * (PEDESTRIAN_FEATURES * (self.k - len(nearest)))
        return np.array(values, dtype=np.float32)


def build_observation(snapshot: Snapshot, config: dict) -> np.ndarray:
    """The observation vector of `snapshot` (see the module docstring)."""
    return ObservationBuilder(config)(snapshot)


def describe_observation(k: int) -> list[str]:
    """Names of the observation entries, in order."""
    return FIELD_NAMES + [f"ped{i}_{name}" for i in range(k) for name in PEDESTRIAN_FIELD_NAMES]
