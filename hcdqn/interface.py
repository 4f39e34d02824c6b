"""The shared interface: a backend-neutral snapshot, the spaces, and the observation layout.

Every backend reads its simulator into a ``Snapshot``; ``CrossingTask`` encodes it
with ``ObservationLayout``, which every decoder (the rules, the state discretiser)
uses as well. Nothing else knows where a field sits in the vector.

Frames and units
----------------
The route frame runs along the ego's path. ``s`` is the distance along the
route of the ego's *front bumper* [m]. A pedestrian's ``lon`` is its route
coordinate minus the ego's ``s`` (positive ahead of the bumper) [m]; ``lat``
is its offset from the path centre, positive to the ego's left [m]. Velocities
are the pedestrian's own, in the same frame [m/s]. ``heading_rel`` is the
pedestrian's walking direction minus the route's direction where the pedestrian is
(the ego's heading on a straight road) [rad], so a pedestrian crossing the route from
its right has +pi/2, also on the exit arm of a turn.

Observation (float32, every entry in [-1, 1]; values are clipped)
------------------------------------------------------------------
``observation.layout`` versions it: layout 2 adds ``hidden_curb``, layout 3 (the default) the
signal; a checkpoint saved before layouts were versioned is layout 1 (``hcdqn.experiment.folder``).

index        field (name)            scale
0            ego speed (ego_speed)   / observation.speed_scale_mps (20 m/s)
1            ego acceleration (ego_accel)       / observation.accel_scale_mps2 (8 m/s^2)
2            next crosswalk near edge minus s (crosswalk_near)  / distance_scale_m (150 m); 1 if none is left
3            next crosswalk far edge minus s (crosswalk_far)    / distance_scale_m; 1 if none is left
4            (layouts 2, 3) share of the next crosswalk's waiting places hidden by parked cars
             (hidden_curb, ``hcdqn.occlusion``); 0 without parked cars
5, 6, 7      (layout 3) the cars' light of the signal at the route's first crosswalk, one-hot:
             green, yellow, red (signal_green, signal_yellow, signal_red; ``hcdqn.traffic_signal``,
             whose stop line is that crosswalk's near edge); all 0 without a signal or once the
             front bumper is past the stop line
8            (layout 3) time until the cars' light changes (signal_change) / time_scale_s; 0 without
then, for each of the K nearest pedestrians in the driver's sight (by distance to the bumper;
absent ones all 0; E = 4 ego fields in layout 1, 5 in layout 2, 9 in layout 3):
E + 9k + 0   presence (present)      1 or 0
       + 1   lon                     / distance_scale_m
       + 2   lat                     / lateral_scale_m (10 m)
       + 3   velocity along (v_lon)  / ped_speed_scale_mps (3 m/s)
       + 4   velocity left (v_lat)   / ped_speed_scale_mps
       + 5   cos(heading_rel) (cos_heading)
       + 6   sin(heading_rel) (sin_heading)
       + 7   in crosswalk (in_crosswalk)  1 if crossing inside a crosswalk's extent, else 0
       + 8   time until the bumper reaches the pedestrian's crossing line (tta)
             / time_scale_s (10 s); 0 while the car is over that line,
             1 once passed or while the car stands still
The "next" crosswalk is the first whose far edge is still ahead of the ego's rear. A pedestrian
hidden by a parked car (``hcdqn.occlusion``) is not observed. A layout's size tells its version:
E + 9K entries, and no two versions' E differ by a multiple of 9 (``layout_of_size``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from gymnasium import spaces

from hcdqn.occlusion import hidden_curb, hidden_pedestrians
from hcdqn.traffic_signal import CAR_LIGHTS, SignalState, stop_line

WAITING, CROSSING, DONE = 0, 1, 2
SIGNAL_FIELDS = ("signal_green", "signal_yellow", "signal_red", "signal_change")
EGO_FIELDS = ("ego_speed", "ego_accel", "crosswalk_near", "crosswalk_far", "hidden_curb", *SIGNAL_FIELDS)
LAYOUTS = {1: EGO_FIELDS[:4], 2: EGO_FIELDS[:5], 3: EGO_FIELDS}  # observation.layout -> its ego fields
PEDESTRIAN_FIELDS = ("present", "lon", "lat", "v_lon", "v_lat", "cos_heading", "sin_heading", "in_crosswalk", "tta")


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
    heading_rel: float  # walking direction minus the route's direction at the pedestrian [rad]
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
    occluders: tuple = ()  # parked cars, ``hcdqn.occlusion.Box``es (route frame, absolute s)
    curb_lats: tuple[float, ...] = ()  # where the first crosswalk's pedestrians wait: lat of each curb [m]
    hidden: frozenset[str] | None = None  # ids of pedestrians out of the driver's sight (``hcdqn.occlusion``)
    signal: SignalState | None = None  # the signal at the route's first crosswalk (``hcdqn.traffic_signal``)

    def perceived_as(self, pedestrians: list[PedestrianState], hidden: frozenset[str] | None) -> Snapshot:
        """This snapshot with the pedestrians the car perceives, and who of them was hidden: every
        other field the same (``dataclasses.replace``, without its cost at every policy step)."""
        return Snapshot(self.time_s, self.ego, pedestrians, self.crosswalks, self.route_length, self.collision,
                        self.bystander_collisions, self.info, self.occluders, self.curb_lats, hidden, self.signal)  # fmt: skip


def observation_space(config: dict) -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=(ObservationLayout(config).size,), dtype=np.float32)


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
    """Seconds until the front bumper reaches a line `lon` ahead of it: 0 while the car
    (of `length`) is over the line; inf once it has passed it, or while it stands still."""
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


class ObservedPedestrian(NamedTuple):
    """One observed pedestrian, decoded (route frame, SI units; headings as cos and sin)."""

    lon: float
    lat: float
    v_lon: float
    v_lat: float
    cos_heading: float
    sin_heading: float
    in_crosswalk: bool
    tta: float  # [s]


if ObservedPedestrian._fields != PEDESTRIAN_FIELDS[1:]:  # decode unpacks a slot in this order
    raise ImportError("ObservedPedestrian must list PEDESTRIAN_FIELDS after 'present', in order")


class ObservedScene(NamedTuple):
    """An observation, decoded."""

    ego_speed: float  # [m/s]
    ego_accel: float  # [m/s^2]
    crosswalk_in_view: bool  # the next crosswalk's near edge lies within distance_scale_m
    crosswalk_near: float  # its near edge minus s [m]; distance_scale_m if none is in view
    crosswalk_far: float
    pedestrians: list[ObservedPedestrian]  # the present ones, nearest first
    hidden_curb: float = 0.0  # share of the next crosswalk's waiting places hidden (layouts 2, 3; else 0)
    signal: str | None = None  # the cars' light (layout 3): "green", "yellow" or "red"; None without a signal
    signal_change_s: float = 0.0  # until it changes [s] (up to time_scale_s)


def layout_of_size(size: int) -> tuple[int, int] | None:
    """(layout version, K) of an observation of `size` entries, or None if no layout has that size."""
    for version, fields in LAYOUTS.items():
        k, rest = divmod(size - len(fields), len(PEDESTRIAN_FIELDS))
        if k >= 1 and not rest:
            return version, k
    return None


def layout_text(shape: tuple[int, ...]) -> str:
    """An observation `shape` as a reader would name it: its layout version and K, if it has one."""
    layout = layout_of_size(shape[0]) if len(shape) == 1 else None
    return f"observation.layout = {layout[0]}, observation.pedestrians = {layout[1]}" if layout else "not an hcdqn layout"


class ObservationLayout:
    """The observation vector for one config (see the module docstring): where each field sits
    and its scale. ``encode`` builds it from a snapshot, ``decode`` reads it back; both follow
    its version's ego fields (``LAYOUTS``) and ``PEDESTRIAN_FIELDS``."""

    def __init__(self, config: dict) -> None:
        cfg = config["observation"]
        self.k, self.version = cfg["pedestrians"], cfg["layout"]
        self.ego_fields = LAYOUTS[self.version]
        self.size = len(self.ego_fields) + len(PEDESTRIAN_FIELDS) * self.k
        self.d_scale, self.lat_scale = cfg["distance_scale_m"], cfg["lateral_scale_m"]
        self.speed_scale, self.accel_scale = cfg["speed_scale_mps"], cfg["accel_scale_mps2"]
        self.v_scale, self.t_scale = cfg["ped_speed_scale_mps"], cfg["time_scale_s"]
        self.scales = {
            "ego_speed": self.speed_scale, "ego_accel": self.accel_scale, "crosswalk_near": self.d_scale,
            "crosswalk_far": self.d_scale, "hidden_curb": 1.0, "signal_green": 1.0, "signal_yellow": 1.0,
            "signal_red": 1.0, "signal_change": self.t_scale, "present": 1.0, "lon": self.d_scale, "lat": self.lat_scale,
            "v_lon": self.v_scale, "v_lat": self.v_scale, "cos_heading": 1.0, "sin_heading": 1.0,
            "in_crosswalk": 1.0, "tta": self.t_scale,
        }  # fmt: skip
        self._ego = {name: i for i, name in enumerate(self.ego_fields)}
        self._ped = {name: j for j, name in enumerate(PEDESTRIAN_FIELDS)}
        names = [*self.ego_fields, *PEDESTRIAN_FIELDS * self.k]
        self._scale_vector = np.array([self.scales[name] for name in names], dtype=np.float32)

    def index(self, name: str, pedestrian: int | None = None) -> int:
        """Where field `name` sits: an ego field, or a field of the `pedestrian`-th nearest slot."""
        if pedestrian is None:
            return self._ego[name]
        return len(self.ego_fields) + len(PEDESTRIAN_FIELDS) * pedestrian + self._ped[name]

    def names(self) -> list[str]:
        """Names of the observation entries, in order."""
        return [*self.ego_fields, *(f"ped{i}_{name}" for i in range(self.k) for name in PEDESTRIAN_FIELDS)]

    def encode(self, snapshot: Snapshot) -> np.ndarray:
        ego, d_scale, v_scale = snapshot.ego, self.d_scale, self.v_scale
        zone = next_crosswalk(snapshot)
        values = [  # EGO_FIELDS
            _clip(ego.speed / self.speed_scale),
            _clip(ego.accel / self.accel_scale),
            1.0 if zone is None else _clip((zone[0] - ego.s) / d_scale),
            1.0 if zone is None else _clip((zone[1] - ego.s) / d_scale),
        ]
        if self.version >= 2:
            values.append(hidden_curb(snapshot, zone))
        if self.version >= 3:
            signal = snapshot.signal
            if signal is None or ego.s > stop_line(snapshot):  # none, or the car is past its stop line
                values += (0.0, 0.0, 0.0, 0.0)
            else:
                values += (*(1.0 if signal.car == light else 0.0 for light in CAR_LIGHTS), _clip(signal.to_change_s / self.t_scale))
        hidden = hidden_pedestrians(snapshot)
        nearest = [p for p in sorted_pedestrians(snapshot) if p.id not in hidden][: self.k]
        for ped in nearest:
            tta = time_to_arrival(ped.lon, ego.speed, ego.length)
            values += (  # PEDESTRIAN_FIELDS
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
        values += [0.0] * (len(PEDESTRIAN_FIELDS) * (self.k - len(nearest)))
        return np.array(values, dtype=np.float32)

    def decode(self, obs: np.ndarray, nearest: int | None = None) -> ObservedScene:
        """`obs` in SI units, with the present pedestrians (at most the `nearest` ones); the values
        keep the observation's float32 precision."""
        values = obs * self._scale_vector  # each entry times its scale, in float32
        ego, present = self._ego, self._ped["present"]
        signal = None
        if "signal_red" in ego:
            lit = [light for light in CAR_LIGHTS if obs[ego[f"signal_{light}"]] > 0.5]
            signal = lit[0] if lit else None
        pedestrians = []
        for row in values[len(self.ego_fields) :].reshape(self.k, len(PEDESTRIAN_FIELDS))[:nearest]:
            if row[present] >= 0.5:
                _, lon, lat, v_lon, v_lat, cos_h, sin_h, in_crosswalk, tta = row  # PEDESTRIAN_FIELDS
                pedestrians.append(ObservedPedestrian(lon, lat, v_lon, v_lat, cos_h, sin_h, bool(in_crosswalk > 0.5), tta))
        return ObservedScene(
            values[ego["ego_speed"]], values[ego["ego_accel"]], bool(obs[ego["crosswalk_near"]] < 1.0),
            values[ego["crosswalk_near"]], values[ego["crosswalk_far"]], pedestrians,
            float(values[ego["hidden_curb"]]) if "hidden_curb" in ego else 0.0,
            signal, float(values[ego["signal_change"]]) if signal else 0.0,
        )  # fmt: skip
