import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hcdqn  # noqa: F401  (registers the envs)
from hcdqn.interface import CROSSING, DONE, WAITING
from hcdqn.pedestrian_model import PedestrianSpec
from hcdqn.task import INFO_KEYS

BRAKE, HOLD = 0, 3  # -6 and 0 m/s^2 in the default action list


def crossing_ped(arrival_s=9.0, gap_s=0.5, side=1, speed=1.3):
    return PedestrianSpec("p", "distracted", arrival_s, side, speed, gap_s, 0.0, 120.0, False)


def drive(env, action_at, seed=0, options=None):
    obs, info = env.reset(seed=seed, options=options)
    trace = [obs]
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(action_at(env.unwrapped))
        trace.append(obs)
        done = terminated or truncated
    return info, terminated, truncated, np.array(trace)


def test_gym_make_with_module_prefix_needs_no_prior_import():
    code = "import gymnasium as gym; e = gym.make('hcdqn:crosswalk-v0'); print(e.observation_space.shape, e.action_space.n)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "(45,) 6" in out.stdout


def test_config_dict_and_scenario_file():
    env = gym.make("crosswalk-v0", config={"observation": {"pedestrians": 2}, "action": {"accelerations_mps2": "paper"}})
    assert env.observation_space.shape == (9 + 9 * 2,) and env.action_space.n == 2
    env = gym.make("crosswalk-v0", scene="crosswalk", config={"svo": {"angle_deg": "egoistic"}})
    assert env.unwrapped.config["svo"]["angle_deg"] == 0.0
    assert env.unwrapped.config["crosswalk"]["position_m"] == 120.0


def test_constant_speed_collides_and_hard_braking_does_not():
    env = gym.make("crosswalk-v0")
    opts = {"pedestrians": [crossing_ped()], "ego_speed": 10.0}
    info, terminated, _, _ = drive(env, lambda u: HOLD, options=opts)
    assert terminated and info["collision"] and info["metrics"]["collision"] == 1
    info, _, truncated, _ = drive(env, lambda u: BRAKE if u.road.time >= 9.0 else HOLD, options=opts)
    assert info["metrics"]["collision"] == 0 and info["metrics"]["min_distance_m"] > 1.0


def test_large_critical_gap_waits_then_crosses_after_the_car():
    env = gym.make("crosswalk-v0")
    ped = PedestrianSpec("p", "cautious", 5.0, 1, 1.3, 8.0, 0.0, 120.0, False)  # arrives 60 m ahead of a 12 m/s car
    env.reset(seed=0, options={"pedestrians": [ped], "ego_speed": 12.0})
    states, car_front = [], []
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(HOLD)
        u = env.unwrapped
        if u.road.pedestrians:
            states.append(u.road.pedestrians[0].person.phase)
            car_front.append(u.vehicle.position[0] + u.vehicle.LENGTH / 2)
        done = terminated or truncated
    assert info["success"] and not info["collision"]
    first_cross = states.index(CROSSING) if CROSSING in states else states.index(DONE)
    assert states[0] == WAITING and first_cross > 0
    assert car_front[first_cross] > 120.0  # it stepped off only after the car had passed its line
    assert info["metrics"]["ped_wait_s"] > 1.0


def test_episode_ends_with_success_and_time_limit_truncates():
    env = gym.make("crosswalk-v0", config={"pedestrians": {"count": [0, 0]}})
    info, terminated, truncated, _ = drive(env, lambda u: 5)
    assert terminated and not truncated and info["success"] and info["metrics"]["success"] == 1
    info, terminated, truncated, _ = drive(env, lambda u: BRAKE)
    assert truncated and not terminated and info["time_s"] == pytest.approx(40.0)
    assert set(INFO_KEYS) <= set(info)


def test_same_seed_same_trajectory():
    env = gym.make("crosswalk-v0")
    rng = np.random.default_rng(3)
    actions = rng.integers(0, 6, size=500)
    runs = []
    for _ in range(2):
        i = iter(actions)
        runs.append(drive(env, lambda u, it=i: int(next(it)), seed=42)[3])
    assert runs[0].shape == runs[1].shape and np.array_equal(runs[0], runs[1])
    other = drive(env, lambda u: int(actions[0]), seed=43)[3]
    assert not np.array_equal(runs[0][:5], other[:5])


