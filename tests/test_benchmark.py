"""hcdqn benchmark: policies of every form on the suite, into a results folder, by content."""

from __future__ import annotations

import json
import sys

import numpy as np
import pandas as pd
import pytest
import torch
from helpers import stored_episodes

from hcdqn.cli import main
from hcdqn.engines import run_experiment
from hcdqn.errors import ConfigError
from hcdqn.experiment import ExperimentSpec, make_env, run_episode
from hcdqn.experiment.benchmark import SUITES, run_benchmark
from hcdqn.experiment.configs import env_config, resolved_env_config
from hcdqn.experiment.edge_cases import EDGE_CASES

V2_CASES = ("steps_out", "last_moment", "from_the_left")
from hcdqn.experiment.policies import load_policy
from hcdqn.interface import ObservationLayout
from hcdqn.pedestrian_model import stopping_distance
from hcdqn.store import ResultsStore

CROSSWALK = ["crosswalk-v0"]
RESOLVED = resolved_env_config("crosswalk-v0", env_config("crosswalk-v0", {}, 45.0))  # the default scene's config


def quiet(*_) -> None:
    pass


def benchmark(policy, out, **kwargs):
    """`policy` on suite-v1 (without the edge cases, for speed) on crosswalk-v0, 2 episodes a scene."""
    kwargs = {"suite_name": "suite-v1", "envs": CROSSWALK, "episodes": 2, "progress": quiet} | kwargs
    return run_benchmark(str(policy), out, **kwargs)


def test_the_suite_covers_every_crossing_scene_on_every_env_it_runs_on():
    pairs = SUITES["suite-v1"].pairs
    assert len(pairs) == len(set(pairs)) == 25
    assert {env for env, _ in pairs} == {"crosswalk-v0", "sumo-crosswalk-v0", "sumo-intersection-v0"}
    assert ("sumo-intersection-v0", "route_left_traffic") in pairs and ("crosswalk-v0", "oncoming") in pairs


def test_suite_v2_adds_the_scripted_edge_cases_on_the_crosswalk_envs():
    v1, v2 = SUITES["suite-v1"], SUITES["suite-v2"]
    assert v2.pairs == v1.pairs and not v1.edge_cases
    assert set(v2.edge_cases) == {(env, case) for env in ("crosswalk-v0", "sumo-crosswalk-v0") for case in V2_CASES} - {
        ("sumo-crosswalk-v0", "last_moment")}  # where SUMO holds the pedestrian at the crossing's edge: no last moment


def test_suite_v3_adds_the_realism_scenes_and_a_pedestrian_darting_out_from_behind_parked_cars(tmp_path):
    v2, v3 = SUITES["suite-v2"], SUITES["suite-v3"]
    assert set(v3.pairs) - set(v2.pairs) == {(env, scene) for env in ("crosswalk-v0", "sumo-crosswalk-v0", "sumo-intersection-v0")
                                             for scene in ("occluded", "noisy", "groups")}  # fmt: skip
    assert set(v3.edge_cases) - set(v2.edge_cases) == {("crosswalk-v0", "occluded"), ("sumo-crosswalk-v0", "occluded")}
    rows = {}
    for rule in ("constant", "yield"):
        summary = benchmark(f"rule:{rule}", tmp_path / rule, episodes=1, suite_name="suite-v3")
        rows[rule] = summary.set_index("scene").loc["edge:occluded"]
    assert rows["constant"]["n"] == EDGE_CASES["occluded"].count and rows["constant"]["collision_rate"] > 0.1
    assert rows["yield"]["collision_rate"] == 0.0  # it brakes the moment the pedestrian comes into sight
    store = ResultsStore.open(tmp_path / "yield", create=False)
    keys = [json.loads(k) for name, k in store.db.execute("SELECT name, keys FROM scenes") if name == "edge:occluded"]
    store.close()
    assert keys[0]["occlusion"]["parked_cars"] == [4, 4] and len(keys[0]["scripted_episodes"]) == 30


