"""Parked cars that hide pedestrians (hcdqn.occlusion): the line of sight on both crosswalk
backends, the observation without the hidden, pedestrians who dart out unseen, the metric of
hidden steps, the rules' caution, and checkpoints of the observation layout before it."""

import itertools
import json
from types import SimpleNamespace as Namespace

import gymnasium as gym
import numpy as np
import pytest
from helpers import stored_episodes

import hcdqn  # noqa: F401
from hcdqn.agents.rules import YieldPolicy
from hcdqn.cli import main
from hcdqn.interface import CROSSING, WAITING, ObservationLayout
from hcdqn.occlusion import (
    DRIVER_BACK_M,
    DRIVER_LEFT_M,
    LINE_CLEARANCE_M,
    Box,
    curb_shadows,
    hidden_curb,
    park_cars,
    sees,
)
from hcdqn.scenario import resolve_config

HOLD = 3  # 0 m/s^2 in the default actions
ROW = {
    "parked_cars": [4, 4],
    "sides": "right",
    "row_gap_m": [1.0, 1.0],
    "car_length_m": [4.5, 4.5],
    "spacing_m": [1.0, 1.0],
}
# the row's last car covers s in [112.5, 117] and lat in [-3.65, -1.85]; a pedestrian waits at (120, -2.35)
WAITER = {
    "id": "w",
    "side": 1,
    "arrival_s": 0.0,
    "critical_gap_s": 60.0,
    "crossing_s": 120.0,
    "speed_mps": 1.3,
}


def test_a_line_of_sight_is_blocked_only_by_a_car_it_passes_through():
    box = Box(10.0, 14.0, -3.0, -1.0)
    eye = DRIVER_BACK_M  # a bumper at this s puts the eye at s = 0, lat 0.35
    assert not sees(eye, 20.0, -4.0, [box])  # through it
    assert sees(eye, 20.0, 0.0, [box])  # beside it
    assert sees(eye, 8.0, -2.0, [box])  # ends before it
    assert sees(eye, 30.0, 6.0, [box, Box(40.0, 44.0, -3.0, -1.0)])  # away from both
    assert not sees(eye, 11.0, -2.0, [box]) and not sees(eye + 12.0, 12.0, -5.0, [box])  # into it; straight across it
    # the driver's eye: the waiting place at (120, -2.35) behind this car opens up once the bumper passes 105.6 m
    last = Box(112.5, 117.0, -3.65, -1.85)
    opens = opening(DRIVER_LEFT_M, (117.0, -1.85), (120.0, -2.35))
    assert DRIVER_LEFT_M == 0.35 and opens == pytest.approx(105.6)  # (117 - e) 2.7 = (120 - e) 2.2, e = 103.8 the eye's s
    assert not sees(opens - 0.01, 120.0, -2.35, [last]) and sees(opens + 0.01, 120.0, -2.35, [last])