def test_a_seeded_action_space_stays_seeded_across_resets():
    """highway-env defines its spaces anew at every reset, which unseeded a seeded action_space,
    and draws an action from it in reset."""
    env = gym.make("crosswalk-v0", config={"duration_s": 1.0})
    space = env.action_space
    space.seed(5)
    drawn = []
    for seed in range(3):
        env.reset(seed=seed)
        drawn += [int(env.action_space.sample()) for _ in range(20)]
    expected = gym.spaces.Discrete(6, seed=5)
    assert env.action_space is space and drawn == [int(expected.sample()) for _ in range(60)]
    assert env.observation_space == gym.make("crosswalk-v0").observation_space


def test_rendered_frame_shows_the_zebra_crossing():
    env = gym.make("crosswalk-v0", render_mode="rgb_array", config={"ego": {"start_m": 100.0}})
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 10
    surface = env.unwrapped.viewer.sim_surface
    x, _ = surface.pos2pix(120.0, 0.0)
    _, y_top = surface.pos2pix(0.0, -1.5 * 3.5)
    _, y_bottom = surface.pos2pix(0.0, 0.5 * 3.5)
    column = frame[y_top:y_bottom, x]
    white = np.all(column >= 250, axis=1)
    assert white.sum() >= 4 and (~white).sum() >= 4  # alternating stripes across the road
    assert np.sum(np.diff(white.astype(int)) != 0) >= 6
    env.close()


def test_pedestrians_are_drawn_in_their_own_colour():
    env = gym.make("crosswalk-v0", render_mode="rgb_array", config={"ego": {"start_m": 100.0}})
    env.reset(seed=0, options={"pedestrians": [crossing_ped(arrival_s=0.0, gap_s=30.0)]})
    frame = env.render()
    orange = np.all(frame == np.array([255, 140, 0]), axis=2)
    assert orange.sum() > 3
    env.close()


def test_check_env():
    check_env(gym.make("crosswalk-v0").unwrapped)


def test_jaywalkers_and_oncoming_traffic_run():
    config = {"pedestrians": {"jaywalker_fraction": 1.0, "count": [3, 3]}, "traffic": {"oncoming_vehicles": 3}}
    env = gym.make("crosswalk-v0", config=config)
    env.reset(seed=0)
    assert len(env.unwrapped.road.vehicles) == 4
    info, *_ = drive(env, lambda u: HOLD)
    lines = [p.spec.crossing_s for p in env.unwrapped.road.pedestrians] + [p.crossing_s for p in env.unwrapped.road.pending]
    assert all(abs(line - 120.0) >= 8.0 for line in lines)


@pytest.mark.slow
def test_oncoming_drivers_yield_and_collision_means_the_ego():
    """Before the fix the yield rule "collided" in 11% of these episodes: oncoming IDM cars
    (some routed back into the ego's lane at the road's end) ran pedestrians over."""
    from hcdqn.agents.rules import RULES

    env = gym.make("crosswalk-v0", config={"traffic": {"oncoming_vehicles": 4}})
    policy = RULES["yield"](env.unwrapped.config)
    outcomes = []
    for seed in range(1_000_000, 1_000_040):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.act(obs))
            done = terminated or truncated
            assert all(v.lane_index == ("c", "d", 0) for v in env.unwrapped.road.vehicles[1:])
        outcomes.append((info["metrics"]["collision"], info["metrics"]["bystander_collisions"], info["metrics"]["success"]))
    assert sum(c for c, _, _ in outcomes) == 0 and sum(b for _, b, _ in outcomes) == 0
    assert all(s for *_, s in outcomes)