def test_an_edge_case_steps_out_at_the_last_moment_and_is_the_same_every_time(tmp_path):
    case = EDGE_CASES["last_moment"]
    options = case.episodes(RESOLVED)
    assert len(options) == case.count and len({json.dumps(o, sort_keys=True) for o in options}) == case.count
    env = make_env("crosswalk-v0", env_config("crosswalk-v0", {}, 45.0))
    hold = 3  # 0 m/s^2 of the default actions
    layout = ObservationLayout(RESOLVED)
    obs, _ = env.reset(seed=0, options=options[13])  # 10 m/s, 2 m beyond the stopping distance
    gaps = []
    while True:
        if any(p.in_crosswalk or abs(p.v_lat) > 0 for p in layout.decode(obs).pedestrians) and not gaps:
            gaps.append(layout.decode(obs).crosswalk_near)
        obs, _, terminated, truncated, info = env.step(hold)
        if terminated or truncated:
            break
    env.close()
    stopping = stopping_distance(10.0, RESOLVED["pedestrians"]["safe_decel_mps2"])
    assert stopping <= gaps[0] <= stopping + 4.0  # it steps out when the car can just stop for it
    assert info["metrics"]["collision"]  # a car that holds its speed hits it
    first = benchmark("rule:constant", tmp_path / "a", episodes=1, suite_name="suite-v2")
    again = benchmark("rule:constant", tmp_path / "b", episodes=1, suite_name="suite-v2")
    edge = first[first["scene"].str.startswith("edge:")]
    assert dict(zip(edge["scene"], edge["n"])) == {f"edge:{name}": EDGE_CASES[name].count for name in V2_CASES}
    assert edge.loc[edge["scene"] == "edge:last_moment", "collision_rate"].iloc[0] == 1.0
    assert first.drop(columns="scene_id").equals(again.drop(columns="scene_id")) and list(first["scene_id"]) == list(again["scene_id"])


def test_a_rule_gets_the_episodes_hcdqn_evaluate_plays(tmp_path):
    from hcdqn.agents.rules import YieldPolicy
    from hcdqn.experiment.configs import with_scene

    summary = benchmark("rule:yield", tmp_path / "b", episodes=3)
    assert len(summary) == 8 and set(summary["scene"]) == {scene for _, scene in SUITES["suite-v1"].pairs[:8]}
    rows = stored_episodes(tmp_path / "b")
    assert rows["run_id"].str.startswith("suite-v1__yield__seed0__").all()  # the suite's version in every row
    config = env_config("crosswalk-v0", with_scene({}, "crowd", "crosswalk-v0"), 45.0)
    env = make_env("crosswalk-v0", config)
    rule = YieldPolicy(resolved_env_config("crosswalk-v0", config))
    expected = [run_episode(env, rule, 1_000_000 + i) for i in range(3)]
    env.close()
    got = rows[rows["scene"] == "crowd"].sort_values("episode")
    assert list(got["collision"]) == [m["collision"] for m in expected]
    assert list(got["ego_travel_time_s"]) == pytest.approx([m["ego_travel_time_s"] for m in expected])


def test_an_sb3_ppo_model_saved_by_a_user_script(tmp_path):
    from stable_baselines3 import PPO

    env = make_env("crosswalk-v0", env_config("crosswalk-v0", {}, 45.0))
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    model.save(tmp_path / "ppo_user")
    env.close()
    summary = benchmark(tmp_path / "ppo_user.zip", tmp_path / "b")
    assert set(summary["agent"]) == {"sb3-ppo:ppo_user"} and (summary["n"] == 2).all()
    obs = np.zeros((3, 45), dtype=np.float32)
    policy = load_policy(str(tmp_path / "ppo_user.zip"))
    assert policy.identity["class"] == "PPO"  # found from the zip
    assert list(policy.actor(RESOLVED)(obs)) == list(model.predict(obs, deterministic=True)[0])
    with pytest.raises(ConfigError, match="--sb3-class 'Nope' is invalid"):
        load_policy(str(tmp_path / "ppo_user.zip"), sb3_class="Nope")


