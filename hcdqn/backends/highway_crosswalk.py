"""``crosswalk-v0``: a highway-env scene with a zebra crossing and moving pedestrians.

A straight two-lane urban road along +x (the ego's lane at y = 0, the oncoming
lane at y = -lane_width; highway-env's y axis points down, so the ego's left is
-y). Pedestrians arrive at either curb at the crosswalk, accept or reject the
gap to the car (``hcdqn.pedestrian_model``), hesitate, and cross. The ego is
controlled longitudinally only: each action of the shared ``Discrete`` space is
an acceleration, and the speed is clamped to [0, speed limit].

Configure it like any highway-env env::

    gym.make("crosswalk-v0", config={"pedestrians": {"count": [2, 2]}, "svo": {"angle_deg": 0}})
    gym.make("crosswalk-v0", scene="crowd")

A config that varies per episode (``hcdqn.scene_distribution``) is drawn at each reset;
``scene`` is the episode's concrete config, ``config`` the env's.
"""

from __future__ import annotations

import math

import numpy as np
import pygame
from gymnasium import spaces
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.action import ActionType
from highway_env.envs.common.graphics import EnvViewer
from highway_env.envs.common.observation import ObservationType
from highway_env.road.graphics import RoadGraphics, RoadObjectGraphics
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.graphics import VehicleGraphics
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Obstacle, RoadObject

from hcdqn.errors import ConfigError
from hcdqn.interface import CROSSING, DONE, WAITING, EgoState, PedestrianState, Snapshot
from hcdqn.occlusion import Box, blind_to_car, park_cars
from hcdqn.pedestrian_model import Approach, Pedestrian, PedestrianSpec
from hcdqn.scenario import (
    CURB_OFFSET_M,
    SCHEMA,
    at_end,
    default_config,
    possible_values,
    resolve_config,
    scenario_overrides,
    scene_argument,
    speed_limit_mps,
)
from hcdqn.scene_distribution import SceneDistribution, draw_episode
from hcdqn.task import CrossingTask, Outcome
from hcdqn.traffic_signal import (
    GREEN,
    RED,
    YELLOW,
    YELLOW_STOP_DECEL_MPS2,
    PedestrianSignal,
    SignalState,
    stopping_decel,
)

SIDEWALK_M = 2.5
# two unconnected lanes: an oncoming car that reaches the road's end drives on out of the
# scene (joined at their ends, highway-env would route it back into the ego's lane)
EGO_LANE, ONCOMING_LANE = ("a", "b", 0), ("c", "d", 0)
PEDESTRIAN_COLOR = (255, 140, 0)
ZEBRA_COLOR = (255, 255, 255)
SIDEWALK_COLOR = (150, 150, 150)

VIEWER_DEFAULTS = {"screen_width": 800, "screen_height": 200, "scaling": 5.0}  # a wider window for the long road
SUMO_DEFAULTS = default_config()["sumo"]  # the schema's sumo section, which this env refuses to change


class RecordsPedestrianHits:
    """Remembers which vehicle hit a pedestrian (highway-env only marks both as crashed)."""

    def handle_collisions(self, other: RoadObject, dt: float = 0) -> None:
        super().handle_collisions(other, dt)
        if isinstance(other, PedestrianObject) and other.crashed and self not in other.hit_by:
            other.hit_by.append(self)


class EgoVehicle(RecordsPedestrianHits, Vehicle):
    """Longitudinal-only ego: follows its straight lane; speed clamped to [0, v_max]."""

    def __init__(self, road, position, speed: float, length: float, width: float, v_max: float) -> None:
        self.LENGTH, self.WIDTH = length, width
        super().__init__(road, position, heading=0.0, speed=speed)
        self.v_max = v_max
        self.accel_command = 0.0
        self.accel = 0.0
        self.color = VehicleGraphics.EGO_COLOR

    def act(self, action=None) -> None:
        if action is not None:
            self.accel_command = float(action)

    def step(self, dt: float) -> None:
        new_speed = min(self.v_max, max(0.0, self.speed + self.accel_command * dt))
        self.accel = (new_speed - self.speed) / dt
        self.speed = new_speed
        self.position[0] += self.speed * dt  # semi-implicit Euler, as SUMO's default
        self.impact = None  # a collision is an actual overlap (``crashed``), not a predicted one