def test_a_bystander_hit_is_counted_and_does_not_end_the_episode():
    from hcdqn.backends.highway_crosswalk import OncomingVehicle

    env = gym.make("crosswalk-v0", config={"pedestrians": {"safe_step_off": False}})
    # starts at the far curb (side -1) at once, with a tiny critical gap: it steps in front of the car below
    env.reset(seed=0, options={"pedestrians": [crossing_ped(arrival_s=0.0, gap_s=0.5, side=-1, speed=2.0)], "ego_speed": 0.0})
    road = env.unwrapped.road
    lane = road.network.get_lane(("c", "d", 0))
    car = OncomingVehicle(road, lane.position(200.0 - 130.0, 0.0), lane.heading_at(0.0), 12.0)
    road.vehicles.append(car)
    terminated = truncated = False
    for _ in range(20):
        _, _, terminated, truncated, info = env.step(HOLD)
        if info["metrics" if terminated or truncated else "collision"]:
            break
    assert road.bystander_collisions == 1 and not road.pedestrians  # hit, counted, taken off the road
    assert not terminated and info["collision"] is False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(5)  # +2 m/s^2 to the end of the road
    assert info["metrics"]["bystander_collisions"] == 1 and info["metrics"]["collision"] == 0


def test_invalid_action_gets_a_one_line_error():
    from hcdqn.errors import ConfigError

    env = gym.make("crosswalk-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ConfigError, match=r"action = 9 is invalid; allowed: an integer in \[0, 5\]"):
        env.step(9)


def test_record_video(tmp_path):
    pytest.importorskip("moviepy", reason="the video extra (moviepy) is not installed: pip install 'hcdqn[video]'")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make("crosswalk-v0", render_mode="rgb_array"), str(tmp_path), episode_trigger=lambda e: True)
    env.reset(seed=0)
    for _ in range(10):
        env.step(HOLD)
    env.close()
    assert list(tmp_path.glob("*.mp4"))


def test_video_helper_needs_rgb_array(tmp_path):
    pytest.importorskip("moviepy", reason="the video extra (moviepy) is not installed: pip install 'hcdqn[video]'")
    from hcdqn.errors import ConfigError
    from hcdqn.video import record_video

    with pytest.raises(ConfigError, match="render_mode = None is invalid for video"):
        record_video(gym.make("crosswalk-v0"), tmp_path)
    env = record_video(gym.make("crosswalk-v0", render_mode="rgb_array", config={"duration_s": 2.0}), tmp_path)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(HOLD)
        done = terminated or truncated
    env.close()
    assert len(list(tmp_path.glob("*.mp4"))) == 1


def test_hooks_are_pure_reads_of_highway_envs_own_step():
    """AbstractEnv.step runs _simulate, then the hooks; called again, in any order, they give
    what step returned: the scene is read once per step, and no hook changes it."""
    env = gym.make("crosswalk-v0", config={"pedestrians": {"count": [3, 3]}}).unwrapped
    obs, info = env.reset(seed=3)
    for hook in (env._is_truncated, env._is_terminated, lambda: env._reward(HOLD)):
        hook()
    assert np.array_equal(env.observation_type.observe(), obs) and env._info(obs) == info
    done, steps = False, 0
    while not done:
        obs, reward, terminated, truncated, info = env.step(HOLD)
        again = (env._is_truncated(), env._info(obs, HOLD), env._is_terminated(), env._reward(HOLD))
        assert again == (truncated, info, terminated, reward)
        assert np.array_equal(env.observation_type.observe(), obs)
        done, steps = terminated or truncated, steps + 1
    assert steps > 10 and "metrics" in info


def test_default_config_extends_highway_envs():
    from highway_env.envs.common.abstract import AbstractEnv

    from hcdqn.backends.highway_crosswalk import CrosswalkEnv
    from hcdqn.scenario import SCHEMA

    ours, theirs = CrosswalkEnv.default_config(), AbstractEnv.default_config()
    assert set(theirs) <= set(ours)  # every highway-env key is kept
    assert ours["observation"]["pedestrians"] == 4 and ours["policy_frequency"] == 5  # hcdqn's sections replace its
    assert {k: ours[k] for k in theirs if k not in SCHEMA and k not in ("screen_width", "screen_height", "scaling")} == {
        k: v for k, v in theirs.items() if k not in SCHEMA and k not in ("screen_width", "screen_height", "scaling")
    }