def test_an_sb3_model_of_an_older_layout_or_another_k_plays_in_its_own_observation(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    env = make_env("crosswalk-v0", env_config("crosswalk-v0", {"observation": {"layout": 1, "pedestrians": 6}}, 45.0))
    PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu").learn(32).save(tmp_path / "old")
    env.close()
    assert load_policy(str(tmp_path / "old.zip")).sections == {"observation": {"layout": 1, "pedestrians": 6}}
    summary = benchmark(tmp_path / "old.zip", tmp_path / "b")
    assert (summary["n"] == 2).all()


def test_an_sb3_model_of_another_observation_space_is_refused_in_one_line(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import DQN

    DQN("MlpPolicy", gym.make("CartPole-v1"), learning_starts=0, device="cpu").save(tmp_path / "cartpole")
    with pytest.raises(ConfigError, match=r"observation shape \(4,\) \(not an hcdqn layout\) does not match the env's \(45,\)") as err:
        benchmark(tmp_path / "cartpole.zip", tmp_path / "b")
    assert "\n" not in str(err.value)


def test_a_torchscript_file_of_q_values_or_of_actions(tmp_path):
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(45, 16), torch.nn.ReLU(), torch.nn.Linear(16, 6))
    torch.jit.save(torch.jit.script(net), tmp_path / "q.pt")
    summary = benchmark(tmp_path / "q.pt", tmp_path / "b")
    assert set(summary["agent"]) == {"torchscript:q"}
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 45)).astype(np.float32)
    actor = load_policy(str(tmp_path / "q.pt")).actor(RESOLVED)
    assert list(actor(obs)) == list(net(torch.as_tensor(obs)).argmax(1).numpy())

    class Actions(torch.nn.Module):
        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return torch.full((obs.shape[0],), 2, dtype=torch.long)

    torch.jit.save(torch.jit.script(Actions()), tmp_path / "a.pt")
    assert list(load_policy(str(tmp_path / "a.pt")).actor(RESOLVED)(obs)) == [2] * 5
    torch.jit.save(torch.jit.script(torch.nn.Linear(10, 6)), tmp_path / "small.pt")
    with pytest.raises(ConfigError, match=r"policy torchscript:small: fails on observations of shape \(2, 45\) \(.*mat1 and mat2 shapes cannot be multiplied"):
        benchmark(tmp_path / "small.pt", tmp_path / "c")
    for width in (3, 10):  # Q-values for another action space, whatever their argmax
        torch.jit.save(torch.jit.script(torch.nn.Linear(45, width)), tmp_path / f"q{width}.pt")
        with pytest.raises(ConfigError, match=rf"policy torchscript:q{width}: returned {width} values per observation for the env's Discrete\(6\)"):
            load_policy(str(tmp_path / f"q{width}.pt")).actor(RESOLVED)(obs)


