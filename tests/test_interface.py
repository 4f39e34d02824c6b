import math

import numpy as np
import pytest

from hcdqn.interface import ObservationLayout, action_space, layout_of_size, observation_space
from hcdqn.scenario import resolve_config
from helpers import CONFIG, DONE, WAITING, ped, snapshot

K = CONFIG["observation"]["pedestrians"]
LAYOUT = ObservationLayout(CONFIG)
EGO_FEATURES, PEDESTRIAN_FEATURES = 9, 9  # layout 3


def build_observation(snap, config):
    return ObservationLayout(config).encode(snap)


def slot(obs, i):
    start = LAYOUT.index("present", i)
    return obs[start : start + PEDESTRIAN_FEATURES]


def test_spaces_shapes_and_bounds():
    space = observation_space(CONFIG)
    assert space.shape == (EGO_FEATURES + PEDESTRIAN_FEATURES * 4,)
    assert space.dtype == np.float32 and np.all(space.low == -1) and np.all(space.high == 1)
    assert action_space(CONFIG).n == 6
    assert action_space(resolve_config({"action": {"accelerations_mps2": "paper"}})).n == 2
    k8 = resolve_config({"observation": {"pedestrians": 8}})
    assert observation_space(k8).shape == (9 + 9 * 8,)
    assert len(LAYOUT.names()) == space.shape[0]
    layout1 = resolve_config({"observation": {"pedestrians": 8, "layout": 1}})  # a checkpoint's from before hidden_curb
    assert observation_space(layout1).shape == (4 + 9 * 8,) and "hidden_curb" not in ObservationLayout(layout1).names()
    assert layout_of_size(4 + 9 * 8) == (1, 8) and layout_of_size(5 + 9 * 8) == (2, 8) and layout_of_size(9 + 9 * 8) == (3, 8)
    assert layout_of_size(7) is None


def test_pedestrian_straight_ahead_in_crosswalk():
    obs = build_observation(snapshot([ped(lon=20.0, lat=0.0)], s=100.0, speed=10.0), CONFIG)
    assert obs.dtype == np.float32 and observation_space(CONFIG).contains(obs)
    assert obs[0] == pytest.approx(10.0 / 20.0)
    assert obs[2] == pytest.approx(18.0 / 150.0) and obs[3] == pytest.approx(22.0 / 150.0)
    f = slot(obs, 0)
    assert f[0] == 1.0
    assert f[1] == pytest.approx(20.0 / 150.0) and f[2] == pytest.approx(0.0)
    assert f[4] == pytest.approx(1.3 / 3.0)
    assert f[5] == pytest.approx(0.0, abs=1e-6) and f[6] == pytest.approx(1.0)
    assert f[7] == 1.0  # route position 120 is inside [118, 122]
    assert f[8] == pytest.approx(2.0 / 10.0)  # 20 m at 10 m/s
    assert np.all(obs[EGO_FEATURES + PEDESTRIAN_FEATURES :] == 0)


def test_pedestrian_behind_the_car():
    obs = build_observation(snapshot([ped(lon=-8.0, lat=0.0, state=DONE)], s=130.0), CONFIG)
    f = slot(obs, 0)
    assert f[0] == 1.0 and f[1] == pytest.approx(-8.0 / 150.0)
    assert f[7] == 0.0 and f[8] == 1.0  # passed: never reached again
    assert obs[2] == 1.0 and obs[3] == 1.0  # no crosswalk left ahead of the car's rear


def test_pedestrian_waiting_at_the_curb():
    obs = build_observation(snapshot([ped(lon=20.0, lat=-2.35, v_lat=0.0, state=WAITING, wait=3.0)]), CONFIG)
    f = slot(obs, 0)
    assert f[0] == 1.0 and f[2] == pytest.approx(-0.235)
    assert f[3] == 0.0 and f[4] == 0.0 and f[7] == 0.0


def test_no_pedestrians_all_zero_padding():
    obs = build_observation(snapshot([]), CONFIG)
    assert np.all(obs[EGO_FEATURES:] == 0)
    stopped = build_observation(snapshot([ped(lon=5.0)], speed=0.0), CONFIG)
    assert slot(stopped, 0)[8] == 1.0  # a standing car never arrives


def test_more_than_k_pedestrians_keeps_the_nearest_sorted():
    peds = [ped(pid=f"p{i}", lon=float(d), lat=1.0) for i, d in enumerate([50, 5, 30, 10, 70, 2])]
    obs = build_observation(snapshot(peds), CONFIG)
    lons = [slot(obs, i)[1] * 150.0 for i in range(K)]
    assert lons == pytest.approx([2, 5, 10, 30])


def test_values_are_clipped_into_the_box():
    obs = build_observation(snapshot([ped(lon=900.0, lat=-50.0, v_lat=-20.0)], speed=80.0, accel=-30.0), CONFIG)
    assert observation_space(CONFIG).contains(obs)
    assert obs[0] == 1.0 and obs[1] == -1.0 and slot(obs, 0)[2] == -1.0


def test_heading_relative_encoding():
    obs = build_observation(snapshot([ped(heading=math.pi)]), CONFIG)
    assert slot(obs, 0)[5] == pytest.approx(-1.0) and slot(obs, 0)[6] == pytest.approx(0.0, abs=1e-6)
    from_right = slot(build_observation(snapshot([ped(heading=math.pi / 2)]), CONFIG), 0)
    from_left = slot(build_observation(snapshot([ped(heading=-math.pi / 2)]), CONFIG), 0)
    assert from_right[6] == pytest.approx(1.0) and from_left[6] == pytest.approx(-1.0)
    assert from_right[5] == pytest.approx(0.0, abs=1e-6) and from_left[5] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("k", [1, 4, 7])
def test_decode_reads_back_every_field_by_name(k):
    config = resolve_config({"observation": {"pedestrians": k}})
    layout = ObservationLayout(config)
    peds = [ped(pid=f"p{i}", lon=5.0 + 7 * i, lat=1.5 - i, v_lon=0.2, v_lat=-1.1, heading=0.3 * i) for i in range(k + 1)]
    snap = snapshot(peds, s=100.0, speed=9.0, accel=-2.0)
    scene = layout.decode(layout.encode(snap))
    assert (scene.ego_speed, scene.ego_accel) == pytest.approx((9.0, -2.0))
    assert scene.crosswalk_in_view and (scene.crosswalk_near, scene.crosswalk_far) == pytest.approx((18.0, 22.0))
    assert len(scene.pedestrians) == k  # the k nearest of k + 1
    for decoded, p in zip(scene.pedestrians, peds):
        assert (decoded.lon, decoded.lat, decoded.v_lon, decoded.v_lat) == pytest.approx((p.lon, p.lat, p.v_lon, p.v_lat), abs=1e-4)
        assert (decoded.cos_heading, decoded.sin_heading) == pytest.approx((math.cos(p.heading_rel), math.sin(p.heading_rel)), abs=1e-6)
        assert decoded.tta == pytest.approx(p.lon / 9.0, abs=1e-4)
        assert decoded.in_crosswalk == (118.0 <= 100.0 + p.lon <= 122.0)  # the crosswalk's extent
    assert any(d.in_crosswalk for d in scene.pedestrians) == (k >= 3)  # lon 19: the third pedestrian
    assert layout.index("tta", k - 1) == layout.size - 1 and len(layout.names()) == layout.size
    assert layout.decode(layout.encode(snapshot([], s=190.0))).crosswalk_in_view is False
