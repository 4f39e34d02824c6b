import math

import pytest

from hcdqn.reward import compute_reward, heading_weight, svo_mix
from hcdqn.risk import RiskParams
from hcdqn.scenario import resolve_config
from helpers import WAITING, ped, snapshot

PARAMS = RiskParams.from_config(resolve_config())


def terms(phi, prev, cur, success=False):
    config = resolve_config({"svo": {"angle_deg": phi}})
    return compute_reward(prev, cur, success, config, PARAMS, 0.2)


def scenes():
    """Pairs of (previous, current) that differ in pedestrian terms or in ego progress."""
    calm = (snapshot([], s=100.0), snapshot([], s=102.0))
    risky = (snapshot([ped(lon=6.0)], s=100.0), snapshot([ped(lon=4.0)], s=102.0))
    waiting = (
        snapshot([ped(lat=-2.35, v_lat=0.0, state=WAITING, wait=1.0)], s=100.0),
        snapshot([ped(lat=-2.35, v_lat=0.0, state=WAITING, wait=1.2)], s=102.0),
    )
    slow = (snapshot([], s=100.0), snapshot([], s=100.5))
    return calm, risky, waiting, slow


def test_egoistic_ignores_pedestrian_terms():
    calm, risky, waiting, _ = scenes()
    r = [terms(0.0, *scene).reward for scene in (calm, risky, waiting)]
    assert r[0] == pytest.approx(r[1]) == pytest.approx(r[2])
    assert terms(0.0, *risky).r_ped < 0  # the term exists; phi = 0 just gives it no weight


def test_altruistic_ignores_ego_progress():
    calm, _, _, slow = scenes()
    assert terms(90.0, *calm).reward == pytest.approx(terms(90.0, *slow).reward)
    assert terms(90.0, *calm).r_ego != pytest.approx(terms(90.0, *slow).r_ego)


def test_prosocial_lies_between():
    _, risky, _, _ = scenes()
    t = terms(45.0, *risky)
    ego_only, ped_only = t.r_ego, t.r_ped
    mixed = t.reward / (math.cos(math.radians(45)) + math.sin(math.radians(45)))
    assert min(ego_only, ped_only) <= mixed <= max(ego_only, ped_only)
    assert svo_mix(1.0, -1.0, 45.0) == pytest.approx(0.0)


def test_collision_penalises_every_angle():
    prev = snapshot([ped(lon=1.0)], s=100.0)
    hit = snapshot([ped(lon=0.0)], s=102.0, collision=True)
    near = snapshot([ped(lon=0.0)], s=102.0, collision=False)
    for phi in (-45.0, 0.0, 45.0, 90.0):
        assert terms(phi, prev, hit).reward < terms(phi, prev, near).reward - 1.0


def test_heading_weight_and_waiting_term():
    assert heading_weight(math.pi / 2, 0.25) == pytest.approx(1.0)
    assert heading_weight(0.0, 0.25) == pytest.approx(0.25)
    _, _, waiting, _ = scenes()
    assert terms(90.0, *waiting).r_ped == pytest.approx(-0.05 * 0.2)


def test_info_fields_present():
    t = terms(45.0, *scenes()[1])
    assert 0 < t.risk <= 1 and t.collision is False
