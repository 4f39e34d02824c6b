"""Scenes: the suite, per-episode distributions, mixtures, and evaluation on scenes."""

import collections

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import hcdqn  # noqa: F401
from hcdqn.agents.rules import YieldPolicy
from hcdqn.cli import main
from hcdqn.errors import ConfigError
from hcdqn.experiment import ExperimentSpec, run_cell, run_episode
from hcdqn.plots import plot_scenes
from hcdqn.registration import env_class
from hcdqn.results import summarize
from helpers import cell_dir
from hcdqn.scenario import SCENARIO_DIR, load_scenario, resolve_config
from hcdqn.scene_distribution import SceneDistribution

CROSSWALK_SCENES = ["default", "crowd", "runners", "distracted", "near_crosswalk", "far_crosswalk", "jaywalkers", "oncoming"]
INTERSECTION_SCENES = [f"route_{r}{t}" for r in ("straight", "left", "right") for t in ("", "_traffic")]


def yield_episode(env, seed):
    return run_episode(env, YieldPolicy(env.unwrapped.scene), seed)


@pytest.mark.parametrize("env_id", ["crosswalk-v0", "sumo-crosswalk-v0"])
@pytest.mark.parametrize("scene", CROSSWALK_SCENES)
def test_every_crosswalk_scene_exists_on_both_backends_and_yield_clears_it(env_id, scene):
    env = gym.make(env_id, scene=scene, config={"observation": {"pedestrians": 10}})
    try:
        results = [yield_episode(env, 3_000_000 + i) for i in range(3)]
    finally:
        env.close()
    assert not any(m["collision"] for m in results) and all(m["success"] for m in results)


@pytest.mark.parametrize("scene", INTERSECTION_SCENES)
def test_every_intersection_route_scene_runs(scene):
    env = gym.make("sumo-intersection-v0", scene=scene)
    try:
        metrics = yield_episode(env, 3_000_000)
    finally:
        env.close()
    assert metrics["episode_length_s"] > 0
    route = load_scenario(SCENARIO_DIR / f"{scene}.toml")["sumo"]["route"]
    assert env.unwrapped.scene["sumo"]["route"] == route


@pytest.mark.parametrize(("env_id", "scene"), [("crosswalk-v0", "crosswalk"), ("sumo-crosswalk-v0", "crosswalk"),
                                               ("sumo-intersection-v0", "intersection")])  # fmt: skip
def test_the_default_scene_files_describe_the_defaults_each_env_declares(env_id, scene):
    cls = env_class(env_id)
    assert cls.resolved_config(scene=scene) == cls.resolved_config()


def test_sumo_picks_the_network_of_the_crosswalk_position():
    for position, net in ((120.0, "crosswalk"), (60.0, "crosswalk_60m"), (160.0, "crosswalk_160m")):
        env = gym.make("sumo-crosswalk-v0", config={"crosswalk": {"position_m": position}})
        try:
            env.reset(seed=0)
            near, far = env.unwrapped.last_snapshot.crosswalks[0]
            assert env.unwrapped.net_name == net and abs((near + far) / 2 - position) < 0.05
        finally:
            env.close()


def test_sumo_jaywalkers_cross_on_the_unmarked_crossings_20_m_from_the_zebra():
    env = gym.make("sumo-crosswalk-v0", scene="jaywalkers", config={"pedestrians": {"jaywalker_fraction": 1.0}})
    try:
        env.reset(seed=1)
        u = env.unwrapped
        assert u.net_name == "crosswalk_120m" and u.last_snapshot.crosswalks == u.zones and len(u.zones) == 1
        assert {round(p.line_s) for p in u.peds.values()} <= {100, 140}
        roads = set()
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(0 if u.speed > 1 else 3)  # stop, then wait
            roads |= {u.sim.person.getRoadID(p) for p in u.sim.person.getIDList()}
            done = terminated or truncated or u.time > 20
    finally:
        env.close()
    assert any(r.startswith(":J") and "_c" in r for r in roads) and not any(r.startswith(":C_c") for r in roads)