class OncomingVehicle(RecordsPedestrianHits, IDMVehicle):
    """An IDM driver in the opposite lane that yields to pedestrians on the road ahead of it.

    While a pedestrian is crossing (or hesitating) at a line ahead of the car's front, IDM
    treats that line as a standing obstacle: the car stops before it and waits until the
    pedestrian has reached the far curb, as SUMO's drivers do at a zebra crossing. At a signal
    (``hcdqn.traffic_signal``) its stop line, the crosswalk's far edge, is one too while the
    cars have red, and on yellow where it can stop at ``YELLOW_STOP_DECEL_MPS2``."""

    YIELD_LOOKAHEAD_M = 80.0

    def act(self, action=None) -> None:
        super().act(action)
        if self.crashed:
            return
        front = self.position[0] - self.LENGTH / 2  # drives toward -x
        lines = [p.position[0] for p in self.road.pedestrians if p.person.phase == CROSSING and not p.crashed]
        signal = self.road.signal_state()
        if signal is not None and signal.car != GREEN:
            stop = front - self.road.oncoming_stop_line
            if stop > 0 and (signal.car == RED or stopping_decel(stop, self.speed) <= YELLOW_STOP_DECEL_MPS2):
                lines.append(self.road.oncoming_stop_line)
        gaps = [front - x for x in lines if 0.0 < front - x < self.YIELD_LOOKAHEAD_M]
        if gaps:
            obstacle = Obstacle(self.road, [front - min(gaps), self.position[1]], math.pi)
            self.action["acceleration"] = float(
                np.clip(min(self.action["acceleration"], self.acceleration(self, obstacle)), -self.ACC_MAX, self.ACC_MAX)
            )


class PedestrianObject(RoadObject):
    """A pedestrian on the road: ``hcdqn.pedestrian_model.Pedestrian`` decides, this object moves.

    It starts walking in the simulation step in which it steps off."""

    LENGTH = 0.5
    WIDTH = 0.5

    def __init__(self, road: CrosswalkRoad, spec: PedestrianSpec, y_start: float, y_end: float) -> None:
        heading = math.pi / 2 if y_end > y_start else -math.pi / 2
        super().__init__(road, [spec.crossing_s, y_start], heading=heading, speed=0.0)
        self.spec = spec
        self.person = Pedestrian(spec)
        self.y_end = y_end
        self.solid = True
        self.hit_by: list[Vehicle] = []

    def step(self, dt: float, ego: EgoVehicle, config: dict, walk: bool | None) -> None:
        """`walk`: the signal's WALK now (None without a signal; a jaywalker ignores it)."""
        person = self.person
        if person.phase == WAITING:
            cars = [self.approach_of(v) for v in self.road.oncoming_vehicles()]
            front, s, lat = ego.position[0] + ego.LENGTH / 2, self.position[0], -self.position[1]
            if not blind_to_car(config, self.road.parked, front, s, lat):
                cars.insert(0, self.approach_of(ego))
            if not person.consider_crossing(dt, cars, config, None if self.spec.jaywalker else walk):
                return
        if person.phase == DONE:  # walks away along the sidewalk
            self.position[0] += self.speed * math.cos(self.heading) * dt
            return
        self.speed = person.walking_speed(dt, self.approach_of(ego))
        direction = 1.0 if self.y_end > self.position[1] else -1.0
        self.position[1] += direction * self.speed * dt
        if (self.y_end - self.position[1]) * direction <= 0.0:
            self.position[1] = self.y_end
            person.reach_far_curb()
            self.heading = 0.0 if self.spec.exit_dir > 0 else math.pi
        self.lane_index = self.road.lane_at(self.position[1])

    def approach_of(self, vehicle: Vehicle) -> Approach:
        """`vehicle` as this pedestrian sees it: the ego drives +x, oncoming cars -x."""
        line, half = self.spec.crossing_s, vehicle.LENGTH / 2
        gap = line - (vehicle.position[0] + half) if isinstance(vehicle, EgoVehicle) else vehicle.position[0] - half - line
        accel = vehicle.accel if isinstance(vehicle, EgoVehicle) else vehicle.action.get("acceleration", 0.0)
        return Approach(gap, vehicle.speed, vehicle.LENGTH, float(accel))

    def handle_collisions(self, other: RoadObject, dt: float = 0) -> None:
        if not isinstance(other, PedestrianObject):
            super().handle_collisions(other, dt)


