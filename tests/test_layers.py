"""The house: the core imports no simulator, backends import no agent and not each other,
agents import no backend. Each check imports in a fresh interpreter."""

import json
import subprocess
import sys

import pytest

CORE = ["interface", "task", "svo", "reward", "risk", "metrics", "discretiser", "pedestrian_model", "scenario", "scene_distribution",
        "registration", "path", "errors", "subprocess_env"]
SIMULATORS = ["highway_env", "libsumo", "traci", "torch"]


def loaded_after(modules: list[str]) -> set[str]:
    code = f"import importlib, json, sys\nfor m in {modules!r}: importlib.import_module(m)\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return set(json.loads(out))


def test_the_core_imports_no_simulator_and_nothing_above_it():
    loaded = loaded_after([f"hcdqn.{m}" for m in CORE])
    assert not [m for m in loaded if m.split(".")[0] in SIMULATORS]
    assert not [m for m in loaded if m.startswith(("hcdqn.backends", "hcdqn.agents", "hcdqn.experiment", "hcdqn.cli"))]


@pytest.mark.parametrize("backend, other", [("highway_crosswalk", "sumo_env"), ("sumo_env", "highway_crosswalk")])
def test_a_backend_imports_the_core_only(backend, other):
    loaded = loaded_after([f"hcdqn.backends.{backend}"])
    assert f"hcdqn.backends.{other}" not in loaded
    assert not [m for m in loaded if m.startswith(("hcdqn.agents", "hcdqn.experiment", "hcdqn.engines", "hcdqn.cli"))]


def test_agents_import_no_backend():
    agents = ["hcdqn.agents.dqn", "hcdqn.agents.dqn_svo", "hcdqn.agents.pqn", "hcdqn.agents.qlearning", "hcdqn.agents.rules", "hcdqn.agents.training",
              "hcdqn.agents.inference"]
    loaded = loaded_after(agents)
    assert not [m for m in loaded if m.startswith(("hcdqn.backends", "hcdqn.experiment")) or m.split(".")[0] in ("highway_env", "libsumo", "traci")]
