"""The results store: identity by content, one transaction per cell and per evaluation, scenes
told apart by their keys, provenance, and the CSVs and reports exported from it."""

import json
import shutil
import sqlite3

import pandas as pd
import pytest

import hcdqn  # noqa: F401
from hcdqn.cli import main
from hcdqn.errors import ConfigError
from hcdqn.experiment import ExperimentSpec
from hcdqn.experiment.runner import check_same_experiment
from hcdqn.report import report
from hcdqn.store import ResultsStore, content_key, read_episodes
from helpers import cell_dir, run_name

QUIET = ["--no-progress", "--no-plots"]


def compare(out, *flags) -> int:
    return main(["compare", "--episodes", "2", "--out", str(out), *QUIET, *flags])


def episodes(folder) -> pd.DataFrame:
    return pd.read_csv(folder / "episodes.csv", dtype={"scene": str}, keep_default_na=False, na_values={"return": [""]})


# -- identity by content -----------------------------------------------------------
def test_content_keys_spell_every_number_one_way():
    assert content_key({"svo": 45, "x": [1.0, 2]}) == content_key({"x": [1, 2.0], "svo": 45.0})
    assert content_key({"svo": 45.0}) != content_key({"svo": 45.0000001})


@pytest.mark.parametrize("workers", ["1", "2"])
@pytest.mark.slow
def test_angles_that_print_alike_are_two_cells_in_two_folders(tmp_path, workers):
    assert compare(tmp_path, "--agents", "dqn", "--svo", "45,45.0000001", "--steps", "200", "--workers", workers) == 0
    folders = sorted(p.name for p in (tmp_path / "cells").iterdir())
    assert len(folders) == 2 and len({run_name(f) for f in folders}) == 1
    rows = episodes(tmp_path)
    assert rows.groupby("run_id").size().to_dict() == {f: 2 for f in folders}
    assert sorted(rows["svo_deg"].unique()) == [45.0, 45.0000001]


def test_a_folder_recorded_before_a_key_was_added_resumes_and_another_value_is_refused(tmp_path, capsys):
    """A key added later (here signal.end_on_red_light_run) is absent from the experiment a folder of
    before recorded: at the value that plays as before, the folder is still the same experiment."""
    assert compare(tmp_path, "--agents", "yield", "--svo", "45", "--scene", "signalised") == 0
    store = ResultsStore.open(tmp_path, "experiment")
    recorded = store.experiment()
    store.close()

    def record(end_on) -> None:
        experiment = json.loads(json.dumps(recorded))
        signal = experiment["env_configs"]["crosswalk-v0"]["signal"]
        signal.pop("end_on_red_light_run")
        if end_on is not None:
            signal["end_on_red_light_run"] = end_on
        db = sqlite3.connect(tmp_path / "results.sqlite")
        with db:
            db.execute("UPDATE meta SET value = ? WHERE key = 'experiment'", (json.dumps(experiment),))
        db.close()

    record(None)  # as an hcdqn before the key wrote it
    assert compare(tmp_path, "--agents", "yield", "--svo", "45", "--scene", "signalised", "--resume") == 0
    record(True)  # another experiment
    assert compare(tmp_path, "--agents", "yield", "--svo", "45", "--scene", "signalised", "--resume") == 2
    assert "differs at 'env_configs.crosswalk-v0.signal.end_on_red_light_run'" in capsys.readouterr().err

    before_section = json.loads(json.dumps(recorded))  # a whole section added later, absent
    del before_section["env_configs"]["crosswalk-v0"]["perception"]
    check_same_experiment(before_section, recorded, tmp_path, resume=True)
    noisy = json.loads(json.dumps(recorded))
    noisy["env_configs"]["crosswalk-v0"]["perception"]["latency_steps"] = 1
    with pytest.raises(ConfigError, match=r"differs at 'env_configs\.crosswalk-v0\.perception\.latency_steps'"):
        check_same_experiment(before_section, noisy, tmp_path, resume=True)  # named by its key, not its section


