import math

import pytest

from hcdqn.reward import SvoReward, heading_weight, pedestrian_risk
from hcdqn.risk import RiskParams
from hcdqn.scenario import resolve_config
from helpers import WAITING, ped, snapshot

PARAMS = RiskParams.from_config(resolve_config())


def terms(phi, prev, cur, success=False):
    config = resolve_config({"svo": {"angle_deg": phi}})
    return SvoReward(config, PARAMS, 0.2)(prev, cur, success)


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


def test_every_angle_mixes_the_same_two_terms():
    """r(phi) = cos(phi) r(0) + sin(phi) r(90): the terms do not depend on the angle."""
    for scene in scenes():
        ego, ped_term = terms(0.0, *scene).reward, terms(90.0, *scene).reward
        for phi in (-45.0, 15.0, 45.0, 75.0):
            t = terms(phi, *scene)
            assert (t.r_ego, t.r_ped) == pytest.approx((ego, ped_term))
            assert t.reward == pytest.approx(math.cos(math.radians(phi)) * ego + math.sin(math.radians(phi)) * ped_term)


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


def test_terms_report_the_largest_risk_and_the_collision():
    prev, cur = scenes()[1]
    t = terms(45.0, prev, cur)
    assert t.risk == pytest.approx(max(pedestrian_risk(p, cur.ego.speed, PARAMS) for p in cur.pedestrians)) and 0 < t.risk <= 1
    assert t.collision is False and terms(45.0, *scenes()[0]).risk == 0.0
    assert terms(45.0, prev, snapshot(cur.pedestrians, s=102.0, collision=True)).collision is True
