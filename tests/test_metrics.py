import math

import pytest

from hcdqn.metrics import METRIC_NAMES, EpisodeMetrics, clearance
from helpers import ped, snapshot


def run(frames, success=True, rewards=None, svo_deg=0.0):
    """`rewards` are (r_ego, r_ped) per frame."""
    m = EpisodeMetrics(half_corridor_m=1.4, svo_deg=svo_deg)
    for i, snap in enumerate(frames):
        m.update(snap, 0.1 * i, *(rewards or [(0.0, 0.0)] * len(frames))[i])
    return m.result(success)


def test_constant_speed_no_pedestrians():
    frames = [snapshot([], s=100.0 + 2.0 * i, speed=10.0, time_s=0.2 * i) for i in range(16)]
    out = run(frames, rewards=[(1.0, -0.5)] * 16)
    assert list(out) == METRIC_NAMES
    assert out["collision"] == 0 and out["success"] == 1
    assert out["episode_length_s"] == pytest.approx(3.0)
    assert out["mean_speed"] == pytest.approx(10.0)
    assert out["max_decel"] == 0.0 and out["mean_abs_jerk"] == 0.0
    assert out["return"] == pytest.approx(16.0) and out["return_ped"] == pytest.approx(-8.0)
    at_45 = run(frames, rewards=[(1.0, -0.5)] * 16, svo_deg=45.0)
    assert at_45["return"] == pytest.approx((16.0 - 8.0) * math.sqrt(0.5))  # cos 45 * 16 + sin 45 * -8
    # the rear (s - 4.5) clears the far edge 122 once s >= 126.5: s = 128 at t = 2.8 s
    assert out["ego_travel_time_s"] == pytest.approx(2.8)
    assert math.isnan(out["min_ttc_s"]) and math.isnan(out["pet_s"]) and math.isnan(out["min_distance_m"])
    assert out["max_risk"] == pytest.approx(1.5)  # the risks fed in were 0.1 * i


def test_braking_profile_decel_and_jerk():
    accels = [0.0, -3.0, -6.0, -6.0, 0.0]
    frames = [snapshot([], s=100.0 + i, speed=5.0, accel=a, time_s=0.2 * i) for i, a in enumerate(accels)]
    out = run(frames, success=False)
    assert out["max_decel"] == 6.0
    assert out["mean_abs_jerk"] == pytest.approx((15 + 15 + 0 + 30) / 4)
    assert out["success"] == 0


def test_distance_ttc_pet_and_waiting():
    # a pedestrian stands in the lane at route position 120 from t = 0 to t = 1.0, then leaves;
    # the car (10 m/s) reaches it at t = 2.0: PET = 1.0 s
    frames = []
    for i in range(21):
        t, s = 0.1 * i, 100.0 + 1.0 * i
        lat = 0.0 if t <= 1.0 + 1e-9 else 5.0
        frames.append(snapshot([ped(lon=120.0 - s, lat=lat, v_lat=0.0, wait=0.5)], s=s, speed=10.0, time_s=t))
    out = run(frames)
    assert out["pet_s"] == pytest.approx(1.0)
    assert out["min_ttc_s"] == pytest.approx(1.0)  # 10 m ahead at 10 m/s, the last time it was in the corridor
    assert out["ped_wait_s"] == pytest.approx(0.5)
    assert out["min_distance_m"] == pytest.approx(clearance(0.0, 5.0, 4.5, 1.8))


def test_clearance_geometry():
    assert clearance(3.0, 0.0, 4.5, 1.8) == 3.0  # ahead of the bumper
    assert clearance(-2.0, 0.5, 4.5, 1.8) == 0.0  # beside, touching
    assert clearance(-6.5, 0.0, 4.5, 1.8) == pytest.approx(2.0)  # behind the rear
    assert clearance(1.0, 1.9, 4.5, 1.8) == pytest.approx(math.hypot(1.0, 1.0))


def test_the_sweep_plot_takes_a_wilson_bound_a_hair_past_its_rate(tmp_path):
    """A rate of 0 with a lower bound of 1e-17 (floating point) drew a negative error bar."""
    import pandas as pd

    from hcdqn.plots import plot_sweep
    from hcdqn.results import summary_columns

    rows = []
    for angle, rate in ((0.0, 0.0), (45.0, 0.02)):
        row = dict.fromkeys(summary_columns(), 1.0)
        row.update(env_id="crosswalk-v0", agent="dqn", svo_deg=angle, collision_rate=rate, collision_wilson_low=rate + 1e-17,
                   collision_wilson_high=rate + 0.01, ped_wait_s_mean=0.1, ped_wait_s_ci95=0.5)  # fmt: skip
        rows.append(row)
    assert plot_sweep(tmp_path, pd.DataFrame(rows)).stat().st_size > 0


def test_the_sweep_plot_shows_every_agents_points(tmp_path, monkeypatch):
    """A second agent's collision rates above the first's stay on the axis (they were cut off)."""
    import pandas as pd

    from hcdqn import plots
    from hcdqn.results import summary_columns

    rows = []
    for agent, rates in (("dqn", (0.1, 0.01)), ("dqn-svo", (0.3, 0.02))):
        for angle, rate in zip((0.0, 45.0), rates):
            row = dict.fromkeys(summary_columns(), 1.0)
            row.update(env_id="crosswalk-v0", agent=agent, svo_deg=angle, collision_rate=rate, collision_wilson_low=rate / 2,
                       collision_wilson_high=rate * 1.2)  # fmt: skip
            rows.append(row)
    figures = []
    monkeypatch.setattr(plots.plt, "close", figures.append)
    plots.plot_sweep(tmp_path, pd.DataFrame(rows))
    assert figures[0].axes[3].get_ylim()[0] == 0 and figures[0].axes[3].get_ylim()[1] >= 0.36


def test_wilson_bounds_are_exact_at_zero_and_at_all():
    from hcdqn.results import wilson_interval

    assert wilson_interval(0, 1500)[0] == 0.0 and wilson_interval(1500, 1500)[1] == 1.0
    low, high = wilson_interval(3, 1500)
    assert 0.0 < low < 3 / 1500 < high < 0.01
