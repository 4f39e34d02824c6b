"""The pedestrian signal (hcdqn.traffic_signal): its cycle, what pedestrians and the rules do with
it on both crosswalk backends, SUMO's traffic light, the observation and the metric."""

import gymnasium as gym
import numpy as np
import pytest

import hcdqn  # noqa: F401
from hcdqn.agents.rules import RULES
from hcdqn.errors import ConfigError
from hcdqn.interface import CROSSING, ObservationLayout
from hcdqn.scenario import resolve_config
from hcdqn.scene_distribution import SceneDistribution, draw_episode
from hcdqn.traffic_signal import (
    GREEN,
    RED,
    YELLOW,
    YELLOW_STOP_DECEL_MPS2,
    PedestrianSignal,
    SignalPhase,
    ran_red_light,
    stop_line,
    stopping_decel,
    sumo_state,
)
from tests.helpers import snapshot

SIGNAL = resolve_config({"signal": {"enabled": True}})
CYCLE_S = 39.5  # the default cycle: 20 green, 3.5 yellow, 1 all-red, 7 WALK, 8 clearance
BOTH = ["crosswalk-v0", "sumo-crosswalk-v0"]
HOLD = 3  # 0 m/s^2 in the default actions


def started_at(start_s: float, **config) -> dict:
    """A signalised scene whose cycle starts `start_s` in (on the 0.2 s policy step)."""
    share = start_s / CYCLE_S
    return {"duration_s": 60.0, "signal": {"enabled": True, "start_share": [share, share]}, **config}


def test_the_cycle_and_the_time_to_each_change():
    signal = PedestrianSignal(SIGNAL)
    assert signal.cycle_s == CYCLE_S
    times = np.arange(0.0, 2 * CYCLE_S, 0.1).round(9)
    states = [signal.at(t) for t in times]
    lights = np.array([s.car for s in states])
    walk = np.array([s.walk for s in states])
    for light, seconds in ((GREEN, 20.0), (YELLOW, 3.5), (RED, 16.0)):
        assert (lights == light).sum() * 0.1 == pytest.approx(2 * seconds)
    assert walk.sum() * 0.1 == pytest.approx(2 * 7.0) and not (walk & (lights != RED)).any()
    assert [s.to_change_s for s in states[:3]] == pytest.approx([20.0, 19.9, 19.8])
    assert signal.at(23.4).to_change_s == pytest.approx(0.1) and signal.at(23.5).to_change_s == pytest.approx(16.0)
    later = PedestrianSignal(SIGNAL, 23.5)  # started at the red
    assert later.at(0.0) == signal.at(23.5) and later.at(CYCLE_S + 1.0) == signal.at(24.5)


def test_a_scene_without_a_signal_draws_nothing_for_it():
    rng, same = np.random.default_rng(7), np.random.default_rng(7)
    assert PedestrianSignal.drawn(resolve_config(), rng) is None
    assert rng.random() == same.random()
    drawn = [draw_episode(SceneDistribution(SIGNAL), np.random.default_rng(s), None).signal.start_s for s in range(50)]
    assert 0.0 <= min(drawn) < 5.0 and CYCLE_S - 5.0 < max(drawn) < CYCLE_S  # over the whole cycle
    assert all(abs(s / 0.2 - round(s / 0.2)) < 1e-6 for s in drawn)  # on the policy step


def test_the_observation_holds_the_light_ahead():
    layout = ObservationLayout(SIGNAL)
    assert layout.size == 45 and layout.names()[5:9] == ["signal_green", "signal_yellow", "signal_red", "signal_change"]
    snap = snapshot(s=100.0)
    snap.crosswalks = [(118.0, 122.0)]
    snap.signal = PedestrianSignal(SIGNAL).at(21.0)  # yellow, 2.5 s left
    obs = layout.encode(snap)
    assert list(obs[5:9]) == pytest.approx([0.0, 1.0, 0.0, 0.25])
    scene = layout.decode(obs)
    assert scene.signal == YELLOW and scene.signal_change_s == pytest.approx(2.5)
    snap.ego.s = 118.5  # over its stop line: the light no longer governs the car
    assert list(layout.encode(snap)[5:9]) == [0.0] * 4
    snap.signal = None
    assert list(layout.encode(snap)[5:9]) == [0.0] * 4 and layout.decode(layout.encode(snap)).signal is None


def test_sumo_states_of_a_phase():
    assert sumo_state(SignalPhase(1.0, GREEN, False), (0, 1), (2,)) == "GGr"
    assert sumo_state(SignalPhase(1.0, RED, True), (1, 2), (0,)) == "Grr"


