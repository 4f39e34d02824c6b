"""Bad input, faults and determinism (the reliability issue)."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hcdqn  # noqa: F401
from hcdqn.cli import main
from hcdqn.errors import ConfigError, MissingExtraError, require_extra

ROOT = Path(__file__).resolve().parent.parent


def cli_error(args, capsys) -> str:
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


BAD_CLI = [
    (["compare", "--svo", "200"], "svo = 200.0 is invalid; allowed: degrees in [-90, 90]"),
    (["compare", "--svo", "friendly"], "svo = 'friendly' is invalid"),
    (["compare", "--agents", "ppo"], "agent = 'ppo' is invalid; allowed: one of dqn, qlearning"),
    (["compare", "--env", "crosswalk-v1"], "env = 'crosswalk-v1' is invalid; allowed: one of crosswalk-v0"),
    (["compare", "--seeds", "a,b"], "--seeds = 'a,b' is invalid; allowed: comma-separated integers"),
    (["compare", "--episodes", "0"], "eval_episodes = 0 is invalid; allowed: an integer >= 1"),
    (["compare", "--workers", "0"], "--workers = 0 is invalid; allowed: an integer >= 1"),
    (["compare", "--engine", "spark"], "--engine = 'spark' is invalid; allowed: one of local, ray"),
    (["compare", "--scenario", "nowhere.toml"], "scenario 'nowhere.toml' not found"),
    (["compare", "--env", "crosswalk-v0", "--backend", "sumo"], "--env and --backend are exclusive"),
    (["run", "missing_spec.toml"], "experiment spec missing_spec.toml: file not found"),
    (["evaluate", "no/such/run", "--env", "crosswalk-v0"], "run no/such/run: no run.json"),
    (["evaluate", "x", "--env", "mars-v0"], "--env = 'mars-v0' is invalid"),
    (["plot", "no/such/results"], "results folder no/such/results: not found"),
]


@pytest.mark.parametrize("args,message", BAD_CLI)
def test_cli_bad_input_table(args, message, tmp_path, capsys):
    if args[0] in ("compare", "run", "evaluate"):
        args = [*args, "--out", str(tmp_path / "out")]
    assert message in cli_error(args, capsys)


BAD_ENV_CONFIG = [
    ({"crosswalk": {"widht_m": 3}}, "unknown key 'crosswalk.widht_m'"),
    ({"ego": {"length_m": "long"}}, "ego.length_m = 'long' is invalid; allowed: a number"),
    ({"road": {"speed_limit_kmh": -30}}, "road.speed_limit_kmh = -30 is invalid; allowed: a number in [5, 130]"),
    ({"ego": {"initial_speed_mps": [-2, 5]}}, "ego.initial_speed_mps = [-2, 5] is invalid"),
    ({"crosswalk": {"position_m": 250}}, "crosswalk.position_m = 250 is invalid; allowed: within the road"),
    ({"observation": {"pedestrians": 0}}, "observation.pedestrians = 0 is invalid"),
    ({"svo": {"angle_deg": -91}}, "svo.angle_deg = -91 is invalid"),
    ({"action": {"accelerations_mps2": []}}, "action.accelerations_mps2 = [] is invalid"),
]


@pytest.mark.parametrize("env_id", ["crosswalk-v0", "sumo-crosswalk-v0"])
@pytest.mark.parametrize("config,message", BAD_ENV_CONFIG)
def test_gym_make_bad_config_table(env_id, config, message):
    with pytest.raises(ConfigError) as err:
        gym.make(env_id, config=config)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_bad_scenario_and_spec_files(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text("[pedestrians]\ncount = [3, 1]\n")
    err = cli_error(["compare", "--scenario", str(scenario), "--out", str(tmp_path / "o")], capsys)
    assert "pedestrians.count = [3, 1] is invalid" in err
    spec = tmp_path / "spec.toml"
    spec.write_text('envs = ["crosswalk-v0"]\n[dqn]\nlearnin_rate = 0.1\n')
    assert "unknown key 'dqn.learnin_rate'" in cli_error(["run", str(spec), "--out", str(tmp_path / "o")], capsys)
    spec.write_text('envs = ["sumo-crosswalk-v0"]\n[scenario.sumo]\nnet = "moon"\n')
    assert "sumo.net = 'moon'" in cli_error(["run", str(spec), "--out", str(tmp_path / "o")], capsys)


def test_missing_network_file():
    with pytest.raises(ConfigError, match=r"sumo.net = '/nowhere/x.net.xml': network file .* not found"):
        gym.make("sumo-crosswalk-v0", config={"sumo": {"net": "/nowhere/x.net.xml"}})


def _trained_run(tmp_path) -> Path:
    out = tmp_path / "trained"
    assert main(["train", "--steps", "200", "--episodes", "1", "--out", str(out), "--no-progress", "--no-plots"]) == 0
    return out / "cells" / "crosswalk-v0__dqn__svo45__seed0"


def test_corrupt_and_mismatched_checkpoints(tmp_path, capsys):
    run = _trained_run(tmp_path)
    capsys.readouterr()
    small = ["evaluate", str(run), "--env", "crosswalk-v0", "--episodes", "1", "--out", str(tmp_path / "e")]
    import json

    info = json.loads((run / "run.json").read_text())
    info["task_config"]["observation"]["pedestrians"] = 2
    (run / "run.json").write_text(json.dumps(info))
    assert "observation shape (40,) does not match the env's (22,)" in cli_error(small, capsys)
    (run / "agent.pt").write_bytes(b"\x00garbage")
    (run / "agent_best.pt").write_bytes(b"\x00garbage")
    assert "corrupt or unreadable" in cli_error(small, capsys)


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert "--out " in cli_error(["compare", "--agents", "yield", "--out", str(blocker / "sub")], capsys)


def test_missing_optional_dependency_names_the_extra(monkeypatch):
    with pytest.raises(MissingExtraError, match=r"pip install 'hcdqn\[ray\]'"):
        require_extra("a_module_that_is_not_installed", "ray")


def test_invalid_actions_get_one_line_errors():
    env = gym.make("sumo-crosswalk-v0")
    try:
        env.reset(seed=0)
        for bad in (-1, 6, 1.5, "1", True):
            with pytest.raises(ConfigError, match="is invalid; allowed: an integer in"):
                env.unwrapped.step(bad)
    finally:
        env.close()


# -- fuzzing (the long version: benchmarks/fuzz_envs.py) ------------------------
configs = st.fixed_dictionaries(
    {
        "pedestrians": st.fixed_dictionaries(
            {
                "count": st.tuples(st.integers(0, 4), st.integers(0, 4)).map(sorted).map(list),
                "arrival_window_s": st.tuples(st.floats(0, 20), st.floats(0, 20)).map(sorted).map(list),
                "speed_mean_mps": st.floats(0.3, 3.0),
                "hesitation": st.booleans(),
                "safe_step_off": st.booleans(),
            }
        ),
        "ego": st.fixed_dictionaries({"initial_speed_mps": st.tuples(st.floats(0, 13.8), st.floats(0, 13.8)).map(sorted).map(list)}),
        "svo": st.fixed_dictionaries({"angle_deg": st.floats(-90, 90)}),
        "observation": st.fixed_dictionaries({"pedestrians": st.integers(1, 6)}),
    }
)


def _fuzz(env, seed, steps=150):
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    for _ in range(steps):
        assert env.observation_space.contains(obs)
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        assert np.isfinite(reward) and np.all(np.isfinite(obs))
        assert all(np.isfinite(v) for k, v in info.items() if isinstance(v, float))
        if terminated or truncated:
            assert all(np.isfinite(v) or np.isnan(v) for v in info["metrics"].values())
            obs, info = env.reset()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(configs, st.integers(0, 10_000))
def test_fuzz_highway(config, seed):
    _fuzz(gym.make("crosswalk-v0", config=config), seed)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(configs, st.integers(0, 10_000))
def test_fuzz_sumo(config, seed):
    env = gym.make("sumo-crosswalk-v0", config=config)
    try:
        _fuzz(env, seed)
    finally:
        env.close()


# -- faults --------------------------------------------------------------------
def _spec(tmp_path, steps=3000, env="crosswalk-v0") -> Path:
    spec = tmp_path / "spec.toml"
    spec.write_text(
        f'envs = ["{env}"]\nagents = ["dqn"]\nsvo = [45]\nseeds = [0]\ntrain_steps = {steps}\neval_episodes = 2\n'
        "[dqn]\ncheckpoint_interval = 500\nlearning_starts = 200\nhidden_sizes = [32]\n"
    )
    return spec


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killed_training_resumes_from_its_checkpoint(tmp_path, sig):
    spec, out = _spec(tmp_path), tmp_path / "out"
    cmd = [sys.executable, "-m", "hcdqn.cli", "run", str(spec), "--out", str(out), "--no-progress", "--no-plots"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    checkpoint = out / "cells" / "crosswalk-v0__dqn__svo45__seed0" / "agent.pt"
    deadline = time.time() + 120
    while not checkpoint.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(sig)
    proc.wait(30)
    assert not (out / "completed.txt").exists() or not (out / "completed.txt").read_text()
    from hcdqn.agents.dqn import DQNAgent

    saved = DQNAgent.load(checkpoint)
    assert 500 <= saved.step < 3000
    assert main(["run", str(spec), "--out", str(out), "--resume", "--no-progress", "--no-plots"]) == 0
    training = pd.read_csv(out / "training.csv")
    assert training["step"].is_monotonic_increasing and training["episode"].is_unique
    assert list(training["episode"]) == list(range(1, len(training) + 1))  # none lost, none duplicated
    assert training["step"].iloc[-1] > max(saved.step, 3000 - 200)  # an episode lasts at most 40 s = 200 steps
    final = DQNAgent.load(checkpoint)
    assert final.step >= 3000 and final.epsilon == pytest.approx(0.05)
    assert len(pd.read_csv(out / "episodes.csv")) == 2


def test_a_dying_worker_is_reported_and_the_sweep_goes_on(tmp_path, monkeypatch):
    from hcdqn.engines import run_experiment
    from hcdqn.experiment import ExperimentSpec

    spec = ExperimentSpec(envs=["crosswalk-v0"], agents=["yield", "constant"], svo=[45.0], eval_episodes=2,
                          scenario={"duration_s": 5.0}).validate()  # fmt: skip
    monkeypatch.setenv("HCDQN_FAULT_KILL_AGENT", "constant")  # the worker of that cell kills itself
    run_experiment(spec, tmp_path, workers=2, retries=1, show_progress=False)
    failed = pd.read_csv(tmp_path / "failed.csv")
    assert list(failed["run_id"]) == ["crosswalk-v0__constant__svo45__seed0"]
    assert "worker process died" in failed["error"].iloc[0]
    assert set(pd.read_csv(tmp_path / "episodes.csv")["agent"]) == {"yield"}


def test_resume_skips_completed_cells_and_drops_partial_rows(tmp_path):
    from hcdqn.engines import run_experiment
    from hcdqn.experiment import ExperimentSpec

    spec = ExperimentSpec(envs=["crosswalk-v0"], agents=["yield", "ttc"], svo=[45.0], eval_episodes=2).validate()
    run_experiment(spec, tmp_path, show_progress=False)
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    # simulate a crash between appending a cell's rows and marking it complete
    (tmp_path / "completed.txt").write_text("crosswalk-v0__yield__svo45__seed0\n")
    run_experiment(spec, tmp_path, resume=True, show_progress=False)
    again = pd.read_csv(tmp_path / "episodes.csv")
    assert len(again) == len(episodes) == 4 and again.duplicated().sum() == 0


# -- determinism -------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ["crosswalk-v0", "sumo-crosswalk-v0"])
def test_same_seed_and_config_give_byte_identical_episodes(env_id, tmp_path):
    args = ["compare", "--env", env_id, "--agents", "dqn,yield", "--svo", "45", "--steps", "400", "--episodes", "3",
            "--no-progress", "--no-plots"]  # fmt: skip
    for name in ("a", "b"):
        assert main([*args, "--out", str(tmp_path / name)]) == 0
    assert (tmp_path / "a" / "episodes.csv").read_bytes() == (tmp_path / "b" / "episodes.csv").read_bytes()
    assert (tmp_path / "a" / "training.csv").read_bytes() == (tmp_path / "b" / "training.csv").read_bytes()
