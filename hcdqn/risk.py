"""Collision risk of the ego with one pedestrian, in [0, 1].

The measure is the brake threat number (BTN), a standard surrogate-safety
indicator: the deceleration needed to stop before the pedestrian's conflict
point, relative to the car's maximum braking,

    BTN = v^2 / (2 * d * a_max),     risk = clip(BTN, 0, 1) * exposure,

with v the ego speed [m/s], d the gap from the front bumper to the pedestrian's
crossing line [m] and a_max the maximum braking [m/s^2]. A pedestrian overlapping
the car's front (-L <= d <= 0) gives risk 1 at any speed > 0; one behind the
car (d < -L), or any pedestrian when the car stands still, gives 0.

`exposure` is 1 for a pedestrian inside the path corridor (|lateral| <= car
half-width + margin). Outside it, a pedestrian walking toward the corridor who
would enter it within `entry_horizon_s` counts with 1 - t_enter / horizon;
everyone else outside counts 0.

Shape against the seed paper's Figure 8: the paper's risk rises as the car
nears the pedestrian, faster at higher speed (about 0.04 at 1 m at low speed,
0.12 at 0.5 m at high speed). BTN has the same shape, rising as 1/d and as v^2,
but on an absolute scale: 1 means a stop is no longer possible, so its values
near the pedestrian are larger than the paper's (e.g. v = 2 m/s, d = 1 m and
a_max = 8 m/s^2 give 0.25).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RiskParams:
    max_decel_mps2: float = 8.0
    half_corridor_m: float = 1.4
    entry_horizon_s: float = 3.0
    vehicle_length_m: float = 4.5

    @classmethod
    def from_config(cls, config: dict) -> RiskParams:
        risk, ego = config["risk"], config["ego"]
        return cls(
            max_decel_mps2=risk["max_decel_mps2"],
            half_corridor_m=ego["width_m"] / 2 + risk["corridor_margin_m"],
            entry_horizon_s=risk["entry_horizon_s"],
            vehicle_length_m=ego["length_m"],
        )


def exposure(lateral_m: float, lateral_speed_toward_mps: float, params: RiskParams) -> float:
    """1 inside the corridor, a ramp for a pedestrian about to enter it, else 0."""
    outside = abs(lateral_m) - params.half_corridor_m
    if outside <= 0.0:
        return 1.0
    if lateral_speed_toward_mps <= 1e-6:
        return 0.0
    t_enter = outside / lateral_speed_toward_mps
    return max(0.0, 1.0 - t_enter / params.entry_horizon_s)


def brake_threat(speed_mps: float, gap_m: float, params: RiskParams) -> float:
    """clip(v^2 / (2 d a_max), 0, 1); 1 when overlapping the car's front, 0 once passed."""
    if speed_mps <= 0.0 or gap_m < -params.vehicle_length_m:
        return 0.0
    if gap_m <= 0.0:
        return 1.0
    return min(1.0, speed_mps * speed_mps / (2.0 * gap_m * params.max_decel_mps2))


def collision_risk(
    speed_mps: float, gap_m: float, lateral_m: float, lateral_speed_toward_mps: float, params: RiskParams
) -> float:
    """Risk in [0, 1]: non-decreasing in speed, non-increasing in gap, 0 outside the corridor."""
    e = exposure(lateral_m, lateral_speed_toward_mps, params)
    return 0.0 if e == 0.0 else e * brake_threat(speed_mps, gap_m, params)