@pytest.mark.parametrize("env_id", BOTH)
def test_pedestrians_wait_for_walk_and_red_light_crossers_do_not(env_id):
    # the car stands far away: an unsignalised crossing's pedestrians would both go at once; WALK starts at 24.5 s
    peds = [{"id": "waits", "arrival_s": 1.0, "critical_gap_s": 2.0}, {"id": "goes", "arrival_s": 1.0, "critical_gap_s": 2.0,
            "red_light_crosser": True, "crossing_s": 121.0}]  # fmt: skip
    env = gym.make(env_id, config=started_at(0.0))
    try:
        env.reset(seed=0, options={"pedestrians": peds, "ego_speed": 0.0})
        stepped_off, on_crossing = {}, {}
        for _ in range(150):  # 30 s
            env.step(HOLD)
            snap = env.unwrapped.last_snapshot
            for p in snap.pedestrians:
                if p.state == CROSSING:
                    stepped_off.setdefault(p.id, snap.time_s)
            if env_id.startswith("sumo"):
                for pid in env.unwrapped.sim.person.getIDList():
                    if env.unwrapped.sim.person.getRoadID(pid).startswith(":C_c"):
                        on_crossing.setdefault(pid, (snap.time_s, snap.signal.walk))
    finally:
        env.close()
    assert stepped_off["goes"] < 2.0  # on red, judging the gap to a standing car
    walk_in = 2.0 if env_id.startswith("sumo") else 0.0  # SUMO's walk to the crossing, about 1.5 s
    assert 24.5 - walk_in <= stepped_off["waits"] <= 24.5 + 0.2
    if on_crossing:  # SUMO: the traffic light holds the compliant one, and lets the crosser pass on red
        assert on_crossing["waits"][1] and not on_crossing["goes"][1]


@pytest.mark.parametrize("env_id", BOTH)
def test_constant_speed_runs_the_red_and_yield_stops_for_it(env_id):
    config = started_at(23.6, pedestrians={"count": [0, 0]})  # red from 0 s to 15.9 s; the car reaches the line at about 10 s
    results = {}
    for rule in ("constant", "yield"):
        env = gym.make(env_id, config=config)
        try:
            obs, _ = env.reset(seed=0, options={"ego_speed": 10.0})
            policy, done, rewards = RULES[rule](env.unwrapped.scene), False, []
            while not done:
                obs, _, terminated, truncated, info = env.step(policy.act(obs))
                rewards.append(info["r_ego"])
                done = terminated or truncated
        finally:
            env.close()
        results[rule] = info["metrics"], rewards
    ran, ran_rewards = results["constant"]
    assert ran["red_light_runs"] == 1 and ran["success"] == 0 and ran["collision"] == 0
    assert min(ran_rewards) < -4.9  # reward.red_light_penalty = 5 in r_ego, once
    stopped, _ = results["yield"]
    assert stopped["red_light_runs"] == 0 and stopped["success"] == 1
    assert stopped["episode_length_s"] > 16.0  # it waited for the green


@pytest.mark.parametrize("env_id", BOTH)
def test_a_red_light_run_ends_the_episode_where_the_scene_says_so(env_id):
    goes_on = started_at(23.6, pedestrians={"count": [0, 0]})  # red from 0 s to 15.9 s; the car reaches the line at about 10 s
    ends = started_at(23.6, pedestrians={"count": [0, 0]})
    ends["signal"]["end_on_red_light_run"] = True
    outcomes = {}
    for name, config in (("goes on", goes_on), ("ends", ends)):
        env = gym.make(env_id, config=config)
        try:
            env.reset(seed=0, options={"ego_speed": 10.0})
            done, steps = False, 0
            while not done:
                _, _, terminated, truncated, info = env.step(HOLD)
                done, steps = terminated or truncated, steps + 1
        finally:
            env.close()
        outcomes[name] = terminated, info["metrics"], info["s"], env.unwrapped.task.previous
    terminated, metrics, s, last = outcomes["ends"]
    assert terminated and metrics["red_light_runs"] == 1 and metrics["success"] == 0 and metrics["collision"] == 0
    assert 0.0 < s - stop_line(last) <= 10.0 * 0.2 + 1e-6  # ended in the policy step that crossed the line on red
    terminated, metrics, s, last = outcomes["goes on"]
    assert terminated and metrics["red_light_runs"] == 1 and s >= last.route_length  # it drove on to its route's end


def test_sumos_traffic_light_shows_the_cycle_at_every_step():
    env = gym.make("sumo-crosswalk-v0", config=started_at(19.8, pedestrians={"count": [0, 0]}))
    try:
        env.reset(seed=0)
        sim = env.unwrapped.sim
        for step in range(int(2 * CYCLE_S / 0.1)):  # SUMO steps, over two cycles
            state = env.unwrapped.signal.at(round(step * 0.1, 9))
            assert sim.trafficlight.getRedYellowGreenState("C") == sumo_state(SignalPhase(0.0, state.car, state.walk), (0, 1), (2,)), step
            sim.simulationStep()
    finally:
        env.close()