@pytest.mark.parametrize("env_id", ["crosswalk-v0", "sumo-crosswalk-v0"])
def test_a_mixture_draws_scenes_by_weight_reproducibly_per_seed(env_id):
    env = gym.make(env_id, scene="train_mix")
    try:
        names = []
        for seed in range(40):
            env.reset(seed=seed)
            names.append(env.unwrapped.scene_name)
        again = []
        for seed in range(5):
            env.reset(seed=seed)
            again.append((env.unwrapped.scene_name, env.unwrapped.scene["crosswalk"]["position_m"]))
    finally:
        env.close()
    counts = collections.Counter(names)
    assert set(counts) <= set(CROSSWALK_SCENES) and len(counts) >= 6 and counts["default"] >= 4
    assert [name for name, _ in again] == names[:5]
    positions = {"near_crosswalk": 60.0, "far_crosswalk": 160.0}
    assert all(pos == positions.get(name, 120.0) for name, pos in again)


def test_a_distribution_is_drawn_per_episode_and_a_fixed_config_draws_nothing():
    config = resolve_config({"pedestrians": {"count": {"choice": [[1, 1], [5, 5]]}, "speed_mean_mps": {"uniform": [1.0, 2.0]}}})
    dist = SceneDistribution(config)
    rng = np.random.default_rng(0)
    draws = [dist.draw(rng)[1]["pedestrians"] for _ in range(50)]
    assert {tuple(d["count"]) for d in draws} == {(1, 1), (5, 5)}
    assert all(1.0 <= d["speed_mean_mps"] <= 2.0 for d in draws) and len({d["speed_mean_mps"] for d in draws}) == 50
    fixed = SceneDistribution(resolve_config())
    rng, state = np.random.default_rng(0), np.random.default_rng(0).bit_generator.state
    assert fixed.draw(rng)[1] is fixed.config and rng.bit_generator.state == state  # no draw: fixed scenes keep their episodes
    env = gym.make("crosswalk-v0", config={"pedestrians": {"count": {"choice": [[1, 1], [5, 5]]}}})
    counts = set()
    for seed in range(10):
        env.reset(seed=seed)
        counts.add(len(env.unwrapped.road.pending) + len(env.unwrapped.road.pedestrians))
    env.close()
    assert counts == {1, 5}


def test_scene_errors_are_one_line():
    with pytest.raises(ConfigError, match="scenes: scene 'crosswalk' sets simulation_frequency, which cannot vary"):
        gym.make("crosswalk-v0", config={"scenes": {"crosswalk": 1}})
    with pytest.raises(ConfigError, match="sumo.route = 'left' is invalid for crosswalk-v0"):
        gym.make("crosswalk-v0", config={"scenes": {"default": 1, "route_left": 1}})
    with pytest.raises(ConfigError, match=r"eval_scenes: scene 'route_left' on crosswalk-v0: scene 'route_left' sets sumo keys \(route\), which crosswalk-v0 has not"):
        ExperimentSpec(envs=["crosswalk-v0"], agents=["yield"], eval_scenes=["route_left"])


def test_eval_scenes_give_a_scene_column_and_a_summary_per_scene(tmp_path):
    spec = ExperimentSpec(envs=["crosswalk-v0"], agents=["yield"], svo=[45.0], eval_episodes=2,
                          eval_scenes=["default", "crowd"], train_steps=0)  # fmt: skip
    cell, = spec.expand()
    result = run_cell(cell, spec, tmp_path)
    assert [e["scene"]["name"] for e in result["evaluations"]] == ["default", "crowd"]
    rows = pd.DataFrame([{**r, "scene_id": e["scene"]["scene_id"]} for e in result["evaluations"] for r in e["rows"]])
    assert rows.groupby("scene").size().to_dict() == {"crowd": 2, "default": 2}
    assert (tmp_path / "cells" / cell.run_id / "trajectory_crosswalk-v0_crowd.csv").is_file()
    crowd = gym.make("crosswalk-v0", scene="crowd")
    assert rows[rows.scene == "crowd"].iloc[0]["return"] == pytest.approx(yield_episode(crowd, 1_000_000)["return"])
    crowd.close()
    summary = summarize(rows)
    assert list(summary["scene"]) == ["crowd", "default"] and list(summary["n"]) == [2, 2]
    assert plot_scenes(tmp_path, summary).stat().st_size > 0


