"""stable-baselines3 agents (sb3-ppo, sb3-dqn, sb3-qrdqn) trained through hcdqn's runner."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from helpers import cell_dir

from hcdqn.engines import run_experiment
from hcdqn.errors import ConfigError
from hcdqn.experiment import EVAL_SEED_BASE, ExperimentSpec, make_env, run_episode
from hcdqn.experiment.benchmark import run_benchmark
from hcdqn.experiment.configs import env_config
from hcdqn.experiment.sb3_kinds import SB3Policy

pytest.importorskip("sb3_contrib", reason="the bench extra is not installed: pip install 'hcdqn[bench]'")


def spec(agents, steps=600, **keys):
    return ExperimentSpec(envs=["crosswalk-v0"], agents=agents, svo=[45.0], train_steps=steps, eval_episodes=2, **keys).validate()


def test_sb3_agents_train_log_evaluate_and_benchmark_like_hcdqns(tmp_path):
    from stable_baselines3 import PPO

    run_experiment(spec(["sb3-ppo", "sb3-qrdqn"]), tmp_path / "run", show_progress=False)
    training = pd.read_csv(tmp_path / "run" / "training.csv")
    for agent in ("sb3-ppo", "sb3-qrdqn"):
        rows = training[training["run_id"].str.contains(f"__{agent}__")]
        assert len(rows) > 0 and rows["step"].is_monotonic_increasing
    trained = {agent: json.loads((cell_dir(tmp_path / "run", f"crosswalk-v0__{agent}__svo45__seed0") / "run.json").read_text())["sb3"]["trained_steps"]
               for agent in ("sb3-ppo", "sb3-qrdqn")}  # fmt: skip
    assert trained == {"sb3-ppo": 2048, "sb3-qrdqn": 600}  # learn(600): PPO finishes its first rollout of 2048 steps
    cell = cell_dir(tmp_path / "run", "crosswalk-v0__sb3-ppo__svo45__seed0")
    episodes = pd.read_csv(tmp_path / "run" / "episodes.csv")
    assert set(episodes["agent"]) == {"sb3-ppo", "sb3-qrdqn"} and len(episodes) == 4
    saved = SB3Policy(PPO.load(cell / "sb3_model.zip", device="cpu"))  # the evaluation played the saved model
    env = make_env("crosswalk-v0", env_config("crosswalk-v0", {}, 45.0))
    replayed = [run_episode(env, saved, EVAL_SEED_BASE + i) for i in range(2)]
    env.close()
    own = episodes[episodes["agent"] == "sb3-ppo"].sort_values("episode")
    assert list(own["ego_travel_time_s"].fillna(-1)) == [m["ego_travel_time_s"] if m["success"] else -1 for m in replayed]
    assert list(own["collision"]) == [m["collision"] for m in replayed]
    summary = run_benchmark(str(cell), tmp_path / "bench", "suite-v1", envs=["crosswalk-v0"], episodes=2, progress=lambda *_: None)
    assert len(summary) == 8 and set(summary["agent"]) == {cell.name}  # the cell is a policy of hcdqn benchmark too


def test_sb3_training_reports_its_steps_to_the_progress_bar_once(tmp_path):
    from hcdqn.experiment.cell import run_cell

    reported = []
    cell = spec(["sb3-dqn"], steps=2500).expand()[0]
    run_cell(cell, spec(["sb3-dqn"], steps=2500), tmp_path, progress=reported.append)
    assert reported == [1000, 1000, 500]  # the steps since the last call, as tqdm's update takes them


def test_the_same_seed_gives_the_same_sb3_training(tmp_path):
    for name in ("a", "b"):
        run_experiment(spec(["sb3-dqn"], steps=400, sb3_dqn={"learning_starts": 100}), tmp_path / name, show_progress=False)
    first, again = (pd.read_csv(tmp_path / name / "episodes.csv") for name in ("a", "b"))
    assert first.drop(columns=["run_id", "eval_id"]).equals(again.drop(columns=["run_id", "eval_id"]))
    assert np.array_equal(pd.read_csv(tmp_path / "a" / "training.csv")["return"], pd.read_csv(tmp_path / "b" / "training.csv")["return"])


def test_sb3_keys_and_values_are_checked_before_training():
    with pytest.raises(ConfigError, match="sb3_ppo.learning_rat is invalid; allowed: learning_rate, n_steps"):
        spec(["sb3-ppo"], sb3_ppo={"learning_rat": 1e-3})
    with pytest.raises(ConfigError, match=r"sb3_dqn.seed = 3 is invalid in an experiment; allowed: leave it out \(set by the spec's seeds\)"):
        spec(["sb3-dqn"], sb3_dqn={"seed": 3})
    with pytest.raises(ConfigError, match=r"sb3_dqn.device is invalid; allowed: leave it out \(set by the cell"):
        spec(["sb3-dqn"], sb3_dqn={"device": "cuda"})
    with pytest.raises(ConfigError, match="sb3_dqn.n_quantiles is invalid"):
        spec(["sb3-dqn"], sb3_dqn={"n_quantiles": 50})  # QR-DQN's, not DQN's
    with pytest.raises(ConfigError, match=r"sb3_ppo = \{'n_steps': -1\} is invalid for PPO: AssertionError: `n_steps \* n_envs` must be greater than 1"):
        spec(["sb3-ppo"], sb3_ppo={"n_steps": -1})
    with pytest.raises(ConfigError, match="sb3_qrdqn = {'batch_size': 0} is invalid for QRDQN: ZeroDivisionError"):
        spec(["sb3-qrdqn"], sb3_qrdqn={"batch_size": 0})
    both = spec(["sb3-ppo", "sb3-dqn"], sb3_ppo={"n_steps": 64})  # each algorithm its own table: PPO's rollout is not DQN's n-step return
    assert both.overrides(both.expand()[1], "sb3_dqn") == {}
