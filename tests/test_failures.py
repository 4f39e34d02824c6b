"""benchmarks/failures.py classes a policy's failed episodes; bench_time_to_policy.py --save writes
hcdqn's best network as TorchScript that it and ``hcdqn benchmark`` play."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import hcdqn  # noqa: F401
from hcdqn.interface import Snapshot
from tests.helpers import ego

BENCHMARKS = Path(__file__).parent.parent / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
from failures import failure  # noqa: E402


def run(script: str, *args, cwd=None, env=None):
    return subprocess.run([sys.executable, str(BENCHMARKS / script), *args], capture_output=True, text=True, timeout=600,
                          cwd=cwd, env=env)  # fmt: skip


def ended(s: float, speed: float) -> Snapshot:
    return Snapshot(40.0, ego(s, speed, 0.0), [], [(118.0, 122.0)], 200.0)


OK = {"success": 0, "collision": 0, "red_light_runs": 0}


@pytest.mark.parametrize("metrics, truncated, s, speed, seen, expected", [
    ({**OK, "success": 1}, False, 200.0, 10.0, 0, None),
    ({**OK, "collision": 1, "red_light_runs": 1}, False, 119.0, 5.0, 1, "collision"),
    ({**OK, "red_light_runs": 1}, False, 200.0, 10.0, 0, "ran a red light"),
    (OK, True, 110.0, 0.0, 2, "timed out before the crosswalk, standing"),
    (OK, True, 120.0, 0.0, 1, "timed out on the crosswalk, standing"),
    (OK, True, 124.0, 0.0, 1, "timed out on the crosswalk, standing"),  # its rear (4.5 m behind) still on it
    (OK, True, 190.0, 0.0, 0, "timed out after the crosswalk, standing, no pedestrian in view"),
    (OK, True, 190.0, 2.0, 1, "timed out after the crosswalk"),
])  # fmt: skip
def test_a_failed_episode_is_classed_by_how_it_ended(metrics, truncated, s, speed, seen, expected):
    assert failure(metrics, truncated, ended(s, speed), seen) == expected


@pytest.mark.parametrize("s, expected", [
    (90.0, "before crosswalk 1 of 2"), (98.0, "on crosswalk 1 of 2"),  # its rear (4.5 m behind the bumper) still on the entry
    (102.1, "before crosswalk 2 of 2"), (104.0, "on crosswalk 2 of 2"), (115.0, "after the last crosswalk"),
])  # fmt: skip
def test_on_a_route_of_two_crosswalks_a_time_out_names_the_one_not_cleared(s, expected):
    snapshot = ended(s, 0.0)
    snapshot.crosswalks = [(92.5, 96.5), (103.5, 107.5)]  # an intersection route's entry and exit
    assert failure(OK, True, snapshot, 1) == f"timed out {expected}, standing"


def test_a_policy_that_never_starts_times_out_before_the_crosswalk(tmp_path):
    (tmp_path / "brake.py").write_text("def act(obs):\n    return 0  # -6 m/s^2, always\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    done = run("failures.py", "brake:act", "rule:yield", "--episodes", "3", "--show", "2", env=env)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "brake:act crosswalk-v0 default: 3 of 3 episodes failed"
    assert lines[1].split(" (")[0].split(maxsplit=1) == ["3", "timed out before the crosswalk, standing"]
    assert lines[1].endswith("(seeds 3000000, 3000001, ...)")
    assert lines[2] == "rule:yield crosswalk-v0 default: 0 of 3 episodes failed"
    for args, message in ((["--episodes", "0"], "--episodes = 0 is invalid"), (["--env", "x"], "--env 'x' is invalid"),
                          (["--scene", "nope"], "scene 'nope' not found"), (["--scene", "edge:nope"], "--scene 'edge:nope' is invalid"),
                          (["rule:nope"], "rule:nope")):  # fmt: skip
        bad = run("failures.py", "rule:yield", *args)
        assert bad.returncode != 0 and message in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
        assert bad.stdout == ""  # refused before any policy plays


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
def test_bench_time_to_policy_saves_the_best_network_as_torchscript(tmp_path):
    done = run("bench_time_to_policy.py", "--hcdqn-only", "--seeds", "0", "--budget", "600", "--check-every", "300",
               "--episodes", "2", "--validation-episodes", "2", "--save", str(tmp_path))  # fmt: skip
    assert done.returncode == 0, done.stderr
    path = tmp_path / "crosswalk-v0__hcdqn_pqn__seed0.pt"
    assert f"best network saved: {path}" in done.stdout
    net = torch.jit.load(str(path))
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 9 + 9 * 4)).astype(np.float32)  # layout 3, K = 4
    assert net(torch.as_tensor(obs)).shape == (5, 6) and net(torch.as_tensor(obs[:1])).shape == (1, 6)  # any batch
    played = run("failures.py", str(path), "--episodes", "2")
    assert played.returncode == 0 and played.stdout.startswith(f"{path} crosswalk-v0 default: "), played.stderr