@pytest.mark.parametrize("cells, variants", [
    ([{"agent": "dqn", "svo": 45, "variant": "a"}, {"agent": "dqn", "svo": 45}], [{"name": "a", "dqn": {"gamma": 0.9}}]),
    ([{"agent": "dqn", "svo": 45, "variant": "a"}, {"agent": "dqn", "svo": 45, "variant": "b"}],
     [{"name": "a", "dqn": {"gamma": 0.9}}, {"name": "b", "dqn": {"gamma": 0.90}}]),
    ([{"agent": "dqn", "variant": "a"}, {"agent": "dqn", "svo": 0, "variant": "a"}], [{"name": "a"}]),
])  # fmt: skip
def test_two_spec_entries_of_one_content_are_refused_up_front(cells, variants):
    with pytest.raises(ConfigError, match="have the same content"):
        ExperimentSpec(cells=cells, variants=variants)


def test_a_rerun_of_the_same_experiment_replaces_its_cells_and_another_experiment_is_refused(tmp_path, capsys):
    assert compare(tmp_path, "--agents", "yield", "--svo", "45") == 0
    first = (tmp_path / "episodes.csv").read_bytes()
    assert compare(tmp_path, "--agents", "yield", "--svo", "45") == 0
    assert (tmp_path / "episodes.csv").read_bytes() == first
    assert compare(tmp_path, "--agents", "ttc", "--svo", "45") == 2
    assert "holds another experiment" in capsys.readouterr().err
    assert (tmp_path / "episodes.csv").read_bytes() == first


# -- scenes: a name for display, the keys for identity ----------------------------------
def test_two_scenes_of_one_name_or_one_scene_of_two_names_are_refused_in_a_spec(tmp_path):
    (tmp_path / "my").mkdir()
    (tmp_path / "my" / "crowd.toml").write_text("[pedestrians]\ncount = [3, 3]\n")
    with pytest.raises(ConfigError, match="have the same name"):
        ExperimentSpec(agents=["yield"], eval_scenes=["crowd", str(tmp_path / "my" / "crowd.toml")])
    shutil.copy(hcdqn.scenario.SCENARIO_DIR / "crowd.toml", tmp_path / "crowd_copy.toml")
    with pytest.raises(ConfigError, match="are the same scene"):
        ExperimentSpec(agents=["yield"], eval_scenes=["crowd", str(tmp_path / "crowd_copy.toml")])


@pytest.mark.parametrize("name", ["NA", "1", "2.5", "null"])
def test_a_scene_name_is_text_in_every_csv_and_table(tmp_path, name):
    (tmp_path / f"{name}.toml").write_text("[pedestrians]\ncount = [1, 1]\n")
    assert compare(tmp_path / "out", "--agents", "yield", "--svo", "45", "--scene", str(tmp_path / f"{name}.toml")) == 0
    assert set(read_episodes(tmp_path / "out")["scene"]) == {name}
    assert set(episodes(tmp_path / "out")["scene"]) == {name}
    assert f"| crosswalk-v0 | {name} | yield |" in report([tmp_path / "out"])


