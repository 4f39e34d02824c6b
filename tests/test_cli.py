import json
import subprocess
import sys

import pandas as pd
import pytest

from hcdqn.cli import main
from hcdqn.metrics import METRIC_NAMES
from hcdqn.results import summary_columns
from helpers import cell_dir, run_name

EPISODE_COLUMNS = ["run_id", "eval_id", "env_id", "backend", "agent", "svo_deg", "seed", "scene", "scene_id", "episode",
                   *METRIC_NAMES]  # fmt: skip


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    cmd = [sys.executable, "-m", "hcdqn.cli", "compare", "--agents", "dqn,yield", "--svo", "egoistic,45",
           "--steps", "300", "--episodes", "2", "--out", str(out), "--no-progress"]  # fmt: skip
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return out, result.stdout


def test_smoke_run_writes_the_documented_columns(smoke):
    out, stdout = smoke
    episodes = pd.read_csv(out / "episodes.csv")
    assert list(episodes.columns) == EPISODE_COLUMNS
    assert len(episodes) == 2 * 2 * 2  # agents x angles x episodes
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns) == summary_columns()
    assert set(summary["svo_deg"]) == {0.0, 45.0} and set(summary["n"]) == {2}
    training = pd.read_csv(out / "training.csv")
    assert list(training.columns) == ["run_id", "env_id", "step", "episode", "svo_deg", "return", "collision", "length", "epsilon", "loss", "q_mean"]
    assert set(map(run_name, training["run_id"])) == {"crosswalk-v0__dqn__svo0__seed0", "crosswalk-v0__dqn__svo45__seed0"}
    config = json.loads((out / "config.json").read_text())
    assert config["code"]["commit"] and config["versions"]["torch"] and config["command"][:2] == ["hcdqn", "compare"]
    assert "collision" in stdout and "yield" in stdout


def test_plot_makes_non_empty_pngs(smoke):
    out, _ = smoke
    assert main(["plot", str(out)]) == 0
    pngs = sorted((out / "plots").glob("*.png"))
    names = {p.name.split("__")[0] for p in pngs}
    for expected in ("q_values_vs_distance", "positions_over_time", "state_action_visits", "reward_histogram",
                     "risk_vs_speed_distance", "epsilon_schedule", "value_function", "rewards_over_episodes",
                     "svo_sweep.png", "training_curves.png"):  # fmt: skip
        assert any(n.startswith(expected.replace(".png", "")) for n in names), expected
    assert all(p.stat().st_size > 5000 for p in pngs)


def test_evaluate_a_highway_run_on_the_sumo_crosswalk(smoke, tmp_path):
    out, _ = smoke
    run = cell_dir(out, "crosswalk-v0__dqn__svo45__seed0")
    assert main(["evaluate", str(run), "--env", "sumo-crosswalk-v0", "--episodes", "2", "--out", str(tmp_path)]) == 0
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    assert list(episodes.columns) == EPISODE_COLUMNS
    assert set(episodes["env_id"]) == {"sumo-crosswalk-v0"} and set(episodes["agent"]) == {"dqn<-crosswalk-v0"}