@pytest.mark.slow
def test_cli_trains_on_a_mixture_and_evaluates_a_saved_run_in_a_scene(tmp_path):
    out = tmp_path / "mix"
    assert main(["compare", "--agents", "dqn", "--svo", "45", "--steps", "300", "--episodes", "2", "--scene", "train_mix",
                 "--out", str(out), "--no-progress", "--no-plots"]) == 0  # fmt: skip
    episodes = pd.read_csv(out / "episodes.csv")
    assert set(episodes["scene"]) == {"train_mix"}
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns[:5]) == ["env_id", "scene", "scene_id", "agent", "svo_deg"]
    run = cell_dir(out, "crosswalk-v0__dqn__svo45__seed0")
    for scene in ("jaywalkers", "near_crosswalk"):
        assert main(["evaluate", str(run), "--env", "sumo-crosswalk-v0", "--episodes", "2", "--scene", scene,
                     "--out", str(tmp_path / "ev")]) == 0  # fmt: skip
    evaluated = pd.read_csv(tmp_path / "ev" / "episodes.csv")
    assert evaluated.groupby("scene").size().to_dict() == {"jaywalkers": 2, "near_crosswalk": 2}


def test_a_training_scene_with_sumo_keys_is_refused_on_crosswalk_v0():
    with pytest.raises(ConfigError, match="scene 'route_left' sets sumo keys"):
        ExperimentSpec(envs=["crosswalk-v0"], agents=["dqn"], train_scene="route_left")


def test_published_pedestrians_draw_one_normal_gap_and_read_the_yielding_cue():
    from hcdqn.pedestrian_model import Approach, PedestrianSpec, accepts_gap, draw_pedestrians

    config = load_scenario("published_pedestrians", {"pedestrians": {"count": [50, 50]}})
    gaps = [p.critical_gap_s for p in draw_pedestrians(np.random.default_rng(0), config)]
    assert min(gaps) >= 1.0 and 3.0 < np.mean(gaps) < 5.0 and np.std(gaps) > 1.5  # N(4.0, 2.5) clipped at 1 s
    spec = PedestrianSpec("p", "cautious", 0.0, 1, 1.3, 5.0, 0.0, 120.0, False)
    coasting = Approach(gap_m=30.0, speed=10.0, length=4.5)  # 3 s away: below its 5 s gap
    braking = Approach(gap_m=30.0, speed=10.0, length=4.5, accel=-3.0)  # stops within 16.7 m
    too_late = Approach(gap_m=15.0, speed=10.0, length=4.5, accel=-3.0)  # would stop beyond its line
    assert not accepts_gap(spec, coasting, config) and accepts_gap(spec, braking, config)
    assert not accepts_gap(spec, too_late, config)
    assert not accepts_gap(spec, braking, load_scenario("default"))  # the default model has no cue


@pytest.mark.parametrize("scene", CROSSWALK_SCENES)
def test_parity_of_the_two_backends_in_every_shared_scene(scene):
    """The ego and one waiting pedestrian at the same relative positions on both backends, in each
    scene of the suite (a jaywalker at an unmarked crossing in `jaywalkers`)."""
    config = {"observation": {"pedestrians": 10}}
    sumo = gym.make("sumo-crosswalk-v0", scene=scene, config=config)
    highway = gym.make("crosswalk-v0", scene=scene, config=config)
    try:
        zebra = sumo.unwrapped.scene["crosswalk"]["position_m"]
        jaywalker = scene == "jaywalkers"
        waiting = {"id": "p", "kind": "cautious", "side": 1, "speed_mps": 1.3, "critical_gap_s": 30.0,
                   "crossing_s": zebra - 20.0 if jaywalker else zebra, "jaywalker": jaywalker}  # fmt: skip
        sumo.reset(seed=0, options={"pedestrians": [waiting], "ego_speed": 8.0})
        curb_s = sumo.unwrapped.peds["p"].curb_frame[0]  # where SUMO's pedestrian waits along the route
        opts = {"pedestrians": [{**waiting, "crossing_s": curb_s}], "ego_speed": 8.0}
        obs_s, _ = sumo.reset(seed=0, options=opts)
        obs_h, _ = highway.reset(seed=0, options=opts)
        for action in [4, 4, 5, 3, 2, 1, 0, 0, 3, 5, 5, 4] * 2:
            np.testing.assert_allclose(obs_s[:4], obs_h[:4], atol=0.005)  # speed, accel, crosswalk edges
            np.testing.assert_allclose(obs_s[4:13], obs_h[4:13], atol=0.01)  # the pedestrian
            obs_s, *_ = sumo.step(action)
            obs_h, *_ = highway.step(action)
    finally:
        sumo.close()
        highway.close()
