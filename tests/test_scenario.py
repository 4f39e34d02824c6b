import pytest

from hcdqn.errors import ConfigError
from hcdqn.scenario import default_config, load_scenario, parse_svo, resolve_config

BAD = [
    ({"road": {"lenght_m": 3}}, "unknown key 'road.lenght_m'"),
    ({"bogus": 1}, "unknown key 'bogus'"),
    ({"road": {"length_m": "long"}}, "road.length_m = 'long' is invalid; allowed: a number in [20, 5000]"),
    ({"ego": {"initial_speed_mps": [-1.0, 3.0]}}, "ego.initial_speed_mps = [-1.0, 3.0] is invalid"),
    ({"crosswalk": {"position_m": 400.0}}, "crosswalk.position_m = 400 is invalid; allowed: within the road"),
    ({"observation": {"pedestrians": 0}}, "observation.pedestrians = 0 is invalid; allowed: an integer in [1, 32]"),
    ({"svo": {"angle_deg": 120}}, "svo.angle_deg = 120 is invalid; allowed: degrees in [-90, 90]"),
    ({"action": {"accelerations_mps2": []}}, "action.accelerations_mps2 = [] is invalid"),
    ({"pedestrians": {"hesitation": "yes"}}, "pedestrians.hesitation = 'yes' is invalid; allowed: true or false"),
    ({"simulation_frequency": 16}, "simulation_frequency = 16 is invalid; allowed: a multiple of policy_frequency"),
    ({"road": 3}, "road: expected a table"),
]


@pytest.mark.parametrize("user,message", BAD)
def test_validation_errors_are_one_line_and_name_the_key(user, message):
    with pytest.raises(ConfigError) as err:
        resolve_config(user)
    text = str(err.value)
    assert message in text and "\n" not in text


def test_presets_and_defaults():
    assert parse_svo("prosocial") == 45.0 and parse_svo("egoistic") == 0.0 and parse_svo("-45") == -45.0
    assert resolve_config({"action": {"accelerations_mps2": "paper"}})["action"]["accelerations_mps2"] == [-6.0, 2.0]
    assert default_config()["svo"]["angle_deg"] == 45.0


def test_shipped_scenarios_load_and_the_default_matches():
    assert load_scenario("crosswalk") == default_config()
    inter = load_scenario("intersection")
    assert inter["sumo"]["net"] == "intersection" and inter["crosswalk"]["position_m"] == 94.5


def test_scenario_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="scene 'nope' not found"):
        load_scenario("nope")
    bad = tmp_path / "bad.toml"
    bad.write_text("[road]\nlength_m = = 3\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(bad)
    typo = tmp_path / "typo.toml"
    typo.write_text("[crosswalk]\nwidht_m = 3\n")
    with pytest.raises(ConfigError, match="unknown key 'crosswalk.widht_m'"):
        load_scenario(typo)


def test_merging_keeps_other_keys():
    config = resolve_config({"pedestrians": {"count": [2, 2]}})
    assert config["pedestrians"]["count"] == [2, 2]
    assert config["pedestrians"]["speed_mean_mps"] == 1.3
