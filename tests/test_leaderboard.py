"""hcdqn report --leaderboard: policies across seeds and pairs of one suite, through rliable."""

from __future__ import annotations

import pandas as pd
import pytest

pytest.importorskip("rliable", reason="the stats extra is not installed: pip install 'hcdqn[stats]'")
from helpers import stored_episodes
from scipy import stats

from hcdqn.cli import main
from hcdqn.engines import run_experiment
from hcdqn.errors import ConfigError
from hcdqn.experiment import ExperimentSpec
from hcdqn.experiment.benchmark import run_benchmark
from hcdqn.experiment.leaderboard import leaderboard

REPS = 200  # bootstrap replications: enough to test, fast


def quiet(*_) -> None:
    pass


def bench(policy, out, suite="suite-v1", **kwargs):
    return run_benchmark(policy, out, suite, envs=["crosswalk-v0"], episodes=kwargs.pop("episodes", 4), progress=quiet, **kwargs)


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("leaderboard")
    bench("rule:constant", root / "rules")
    bench("rule:yield", root / "rules")
    # one policy whose two seeds act differently: an interval from resampling seeds
    bench("rule:constant", root / "mixed", name="mixed", seed=0)
    bench("rule:yield", root / "mixed", name="mixed", seed=1)
    bench("rule:yield", root / "long", episodes=30)
    return root


def pair_scores(episodes: pd.DataFrame) -> pd.Series:
    return (episodes["success"] - episodes["collision"]).groupby([episodes["seed"], episodes["scene"]]).mean()


def test_a_row_per_policy_from_the_episodes(folders, tmp_path):
    text = leaderboard([folders / "rules", folders / "mixed"], out=tmp_path / "lb.md", reps=REPS)
    rows = pd.read_csv(tmp_path / "lb.csv")
    assert (tmp_path / "lb.png").stat().st_size > 0 and (tmp_path / "lb_scenes.csv").exists() and (tmp_path / "lb.md").read_text() == text
    episodes = pd.concat([stored_episodes(folders / "rules"), stored_episodes(folders / "mixed")])
    for _, row in rows.iterrows():
        own = episodes[episodes["agent"] == row["policy"]]
        assert row["episodes"] == len(own) and row["collision_rate"] == pytest.approx(own["collision"].mean())
        assert row["seeds"] == own["seed"].nunique() and row["pairs"] == 8
        assert row["score_iqm"] == pytest.approx(stats.trim_mean(pair_scores(own).to_numpy(), 0.25))  # rliable's IQM, checked by scipy
    by_policy = rows.set_index("policy")
    assert list(rows["score_iqm"]) == sorted(rows["score_iqm"], reverse=True)
    assert by_policy.loc["mixed", "seeds"] == 2 and by_policy.loc["yield", "baseline"] == "yield"
    low, high = by_policy.loc["mixed", ["score_iqm_low", "score_iqm_high"]]
    assert low < by_policy.loc["mixed", "score_iqm"] < high  # its seeds differ: the bootstrap over seeds has width
    # P(constant beats yield): per scene 1 if its score is higher, 1/2 on a tie, 0 if lower, averaged over the scenes
    constant, yielding = (pair_scores(episodes[episodes["agent"] == a]).droplevel("seed") for a in ("constant", "yield"))
    expected = ((constant > yielding) + 0.5 * (constant == yielding)).mean()
    assert by_policy.loc["constant", "p_improvement"] == pytest.approx(expected) and expected < 0.5
    assert pd.isna(by_policy.loc["yield", "p_improvement"])  # no duel with itself
    assert "| yield | 1 | 8 of 25 |" in text and "(baseline)" in text and "`crosswalk-v0`: collisions [95%] / success per scene" in text
    assert leaderboard([folders / "rules", folders / "mixed"], reps=REPS) == text.replace("![IQM of the score per policy](lb.png)\n\n", "")


def test_a_policys_intervals_do_not_depend_on_the_other_policies(folders):
    def iqm_cell(folders_given) -> str:  # "IQM [low, high]", the 12th column
        row = next(line for line in leaderboard(folders_given, reps=REPS).splitlines() if line.startswith("| mixed |"))
        return row.split(" | ")[11].rstrip(" |")

    alone = iqm_cell([folders / "mixed"])
    assert "[" in alone and alone == iqm_cell([folders / "rules", folders / "mixed"]) == iqm_cell([folders / "mixed", folders / "rules"])


def test_an_episode_in_two_folders_counts_once_and_zero_collisions_show_the_rule_of_three(folders, tmp_path):
    import shutil

    shutil.copytree(folders / "long", tmp_path / "copy")
    text = leaderboard([folders / "long", tmp_path / "copy"], reps=REPS)
    default = next(line for line in text.splitlines() if line.startswith("| default |"))
    assert default.split(" | ")[1].rstrip(" |") == "0 of 30 (at most 10.0%) / 100.0%"  # 3 / n where none of n collided, counted once
    short = leaderboard([folders / "rules"], baseline="constant", reps=REPS)
    default = next(line for line in short.splitlines() if line.startswith("| default |"))
    assert default.split(" | ")[1] == "0.0% [0.0%, 49.0%] / 100.0%"  # below 30 episodes, the Wilson interval
    assert "P(better than constant)" in short


def test_a_changed_rule_is_another_policy(monkeypatch):
    from hcdqn.agents import rules
    from hcdqn.experiment.policies import load_policy

    before = load_policy("rule:yield").identity

    class Yield(rules.YieldPolicy):
        stop_margin = 2.0  # another rule under the same name

    monkeypatch.setitem(rules.RULES, "yield", Yield)
    assert load_policy("rule:yield").identity != before


def test_leaderboard_on_the_command_line(folders, tmp_path, capsys):
    (tmp_path / "docs").mkdir()
    assert main(["report", "--leaderboard", str(folders / "rules"), "--out", str(tmp_path / "docs" / "lb.md"), "--title", "Leaderboard"]) == 0
    page = (tmp_path / "docs" / "lb.md").read_text()
    assert page.startswith("# Leaderboard\n\nThis page is generated by `hcdqn report --leaderboard") and "![IQM" in page


def test_leaderboard_refuses_what_it_cannot_rank(folders, tmp_path):
    with pytest.raises(ConfigError, match="--baseline 'ttc' is not in the folders; allowed: one of constant, yield"):
        leaderboard([folders / "rules"], baseline="ttc", reps=REPS)
    bench("rule:ttc", tmp_path / "v2", suite="suite-v2", episodes=1)
    with pytest.raises(ConfigError, match="the folders hold suite-v1 and suite-v2; allowed: folders of one suite"):
        leaderboard([folders / "rules", tmp_path / "v2"], reps=REPS)
    bench("rule:ttc", tmp_path / "named", name="constant")
    with pytest.raises(ConfigError, match="two policies are named 'constant' with seed 0"):
        leaderboard([folders / "rules", tmp_path / "named"], reps=REPS)
    run_experiment(ExperimentSpec(envs=["crosswalk-v0"], agents=["yield"], svo=[45.0], eval_episodes=1).validate(), tmp_path / "run", show_progress=False)
    with pytest.raises(ConfigError, match="run: not written by hcdqn benchmark"):
        leaderboard([tmp_path / "run"], reps=REPS)
    with pytest.raises(ConfigError, match="no such folder"):
        leaderboard([tmp_path / "missing"], reps=REPS)
