"""The reset sequence both backends share: the episode's scene is drawn first, then the reset
options are read against it."""

import gymnasium as gym
import pytest
from gymnasium.utils import seeding

import hcdqn  # noqa: F401
from hcdqn.scene_distribution import draw_episode


@pytest.mark.parametrize("env_id", ["crosswalk-v0", "sumo-crosswalk-v0"])
def test_reset_options_are_read_against_the_episodes_drawn_scene(env_id):
    """A scripted pedestrian without crossing_s waits at the crosswalk of the scene its reset
    draws (the crosswalks are 100 m apart), not at the previous episode's."""
    env = gym.make(env_id, config={"crosswalk": {"position_m": {"choice": [60.0, 160.0]}}})
    options = {"pedestrians": [{"id": "p", "critical_gap_s": 30.0}]}
    try:
        positions = []
        for seed in range(8):
            env.reset(seed=seed, options=options)
            snapshot = env.unwrapped.last_snapshot
            (near, far), (ped,) = snapshot.crosswalks[0], snapshot.pedestrians
            positions.append(env.unwrapped.scene["crosswalk"]["position_m"])
            waits_at = snapshot.ego.s + ped.lon  # SUMO's curb point lies 0.1 m before the zebra
            assert near - 1.0 <= waits_at <= far + 1.0, (seed, positions[-1])
    finally:
        env.close()
    assert set(positions) == {60.0, 160.0}  # both drawn: the scene changed between resets


def _pedestrian_specs(env):
    if hasattr(env, "peds"):  # SUMO
        return sorted((p.person.spec for p in env.peds.values()), key=lambda s: s.id)
    return sorted([*env.road.pending, *(p.spec for p in env.road.pedestrians)], key=lambda s: s.id)


@pytest.mark.parametrize("env_id", ["crosswalk-v0", "sumo-crosswalk-v0"])
def test_both_backends_start_the_episode_that_draw_episode_gives(env_id):
    """Each backend's reset takes its scene, pedestrians and ego speed from ``draw_episode``, on the env's RNG."""
    env = gym.make(env_id, scene="train_mix")
    try:
        for seed, options in ((0, None), (1, None), (2, {"ego_speed": 9.0}), (3, {"pedestrians": [{"id": "p"}]})):
            env.reset(seed=seed, options=options)
            u = env.unwrapped
            episode = draw_episode(u.scenes, seeding.np_random(seed)[0], options)
            assert (u.scene_name, u.scene) == (episode.scene_name, episode.scene)
            assert _pedestrian_specs(u) == sorted(episode.pedestrians, key=lambda s: s.id)
            assert u.last_snapshot.ego.speed == episode.ego_speed
    finally:
        env.close()