def test_a_module_callable_from_the_working_folder_and_workers(tmp_path, monkeypatch):
    (tmp_path / "my_policy.py").write_text("def brake(obs):\n    return 0\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    summary = benchmark("my_policy:brake", tmp_path / "b", workers=2)
    assert set(summary["agent"]) == {"my_policy:brake"} and len(summary) == 8
    assert (summary["success_mean"] == 0).all()  # always the hardest braking: it never arrives


def test_a_cell_folder_of_hcdqn_is_benchmarked_with_its_own_observation(tmp_path):
    spec = ExperimentSpec(envs=CROSSWALK, agents=["dqn"], svo=[45.0], seeds=[3], train_steps=300, eval_episodes=1, validation_episodes=0,
                          scene={"observation": {"pedestrians": 2}, "reward": {"ego_collision_penalty": 50.0}},
                          dqn={"learning_starts": 100, "hidden_sizes": [8]})  # fmt: skip
    run_experiment(spec, tmp_path / "run", show_progress=False)
    cell = next((tmp_path / "run" / "cells").iterdir())
    summary = benchmark(cell, tmp_path / "b")
    assert len(summary) == 8 and summary["agent"].iloc[0] == cell.name
    rows = stored_episodes(tmp_path / "b")
    assert (rows["seed"] == 3).all() and rows["run_id"].str.contains("__seed3__").all()  # the cell's own seed
    store = ResultsStore.open(tmp_path / "b", create=False)
    keys = [json.loads(k) for (k,) in store.db.execute("SELECT keys FROM scenes")]
    store.close()
    # its observation, and the suite's reward, not its own
    assert all(k["observation"]["pedestrians"] == 2 and k["reward"]["ego_collision_penalty"] == 10.0 for k in keys)
    with pytest.raises(ConfigError, match=r"observation shape \(27,\) \(observation.layout = 3, observation.pedestrians = 2\) does not match the env's \(45,\)"):
        load_policy(str(cell)).actor(RESOLVED)


def test_pairs_are_committed_as_they_finish_and_a_rerun_skips_them(tmp_path, monkeypatch):
    # the policy fails once the marker exists; the marker is made when the first pair is committed
    (tmp_path / "flaky.py").write_text(
        "import os\n"
        "def act(obs):\n"
        "    if obs.any() and os.path.exists(os.environ['HCDQN_TEST_MARKER']):\n"
        "        raise RuntimeError('stopped')\n"
        "    return 2\n"
    )
    marker = tmp_path / "marker"
    monkeypatch.setenv("HCDQN_TEST_MARKER", str(marker))
    monkeypatch.syspath_prepend(str(tmp_path))
    lines = []

    def progress(line):
        lines.append(line)
        if len(lines) == 2:  # the header, then the first pair
            marker.touch()

    with pytest.raises(ConfigError, match="policy flaky:act: raised RuntimeError"):
        run_benchmark("flaky:act", tmp_path / "b", "suite-v1", envs=CROSSWALK, episodes=1, progress=progress)
    assert len(stored_episodes(tmp_path / "b")) == 1  # the pair done before the failure is kept
    marker.unlink()
    lines.clear()
    summary = run_benchmark("flaky:act", tmp_path / "b", "suite-v1", envs=CROSSWALK, episodes=1, progress=lines.append)
    assert "(1 already in" in lines[0] and len(lines) == 1 + 7 and len(summary) == 8
    again = []
    assert len(run_benchmark("flaky:act", tmp_path / "b", "suite-v1", envs=CROSSWALK, episodes=1, progress=again.append)) == 8
    assert "(8 already in" in again[0] and len(again) == 1  # nothing played again
    other = benchmark("flaky:act", tmp_path / "b", episodes=1, name="flaky-2")  # another name is another policy
    assert len(other) == 8 and len(stored_episodes(tmp_path / "b")) == 16


def test_benchmark_on_the_command_line(tmp_path, capsys):
    assert main(["benchmark", "rule:constant", "--envs", "crosswalk-v0", "--episodes", "1", "--out", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "constant on suite-v2, 11 env-scene pairs x 1 episodes" in out and "oncoming" in out and "edge:last_moment" in out


def test_a_native_cell_plays_sumos_driver_on_sumo_pairs_only(tmp_path):
    spec = ExperimentSpec(envs=["sumo-crosswalk-v0"], agents=["native"], svo=[45.0], eval_episodes=1).validate()
    run_experiment(spec, tmp_path / "run", show_progress=False)
    cell = next((tmp_path / "run" / "cells").iterdir())
    lines = []
    summary = run_benchmark(str(cell), tmp_path / "b", "suite-v1", envs=["crosswalk-v0", "sumo-crosswalk-v0"], episodes=1, progress=lines.append)
    assert set(summary["env_id"]) == {"sumo-crosswalk-v0"} and "left out: crosswalk-v0 (not its backend)" in lines[0]
    own = pd.read_csv(tmp_path / "run" / "episodes.csv")
    played = summary[summary["scene"] == "default"]
    assert played["ego_travel_time_s_mean"].iloc[0] == pytest.approx(own["ego_travel_time_s"].iloc[0])  # SUMO's driver, not a rule


def test_a_folder_refuses_another_policy_of_the_same_name_and_an_experiments_folder(tmp_path):
    benchmark("rule:yield", tmp_path / "b", episodes=1, name="mine")
    with pytest.raises(ConfigError, match="holds another policy named 'mine' with seed 0"):
        benchmark("rule:constant", tmp_path / "b", episodes=1, name="mine")
    assert len(benchmark("rule:constant", tmp_path / "b", episodes=1, name="mine", seed=1)) == 8  # another seed of it
    run_experiment(ExperimentSpec(envs=CROSSWALK, agents=["yield"], svo=[45.0], eval_episodes=1).validate(), tmp_path / "run", show_progress=False)
    with pytest.raises(ConfigError, match="holds an experiment's results"):
        benchmark("rule:yield", tmp_path / "run", episodes=1)


def test_a_policy_changed_on_disk_during_a_run_is_refused(tmp_path):
    from hcdqn.experiment.benchmark import Pair, play_pair

    pair = Pair("rule:yield", None, None, "crosswalk-v0", "default", 1, 1_000_000, 45.0, identity="0" * 64)
    with pytest.raises(ConfigError, match="changed on disk during the benchmark"):
        play_pair(pair)