def test_hidden_curb_looks_up_what_the_line_of_sight_decides():
    """The waiting places' shadows, computed once per episode, agree with ``sees`` at every eye position."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        boxes = []
        for _ in range(rng.integers(0, 8)):
            s, lat = rng.uniform(0.0, 120.0), rng.uniform(-8.0, 8.0)
            boxes.append(Box(s, s + rng.uniform(0.5, 6.0), lat, lat + rng.uniform(0.3, 3.0)))
        near = rng.uniform(60.0, 140.0)
        crosswalk, curbs = (near, near + rng.uniform(2.0, 8.0)), (rng.uniform(-7.0, -1.0), rng.uniform(1.5, 9.0))
        if rng.random() < 0.1:
            curbs = (curbs[0], DRIVER_LEFT_M)  # a place straight ahead of the eye
        places = [(s, lat) for lat in curbs for s in (crosswalk[0], sum(crosswalk) / 2, crosswalk[1])]
        for front in rng.uniform(-20.0, 160.0, size=20):
            snapshot = Namespace(ego=Namespace(s=front), occluders=tuple(boxes), curb_lats=curbs)
            expected = sum(not sees(front, s, lat, boxes) for s, lat in places) / len(places)
            assert hidden_curb(snapshot, crosswalk) == expected
    assert curb_shadows.cache_info().hits > 0  # looked up, not recomputed, along an episode

@pytest.mark.parametrize("seed", range(20))
def test_parked_cars_keep_clear_of_every_crossing_line(seed):
    rng = np.random.default_rng(seed)
    config = resolve_config({"occlusion": {"parked_cars": [2, 8], "sides": "both", "spacing_m": [0.0, 2.0]}})
    lines = sorted(rng.uniform(60.0, 118.0, size=3))
    boxes = park_cars(rng, config, 118.0, (-2.35, 5.85), list(lines))
    assert boxes and all(b.s_max <= 118.0 - 1.0 and b.s_min >= 0.0 for b in boxes)
    for b in boxes:
        assert 4.0 <= b.s_max - b.s_min <= 5.0 and b.lat_max - b.lat_min == pytest.approx(1.8)
        assert all(x <= b.s_min - LINE_CLEARANCE_M or x >= b.s_max + LINE_CLEARANCE_M for x in lines)
        assert (b.lat_min, b.lat_max) in (
            (pytest.approx(-3.65), pytest.approx(-1.85)),
            (pytest.approx(5.35), pytest.approx(7.15)),
        )
    for side in (-1.85, 5.35):
        row = sorted(
            (b for b in boxes if b.lat_max == pytest.approx(side) or b.lat_min == pytest.approx(side)),
            key=lambda b: b.s_min,
        )
        assert all(a.s_max <= b.s_min for a, b in itertools.pairwise(row))  # no two overlap
    untouched = np.random.default_rng(seed)
    assert park_cars(untouched, resolve_config({}), 118.0, (-2.35, 5.85), []) == ()
    assert untouched.random() == np.random.default_rng(seed).random()  # no parked cars: nothing drawn


def drive(env, options, action=HOLD):
    """Per step: (front bumper s, the waiter hidden, the waiter observed, hidden_curb, its state, its
    (s, lat)); and the final info."""
    obs, info = env.reset(seed=0, options=options)
    unwrapped = env.unwrapped
    layout = ObservationLayout(unwrapped.config)
    steps, done = [], False
    while not done:
        snap = unwrapped.last_snapshot
        waiter = [p for p in snap.pedestrians if p.id == "w"]
        scene = layout.decode(obs)
        place = (snap.ego.s + waiter[0].lon, waiter[0].lat) if waiter else None
        steps.append(
            (
                snap.ego.s,
                "w" in snap.hidden,
                len(scene.pedestrians) > 0,
                scene.hidden_curb,
                waiter[0].state if waiter else None,
                place,
            )
        )
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return steps, info


def opening(eye_lat: float, corner: tuple[float, float], place: tuple[float, float]) -> float:
    """The front bumper's s at which the line from the eye to `place` clears the parked car's
    road-side downstream `corner`: where the line's lat at the corner's s equals the corner's."""
    (cs, clat), (ps, plat) = corner, place
    a, c = plat - eye_lat, clat - eye_lat
    return (c * ps - a * cs) / (c - a) + DRIVER_BACK_M


@pytest.mark.parametrize("env_id", ["crosswalk-v0", "sumo-crosswalk-v0"])
def test_a_pedestrian_behind_a_parked_car_is_unseen_until_the_line_of_sight_opens(
    env_id,
):
    env = gym.make(
        env_id,
        config={"occlusion": {**ROW, "row_gap_m": [3.0, 3.0], "dart_out": False}},
    )
    try:
        steps, _ = drive(env, {"pedestrians": [WAITER], "ego_speed": 10.0})
        snap = env.unwrapped.last_snapshot
        last_car = max(snap.occluders, key=lambda b: b.s_max)
    finally:
        env.close()
    approach = [step for step in steps if step[4] == WAITING]
    hidden = [s for s, is_hidden, *_ in approach if is_hidden]
    seen = [s for s, is_hidden, *_ in approach if not is_hidden]
    assert hidden and seen and max(hidden) < min(seen)  # hidden, then seen from then on
    place = steps[0][5]
    assert max(hidden) <= opening(DRIVER_LEFT_M, (last_car.s_max, last_car.lat_max), place) < min(seen)
    assert all(observed == (not is_hidden) for _, is_hidden, observed, _, _, _ in approach)  # observed exactly when seen
    assert all(curb > 0 for s, _, _, curb, _, _ in approach if s < 90.0)  # the curb beside the row is hidden far out
    assert approach[-1][3] == 0.0  # and seen once the car is close


def test_a_hidden_pedestrian_darts_out_and_its_hidden_steps_are_counted():
    options = {"pedestrians": [WAITER], "ego_speed": 8.0}
    darts, waits = (gym.make("crosswalk-v0", config={"occlusion": {**ROW, "dart_out": dart}}) for dart in (True, False))
    try:
        steps, info = drive(darts, options)
        waiting, waits_info = drive(waits, options)
    finally:
        darts.close()
        waits.close()
    assert steps[1][4] == CROSSING  # hidden, it cannot see the car: it steps out at once, gap or not
    assert all(state == WAITING for s, _, _, _, state, _ in waiting if s < 115.0)  # it sees the car coming: it waits
    hidden_before_ahead = sum(1 for _, is_hidden, *_ in steps if is_hidden)  # from the reset on; never hidden once out
    assert info["metrics"]["hidden_steps"] == hidden_before_ahead > 0
    assert waits_info["metrics"]["hidden_steps"] == 0  # it crossed behind the car, never ahead of it