def test_oncoming_cars_stop_for_the_red_on_crosswalk_v0():
    env = gym.make("crosswalk-v0", config=started_at(21.0, pedestrians={"count": [0, 0]}, traffic={"oncoming_vehicles": 4}))
    env.reset(seed=1, options={"ego_speed": 0.0})
    road, passed_on_red, stopped = env.unwrapped.road, 0, 0
    line = road.oncoming_stop_line
    fronts = {id(v): v.position[0] - v.LENGTH / 2 for v in road.oncoming_vehicles()}
    for _ in range(100):
        env.step(HOLD)
        light = road.signal_state().car
        for v in road.oncoming_vehicles():
            front = v.position[0] - v.LENGTH / 2
            before = fronts.get(id(v), front)
            passed_on_red += light == RED and before > line >= front and before - line > 1.0
            stopped += light == RED and 0.0 < front - line < 10.0 and abs(v.speed) < 0.5  # IDM keeps its distance wanted
            fronts[id(v)] = front
    env.close()
    assert passed_on_red == 0 and stopped > 0


def test_oncoming_cars_stop_on_yellow_where_they_can_at_3_mps2():
    stopped_for, passed = 0, 0
    for seed in range(4):  # seeds 2 and 3 hold a car that can stop but would reach the line within the yellow
        env = gym.make("crosswalk-v0", config=started_at(20.0, pedestrians={"count": [0, 0]}, traffic={"oncoming_vehicles": 8}))
        env.reset(seed=seed, options={"ego_speed": 0.0})  # the yellow begins now, for 3.5 s
        road = env.unwrapped.road
        line = road.oncoming_stop_line
        ahead = [v for v in road.oncoming_vehicles() if v.position[0] - v.LENGTH / 2 > line]  # not yet over their stop line
        can_stop = {id(v): stopping_decel(v.position[0] - v.LENGTH / 2 - line, v.speed) <= YELLOW_STOP_DECEL_MPS2 for v in ahead}
        for _ in range(5 * 19):  # to the end of the red
            env.step(HOLD)
            for v in road.oncoming_vehicles():
                if id(v) in can_stop and v.position[0] - v.LENGTH / 2 < line:
                    assert not can_stop.pop(id(v)), "a car that could stop at 3 m/s^2 drove over its stop line on yellow or red"
                    passed += 1
        stopped_for += sum(can_stop.values())
        env.close()
    assert stopped_for > 0 and passed > 0  # both cases occurred: some stopped, some too close went on


@pytest.mark.parametrize(
    "config, env_id, message",
    [
        ({"signal": {"enabled": True}, "observation": {"layout": 2}}, "crosswalk-v0",
         "signal.enabled = true is invalid with observation.layout = 2; allowed: observation.layout = 3"),
        ({"signal": {"enabled": True}}, "sumo-intersection-v0", "signal.enabled = true is invalid on intersection.net.xml; allowed: false"),
        ({"signal": {"enabled": True, "yellow_s": 3.55}}, "sumo-crosswalk-v0", r"signal.yellow_s = 3.55 is invalid for SUMO envs; allowed: a multiple"),
        ({"signal": {"enabled": True}, "pedestrians": {"jaywalker_fraction": 0.2}}, "sumo-crosswalk-v0",
         "signal.enabled = true is invalid with crosswalk.position_m = 120 and pedestrians.jaywalker_fraction = 0.2"),
        ({"signal": {"walk_s": 0.5}}, "crosswalk-v0", r"signal.walk_s = 0.5 is invalid; allowed: a number in \[1, 600\]"),
        ({"signal": {"yellow_s": 1.0}}, "crosswalk-v0", r"signal.yellow_s = 1.0 is invalid; allowed: a number in \[3, 20\]"),
        ({"signal": {"enabled": True, "green_s": {"uniform": [10.0, 20.0]}}}, "sumo-crosswalk-v0",
         r"signal.green_s = \{'uniform': \[10.0, 20.0\]\} is invalid for SUMO envs; allowed: a value or \{choice = \[...\]\}"),
        ({"signal": {"enabled": True, "green_s": {"choice": [10.0, 20.05]}}}, "sumo-crosswalk-v0", "signal.green_s = 20.05 is invalid for SUMO envs; allowed: a multiple of sumo.step_length_s"),
        ({"pedestrians": {"red_light_fraction": 0.2}}, "crosswalk-v0",
         "pedestrians.red_light_fraction = 0.2 is invalid without a signal; allowed: 0, or signal.enabled = true"),
    ],
)  # fmt: skip
def test_a_bad_signal_is_refused_in_one_line(config, env_id, message):
    with pytest.raises(ConfigError, match=message) as err:
        gym.make(env_id, config=config)
    assert "\n" not in str(err.value)