class ParkedCar(Obstacle):
    """A parked car at the road's edge (``hcdqn.occlusion``): it hides pedestrians, and never moves."""

    def __init__(self, road, box: Box) -> None:
        self.LENGTH, self.WIDTH = box.s_max - box.s_min, box.lat_max - box.lat_min
        super().__init__(road, [(box.s_min + box.s_max) / 2, -(box.lat_min + box.lat_max) / 2], heading=0.0)


class CrosswalkRoad(Road):
    """A road whose pedestrians arrive, decide and walk each simulation step."""

    def __init__(self, network, config: dict, specs: list[PedestrianSpec], np_random, record_history=False) -> None:
        super().__init__(network=network, np_random=np_random, record_history=record_history)
        self.config = config
        self.lane_width = config["road"]["lane_width_m"]
        self.pending = sorted(specs, key=lambda s: (s.arrival_s, bool(s.leader), s.id))  # a group's leader before its followers
        self.pedestrians: list[PedestrianObject] = []
        self.bystander_collisions = 0  # pedestrians hit by a car other than the ego
        self.parked: tuple[Box, ...] = ()  # hcdqn.occlusion's parked cars
        self.parked_cars: list[ParkedCar] = []  # the same, as highway-env objects to draw
        self.signal: PedestrianSignal | None = None  # hcdqn.traffic_signal's, at the crosswalk
        centre, width = config["crosswalk"]["position_m"], config["crosswalk"]["width_m"]
        self.oncoming_stop_line = centre + width / 2  # where oncoming cars stop for the signal
        self.time = 0.0

    def signal_state(self) -> SignalState | None:
        return self.signal.at(self.time) if self.signal is not None else None

    def lane_at(self, y: float):
        return EGO_LANE if y > -self.lane_width / 2 else ONCOMING_LANE

    def curbs(self) -> tuple[float, float]:
        """y of the right and the left waiting positions."""
        w = self.lane_width
        return w / 2 + CURB_OFFSET_M, -1.5 * w - CURB_OFFSET_M

    def spawn_arrivals(self) -> None:
        """Place the pedestrians whose arrival time has come at their curb."""
        while self.pending and self.pending[0].arrival_s <= self.time + 1e-9:
            spec = self.pending.pop(0)
            right, left = self.curbs()
            start, end = (right, left) if spec.side > 0 else (left, right)
            ped = PedestrianObject(self, spec, start, end)
            if spec.leader:  # arrives with its leader, who comes first (``pending``'s order)
                ped.person.leader = next(p.person for p in self.pedestrians if p.spec.id == spec.leader)
            self.pedestrians.append(ped)
            self.objects.append(ped)

    def oncoming_vehicles(self) -> list[OncomingVehicle]:
        return [v for v in self.vehicles if isinstance(v, OncomingVehicle) and not v.crashed]

    def neighbour_vehicles(self, vehicle, lane_index=None):
        """highway-env's car following, over vehicles only: a pedestrian on the sidewalk is within
        ``on_lane``'s margin of the outer lane; drivers yield to crossing pedestrians explicitly."""
        objects, self.objects = self.objects, [o for o in self.objects if not isinstance(o, PedestrianObject)]
        try:
            return super().neighbour_vehicles(vehicle, lane_index)
        finally:
            self.objects = objects

    def step(self, dt: float) -> None:
        ego = self.vehicles[0]
        self.spawn_arrivals()
        signal = self.signal_state()
        walk = signal.walk if signal is not None else None
        for ped in self.pedestrians:
            ped.step(dt, ego, self.config, walk)
        super().step(dt)
        self.time += dt
        self.vehicles = [v for v in self.vehicles if not (isinstance(v, OncomingVehicle) and v.position[0] < -v.LENGTH)]
        for ped in [p for p in self.pedestrians if p.hit_by and ego not in p.hit_by]:
            self.bystander_collisions += 1  # counted, and taken off the road; the ego's episode goes on
            self.pedestrians.remove(ped)
            self.objects.remove(ped)


class SnapshotObservation(ObservationType):
    """The shared interface's observation of the scene's snapshot."""

    def space(self) -> spaces.Space:
        return self.env.task.observation_space

    def observe(self) -> np.ndarray:
        return self.env.task.observe(self.env.last_snapshot)


class LongitudinalAction(ActionType):
    """Discrete accelerations [m/s^2] from ``action.accelerations_mps2``."""

    def space(self) -> spaces.Space:
        return self.env.task.action_space

    @property
    def vehicle_class(self):
        return EgoVehicle

    def act(self, action) -> None:
        self.controlled_vehicle.act(self.env.task.acceleration(action))

    def get_available_actions(self) -> list[int]:
        return list(range(self.env.task.action_space.n))