def test_the_yield_rule_slows_where_parked_cars_hide_the_curb():
    speeds = {}
    for parked in (ROW, {}):
        env = gym.make(
            "crosswalk-v0",
            config={"occlusion": parked, "pedestrians": {"count": [0, 0]}},
        )
        rule = YieldPolicy(env.unwrapped.config)
        obs, _ = env.reset(seed=0, options={"ego_speed": 12.0})
        while env.unwrapped.last_snapshot.ego.s < 110.0:
            obs, *_ = env.step(rule.act(obs))
        speeds[bool(parked)] = env.unwrapped.last_snapshot.ego.speed
        env.close()
    assert speeds[False] == pytest.approx(12.0) and speeds[True] < 7.0


def test_the_occluded_scene_runs_on_both_crosswalk_envs_and_the_intersection():
    for env_id in ("crosswalk-v0", "sumo-crosswalk-v0", "sumo-intersection-v0"):
        env = gym.make(env_id, scene="occluded")
        try:
            env.reset(seed=1)
            snap = env.unwrapped.last_snapshot
            assert 6 <= len(snap.occluders) <= 12 and len(snap.curb_lats) == 2  # 3-6 cars on each curb
            assert env.observation_space.shape == (9 + 9 * 4,)
        finally:
            env.close()


def trained_cell_of_layout(tmp_path, layout: int):
    """A DQN cell trained (300 steps) with `observation.layout`, and its run.json."""
    (tmp_path / f"layout{layout}.toml").write_text(f"[observation]\nlayout = {layout}\n")
    args = ["compare", "--agents", "dqn", "--svo", "45", "--steps", "300", "--episodes", "1", "--scene",
            str(tmp_path / f"layout{layout}.toml"), "--out", str(tmp_path / "old"), "--no-progress", "--no-plots"]  # fmt: skip
    assert main(args) == 0
    (cell,) = (tmp_path / "old" / "cells").iterdir()
    return cell, json.loads((cell / "run.json").read_text())


def test_a_cell_saved_before_layouts_were_versioned_is_read_as_layout_1(tmp_path):
    cell, info = trained_cell_of_layout(tmp_path, 1)
    for key in (
        "task_config",
        "config",
    ):  # as a run.json of before: no observation.layout
        section = info.get(key, {}).get("observation", {})
        section.pop("layout", None)
        if not section:
            info[key].pop("observation", None)  # the user's keys had no observation section: the default one
    assert "observation" not in info.get("config", {}) and "observation" in info["task_config"]
    (cell / "run.json").write_text(json.dumps(info))
    assert (
        main(
            [
                "evaluate",
                str(cell),
                "--env",
                "crosswalk-v0",
                "--episodes",
                "2",
                "--out",
                str(tmp_path / "e"),
            ]
        )
        == 0
    )
    assert len(stored_episodes(tmp_path / "e")) == 2


def test_scenes_of_before_keep_their_ids():
    """Keys added later (observation.layout, occlusion, perception, groups, signal.end_on_red_light_run),
    at the values that play the scenes of before, stay out of a scene's identity: its id is the one
    hcdqn wrote before them."""
    from hcdqn.experiment.configs import scene_identity
    from hcdqn.scenario import scenario_overrides

    before = {"observation": {"layout": 1}}
    assert scene_identity("crosswalk-v0", "default", before)["scene_id"].startswith("026a6bd23be4264290ea6b2c10f601df")
    assert scene_identity("sumo-crosswalk-v0", "default", before)["scene_id"].startswith("0001db4b83f1101947a59029e8cb8038")
    assert scene_identity("crosswalk-v0", "default", {})["scene_id"] != scene_identity("crosswalk-v0", "default", before)["scene_id"]
    signalised = scenario_overrides("signalised")
    assert scene_identity("crosswalk-v0", "signalised", signalised)["scene_id"].startswith("2ecb41f66f36c3687cf7f745a9b98fe5")
    ends = {**signalised, "signal": {**signalised["signal"], "end_on_red_light_run": True}}
    assert scene_identity("crosswalk-v0", "signalised", ends)["scene_id"] != scene_identity("crosswalk-v0", "signalised", signalised)["scene_id"]


def test_a_cell_of_the_former_default_layout_plays_in_it(tmp_path):
    """A cell trained with the default observation of before layout 3 wrote layout 2 in its task
    config, and no layout in the user's keys: it plays in layout 2, not in today's default."""
    cell, info = trained_cell_of_layout(tmp_path, 2)
    info["config"].pop("observation")  # as a run.json of before: the default observation, so none in the user's keys
    assert info["task_config"]["observation"]["layout"] == 2
    (cell / "run.json").write_text(json.dumps(info))
    assert main(["evaluate", str(cell), "--env", "crosswalk-v0", "--episodes", "2", "--out", str(tmp_path / "e")]) == 0
    assert len(stored_episodes(tmp_path / "e")) == 2
