"""Agent kinds: the experiment code asks a kind what it needs, so a new agent is one registered class."""

import numpy as np
import pandas as pd
import pytest

from hcdqn.agents.rules import RulePolicy
from hcdqn.engines import run_experiment
from hcdqn.errors import ConfigError
from hcdqn.experiment import AGENT_KINDS, ExperimentSpec, agent_kind, evaluate_run, register
from hcdqn.experiment.kinds import RuleKind
from helpers import cell_dir


class BrakeHard(RulePolicy):
    def decide(self, obs: np.ndarray) -> int:
        return int(np.argmin(self.accels))


@pytest.fixture
def brake():
    kind = register(RuleKind("brake", BrakeHard))
    yield kind
    del AGENT_KINDS["brake"]


def test_a_new_agent_is_one_registered_class(brake, tmp_path):
    spec = ExperimentSpec(agents=["brake", "yield"], svo=[0.0, 45.0], seeds=[0, 1], eval_episodes=2)
    assert [c.run_id.rsplit("__", 1)[0] for c in spec.expand()] == ["crosswalk-v0__brake__seed0", "crosswalk-v0__yield__seed0"]
    run_experiment(spec, tmp_path / "run", show_progress=False)
    rows = pd.read_csv(tmp_path / "run" / "episodes.csv")
    braking = rows[rows["agent"] == "brake"]
    assert braking.groupby("svo_deg").size().to_dict() == {0.0: 2, 45.0: 2}  # one run, a row per angle
    assert (braking["success"] == 0).all() and (braking["collision"] == 0).all()  # it stops and stays stopped
    evaluated = evaluate_run(cell_dir(tmp_path / "run", "crosswalk-v0__brake__seed0"), "sumo-crosswalk-v0", 1, tmp_path / "on_sumo")
    assert set(evaluated["agent"]) == {"brake<-crosswalk-v0"}
    with pytest.raises(ConfigError, match="agent = 'coast' is invalid; allowed: one of dqn, dqn-svo, pqn, qlearning, constant, ttc, yield, autoware, native, sb3-ppo, sb3-dqn, sb3-qrdqn, brake"):
        ExperimentSpec(agents=["coast"])


def test_a_kind_declares_the_backends_it_runs_on():
    assert agent_kind("native").backends == ("sumo",)
    with pytest.raises(ConfigError, match="agent = 'native' is invalid on crosswalk-v0; allowed: sumo-crosswalk-v0, sumo-intersection-v0 only"):
        ExperimentSpec(envs=["sumo-crosswalk-v0"], eval_envs=["sumo-crosswalk-v0", "crosswalk-v0"], agents=["native"])


def test_register_refuses_a_name_that_would_not_name_a_folder_or_is_taken():
    with pytest.raises(ConfigError, match="agent name '../evil' is invalid"):
        register(RuleKind("../evil", BrakeHard))
    with pytest.raises(ConfigError, match="agent = 'yield' is registered already"):
        register(RuleKind("yield", BrakeHard))
    assert "../evil" not in AGENT_KINDS and AGENT_KINDS["yield"].rule is not BrakeHard