class CrosswalkViewer(EnvViewer):
    """highway-env's viewer, with the sidewalks, the zebra stripes and the pedestrians drawn over
    its frame and the cars drawn again on top. It extends ``display`` (whatever its signature)."""

    def display(self, *args, **kwargs) -> None:
        super().display(*args, **kwargs)
        if not self.enabled:
            return
        env, surface = self.env, self.sim_surface
        draw_crosswalk(env, surface)
        draw_signal(env, surface)
        for car in env.road.parked_cars:  # over the sidewalk, so drawn after it
            RoadObjectGraphics.display(car, surface, offscreen=self.offscreen)
        for ped in env.road.pedestrians:
            color = RoadObjectGraphics.RED if ped.crashed else PEDESTRIAN_COLOR
            pygame.draw.circle(surface, color, surface.vec2pix(ped.position), max(3, surface.pix(0.6)))
        RoadGraphics.display_traffic(env.road, surface, env.config["simulation_frequency"], self.offscreen)
        if not self.offscreen:
            self.screen.blit(surface, (0, 0))
            pygame.display.flip()


def draw_crosswalk(env: CrosswalkEnv, surface) -> None:
    w, length = env.scene["road"]["lane_width_m"], env.scene["road"]["length_m"]
    centre, width = env.scene["crosswalk"]["position_m"], env.scene["crosswalk"]["width_m"]
    for y0 in (w / 2, -1.5 * w - SIDEWALK_M):
        x, y = surface.pos2pix(0.0, y0)
        pygame.draw.rect(surface, SIDEWALK_COLOR, (x, y, surface.pix(length), surface.pix(SIDEWALK_M)))
    stripe = 0.5
    y = -1.5 * w + stripe / 2
    while y + stripe <= w / 2:
        x0, y0 = surface.pos2pix(centre - width / 2, y)
        pygame.draw.rect(surface, ZEBRA_COLOR, (x0, y0, surface.pix(width), max(1, surface.pix(stripe))))
        y += 2 * stripe


SIGNAL_COLORS = {GREEN: (0, 200, 0), YELLOW: (240, 200, 0), RED: (220, 0, 0)}


def draw_signal(env: CrosswalkEnv, surface) -> None:
    """The cars' light as a bar across the ego's lane at its stop line, and across the oncoming lane at theirs."""
    signal = env.road.signal_state()
    if signal is None:
        return
    w, color = env.scene["road"]["lane_width_m"], SIGNAL_COLORS[signal.car]
    centre, width = env.scene["crosswalk"]["position_m"], env.scene["crosswalk"]["width_m"]
    for x, y in ((centre - width / 2 - 0.6, -w / 2), (centre + width / 2, -1.5 * w)):
        x0, y0 = surface.pos2pix(x, y)
        pygame.draw.rect(surface, color, (x0, y0, max(2, surface.pix(0.6)), surface.pix(w)))


