"""Parked cars that hide pedestrians, and the driver's line of sight past them: one piece of
code for every backend, on the snapshot's geometry (the route frame of ``hcdqn.interface``).

Parked cars (scene section ``occlusion``) stand at the road's edge, over the curb, in the band
where pedestrians wait: one row on each occluded side, along the approach to the first
crosswalk, its last car ``row_gap_m`` before the crosswalk's near edge, the others upstream of it
with ``spacing_m`` between them (``resolve_config`` refuses a row that could run past the road's
start). No car covers a pedestrian's crossing line, so pedestrians wait in the gaps between cars
and step out from there; a car moved upstream of a line may leave the row's first car off the road,
where it is left out.

The driver's eye sits ``DRIVER_BACK_M`` behind the front bumper and ``DRIVER_LEFT_M`` left of the
path's centre. A pedestrian is seen when the segment from the eye to its centre crosses no parked
car: a top-down view, every parked car taller than the line of sight. On a turn's exit arm the
route frame bends, so the line is exact on the straight approach where the cars stand and an
approximation beyond it. A hidden pedestrian is left out of the observation (``hcdqn.interface``);
the reward and the metrics still see it. With ``occlusion.dart_out`` (the default), the line of
sight works both ways: a waiting pedestrian the driver cannot see cannot see the car either, and
steps out as if no car were coming; the pedestrians' ``safe_step_off`` then no longer protects
a car that does not slow for what it cannot see.
"""

from __future__ import annotations

import bisect
import functools
import math
from typing import NamedTuple

import numpy as np

from hcdqn.scenario import CURB_OFFSET_M

DRIVER_BACK_M = 1.8  # the driver's eye behind the front bumper [m]
DRIVER_LEFT_M = 0.35  # and left of the path's centre [m]
CURB_GAP_M = 0.1  # a parked car's road-side edge beyond the road's edge [m]
LINE_CLEARANCE_M = 0.6  # no parked car within this of a pedestrian's crossing line [m]


class Box(NamedTuple):
    """A parked car in the route frame: ``s`` along the route (absolute), ``lat`` positive left [m]."""

    s_min: float
    s_max: float
    lat_min: float
    lat_max: float


def sees(front_s: float, s: float, lat: float, boxes) -> bool:
    """Whether the driver of a car with its front bumper at `front_s` sees the point (`s`, `lat`)
    past the parked cars `boxes`; the pedestrian there sees the car just as well."""
    es, elat = front_s - DRIVER_BACK_M, DRIVER_LEFT_M
    low, high, right, left = min(es, s), max(es, s), min(elat, lat), max(elat, lat)
    slope = (lat - elat) / (s - es) if s != es else 0.0
    for box in boxes:
        if box.s_max < low or box.s_min > high or box.lat_max < right or box.lat_min > left:
            continue  # outside the segment's bounding box
        if s == es:
            return False  # a segment across the road, through the car's extent along it
        a, b = elat + slope * (max(box.s_min, low) - es), elat + slope * (min(box.s_max, high) - es)
        if min(a, b) <= box.lat_max and max(a, b) >= box.lat_min:
            return False  # the segment's lat over the car's length overlaps the car's width
    return True


def blind_to_car(config: dict, boxes, front_s: float, s: float, lat: float) -> bool:
    """Whether a pedestrian waiting at (`s`, `lat`) decides without the car (``occlusion.dart_out``):
    hidden from its driver, it cannot see the car either, and crosses as if it were not there."""
    return bool(boxes) and config["occlusion"]["dart_out"] and not sees(front_s, s, lat, boxes)


def hidden_pedestrians(snapshot) -> frozenset[str]:
    """The ids of the pedestrians the driver cannot see, computed once per snapshot."""
    if snapshot.hidden is None:
        front, boxes = snapshot.ego.s, snapshot.occluders
        hidden = (p.id for p in snapshot.pedestrians if not sees(front, front + p.lon, p.lat, boxes))
        snapshot.hidden = frozenset(hidden) if boxes else frozenset()
    return snapshot.hidden


