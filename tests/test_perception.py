"""Imperfect perception (hcdqn.perception): noise, missed detections and latency, checked by
their statistics over many steps, the same on every backend, and the truth kept for the metrics."""

import gymnasium as gym
import numpy as np
import pytest
from helpers import ped, snapshot

import hcdqn  # noqa: F401
from hcdqn.interface import ObservationLayout
from hcdqn.perception import Perception
from hcdqn.scenario import resolve_config

HOLD = 3  # 0 m/s^2 in the default actions
WAITER = {"pedestrians": [{"arrival_s": 0.0, "critical_gap_s": 60.0}], "ego_speed": 6.0}  # one who waits for the car


def perception(**keys) -> Perception:
    return Perception(resolve_config({"perception": keys}), np.random.default_rng(0))


def test_noise_has_the_configured_spread_and_no_bias():
    seen = perception(position_noise_m=0.3, speed_noise_mps=0.2)
    truth = ped(lon=20.0, lat=-2.0, v_lon=0.0, v_lat=1.3)
    rows = np.array(
        [[p.lon, p.lat, p.v_lon, p.v_lat] for p in (seen.perceive(snapshot([truth])).pedestrians[0] for _ in range(20_000))]
    )
    errors = rows - [20.0, -2.0, 0.0, 1.3]
    assert np.abs(errors.mean(axis=0)).max() < 0.01  # 20,000 draws: the standard error of a mean is 0.002
    assert errors.std(axis=0) == pytest.approx([0.3, 0.3, 0.2, 0.2], rel=0.03)
    assert abs(np.corrcoef(errors[:, 0], errors[:, 1])[0, 1]) < 0.03  # independent


def test_each_pedestrian_is_missed_independently_at_the_configured_rate():
    seen = perception(miss_probability=0.1)
    peds = [ped(pid=f"p{i}", lon=10.0 + i) for i in range(4)]
    kept = np.array([[p.id in {q.id for q in seen.perceive(snapshot(peds)).pedestrians} for p in peds] for _ in range(10_000)])
    assert 1 - kept.mean() == pytest.approx(0.1, abs=0.01)  # 40,000 draws: standard error 0.0015
    both = (~kept[:, 0] & ~kept[:, 1]).mean()
    assert both == pytest.approx(0.01, abs=0.004)  # missed together as often as chance says
    assert perception(miss_probability=1.0).perceive(snapshot(peds)).pedestrians == []


def test_latency_shows_the_pedestrians_of_k_steps_ago_from_where_the_car_is_now():
    seen = perception(latency_steps=3)
    for t in range(10):
        s = 50.0 + 2.0 * t  # the car drives 2 m per step; the pedestrian walks 0.26 m across per step
        perceived = seen.perceive(snapshot([ped(lon=130.0 - s, lat=-2.0 + 0.26 * t)], s=s, time_s=0.2 * t))
        then = max(t - 3, 0)  # the first snapshot until there are three before
        (p,) = perceived.pedestrians
        assert (s + p.lon, p.lat) == pytest.approx((130.0, -2.0 + 0.26 * then))  # where it was then, in the world
        assert perceived.ego.s == s and perceived.time_s == pytest.approx(0.2 * t)  # the car's own state is now


@pytest.mark.parametrize("env_id", ["crosswalk-v0", "sumo-crosswalk-v0"])
def test_the_noisy_scene_changes_what_the_car_sees_not_what_happens(env_id):
    """The same actions on the same seed: the episodes' metrics are the same with and without
    imperfect perception (it draws from its own generator), the observations are not."""
    runs = {}
    for scene in ("default", "noisy"):
        env = gym.make(env_id, scene=scene)
        layout = ObservationLayout(env.unwrapped.config)
        try:
            obs, _ = env.reset(seed=4, options=WAITER)
            observed, done = [obs], False
            while not done:
                obs, _, terminated, truncated, info = env.step(HOLD)
                observed.append(obs)
                done = terminated or truncated
        finally:
            env.close()
        runs[scene] = (np.array(observed), info["metrics"], layout)
    (plain, m_plain, layout), (noisy, m_noisy, _) = runs["default"], runs["noisy"]
    assert m_plain.keys() == m_noisy.keys() and all(
        m_plain[k] == m_noisy[k] or np.isnan(m_plain[k]) and np.isnan(m_noisy[k]) for k in m_plain
    )
    assert len(plain) == len(noisy) and not np.array_equal(plain, noisy)
    ego = [layout.index(name) for name in ("ego_speed", "ego_accel", "crosswalk_near", "crosswalk_far")]
    np.testing.assert_array_equal(plain[:, ego], noisy[:, ego])  # the car's own state is exact
    again = gym.make(env_id, scene="noisy")
    try:
        obs, _ = again.reset(seed=4, options=WAITER)
        np.testing.assert_array_equal(obs, noisy[0])  # the same seed, the same perception
        np.testing.assert_array_equal(again.step(HOLD)[0], noisy[1])
        np.testing.assert_array_equal(
            again.unwrapped.task.observe(again.unwrapped.last_snapshot), noisy[1]
        )  # asked twice: one draw
    finally:
        again.close()


def test_a_perceived_snapshot_keeps_every_other_field_of_the_true_one():
    import dataclasses

    true = snapshot([ped(12.0, -3.0)])
    values = {f.name: object() for f in dataclasses.fields(true)}  # a distinct value in every field
    true = dataclasses.replace(true, **values)
    seen = true.perceived_as(["perceived"], frozenset({"a"}))
    assert {f.name for f in dataclasses.fields(true) if getattr(seen, f.name) is not getattr(true, f.name)} == {"pedestrians", "hidden"}
    assert (seen.pedestrians, seen.hidden) == (["perceived"], frozenset({"a"}))
