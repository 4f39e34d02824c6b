"""Local process pool and Ray engines give the same rows; failures are recorded; resume skips."""

import pandas as pd
import pytest

from hcdqn.engines import run_experiment
from hcdqn.experiment import ExperimentSpec
from helpers import run_name

ray = pytest.importorskip("ray", reason="the ray extra is not installed: pip install 'hcdqn[ray]'")
pytestmark = pytest.mark.slow  # Ray sweeps


@pytest.fixture(scope="module")
def ray_instance():
    ray.init(num_cpus=2, log_to_driver=False, include_dashboard=False)
    yield
    ray.shutdown()


def spec(**changes):
    base = dict(envs=["crosswalk-v0", "sumo-crosswalk-v0"], agents=["dqn", "yield"], svo=[45.0], seeds=[0],
                train_steps=300, eval_episodes=2)  # fmt: skip
    return ExperimentSpec(**{**base, **changes}).validate()


def rows(folder):
    frame = pd.read_csv(folder / "episodes.csv")
    return frame.sort_values(["run_id", "env_id", "episode"]).reset_index(drop=True)


def test_ray_and_local_engines_give_the_same_rows(tmp_path, ray_instance):
    run_experiment(spec(), tmp_path / "local", engine="local", workers=2, show_progress=False)
    run_experiment(spec(), tmp_path / "ray", engine="ray", workers=2, show_progress=False)
    local, on_ray = rows(tmp_path / "local"), rows(tmp_path / "ray")
    assert len(local) == 4 * 2
    pd.testing.assert_frame_equal(local, on_ray)
    assert (tmp_path / "ray" / "summary.csv").stat().st_size > 0


def test_ray_failed_task_is_retried_then_recorded_and_resume_skips_done_cells(tmp_path, ray_instance, monkeypatch):
    monkeypatch.setenv("HCDQN_FAULT_KILL_AGENT", "yield")
    two = spec(envs=["crosswalk-v0"])
    run_experiment(two, tmp_path, engine="ray", workers=2, retries=1, show_progress=False)
    cells = pd.read_csv(tmp_path / "cells.csv")
    assert {run_name(r): s for r, s in zip(cells["run_id"], cells["status"])} == {
        "crosswalk-v0__dqn__svo45__seed0": "done", "crosswalk-v0__yield__seed0": "failed"}
    assert list(map(run_name, pd.read_csv(tmp_path / "failed.csv")["run_id"])) == ["crosswalk-v0__yield__seed0"]
    monkeypatch.delenv("HCDQN_FAULT_KILL_AGENT")
    run_experiment(two, tmp_path, engine="ray", workers=2, resume=True, show_progress=False)
    assert set(pd.read_csv(tmp_path / "cells.csv")["status"]) == {"done"} and not (tmp_path / "failed.csv").exists()
    assert len(rows(tmp_path)) == 4