def shadow(s: float, lat: float, box: Box) -> tuple[float, float] | None:
    """The driver's eye positions along the route, ``es`` (its lat fixed at ``DRIVER_LEFT_M``), from
    which `box` hides the point (`s`, `lat`): an interval, as ``sees`` decides it, or None.

    On the segment from the point to the eye, lat(t) = lat + t (DRIVER_LEFT_M - lat) for t in [0, 1]
    does not depend on es: it lies within the car's width for t in [t0, t1]. There s(t) - s =
    t (es - s) must fall within the car's length, [a, b] relative to s: es - s in [a/t, b/t] for some
    t in [t0, t1], a union of intervals that is one interval."""
    if lat == DRIVER_LEFT_M:  # a segment along the route (no waiting place lies there)
        if not box.lat_min <= lat <= box.lat_max:
            return None
        return (box.s_min, math.inf) if s < box.s_min else (-math.inf, box.s_max) if s > box.s_max else (-math.inf, math.inf)
    d = DRIVER_LEFT_M - lat
    t0, t1 = sorted(((box.lat_min - lat) / d, (box.lat_max - lat) / d))
    t0, t1 = max(t0, 0.0), min(t1, 1.0)
    if t0 > t1:
        return None  # the segment never reaches the car's width
    a, b = box.s_min - s, box.s_max - s
    if t0 > 0.0:
        return s + min(a / t0, a / t1), s + max(b / t0, b / t1)
    if a <= 0.0 <= b:
        return -math.inf, math.inf  # the point lies within the car
    return (s + a / t1, math.inf) if a > 0.0 else (-math.inf, s + b / t1)


@functools.lru_cache(maxsize=64)
def curb_shadows(boxes: tuple[Box, ...], crosswalk: tuple[float, float], curb_lats: tuple[float, ...]) -> tuple:
    """The eye positions from which parked cars hide each waiting place of `crosswalk` (each curb
    at its near edge, centre and far edge): fixed for an episode, so computed once. Returned as
    (sorted starts, sorted ends, number of places) of every place's merged intervals, so that a
    step counts the places hidden at an eye position with two bisections."""
    near, far = crosswalk
    starts, ends, places = [], [], 0
    for lat in curb_lats:
        for s in (near, (near + far) / 2, far):
            places += 1
            merged: list[list[float]] = []
            for lo, hi in sorted(span for box in boxes if (span := shadow(s, lat, box)) is not None):
                if merged and lo <= merged[-1][1]:
                    merged[-1][1] = max(merged[-1][1], hi)
                else:
                    merged.append([lo, hi])
            starts += [lo for lo, _ in merged]
            ends += [hi for _, hi in merged]
    return tuple(sorted(starts)), tuple(sorted(ends)), places


def hidden_curb(snapshot, crosswalk: tuple[float, float] | None) -> float:
    """The share of `crosswalk`'s waiting places (each curb at its near edge, centre and far edge)
    hidden from the driver; 0 without parked cars or a crosswalk ahead."""
    if not snapshot.occluders or crosswalk is None or not snapshot.curb_lats:
        return 0.0
    starts, ends, places = curb_shadows(tuple(snapshot.occluders), tuple(crosswalk), tuple(snapshot.curb_lats))
    eye = snapshot.ego.s - DRIVER_BACK_M
    # a place's merged intervals are disjoint: the intervals holding the eye are those that start
    # at or before it, less those that end before it
    return (bisect.bisect_right(starts, eye) - bisect.bisect_left(ends, eye)) / places


def park_cars(rng: np.random.Generator, config: dict, near_edge: float, curb_lats: tuple[float, float],
              lines: list[float]) -> tuple[Box, ...]:  # fmt: skip
    """The parked cars of one episode: a row per occluded side (`curb_lats`: where the right and the
    left curb's pedestrians wait, as ``Snapshot.curb_lats``), ending before `near_edge` (the first
    crosswalk's), clear of every crossing line in `lines`. Draws nothing without parked cars."""
    cfg = config["occlusion"]
    low, high = (int(x) for x in cfg["parked_cars"])
    if high == 0:
        return ()
    sides = {"right": (1,), "left": (-1,), "both": (1, -1)}[cfg["sides"]]
    boxes = []
    for side in sides:
        count = int(rng.integers(low, high + 1))
        curb = curb_lats[0] if side > 0 else curb_lats[1]
        inner = curb + side * (CURB_OFFSET_M - CURB_GAP_M)  # the car's road-side edge (right side: lat < 0)
        outer = inner - side * cfg["car_width_m"]
        lat_min, lat_max = min(inner, outer), max(inner, outer)
        end = near_edge - float(rng.uniform(*cfg["row_gap_m"]))
        for _ in range(count):
            length = float(rng.uniform(*cfg["car_length_m"]))
            start = end - length
            while covered := [x for x in lines if start - LINE_CLEARANCE_M < x < end + LINE_CLEARANCE_M]:
                end = min(covered) - LINE_CLEARANCE_M  # leave the gap at the line: this car parks upstream of it
                start = end - length
            if start < 0.0:
                break
            boxes.append(Box(float(start), float(end), float(lat_min), float(lat_max)))
            end = start - float(rng.uniform(*cfg["spacing_m"]))
    return tuple(boxes)