def test_rows_are_labelled_with_the_scene_that_ran(tmp_path):
    out = tmp_path / "crowd"
    assert compare(out, "--agents", "yield", "--svo", "45", "--scene", "crowd", "--eval-scenes", "default,crowd") == 0
    rows = episodes(out)
    default, crowd = (rows[rows.scene == s].reset_index(drop=True) for s in ("default", "crowd"))
    assert len(default) == len(crowd) == 2 and not default["return"].equals(crowd["return"])
    assert rows.groupby("scene")["scene_id"].nunique().to_dict() == {"crowd": 1, "default": 1}
    assert compare(tmp_path / "trained", "--agents", "yield", "--svo", "45", "--scene", "crowd") == 0
    cell = cell_dir(tmp_path / "trained", "crosswalk-v0__yield__seed0")
    assert main(["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "2", "--out", str(tmp_path / "ev")]) == 0
    evaluated = episodes(tmp_path / "ev")
    assert set(evaluated["scene"]) == {"crowd"}
    assert list(evaluated["return"]) == list(crowd["return"]) and set(evaluated["scene_id"]) == set(crowd["scene_id"])


def test_evaluate_applies_the_scenes_keys_for_every_agent_kind(tmp_path):
    scene = tmp_path / "scaled.toml"
    scene.write_text("[observation]\ndistance_scale_m = 400.0\n")
    assert compare(tmp_path / "run", "--agents", "yield,qlearning", "--svo", "45", "--steps", "300") == 0
    assert compare(tmp_path / "direct", "--agents", "yield", "--svo", "45", "--scene", str(scene)) == 0
    direct = episodes(tmp_path / "direct")
    for agent in ("yield", "qlearning"):
        cell = cell_dir(tmp_path / "run", f"crosswalk-v0__{agent}__" + ("seed0" if agent == "yield" else "svo45__seed0"))
        assert main(["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "2", "--scene", str(scene),
                     "--out", str(tmp_path / "ev")]) == 0  # fmt: skip
    evaluated = episodes(tmp_path / "ev")
    assert list(evaluated[evaluated.agent == "yield"]["return"]) == list(direct["return"])
    assert set(evaluated["scene"]) == {"scaled"} and len(evaluated) == 4
    (tmp_path / "ten.toml").write_text("[observation]\npedestrians = 10\n")  # another observation size
    for cell in (tmp_path / "run" / "cells").iterdir():
        assert main(["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "1", "--scene", str(tmp_path / "ten.toml"),
                     "--out", str(tmp_path / "ev")]) == 0  # fmt: skip
    assert len(episodes(tmp_path / "ev")) == 6


# -- evaluations: one transaction each, keyed by where the cell came from ---------------
def test_an_interrupted_evaluation_into_the_runs_own_folder_keeps_every_row(tmp_path, monkeypatch, capsys):
    assert compare(tmp_path, "--agents", "yield", "--svo", "45") == 0
    before = {n: (tmp_path / n).read_bytes() for n in ("episodes.csv", "summary.csv")}
    cell = cell_dir(tmp_path, "crosswalk-v0__yield__seed0")
    again = ["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "2", "--out", str(tmp_path)]

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("hcdqn.experiment.evaluation.run_lockstep", interrupted)
    assert main(again) == 130
    assert main([*again, "--video", str(tmp_path / "episodes.csv")]) != 0  # a bad --video path
    assert {n: (tmp_path / n).read_bytes() for n in before} == before
    monkeypatch.undo()
    assert main(again) == 0  # the same evaluation again: replaced, not added
    assert {n: (tmp_path / n).read_bytes() for n in before} == before
    assert main(["run", str(tmp_path / "none.toml"), "--out", str(tmp_path), "--resume"]) == 2


def test_cells_of_two_runs_evaluated_into_one_folder_never_replace_or_double_each_other(tmp_path, capsys):
    for run, scene in (("a", "default"), ("b", "crowd"), ("c", "default")):  # c: a's content again
        assert compare(tmp_path / run, "--agents", "yield", "--svo", "45", "--scene", scene) == 0
    evaluate = ["--env", "crosswalk-v0", "--episodes", "2", "--scene", "default", "--out", str(tmp_path / "ev")]
    for run in ("a", "b"):
        assert main(["evaluate", str(cell_dir(tmp_path / run, "crosswalk-v0__yield__seed0")), *evaluate]) == 0
    rows = episodes(tmp_path / "ev")
    assert len(rows) == 4 and rows["run_id"].nunique() == 2 and rows["eval_id"].nunique() == 2
    assert main(["evaluate", str(cell_dir(tmp_path / "c", "crosswalk-v0__yield__seed0")), *evaluate]) == 2
    assert "already holds 2 episodes (seeds from 1,000,000) of a cell of the same content from another results folder" in capsys.readouterr().err
    pd.testing.assert_frame_equal(episodes(tmp_path / "ev"), rows)  # the same episodes would count twice
    assert main(["evaluate", str(cell_dir(tmp_path / "a", "crosswalk-v0__yield__seed0")), *evaluate[:2], "--episodes", "3",
                 *evaluate[4:]]) == 2  # overlapping seeds of one cell: refused too
    assert main(["evaluate", str(cell_dir(tmp_path / "a", "crosswalk-v0__yield__seed0")), *evaluate]) == 0  # the same again
    pd.testing.assert_frame_equal(episodes(tmp_path / "ev"), rows)


def test_a_folder_of_evaluations_is_not_an_experiment(tmp_path, capsys):
    assert compare(tmp_path / "run", "--agents", "yield", "--svo", "45") == 0
    cell = cell_dir(tmp_path / "run", "crosswalk-v0__yield__seed0")
    assert main(["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "2", "--out", str(tmp_path / "ev")]) == 0
    kept = (tmp_path / "ev" / "episodes.csv").read_bytes()
    for extra in ([], ["--resume"]):
        assert compare(tmp_path / "ev", "--agents", "yield", "--svo", "45", *extra) == 2
        assert "holds the results of hcdqn evaluate" in capsys.readouterr().err
    assert (tmp_path / "ev" / "episodes.csv").read_bytes() == kept


# -- what ran ------------------------------------------------------------------------
def test_every_command_records_its_code_command_line_and_resolved_config(tmp_path):
    assert compare(tmp_path, "--agents", "yield", "--svo", "45") == 0
    store = ResultsStore.open(tmp_path, create=False)
    try:
        (row,) = store.invocations().to_dict("records")
    finally:
        store.close()
    assert json.loads(row["command"])[:4] == ["hcdqn", "compare", "--episodes", "2"]
    code = json.loads(row["code"])
    assert code["hcdqn"] and len(code["commit"]) == 40 and code["dirty"] in (True, False)
    resolved = json.loads(row["resolved"])
    assert resolved["env_configs"]["crosswalk-v0"]["road"] and resolved["cells"][0]["content"]["agent"] == "yield"
    text = report([tmp_path])
    assert "command `hcdqn compare --episodes 2" in text and code["commit"][:10] in text


def test_the_store_refuses_a_second_name_for_one_scene(tmp_path):
    assert compare(tmp_path / "run", "--agents", "yield", "--svo", "45") == 0
    cell = cell_dir(tmp_path / "run", "crosswalk-v0__yield__seed0")
    (tmp_path / "plain.toml").write_text('name = "plain"\n')  # the default scene under another name
    out = ["--env", "crosswalk-v0", "--episodes", "2", "--out", str(tmp_path / "run")]
    assert main(["evaluate", str(cell), *out, "--scene", str(tmp_path / "plain.toml")]) == 2
    assert len(episodes(tmp_path / "run")) == 2


def test_a_transaction_that_fails_leaves_the_last_commit(tmp_path):
    assert compare(tmp_path, "--agents", "yield", "--svo", "45") == 0
    store = ResultsStore.open(tmp_path, create=False)
    try:
        with pytest.raises(sqlite3.IntegrityError):
            with store.transaction() as db:
                db.execute("DELETE FROM episodes")
                db.execute("INSERT INTO cells (cell_key) VALUES ('x')")  # NOT NULL columns missing
        assert len(store.episodes()) == 2
    finally:
        store.close()


@pytest.mark.slow
def test_evaluate_reproduces_the_runs_own_evaluation_for_every_agent_kind(tmp_path):
    assert compare(tmp_path / "run", "--agents", "dqn,qlearning,yield", "--svo", "45", "--steps", "300") == 0
    for cell in (tmp_path / "run" / "cells").iterdir():
        assert main(["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "2", "--out", str(tmp_path / "ev")]) == 0
    run, again = (episodes(tmp_path / f).drop(columns="eval_id") for f in ("run", "ev"))
    pd.testing.assert_frame_equal(run, again)  # a Q-table's ties, too, are broken the same way each time


@pytest.mark.slow
def test_a_rule_runs_once_whatever_the_seeds(tmp_path):
    assert compare(tmp_path, "--agents", "yield,dqn", "--svo", "45", "--seeds", "0,1", "--steps", "200") == 0
    summary = pd.read_csv(tmp_path / "summary.csv").set_index("agent")["n"].to_dict()
    assert summary == {"dqn": 4, "yield": 2}


def test_angles_that_differ_past_ten_decimals_stay_apart(tmp_path):
    assert compare(tmp_path, "--agents", "yield", "--svo", "45,45.00000000001") == 0
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert list(summary["n"]) == [2, 2] and summary["svo_deg"].nunique() == 2
    assert "| yield | 45 | 2 |" in report([tmp_path]) and "| yield | 45.00000000001 | 2 |" in report([tmp_path])


def test_an_edited_scene_file_is_another_experiment(tmp_path, capsys):
    scene = tmp_path / "mine.toml"
    scene.write_text("[pedestrians]\ncount = [2, 2]\n")
    args = ["--agents", "yield", "--svo", "45", "--eval-scenes", str(scene)]
    assert compare(tmp_path / "out", *args) == 0
    kept = (tmp_path / "out" / "episodes.csv").read_bytes()
    scene.write_text("[pedestrians]\ncount = [8, 8]\n")
    for extra in ([], ["--resume"]):
        assert compare(tmp_path / "out", *args, *extra) == 2
        assert "holds another experiment (it differs at 'cells[0].evaluations" in capsys.readouterr().err
    assert (tmp_path / "out" / "episodes.csv").read_bytes() == kept


@pytest.mark.parametrize("damage, message", [
    ("DELETE FROM meta WHERE key = 'kind'", "damaged (its meta table lacks"),
    ("UPDATE meta SET value = '{bad' WHERE key = 'experiment'", "damaged (its experiment is not JSON)"),
    ("UPDATE episodes SET agent = NULL", "damaged (a agent that is not text)"),
    ("UPDATE episodes SET svo_deg = 'x'", "damaged (a svo_deg that is not a number)"),
    ("DROP TABLE meta", "not an hcdqn results database"),
])  # fmt: skip
def test_a_damaged_store_gets_one_line_from_every_command(tmp_path, capsys, damage, message):
    assert compare(tmp_path, "--agents", "yield", "--svo", "45") == 0
    db = sqlite3.connect(tmp_path / "results.sqlite")
    db.execute(damage)
    db.commit()
    db.close()
    for command in (["report", str(tmp_path)], ["compare", "--agents", "yield", "--svo", "45", "--episodes", "2", "--out", str(tmp_path)]):
        code = main(command)
        err = capsys.readouterr().err
        if code == 0:  # a run that does not read the damaged part (the rows) may go on
            assert "agent" in message or "svo_deg" in message, command
            continue
        assert code == 2 and message in err and err.count("\n") == 1, err


def test_a_foreign_database_or_a_folder_in_its_place_is_refused(tmp_path, capsys):
    db = sqlite3.connect(tmp_path / "results.sqlite")
    db.execute("CREATE TABLE foo (x)")
    db.commit()
    db.close()
    assert compare(tmp_path, "--agents", "yield", "--svo", "45") == 2
    assert "not an hcdqn results database" in capsys.readouterr().err
    (tmp_path / "results.sqlite").unlink()
    (tmp_path / "results.sqlite").mkdir()
    (tmp_path / "episodes.csv").write_text("x\n")
    assert compare(tmp_path, "--agents", "yield", "--svo", "45") == 2
    assert "results.sqlite: is a folder" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    assert "results.sqlite: is a folder" in capsys.readouterr().err


def test_plots_read_scene_names_as_text(tmp_path):
    for name in ("NA", "007"):
        (tmp_path / f"{name}.toml").write_text("[pedestrians]\ncount = [1, 1]\n" if name == "NA" else "[pedestrians]\ncount = [2, 2]\n")
    scenes = f"{tmp_path / 'NA.toml'},{tmp_path / '007.toml'}"
    assert compare(tmp_path / "out", "--agents", "yield", "--svo", "45", "--eval-scenes", scenes) == 0
    assert main(["plot", str(tmp_path / "out")]) == 0
    from hcdqn.plots import _read, SUMMARY_NUMBERS, SUMMARY_TEXT

    summary = _read(tmp_path / "out" / "summary.csv", SUMMARY_TEXT, numbers=SUMMARY_NUMBERS)
    assert sorted(summary["scene"]) == ["007", "NA"] and (tmp_path / "out" / "plots" / "scenes.png").is_file()


def test_report_by_scene_keeps_every_folders_rows_apart(tmp_path, capsys):
    assert compare(tmp_path / "X", "--agents", "yield", "--svo", "45") == 0
    assert compare(tmp_path / "Y", "--agents", "yield", "--svo", "45", "--episodes", "3", "--scene", "crowd",
                   "--eval-scenes", "default,crowd") == 0  # fmt: skip
    text = report([tmp_path / "X", tmp_path / "Y"], by_scene=True)
    assert "| scene | yield @ 45 (X) | yield @ 45 (Y) |" in text
    assert main(["report", str(tmp_path / "X"), str(tmp_path / "X") + "/"]) == 2
    assert "is given twice" in capsys.readouterr().err


def test_report_by_scene_puts_folders_of_other_scenes_in_one_column_with_red_light_runs(tmp_path):
    assert compare(tmp_path / "X", "--agents", "constant", "--svo", "45") == 0
    assert compare(tmp_path / "Y", "--agents", "constant", "--svo", "45", "--episodes", "4", "--eval-scenes", "signalised") == 0
    text = report([tmp_path / "X", tmp_path / "Y"], by_scene=True)
    assert "| scene | constant @ 45 |" in text
    (signalised,) = [line for line in text.splitlines() if line.startswith("| signalised |")]
    (default,) = [line for line in text.splitlines() if line.startswith("| default |")]
    assert "ran a red light" in signalised and "ran a red light" not in default


def test_validation_and_evaluation_episodes_of_one_cell_are_never_pooled(tmp_path, capsys):
    spec = tmp_path / "val.toml"
    spec.write_text('envs = ["crosswalk-v0"]\nagents = ["yield"]\nsvo = [45]\neval_episodes = 2\nepisode_seeds = "validation"\n')
    assert main(["run", str(spec), "--out", str(tmp_path), *QUIET]) == 0
    cell = cell_dir(tmp_path, "crosswalk-v0__yield__seed0")
    assert main(["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "2", "--out", str(tmp_path)]) == 2
    assert "seeds from 3,000,000" in capsys.readouterr().err and len(episodes(tmp_path)) == 2


def test_a_training_scene_does_not_silently_label_another_envs_rows(tmp_path, capsys):
    assert compare(tmp_path / "run", "--env", "sumo-intersection-v0", "--agents", "yield", "--svo", "45", "--scene", "route_left") == 0
    cell = cell_dir(tmp_path / "run", "sumo-intersection-v0__yield__seed0")
    assert main(["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "2", "--out", str(tmp_path / "ev")]) == 2
    assert "--scene is needed to evaluate a cell trained in scene 'route_left'" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="need eval_scenes"):
        ExperimentSpec(envs=["crosswalk-v0"], eval_envs=["crosswalk-v0", "sumo-crosswalk-v0"], agents=["yield"], train_scene="crowd")


# -- faults at the edges ------------------------------------------------------------------
@pytest.mark.parametrize("limit_kb", [40, 400])
@pytest.mark.slow
def test_a_file_size_limit_leaves_whole_csvs_and_no_temporary_files(tmp_path, limit_kb):
    import resource
    import subprocess
    import sys

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_kb * 1024, limit_kb * 1024))

    out = tmp_path / "out"
    args = ["compare", "--agents", "dqn,yield", "--svo", "45", "--steps", "600", "--episodes", "3", "--out", str(out), *QUIET]
    done = subprocess.run([sys.executable, "-m", "hcdqn.cli", *args], capture_output=True, text=True, timeout=600, preexec_fn=limit)
    assert done.returncode in (0, 1) and "Traceback" not in done.stderr and done.stderr.count("\n") <= 1, done.stderr
    assert not list(tmp_path.rglob("*.tmp")) and ".tmp" not in done.stderr
    for name in ("episodes.csv", "summary.csv", "cells.csv"):
        if (out / name).is_file():
            frame = pd.read_csv(out / name)
            assert not frame[[c for c in ("run_id", "env_id", "agent") if c in frame]].isna().any().any()
    assert main(["compare", *args[1:], "--resume"]) == 0  # then, without the limit, the run completes
    assert len(episodes(out)) == 6


def test_a_deterministic_failure_is_not_retried_forever(tmp_path, monkeypatch):
    from hcdqn.engines import run_experiment

    calls = []

    def failing(cell, *args, **kwargs):
        calls.append(cell.agent)
        raise RuntimeError("the same error every time")

    monkeypatch.setattr("hcdqn.engines.run_cell", failing)
    run_experiment(ExperimentSpec(agents=["yield"], svo=[45.0], eval_episodes=1), tmp_path, retries=100_000, show_progress=False)
    assert calls == ["yield", "yield"]
    assert "the same error every time" in pd.read_csv(tmp_path / "failed.csv")["error"].iloc[0]


def test_a_figure_that_fails_after_a_committed_run_is_a_warning(tmp_path, monkeypatch, capsys):
    def broken(out):
        raise ValueError("no figure")

    monkeypatch.setattr("hcdqn.plots.plot_results", broken)
    assert main(["compare", "--agents", "yield", "--svo", "45", "--episodes", "2", "--out", str(tmp_path), "--no-progress"]) == 0
    assert "hcdqn: warning: plots not written (ValueError: no figure)" in capsys.readouterr().err
    assert len(episodes(tmp_path)) == 2


def test_a_failed_write_names_the_file_not_its_temporary_file(tmp_path, monkeypatch):
    import os

    from hcdqn.results import atomic_write_text

    def no_rename(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", no_rename)
    with pytest.raises(OSError) as err:
        atomic_write_text(tmp_path / "summary.csv", "x")
    assert err.value.filename == str(tmp_path / "summary.csv") and ".tmp" not in str(err.value)
    assert not list(tmp_path.iterdir())


def as_written_by_schema(folder, schema: str, *statements: str) -> None:
    """The store in `folder` turned back into one of `schema` by `statements`."""
    db = sqlite3.connect(folder / "results.sqlite")
    for statement in statements:
        db.execute(statement)
    db.execute("UPDATE meta SET value = ? WHERE key = 'schema'", (schema,))
    db.commit()
    db.close()


def test_a_store_of_schema_4_names_its_training_rows_by_the_cells_env_and_resumes_with_them(tmp_path):
    assert compare(tmp_path / "old", "--agents", "qlearning", "--svo", "45", "--steps", "1000") == 0
    before = pd.read_csv(tmp_path / "old" / "training.csv")
    assert len(before) > 1
    assert set(before["env_id"]) == {"crosswalk-v0"}  # each episode names the env it ran in
    as_written_by_schema(tmp_path / "old", "4", "ALTER TABLE training DROP COLUMN env_id")
    store = ResultsStore.open(tmp_path / "old")
    assert store.training().equals(before) and store.meta()["schema"] == "5"  # the cell's one env: the rows' env
    store.close()
    cell = cell_dir(tmp_path / "old", "crosswalk-v0__qlearning__svo45__seed0")
    live = pd.read_csv(cell / "training.csv").drop(columns="env_id")  # a live log from before rows named their env
    live.to_csv(cell / "training.csv", index=False)
    from hcdqn.experiment import CellFolder

    rows = CellFolder(cell).logged_rows(len(before), ("crosswalk-v0", "sumo-crosswalk-v0"))
    assert [row["env_id"] for row in rows] == ["crosswalk-v0+sumo-crosswalk-v0"] * len(before)  # one of them, not a guess
    assert list(rows[0]) == list(before.columns)


def test_a_store_of_schema_1_is_read_with_its_scenario_column_renamed(tmp_path):
    assert compare(tmp_path / "old", "--agents", "yield", "--svo", "45", "--scene", "crowd") == 0
    before = read_episodes(tmp_path / "old")
    as_written_by_schema(tmp_path / "old", "1", "ALTER TABLE episodes RENAME COLUMN scene TO scenario")
    assert "| crosswalk-v0 | crowd | yield | 45 |" in report([tmp_path / "old"])
    assert read_episodes(tmp_path / "old").equals(before)
    cell = cell_dir(tmp_path / "old", "crosswalk-v0__yield__seed0")
    assert main(["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "2", "--scene", "default", "--out", str(tmp_path / "old")]) == 0
    assert set(read_episodes(tmp_path / "old")["scene"]) == {"crowd", "default"}


@pytest.mark.parametrize("schema, added", [("2", ["hidden_steps", "red_light_runs"]), ("3", ["red_light_runs"])])
def test_a_store_of_an_older_schema_gains_the_episode_columns_added_since_its_rows_without_the_values(schema, added, tmp_path):
    assert compare(tmp_path / "old", "--agents", "yield", "--svo", "45") == 0
    before = read_episodes(tmp_path / "old")
    as_written_by_schema(tmp_path / "old", schema, *(f"ALTER TABLE episodes DROP COLUMN {column}" for column in added))
    migrated = read_episodes(tmp_path / "old")
    assert migrated[added].isna().all().all()  # not measured then: empty, not 0
    assert migrated.drop(columns=added).equals(before.drop(columns=added))
    cell = cell_dir(tmp_path / "old", "crosswalk-v0__yield__seed0")
    assert main(["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "2", "--scene", "signalised", "--out", str(tmp_path / "old")]) == 0
    rows = read_episodes(tmp_path / "old")
    assert rows.loc[rows["scene"] == "signalised", added].notna().all().all()
