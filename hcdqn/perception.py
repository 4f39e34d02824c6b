"""Imperfect perception of pedestrians (scene section ``perception``), applied where the
observation is encoded, so that every backend gets it from this code.

Each policy step, the car perceives the pedestrians of ``latency_steps`` policy steps ago (the
first snapshot of the episode until there are that many), at the positions they had then, seen
from where the car is now; each is missed with ``miss_probability``, independently per
pedestrian and step; the others get Gaussian noise on their position (``position_noise_m``, on
lon and lat) and velocity (``speed_noise_mps``, on v_lon and v_lat). The ego's own state is
exact. The reward and the metrics see the true scene. The noise comes from a generator spawned
from the env's (``hcdqn.scene_distribution.draw_episode``): the same seed gives the same
perception, and the episode itself (its pedestrians, traffic and parked cars) is the one the
same scene gives without imperfect perception.
"""

from __future__ import annotations

import collections

import numpy as np

from hcdqn.interface import PedestrianState, Snapshot
from hcdqn.occlusion import hidden_pedestrians


def imperfect(config: dict) -> bool:
    """Whether the scene `config` perceives pedestrians imperfectly."""
    cfg = config["perception"]
    return any(cfg[key] for key in ("position_noise_m", "speed_noise_mps", "miss_probability", "latency_steps"))


class Perception:
    """What the car perceives of each snapshot of one episode, in order (``perceive`` once per snapshot)."""

    def __init__(self, config: dict, rng: np.random.Generator) -> None:
        cfg = config["perception"]
        self.rng = rng
        self.position_noise, self.speed_noise = cfg["position_noise_m"], cfg["speed_noise_mps"]
        self.miss = cfg["miss_probability"]
        self.past: collections.deque[Snapshot] = collections.deque(maxlen=cfg["latency_steps"] + 1)

    def perceive(self, snapshot: Snapshot) -> Snapshot:
        self.past.append(snapshot)
        then = self.past[0]  # latency_steps ago, or the episode's first snapshot
        shift = then.ego.s - snapshot.ego.s  # a pedestrian's lon then, seen from the bumper now
        peds, perceived = then.pedestrians, []
        if peds:  # no draws without pedestrians: the generator's calls would draw nothing
            noise = self.rng.standard_normal((len(peds), 4)).tolist()  # per pedestrian: lon, lat, v_lon, v_lat
            draws = self.rng.random(len(peds)).tolist()
            pos, vel = self.position_noise, self.speed_noise
            perceived = [
                PedestrianState(
                    p.id, p.lon + shift + pos * dl, p.lat + pos * dt, p.v_lon + vel * dv, p.v_lat + vel * dw,
                    p.heading_rel, p.state, p.wait_time_s,
                )
                for p, (dl, dt, dv, dw), draw in zip(peds, noise, draws)
                if draw >= self.miss
            ]  # fmt: skip
        # with parked cars, who was out of sight is decided on the true scene of then
        return snapshot.perceived_as(perceived, hidden_pedestrians(then))