class CrosswalkEnv(AbstractEnv):
    """The crosswalk scenario. ``config`` is highway-env's (rendering keys) plus ``hcdqn.scenario.SCHEMA``.

    highway-env's hooks are pure reads: ``AbstractEnv.reset`` calls ``_reset``, then ``observe``
    and ``_info``; ``AbstractEnv.step`` calls ``_simulate``, then ``observe``, ``_reward``,
    ``_is_terminated``, ``_is_truncated`` and ``_info``. The scene is read once, at the end of
    ``_reset`` and of ``_simulate``, into ``last_snapshot`` and the task's outcome, and every hook
    only looks them up, in any order and as often as it is called."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, config: dict | None = None, render_mode: str | None = None, scene: str | None = None,
                 scenario: str | None = None) -> None:  # fmt: skip
        if render_mode not in (None, *self.metadata["render_modes"]):
            allowed = ", ".join(repr(m) for m in (None, *self.metadata["render_modes"]))
            raise ConfigError(f"render_mode = {render_mode!r} is invalid; allowed: one of {allowed}")
        scene = scene_argument(scene, scenario)
        if scene is not None:
            config = self.resolved_config(config, scene)
        self._reset_options: dict | None = None  # of the reset in progress, read by ``_reset``
        self.scene_name, self.scene = "", {}  # the episode's scene and its concrete config
        self.task: CrossingTask | None = None
        self.last_snapshot: Snapshot | None = None
        self._outcome: Outcome | None = None  # of the last step; None after a reset
        self._reset_info: dict = {}
        super().__init__(config, render_mode)

    @classmethod
    def default_config(cls) -> dict:
        """highway-env's defaults, with hcdqn's scenario sections over them (they replace its
        observation and action types, and its simulation and policy frequencies)."""
        highway = {**super().default_config(), **VIEWER_DEFAULTS}
        return {**default_config(), **{k: v for k, v in highway.items() if k not in SCHEMA}}  # hcdqn's sections first

    @classmethod
    def highway_keys(cls) -> dict:
        """The keys highway-env reads (rendering, viewer), with their defaults: accepted as they are."""
        return {k: v for k, v in cls.default_config().items() if k not in SCHEMA}

    @classmethod
    def resolved_config(cls, config: dict | None = None, scene: str | None = None, scenario: str | None = None) -> dict:
        """The env's config for these arguments, checked, without building a scene."""
        base, extra, scene = cls.default_config(), cls.highway_keys(), scene_argument(scene, scenario)
        if scene is not None:  # the scene file's keys over the defaults, then `config` over them
            base = resolve_config(scenario_overrides(scene), base=base, extra_keys=extra)
        return cls._checked(resolve_config(config, base=base, extra_keys=extra))

    @staticmethod
    def _checked(config: dict) -> dict:
        """`config`, with every value a draw of a sumo key can give (in every scene) at its default."""
        for scene in SceneDistribution(config).variants:
            for key, default in SUMO_DEFAULTS.items():
                other = [v for v in possible_values(scene["sumo"][key]) if v != default]
                if other:
                    raise ConfigError(
                        f"sumo.{key} = {other[0]!r} is invalid for crosswalk-v0; allowed: {default!r} "
                        "(sumo keys apply to SUMO envs only)"
                    )
        return config

    def configure(self, config: dict | None) -> None:
        self.config = self._checked(resolve_config(config, base=self.config, extra_keys=self.highway_keys()))
        if self.config["offscreen_rendering"] is None:
            self.config["offscreen_rendering"] = self.render_mode != "human"
        self.scenes = SceneDistribution(self.config)
        self.scene = at_end(self.scenes.variants[0], 0)  # until the first reset draws one
        self.task = CrossingTask(self.scene)

    def define_spaces(self) -> None:
        """highway-env calls this at every reset; the spaces stay the same objects while the config
        gives equal ones, so that a seeded ``action_space`` stays seeded (and ``reset`` draws nothing
        from it), as on any gymnasium env."""
        self.observation_type = SnapshotObservation(self)
        self.action_type = LongitudinalAction(self)
        for name, space in (("observation_space", self.observation_type.space()), ("action_space", self.action_type.space())):
            if getattr(self, name, None) != space:
                setattr(self, name, space)

    # -- scene ---------------------------------------------------------------
    def _reset(self) -> None:
        episode = draw_episode(self.scenes, self.np_random, self._reset_options)  # as on the SUMO envs
        self.scene_name, self.scene, self.task = episode.scene_name, episode.scene, episode.task
        cfg = self.scene
        w, length = cfg["road"]["lane_width_m"], cfg["road"]["length_m"]
        v_max = speed_limit_mps(cfg)
        net = RoadNetwork()
        c, s, n = LineType.CONTINUOUS_LINE, LineType.STRIPED, LineType.NONE
        net.add_lane(*EGO_LANE[:2], StraightLane([0.0, 0.0], [length, 0.0], width=w, line_types=(s, c), speed_limit=v_max))
        net.add_lane(*ONCOMING_LANE[:2], StraightLane([length, -w], [0.0, -w], width=w, line_types=(n, c), speed_limit=v_max))
        self.road = CrosswalkRoad(net, cfg, episode.pedestrians, self.np_random, record_history=cfg["show_trajectories"])
        ego_cfg = cfg["ego"]
        x = ego_cfg["start_m"] - ego_cfg["length_m"] / 2
        ego = EgoVehicle(self.road, [x, 0.0], episode.ego_speed, ego_cfg["length_m"], ego_cfg["width_m"], v_max)
        self.road.vehicles.append(ego)
        self.vehicle = ego
        self._add_oncoming_traffic(cfg["traffic"]["oncoming_vehicles"], length, v_max)
        right, left = self.road.curbs()
        self.curb_lats = (-right, -left)  # highway-env's y points right of the ego
        centre, width = cfg["crosswalk"]["position_m"], cfg["crosswalk"]["width_m"]
        lines = [spec.crossing_s for spec in episode.pedestrians]
        self.parked = self.road.parked = park_cars(self.np_random, cfg, centre - width / 2, self.curb_lats, lines)
        self.road.parked_cars = [ParkedCar(self.road, box) for box in self.parked]  # drawn, never in road.objects: nothing drives there
        self.road.signal = episode.signal
        self.road.spawn_arrivals()
        self.last_snapshot = self.read_snapshot()
        self._reset_info, self._outcome = self.task.begin(self.last_snapshot), None

    def _simulate(self, action=None) -> None:
        super()._simulate(action)
        self.last_snapshot = self.read_snapshot()
        self._outcome = self.task.transition(self.last_snapshot)

    def _add_oncoming_traffic(self, count: int, length: float, v_max: float) -> None:
        if count == 0:
            return
        lane = self.road.network.get_lane(ONCOMING_LANE)
        spacing = length / count
        for i in range(count):
            longitudinal = i * spacing + float(self.np_random.uniform(0, 0.5 * spacing))
            speed = float(self.np_random.uniform(0.6, 1.0)) * v_max
            vehicle = OncomingVehicle(self.road, lane.position(longitudinal, 0.0), lane.heading_at(longitudinal), speed)
            vehicle.target_speed = speed
            self.road.vehicles.append(vehicle)

    def read_snapshot(self) -> Snapshot:
        ego = self.vehicle
        front = float(ego.position[0] + ego.LENGTH / 2)
        lat_ego = -float(ego.position[1])
        pedestrians = [
            PedestrianState(
                id=p.spec.id,
                lon=float(p.position[0]) - front,
                lat=-float(p.position[1]) - lat_ego,
                v_lon=p.speed * math.cos(p.heading),
                v_lat=-p.speed * math.sin(p.heading),
                heading_rel=-p.heading - ego.heading,
                state=p.person.phase,
                wait_time_s=p.person.wait_time_s,
            )
            for p in self.road.pedestrians
        ]
        centre, width = self.scene["crosswalk"]["position_m"], self.scene["crosswalk"]["width_m"]
        return Snapshot(
            time_s=round(self.road.time, 9),
            ego=EgoState(front, float(ego.speed), ego.accel, float(ego.heading), ego.LENGTH, ego.WIDTH),
            pedestrians=pedestrians,
            crosswalks=[(centre - width / 2, centre + width / 2)],
            route_length=self.scene["road"]["length_m"],
            collision=any(ego in p.hit_by for p in self.road.pedestrians),
            bystander_collisions=self.road.bystander_collisions,
            occluders=self.parked,
            curb_lats=self.curb_lats,
            signal=self.road.signal_state(),
        )

    # -- highway-env hooks: reads of the last snapshot and outcome ---------------
    def _reward(self, action) -> float:
        return self._outcome.reward if self._outcome else 0.0

    def _rewards(self, action) -> dict[str, float]:
        info = self._outcome.info if self._outcome else self._reset_info
        return {"r_ego": info["r_ego"], "r_ped": info["r_ped"]}

    def _is_terminated(self) -> bool:
        return bool(self._outcome and self._outcome.terminated)

    def _is_truncated(self) -> bool:
        return bool(self._outcome and self._outcome.truncated)

    def _info(self, obs, action=None) -> dict:
        info = self._outcome.info if self._outcome else self._reset_info
        return {**info, "crashed": bool(self.vehicle.crashed)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Options: ``config`` (as highway-env), ``pedestrians`` (PedestrianSpecs or dicts, replacing the
        drawn ones) and ``ego_speed`` [m/s], for scripted scenes, read against the scene this reset draws."""
        if isinstance(options, dict) and "config" in options:
            self.configure(options["config"])  # highway-env's reset option, applied before the scene is drawn
            options = {k: v for k, v in options.items() if k != "config"}
        self._reset_options = options
        space, self.action_space = self.action_space, None  # highway-env's reset samples an action (unused) from a space of its own
        try:
            return super().reset(seed=seed)
        finally:
            if space is not None and space == self.action_space:
                self.action_space = space

    def step(self, action):
        self.task.acceleration(action)  # a one-line error for an invalid action
        if self.task.done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        return super().step(action)

    def render(self):
        if self.render_mode is not None and self.viewer is None:
            self.viewer = CrosswalkViewer(self)
        return super().render()