def test_bad_spec_gets_one_line_error(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text('envs = ["crosswalk-v0"]\nagents = ["dqn"]\nsvo = [120]\n')
    assert main(["run", str(spec), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "hcdqn: error: svo = 120 is invalid; allowed: degrees in [-90, 90] or one of competitive, egoistic, prosocial, altruistic"
    spec.write_text('envs = ["crosswalk-v0"]\nagent = ["dqn"]\n')
    assert main(["run", str(spec), "--out", str(tmp_path / "r")]) == 2
    assert "unknown key 'agent' in bad.toml" in capsys.readouterr().err


def test_cli_flag_errors_are_one_line(tmp_path, capsys):
    assert main(["compare", "--env", "nowhere-v0", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["compare", "--agents", "native", "--out", str(tmp_path)]) == 2
    assert "agent = 'native' is invalid on crosswalk-v0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["compare", "--episodes", "many", "--out", str(tmp_path)])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_train_help_shows_the_defaults_and_only_the_options_train_reads(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # unwrapped
    assert "--steps STEPS training env steps per learning cell (default: 20000)" in text
    assert "(default: prosocial)" in text and "--env ENV env id:" in text  # train's own default and wording, not compare's
    for other in ("--video", "--by-scene", "--title"):  # options of evaluate and report
        assert other not in text


def test_shipped_experiment_specs_are_valid():
    from pathlib import Path

    from hcdqn.experiment import load_spec

    specs = sorted((Path(__file__).parent.parent / "experiments").glob("*.toml"))
    assert {"paper_table2.toml", "svo_sweep.toml", "hyperparams.toml", "transfer.toml"} <= {p.name for p in specs}
    for path in specs:
        assert load_spec(path).expand()


def test_validation_episode_seeds_are_other_episodes(tmp_path):
    """A spec's episode_seeds = "validation" evaluates on seeds disjoint from the evaluation's."""
    from hcdqn.engines import run_experiment
    from hcdqn.experiment import ExperimentSpec

    frames = {}
    for seeds in ("evaluation", "validation"):
        spec = ExperimentSpec(agents=["constant"], svo=[45.0], eval_episodes=3, episode_seeds=seeds)
        run_experiment(spec, tmp_path / seeds, show_progress=False)
        frames[seeds] = pd.read_csv(tmp_path / seeds / "episodes.csv")
    metrics = ["episode_length_s", "ped_wait_s", "min_distance_m"]
    assert len(frames["evaluation"]) == len(frames["validation"]) == 3
    assert not frames["evaluation"][metrics].equals(frames["validation"][metrics])
    with pytest.raises(Exception, match="episode_seeds = 'test' is invalid; allowed: one of 'evaluation', 'validation'"):
        ExperimentSpec(episode_seeds="test")


def test_dqn_flag_sets_hyperparameters_of_the_trained_agent(tmp_path):
    from hcdqn.agents.dqn import DQNAgent

    args = ["train", "--steps", "300", "--episodes", "1", "--no-progress", "--no-plots", "--out", str(tmp_path),
            "--dqn", "n_steps=3, hidden_sizes=[16,16], encoder=deep-sets"]  # fmt: skip
    assert main(args) == 0
    agent = DQNAgent.load(cell_dir(tmp_path, "crosswalk-v0__dqn__svo45__seed0") / "agent.pt")
    assert (agent.cfg.n_steps, tuple(agent.cfg.hidden_sizes), agent.cfg.encoder) == (3, (16, 16), "deep-sets")
    assert agent.buffer.horizon[: agent.buffer.size].max() == 3.0


def test_per_env_hyperparameters_apply_to_that_envs_cells_under_a_variants(tmp_path):
    from hcdqn.agents.dqn import DQNAgent
    from hcdqn.engines import run_experiment
    from hcdqn.experiment import ExperimentSpec

    spec = ExperimentSpec(envs=["crosswalk-v0", "sumo-crosswalk-v0"], agents=["dqn"], svo=[45.0], dqn={"gamma": 0.9, "n_steps": 2},
                          per_env={"sumo-crosswalk-v0": {"dqn": {"gamma": 0.8, "n_steps": 3}}},
                          variants=[{"name": "short", "dqn": {"n_steps": 1}}, {"name": "plain"}])  # fmt: skip
    found = {(c.env_id, c.variant): spec.overrides(c, "dqn") for c in spec.expand()}
    assert found == {("crosswalk-v0", "short"): {"gamma": 0.9, "n_steps": 1}, ("crosswalk-v0", "plain"): {"gamma": 0.9, "n_steps": 2},
                     ("sumo-crosswalk-v0", "short"): {"gamma": 0.8, "n_steps": 1},
                     ("sumo-crosswalk-v0", "plain"): {"gamma": 0.8, "n_steps": 3}}  # fmt: skip
    trained = ExperimentSpec(agents=["dqn"], svo=[45.0], train_steps=300, eval_episodes=1, validation_episodes=0,
                             per_env={"crosswalk-v0": {"dqn": {"hidden_sizes": [16]}}})  # fmt: skip
    run_experiment(trained, tmp_path, show_progress=False)
    agent = DQNAgent.load(cell_dir(tmp_path, "crosswalk-v0__dqn__svo45__seed0") / "agent.pt")
    assert tuple(agent.cfg.hidden_sizes) == (16,)


def test_also_train_on_mixes_the_envs_of_one_learner_and_is_part_of_its_content(tmp_path, monkeypatch):
    import pandas as pd

    from hcdqn.engines import run_experiment
    from hcdqn.experiment import ExperimentSpec, kinds, resolved_experiment

    plain = ExperimentSpec(agents=["dqn", "yield"], svo=[45.0], train_steps=600, eval_episodes=2, validation_episodes=3,
                           validation_interval=300, dqn={"num_envs": 2, "train_freq": 1, "learning_starts": 100})  # fmt: skip
    both = ExperimentSpec(**{**plain.__dict__, "also_train_on": ["sumo-crosswalk-v0"]})
    dqn, rule = both.expand()
    assert dqn.train_envs == ("crosswalk-v0", "sumo-crosswalk-v0") and dqn.eval_envs == dqn.train_envs
    assert rule.also_train_on == () and rule.key == plain.expand()[1].key  # a rule trains on nothing
    assert "also_train_on" not in plain.cell_content(plain.expand()[0])  # the cells of before keep their keys
    assert both.cell_content(dqn)["also_train_on"][0]["env_id"] == "sumo-crosswalk-v0" and dqn.key != plain.expand()[0].key
    assert dqn.run_id.startswith("crosswalk-v0+sumo-crosswalk-v0__dqn__svo45__seed0__")
    assert kinds.split(3, 2) == [2, 1]

    built = []
    real = kinds.make_vector_env
    monkeypatch.setattr(kinds, "make_vector_env", lambda fns, **kw: built.append([f.args[0] for f in fns]) or real(fns, **kw))
    validations = []
    real_play = kinds.play_episodes
    monkeypatch.setattr(kinds, "play_episodes", lambda act, envs, n, base: validations.append((type(envs[0].unwrapped).__name__, n, base))
                        or real_play(act, envs, n, base))  # fmt: skip
    run_experiment(both, tmp_path, show_progress=False)
    assert built == [["crosswalk-v0", "sumo-crosswalk-v0"]]
    (home, n, base), (other, m, other_base) = validations[:2]  # each validation: 2 episodes here, 1 there, on seeds that follow
    assert (n, m, other_base - base) == (2, 1, 2) and home != other
    episodes = pd.read_csv(tmp_path / "episodes.csv")
    joint = "dqn<-crosswalk-v0+sumo-crosswalk-v0"  # on either env: not a DQN of one env
    assert sorted(episodes.groupby(["agent", "env_id"]).size().items()) == [
        ((joint, "crosswalk-v0"), 2), ((joint, "sumo-crosswalk-v0"), 2), (("yield", "crosswalk-v0"), 2)]  # fmt: skip
    training = pd.read_csv(tmp_path / "training.csv")
    assert set(training["env_id"]) == {"crosswalk-v0", "sumo-crosswalk-v0"}  # each training episode names its env
    assert "also_train_on" not in json.dumps(resolved_experiment(plain))  # folders of before the key still resume
    with pytest.raises(Exception, match="dqn.num_envs = 3 is invalid with also_train_on; allowed: a multiple of 2"):
        ExperimentSpec(**{**both.__dict__, "dqn": {"num_envs": 3}})
    with pytest.raises(Exception, match="also_train_on is invalid for agent 'qlearning'; allowed: it with dqn, dqn-svo, pqn only"):
        ExperimentSpec(**{**both.__dict__, "agents": ["dqn", "qlearning"]})
    with pytest.raises(Exception, match="also_train_on = \\['crosswalk-v0'\\] is invalid; allowed: envs not in envs"):
        ExperimentSpec(**{**both.__dict__, "also_train_on": ["crosswalk-v0"]})
    with pytest.raises(Exception, match="also_train_on: sumo-intersection-v0 in the training scene: crosswalk.position_m = 60 is invalid"):
        ExperimentSpec(**{**both.__dict__, "also_train_on": ["sumo-intersection-v0"], "train_scene": "near_crosswalk"})
    with pytest.raises(Exception, match="eval_scenes: scene 'near_crosswalk' on sumo-intersection-v0: crosswalk.position_m"):
        ExperimentSpec(**{**both.__dict__, "also_train_on": ["sumo-intersection-v0"], "eval_scenes": ["near_crosswalk"]})
    with pytest.raises(Exception, match="validation_episodes = 1 is invalid with also_train_on; allowed: 0 or at least 2"):
        ExperimentSpec(**{**both.__dict__, "validation_episodes": 1})
    with pytest.raises(Exception, match="also_train_on is invalid without an agent that trains on it; allowed: with one of dqn"):
        ExperimentSpec(**{**both.__dict__, "agents": ["yield"]})
    with pytest.raises(Exception, match="also_train_on = 'moon-v0' is invalid; allowed: one of crosswalk-v0"):
        ExperimentSpec(**{**both.__dict__, "also_train_on": ["moon-v0"]})
    with pytest.raises(Exception, match="need eval_scenes"):  # the rule was not trained there: its rows would carry the scene's name
        ExperimentSpec(**{**both.__dict__, "train_scene": "near_crosswalk", "eval_envs": ["crosswalk-v0", "sumo-crosswalk-v0"]})


def test_safety_validation_ranks_the_success_floor_then_collisions_then_the_return():
    from hcdqn.experiment import ExperimentSpec

    def score(spec, successes, collisions, mean_return):
        episodes = [{"success": s, "collision": c} for s, c in zip(successes, collisions)]
        return spec.score(episodes, [mean_return] * len(episodes))

    safety = ExperimentSpec(validation_score="safety", validation_min_success=0.75)
    reckless = score(safety, [1, 1, 1, 0], [0, 0, 0, 1], 5.0)  # 75% success, a collision, the best return
    safe = score(safety, [1, 1, 1, 0], [0, 0, 0, 0], 2.0)
    stalled = score(safety, [1, 1, 0, 0], [0, 0, 0, 0], 9.0)  # below the success floor
    assert safe > reckless > stalled
    assert score(ExperimentSpec(), [1, 1, 1, 0], [0, 0, 0, 1], 5.0) == (5.0,)  # the default: the mean return
    with pytest.raises(Exception, match="validation_score = 'bar' is invalid; allowed: one of 'return', 'safety'"):
        ExperimentSpec(validation_score="bar")
    with pytest.raises(Exception, match="validation_selection = 'best' is invalid; allowed: one of 'paired', 'fixed'"):
        ExperimentSpec(validation_selection="best")


def test_paired_validation_is_part_of_a_cells_content_and_fixed_keeps_the_content_it_had():
    from hcdqn.experiment import ExperimentSpec, agent_kind

    def validation(**changes):
        spec = ExperimentSpec(agents=["dqn"], **changes).validate()
        return agent_kind("dqn").content(spec, spec.expand()[0])["validation"]

    assert validation(validation_selection="fixed") == [100, "return", 0.95, 10_000]  # as before paired selection
    assert validation() == [100, "return", 0.95, 10_000, "paired"]


def test_the_old_scenario_spellings_still_work_with_one_warning_each(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("hcdqn.errors._WARNED", set())  # each warns once per process
    spec = tmp_path / "old.toml"
    spec.write_text('agents = ["yield"]\nsvo = [45]\neval_episodes = 1\ntrain_scenario = "crowd"\neval_scenarios = ["crowd", "default"]\n')
    assert main(["run", str(spec), "--out", str(tmp_path / "spec"), "--no-progress", "--no-plots"]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "deprecated" in line]
    assert warnings == ["hcdqn: warning: 'train_scenario' in old.toml is deprecated; use 'train_scene'",
                        "hcdqn: warning: 'eval_scenarios' in old.toml is deprecated; use 'eval_scenes'"]  # fmt: skip
    assert main(["compare", "--agents", "yield", "--svo", "45", "--episodes", "1", "--scenario", "crowd", "--out", str(tmp_path / "flag"),
                 "--no-progress", "--no-plots"]) == 0  # fmt: skip
    assert "hcdqn: warning: --scenario is deprecated; use --scene" in capsys.readouterr().err
    new = pd.read_csv(tmp_path / "spec" / "episodes.csv", dtype={"scene": str})
    assert sorted(new["scene"]) == ["crowd", "default"]
    assert set(pd.read_csv(tmp_path / "flag" / "episodes.csv", dtype={"scene": str})["scene"]) == {"crowd"}


def test_an_old_and_a_new_spelling_together_are_refused(tmp_path, capsys):
    import gymnasium as gym

    from hcdqn.errors import ConfigError

    spec = tmp_path / "both.toml"
    spec.write_text('agents = ["yield"]\ntrain_scene = "crowd"\ntrain_scenario = "runners"\n')
    assert main(["run", str(spec), "--out", str(tmp_path / "a")]) == 2
    assert "'train_scenario' and 'train_scene' in both.toml are one key given twice" in capsys.readouterr().err
    assert main(["compare", "--scene", "crowd", "--scenario", "runners", "--out", str(tmp_path / "b")]) == 2
    assert "--scenario and --scene are one option given twice; allowed: --scene alone" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="scene= and scenario= are one argument given twice"):
        gym.make("crosswalk-v0", scene="crowd", scenario="runners")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
