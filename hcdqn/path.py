"""The ego's route as a polyline: world (x, y) <-> route frame (s, lateral)."""

from __future__ import annotations

import math

import numpy as np


class RoutePath:
    """A polyline route. ``s`` is the distance along it; lateral is positive to the left."""

    def __init__(self, points) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] != 2:
            raise ValueError("a route needs at least two (x, y) points")
        seg = np.diff(pts, axis=0)
        self.points = pts
        self.seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self.seg_dir = seg / self.seg_len[:, None]
        self.seg_start_s = np.concatenate([[0.0], np.cumsum(self.seg_len)[:-1]])
        self.length = float(self.seg_len.sum())

    def project(self, x: float, y: float) -> tuple[float, float, int]:
        """(s, lateral, segment index) of the closest point on the route."""
        rel = np.array([x, y]) - self.points[:-1]
        along = np.clip(np.einsum("ij,ij->i", rel, self.seg_dir), 0.0, self.seg_len)
        foot = self.points[:-1] + self.seg_dir * along[:, None]
        i = int(np.argmin(np.hypot(*(np.array([x, y]) - foot).T)))
        d = self.seg_dir[i]
        lateral = d[0] * rel[i, 1] - d[1] * rel[i, 0]
        return float(self.seg_start_s[i] + along[i]), float(lateral), i

    def heading(self, segment: int) -> float:
        d = self.seg_dir[segment]
        return math.atan2(d[1], d[0])

    def to_frame(self, segment: int, vx: float, vy: float) -> tuple[float, float]:
        """A world vector in the route frame of `segment`: (along, left)."""
        d = self.seg_dir[segment]
        return d[0] * vx + d[1] * vy, d[0] * vy - d[1] * vx
