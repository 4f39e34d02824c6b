import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hcdqn  # noqa: F401
from hcdqn.errors import ConfigError
from hcdqn.pedestrian_model import PedestrianSpec, stopping_distance
from hcdqn.task import INFO_KEYS

HOLD, BRAKE = 3, 0
UNSAFE = {"pedestrians": {"safe_step_off": False}}


@pytest.fixture
def make():
    envs = []

    def _make(env_id="sumo-crosswalk-v0", **kwargs):
        env = gym.make(env_id, **kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()


def occupied_crossing_ped():
    # steps off at 7 s, so it is on the crossing, in the ego's lane, when a 10 m/s car arrives
    return PedestrianSpec("p", "distracted", 7.0, 1, 1.3, 0.5, 0.0, 120.0, False)


def drive(env, action, seed=0, options=None, record_roads=False):
    obs, info = env.reset(seed=seed, options=options)
    trace, roads, done = [obs], set(), False
    while not done:
        obs, _, terminated, truncated, info = env.step(action)
        trace.append(obs)
        done = terminated or truncated
        if record_roads:
            sim = env.unwrapped.sim
            roads |= {sim.person.getRoadID(p) for p in sim.person.getIDList()}
    return info, np.array(trace), roads


def test_pedestrians_walk_over_the_crossing(make):
    env = make(config={"pedestrians": {"count": [3, 3], "arrival_window_s": [0.0, 2.0]}})
    info, _, roads = drive(env, BRAKE, record_roads=True)
    assert ":C_c0" in roads  # the zebra crossing's edge
    assert {"WC", "CW"} & roads


def test_constant_speed_through_an_occupied_crossing_collides(make):
    env = make(config=UNSAFE)
    opts = {"pedestrians": [occupied_crossing_ped()], "ego_speed": 10.0}
    info, _, _ = drive(env, HOLD, options=opts)
    assert info["collision"] and info["metrics"]["collision"] == 1
    assert info["time_s"] < 15.0


def test_sumo_native_driver_yields(make):
    env = make(config={**UNSAFE, "sumo": {"driver": "native"}})
    info, _, _ = drive(env, HOLD, options={"pedestrians": [occupied_crossing_ped()], "ego_speed": 10.0})
    assert info["metrics"]["collision"] == 0 and info["success"]
    assert info["metrics"]["max_decel"] > 1.0  # it braked for the pedestrian


def test_second_simulation_in_one_process_is_refused(make):
    first = make()
    second = make("sumo-intersection-v0")  # making an env starts nothing: SUMO starts at the first reset
    first.reset(seed=0)
    with pytest.raises(RuntimeError, match="already running in this process"):
        second.reset(seed=0)
    first.close()
    second.reset(seed=0)
    with pytest.raises(RuntimeError, match="already running in this process"):
        first.reset(seed=0)  # a closed env cannot take the simulation back from a live one
    assert second.unwrapped.net_name == "intersection"
    second.unwrapped.step(HOLD)  # unwrapped: gymnasium's passive checker trips over the refused first reset


def test_an_env_deleted_without_close_frees_the_simulation():
    env = gym.make("sumo-crosswalk-v0")
    env.reset(seed=0)
    del env  # no close(): the weak reference lets it go, and its simulation with it
    other = gym.make("sumo-crosswalk-v0")
    try:
        other.reset(seed=0)
        other.step(HOLD)
    finally:
        other.close()


def test_same_seed_same_episode(make):
    env = make(config={"pedestrians": {"count": [3, 3]}})
    a = drive(env, HOLD, seed=7)[1]
    b = drive(env, HOLD, seed=7)[1]
    c = drive(env, HOLD, seed=8)[1]
    assert np.array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


@pytest.mark.parametrize("env_id", ["sumo-crosswalk-v0", "sumo-intersection-v0"])
def test_check_env(make, env_id):
    env = make(env_id)
    check_env(env.unwrapped)  # with its close check, which makes and closes a second env
    env.close()
    env.close()  # closing twice is allowed


def test_intersection_routes_and_crossings(make):
    env = make("sumo-intersection-v0", config={"sumo": {"route": "left"}})
    env.reset(seed=0)
    u = env.unwrapped
    assert u.route_edges == ["WC", "CN"] and len(u.crossings) == 2
    info, _, _ = drive(env, 4)
    assert set(INFO_KEYS) <= set(info) and "metrics" in info


def test_config_errors(make):
    with pytest.raises(ConfigError, match="sumo.net = 'nowhere'"):
        gym.make("sumo-crosswalk-v0", config={"sumo": {"net": "nowhere"}})
    with pytest.raises(ConfigError, match=r"pedestrians.jaywalk_offset_m = \[8.0, 25.0\] is invalid for SUMO; allowed: \[20, 20\]"):
        gym.make("sumo-crosswalk-v0", config={"pedestrians": {"jaywalker_fraction": 0.5}})
    with pytest.raises(ConfigError, match="sumo.step_length_s = 0.03 is invalid"):
        gym.make("sumo-crosswalk-v0", config={"sumo": {"step_length_s": 0.03}})
    with pytest.raises(ConfigError, match="crosswalk.position_m = 100 is invalid for sumo-crosswalk-v0; allowed: one of 60, 120, 160"):
        gym.make("sumo-crosswalk-v0", config={"crosswalk": {"position_m": 100.0}})
    with pytest.raises(ConfigError, match="sumo.route = 'left' is invalid for crosswalk"):
        gym.make("sumo-crosswalk-v0", config={"sumo": {"route": "left"}})


def test_parity_with_the_highway_scene(make):
    """The ego and one waiting pedestrian at the same relative positions on both backends."""
    waiting = {"id": "p", "kind": "cautious", "arrival_s": 0.0, "side": 1, "speed_mps": 1.3,
               "critical_gap_s": 30.0, "hesitation_s": 0.0, "crossing_s": 117.9, "jaywalker": False}  # fmt: skip
    opts = {"pedestrians": [waiting], "ego_speed": 8.0}
    actions = [4, 4, 5, 3, 2, 1, 0, 0, 3, 5, 5, 4] * 3
    sumo = make()
    highway = gym.make("crosswalk-v0")
    obs_s, _ = sumo.reset(seed=0, options=opts)
    obs_h, _ = highway.reset(seed=0, options=opts)
    speeds_s, speeds_h = [], []
    for a in actions:
        np.testing.assert_allclose(obs_s[:4], obs_h[:4], atol=0.005)  # speed, accel, crosswalk edges
        np.testing.assert_allclose(obs_s[4:13], obs_h[4:13], atol=0.01)  # the pedestrian
        obs_s, *_ = sumo.step(a)
        obs_h, *_ = highway.step(a)
        speeds_s.append(sumo.unwrapped.speed)
        speeds_h.append(highway.unwrapped.vehicle.speed)
    np.testing.assert_allclose(speeds_s, speeds_h, atol=1e-6)
    assert abs(sumo.unwrapped.s - highway.unwrapped.last_snapshot.ego.s) < 0.5


def test_two_subprocess_workers_run_independent_simulations():
    from hcdqn.agents.dqn import make_vector_env

    config = {"pedestrians": {"count": [2, 2]}}
    envs = make_vector_env([lambda: gym.make("hcdqn:sumo-crosswalk-v0", config=config)] * 2, asynchronous=True)
    try:
        obs, _ = envs.reset(seed=[11, 12])
        traces = [[obs[0]], [obs[1]]]
        for _ in range(40):
            obs, _, term, trunc, _ = envs.step(np.array([HOLD, BRAKE]))
            traces[0].append(obs[0])
            traces[1].append(obs[1])
            if (term | trunc).any():
                break
    finally:
        envs.close()
    env = gym.make("sumo-crosswalk-v0", config=config)
    try:
        for i, (seed, action) in enumerate([(11, HOLD), (12, BRAKE)]):
            single = [env.reset(seed=seed)[0]]
            for _ in range(len(traces[i]) - 1):
                single.append(env.step(action)[0])
            np.testing.assert_array_equal(np.array(single), np.array(traces[i]))
    finally:
        env.close()


def test_pedestrians_set_foot_on_the_zebra_only_where_the_car_can_stop(make):
    """The safe step-off rule holds where a SUMO pedestrian reaches the crossing, not only at its
    curb point, about 2 m and 1.5 s earlier (at constant speed, checked per policy step)."""
    env = make()
    u = env.unwrapped
    safe_decel = u.config["pedestrians"]["safe_decel_mps2"]
    entries = 0
    for seed in range(12):
        env.reset(seed=seed)
        on_zebra, done = set(), False
        while not done:
            speed = u.speed
            _, _, terminated, truncated, _ = env.step(HOLD)
            done = terminated or truncated
            for pid, p in u.peds.items():
                if pid in on_zebra or pid not in u.sim.person.getIDList() or u.sim.person.getRoadID(pid) != ":C_c0":
                    continue
                on_zebra.add(pid)
                gap = p.line_s - u.s + speed / u.config["policy_frequency"]  # at the start of this policy step
                if gap > -u.ego_length and speed > 0.1:
                    entries += 1
                    assert gap >= stopping_distance(speed, safe_decel) - 0.5, (seed, pid, gap, speed)
    assert entries >= 5