def test_a_red_light_run_is_the_bumper_going_beyond_the_line_on_red():
    def at(s: float, light: str):
        snap = snapshot(s=s)
        snap.crosswalks, snap.signal = [(118.0, 122.0)], PedestrianSignal(SIGNAL).at({GREEN: 0.0, YELLOW: 21.0, RED: 30.0}[light])
        return snap

    assert ran_red_light(at(116.0, RED), at(118.5, RED))
    assert not ran_red_light(at(116.0, RED), at(118.0, RED))  # stopped on the line
    assert ran_red_light(at(118.0, RED), at(118.2, RED))  # and then beyond it
    assert not ran_red_light(at(116.0, YELLOW), at(118.5, RED))  # the step began on yellow
    assert not ran_red_light(at(118.5, RED), at(120.0, RED))  # already beyond


def test_jaywalkers_ignore_the_signal_on_crosswalk_v0():
    env = gym.make("crosswalk-v0", config=started_at(0.0))  # WALK from 24.5 s
    jaywalker = {"id": "j", "arrival_s": 1.0, "critical_gap_s": 2.0, "jaywalker": True, "crossing_s": 100.0}
    env.reset(seed=0, options={"pedestrians": [jaywalker], "ego_speed": 0.0})
    for _ in range(20):
        env.step(HOLD)
    (ped,) = env.unwrapped.last_snapshot.pedestrians
    env.close()
    assert ped.state == CROSSING  # on red, 20 m from the signalised crosswalk


def test_red_light_runs_counts_the_constant_rules_runs_and_refuses_bad_input_in_one_line():
    """benchmarks/red_light_runs.py: the constant rule runs red lights, the yield rule none; a bad
    --envs or --episodes is one line naming the flag."""
    import subprocess
    import sys
    from pathlib import Path

    script = str(Path(__file__).parent.parent / "benchmarks" / "red_light_runs.py")

    def run(*args):
        return subprocess.run([sys.executable, script, *args], capture_output=True, text=True, timeout=300)

    played = run("rule:constant", "rule:yield", "--envs", "crosswalk-v0", "--episodes", "6")
    assert played.returncode == 0, played.stderr
    lines = dict(line.split(": ", 1) for line in played.stdout.splitlines() if line.startswith("rule:"))
    constant = sum(int(lines[f"rule:constant crosswalk-v0 {s}"].split()[0]) for s in ("signalised", "signalised_violators"))
    assert constant >= 1 and lines["rule:yield crosswalk-v0 signalised"].startswith("0 runs in 6 episodes")
    for args, flag in ((["--episodes", "0"], "--episodes = 0 is invalid"), (["--envs", "sumo-intersection-v0"], "--envs: 'sumo-intersection-v0'")):
        bad = run("rule:constant", *args)
        assert bad.returncode != 0 and flag in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_red_light_replay_shows_a_dqn_cells_q_values_and_refuses_other_policies(tmp_path):
    """benchmarks/red_light_replay.py: a DQN cell's Q-values before its red-light runs (or that it
    ran none); a rule, or --runs 0, is one line."""
    import subprocess
    import sys
    from pathlib import Path

    from hcdqn.cli import main

    assert main(["train", "--scene", "signalised", "--steps", "300", "--episodes", "1", "--out", str(tmp_path), "--no-progress", "--no-plots"]) == 0
    cell = str(next((tmp_path / "cells").iterdir()))
    script = str(Path(__file__).parent.parent / "benchmarks" / "red_light_replay.py")

    def run(*args):
        return subprocess.run([sys.executable, script, *args], capture_output=True, text=True, timeout=300)

    shown = run(cell, "--episodes", "4", "--runs", "4", "--steps", "3")
    assert shown.returncode == 0, shown.stderr
    lines = shown.stdout.splitlines()
    assert "Q-values of the accelerations [-6.0, -3.0, -1.0, 0.0, 1.0, 2.0] m/s^2" in lines[0]
    runs = [line for line in lines if line.startswith("episode ")]
    assert runs or lines[-1] == "no red-light run in 4 episodes"
    assert all(line.count("Q [") == 1 for line in lines[1:] if line.startswith("  t "))
    for args, message in ((["rule:yield"], "no run.json"), ([cell, "--runs", "0"], "--runs = 0 is invalid")):
        bad = run(*args)
        assert bad.returncode != 0 and message in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
