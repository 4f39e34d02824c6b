import math

from hypothesis import given
from hypothesis import strategies as st

from hcdqn.risk import RiskParams, brake_threat, collision_risk

P = RiskParams(max_decel_mps2=8.0, half_corridor_m=1.4, entry_horizon_s=3.0, vehicle_length_m=4.5)
speeds = st.floats(0.0, 40.0)
gaps = st.floats(0.01, 500.0)
lats = st.floats(-20.0, 20.0)
toward = st.floats(-3.0, 3.0)


@given(speeds, st.floats(-50.0, 500.0), lats, toward)
def test_bounds(v, d, lat, vt):
    r = collision_risk(v, d, lat, vt, P)
    assert 0.0 <= r <= 1.0 and math.isfinite(r)


@given(speeds, speeds, gaps, st.floats(-1.4, 1.4))
def test_non_decreasing_in_speed(v1, v2, d, lat):
    lo, hi = sorted((v1, v2))
    assert collision_risk(lo, d, lat, 0.0, P) <= collision_risk(hi, d, lat, 0.0, P)


@given(speeds, gaps, gaps, st.floats(-1.4, 1.4))
def test_non_increasing_in_distance(v, d1, d2, lat):
    near, far = sorted((d1, d2))
    assert collision_risk(v, far, lat, 0.0, P) <= collision_risk(v, near, lat, 0.0, P)


@given(speeds, st.floats(-50.0, 500.0), st.floats(1.41, 20.0), st.floats(-3.0, 0.0), st.sampled_from([-1, 1]))
def test_zero_outside_corridor_when_not_entering(v, d, lat_abs, away_or_still, side):
    # moving away from (or parallel to) the corridor: never a risk
    assert collision_risk(v, d, side * lat_abs, away_or_still, P) == 0.0


def test_pedestrian_about_to_enter_counts():
    # 1 m outside the corridor walking toward it at 1 m/s: enters in 1 s, within the 3 s horizon
    assert collision_risk(10.0, 20.0, 2.4, 1.0, P) > 0.0
    # 9 m outside at 1 m/s: 9 s away, not about to enter
    assert collision_risk(10.0, 20.0, 10.4, 1.0, P) == 0.0


def test_known_values_and_shape():
    assert brake_threat(8.0, 4.0, P) == 1.0  # needs exactly a_max
    assert brake_threat(4.0, 8.0, P) == 0.125  # 16 / (2 * 8 * 8)
    assert brake_threat(0.0, 1.0, P) == 0.0
    assert brake_threat(5.0, -1.0, P) == 1.0  # over the pedestrian's line
    assert brake_threat(5.0, -10.0, P) == 0.0  # passed
    # as in the paper's Figure 8: rises as the car nears, faster at higher speed
    slow = [collision_risk(3.0, d, 0.0, 0.0, P) for d in (10.0, 5.0, 2.0)]
    fast = [collision_risk(6.0, d, 0.0, 0.0, P) for d in (10.0, 5.0, 2.0)]
    assert slow == sorted(slow) and fast == sorted(fast)
    assert all(f > s for f, s in zip(fast, slow))
