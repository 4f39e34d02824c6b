"""Discrete states of the shared observation: Q-learning's table, and the visit counts of
every evaluation.

  ego speed                  ``speed_bins`` equal bins over [0, speed_scale]
  distance to the crosswalk  ``distance_bins`` equal bins of the near-edge distance over [-10, distance_scale] m
  nearest pedestrian         its lateral offset (``lateral_bins`` over [-lateral_scale/2, lateral_scale/2]),
                             its time to arrival (``tta_bins`` over [0, time_scale]) and its in-crosswalk flag,
                             or one extra "no pedestrian" state
The state index is the mixed-radix number of these bins.
"""

from __future__ import annotations

import math

import numpy as np

from hcdqn.interface import ObservationLayout


class StateDiscretiser:
    def __init__(self, config: dict, speed_bins: int = 6, distance_bins: int = 8, lateral_bins: int = 5, tta_bins: int = 5) -> None:
        self.layout = ObservationLayout(config)
        self.speed_bins, self.distance_bins = speed_bins, distance_bins
        self.lateral_bins, self.tta_bins = lateral_bins, tta_bins
        self.pedestrian_states = lateral_bins * tta_bins * 2 + 1
        self.n_states = speed_bins * distance_bins * self.pedestrian_states

    @staticmethod
    def _bin(x: float, low: float, high: float, n: int) -> int:
        return int(min(n - 1, max(0, math.floor((x - low) / (high - low) * n))))

    def state(self, obs: np.ndarray) -> int:
        layout, scene = self.layout, self.layout.decode(obs, nearest=1)
        speed = self._bin(scene.ego_speed, 0.0, layout.speed_scale, self.speed_bins)
        distance = self._bin(scene.crosswalk_near, -10.0, layout.d_scale, self.distance_bins)
        if not scene.pedestrians:
            pedestrian = self.pedestrian_states - 1
        else:
            nearest, half_lat = scene.pedestrians[0], layout.lat_scale / 2
            lat = self._bin(nearest.lat, -half_lat, half_lat, self.lateral_bins)
            tta = self._bin(nearest.tta, 0.0, layout.t_scale, self.tta_bins)
            pedestrian = (lat * self.tta_bins + tta) * 2 + int(nearest.in_crosswalk)
        return (speed * self.distance_bins + distance) * self.pedestrian_states + pedestrian
