"""Scenario configuration: one schema, one loader, shared by every backend.

A scenario is a nested dict (the env's ``config``), or a TOML file in ``scenarios/``
with the same sections. ``resolve_config`` merges user values over the defaults
and validates each key; any problem raises a one-line ``ConfigError`` naming
the key and what is allowed.
"""

from __future__ import annotations

import copy
import datetime
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hcdqn.errors import ConfigError

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"

SVO_PRESETS = {"competitive": -45.0, "egoistic": 0.0, "prosocial": 45.0, "altruistic": 90.0}
ACTION_PRESETS = {
    "default": [-6.0, -3.0, -1.0, 0.0, 1.0, 2.0],
    "paper": [-6.0, 2.0],  # the seed paper's two actions: brake and accelerate
}
PEDESTRIAN_TYPES = ("cautious", "average", "distracted")


@dataclass(frozen=True)
class Field:
    """One config key: its default, its kind and its allowed range."""

    default: Any
    kind: str  # "int", "float", "bool", "str", "range" (a [low, high] pair), "ints", "mix", "svo", "actions"
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    help: str = ""

    def allowed(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "svo":
            return f"degrees in [-90, 90] or one of {', '.join(SVO_PRESETS)}"
        if self.kind == "actions":
            return f"a non-empty list of accelerations in [-10, 10] m/s^2 or one of {', '.join(ACTION_PRESETS)}"
        if self.kind == "mix":
            return f"a table of non-negative weights over {', '.join(PEDESTRIAN_TYPES)} with a positive sum"
        kind = {
            "range": "a [low, high] pair of numbers",
            "ints": "a non-empty list of integers",
            "int": "an integer",
            "float": "a number",
            "bool": "true or false",
            "str": "a string",
        }[self.kind]
        bounds = ""
        if self.low is not None or self.high is not None:
            low = "-inf" if self.low is None else f"{self.low:g}"
            high = "inf" if self.high is None else f"{self.high:g}"
            bounds = f" in [{low}, {high}]"
        return kind + bounds


SCHEMA: dict[str, Any] = {
    "simulation_frequency": Field(15, "int", 1, 1000, help="simulation steps per second [Hz]"),
    "policy_frequency": Field(5, "int", 1, 100, help="agent decisions per second [Hz]"),
    "duration_s": Field(40.0, "float", 1.0, 3600.0, help="time limit; the episode is truncated after it [s]"),
    "road": {
        "length_m": Field(200.0, "float", 20.0, 5000.0, help="route length from start to end [m]"),
        "lane_width_m": Field(3.5, "float", 2.0, 6.0, help="lane width [m]"),
        "speed_limit_kmh": Field(50.0, "float", 5.0, 130.0, help="speed limit, also the ego's v_max [km/h]"),
    },
    "crosswalk": {
        "position_m": Field(120.0, "float", 0.0, 5000.0, help="crosswalk centre along the route [m]"),
        "width_m": Field(4.0, "float", 1.0, 20.0, help="crosswalk width along the route [m]"),
    },
    "ego": {
        "start_m": Field(10.0, "float", 0.0, 5000.0, help="front bumper position at reset [m]"),
        "initial_speed_mps": Field([8.0, 12.0], "range", 0.0, 40.0, help="initial speed drawn uniformly [m/s]"),
        "length_m": Field(4.5, "float", 1.0, 20.0),
        "width_m": Field(1.8, "float", 0.5, 4.0),
    },
    "pedestrians": {
        "count": Field([1, 3], "range", 0, 50, help="number of pedestrians drawn uniformly (integers)"),
        "arrival_window_s": Field([0.0, 10.0], "range", 0.0, 3600.0, help="time a pedestrian reaches the curb [s]"),
        "speed_mean_mps": Field(1.3, "float", 0.1, 5.0),
        "speed_sd_mps": Field(0.2, "float", 0.0, 2.0),
        "speed_range_mps": Field([0.8, 2.0], "range", 0.1, 5.0, help="walking speeds are clipped to it [m/s]"),
        "type_mix": Field({"cautious": 0.3, "average": 0.5, "distracted": 0.2}, "mix"),
        "jaywalker_fraction": Field(0.0, "float", 0.0, 1.0, help="share that crosses away from the crosswalk"),
        "jaywalk_offset_m": Field([8.0, 25.0], "range", 0.0, 1000.0, help="distance of a jaywalk from the crosswalk [m]"),
        "hesitation": Field(True, "bool", help="pedestrians may pause when the car is close"),
        "safe_step_off": Field(True, "bool", help="never step out in front of a car that cannot stop"),
        "safe_decel_mps2": Field(4.0, "float", 0.5, 10.0, help="braking assumed by safe_step_off [m/s^2]"),
    },
    "traffic": {
        "oncoming_vehicles": Field(0, "int", 0, 20, help="IDM vehicles in the opposite lane"),
    },
    "observation": {
        "pedestrians": Field(4, "int", 1, 32, help="K, the number of nearest pedestrians observed"),
        "distance_scale_m": Field(150.0, "float", 1.0, 1000.0),
        "lateral_scale_m": Field(10.0, "float", 1.0, 100.0),
        "speed_scale_mps": Field(20.0, "float", 1.0, 100.0),
        "accel_scale_mps2": Field(8.0, "float", 1.0, 50.0),
        "ped_speed_scale_mps": Field(3.0, "float", 0.5, 20.0),
        "time_scale_s": Field(10.0, "float", 0.5, 100.0),
    },
    "action": {
        "accelerations_mps2": Field("default", "actions", help="longitudinal accelerations, one per discrete action"),
    },
    "svo": {
        "angle_deg": Field("prosocial", "svo", help="SVO angle phi: r = cos(phi) r_ego + sin(phi) r_ped"),
    },
    "reward": {
        "target_speed_mps": Field(12.0, "float", 0.5, 40.0),
        "progress_weight": Field(0.1, "float", 0.0, 100.0, help="per step, times distance / (target speed * dt), capped at 1"),
        "time_penalty": Field(0.02, "float", 0.0, 100.0, help="per policy step"),
        "arrival_bonus": Field(1.0, "float", 0.0, 1000.0),
        "ego_collision_penalty": Field(10.0, "float", 0.0, 1000.0),
        "risk_weight": Field(0.5, "float", 0.0, 100.0, help="per policy step, times heading-weighted risk"),
        "wait_weight": Field(0.05, "float", 0.0, 100.0, help="per second of pedestrian waiting"),
        "ped_collision_penalty": Field(5.0, "float", 0.0, 1000.0),
        "heading_weight_min": Field(0.25, "float", 0.0, 1.0, help="weight of a pedestrian walking along the path"),
    },
    "risk": {
        "max_decel_mps2": Field(8.0, "float", 0.5, 15.0, help="the car's maximum braking [m/s^2]"),
        "corridor_margin_m": Field(0.5, "float", 0.0, 5.0, help="added to the half-width of the car [m]"),
        "entry_horizon_s": Field(3.0, "float", 0.1, 30.0, help="a pedestrian entering the corridor within it counts"),
    },
    "sumo": {
        "step_length_s": Field(0.1, "float", 0.001, 1.0, help="SUMO --step-length [s]"),
        "net": Field("crosswalk", "str", help="a network folder in sumo_nets/, or a path to a .net.xml"),
        "route": Field("straight", "str", choices=("straight", "left", "right")),
        "driver": Field("rl", "str", choices=("rl", "native")),
        "background_vehicles": Field(0, "int", 0, 50),
        "gui": Field(False, "bool", help="run sumo-gui through traci (needs eclipse-sumo)"),
    },
}


def default_config() -> dict:
    """The defaults as a nested dict (a fresh copy)."""
    return _defaults(SCHEMA)


def _defaults(schema: dict, prefix: str = "") -> dict:
    return {
        k: _defaults(v, f"{prefix}{k}.") if isinstance(v, dict) else _validate(prefix + k, copy.deepcopy(v.default), v)
        for k, v in schema.items()
    }


def resolve_config(user: dict | None = None, *, base: dict | None = None, extra_keys: dict | None = None) -> dict:
    """Merge `user` over `base` (default: the defaults), validate, and return a new dict.

    `extra_keys` are top-level keys a backend accepts without validation (e.g.
    highway-env's rendering options), with their defaults.
    """
    config = copy.deepcopy(base) if base is not None else default_config()
    for key, value in (extra_keys or {}).items():
        config.setdefault(key, value)
    _merge(config, user or {}, SCHEMA, "", extra_keys or {})
    _check_consistency(config)
    return config


def _merge(config: dict, user: dict, schema: dict, prefix: str, extra: dict) -> None:
    if not isinstance(user, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}: expected a table/dict, got {type(user).__name__}")
    for key, value in user.items():
        name = prefix + str(key)
        if key not in schema:
            if not prefix and key in extra:
                config[key] = value
                continue
            allowed = ", ".join(sorted(list(schema) + (list(extra) if not prefix else [])))
            raise ConfigError(f"unknown key '{name}'; allowed: {allowed}")
        spec = schema[key]
        if isinstance(spec, dict):
            _merge(config[key], value, spec, name + ".", extra)
        else:
            config[key] = _validate(name, value, spec)


def _validate(name: str, value: Any, spec: Field) -> Any:
    def fail() -> ConfigError:
        return ConfigError(f"{name} = {value!r} is invalid; allowed: {spec.allowed()}")

    def number(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise fail()
        if (spec.low is not None and x < spec.low) or (spec.high is not None and x > spec.high):
            raise fail()
        return x

    if spec.kind == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            raise fail()
        return int(number(value))
    if spec.kind == "float":
        return float(number(value))
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise fail()
        return value
    if spec.kind == "str":
        if not isinstance(value, str) or (spec.choices and value not in spec.choices):
            raise fail()
        return value
    if spec.kind == "range":
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise fail()
        low, high = number(value[0]), number(value[1])
        if low > high:
            raise fail()
        return [low, high]
    if spec.kind == "ints":
        if not isinstance(value, (list, tuple)) or not value or any(not isinstance(v, int) or isinstance(v, bool) for v in value):
            raise fail()
        return [int(number(v)) for v in value]
    if spec.kind == "svo":
        return parse_svo(value, name)
    if spec.kind == "actions":
        return parse_actions(value, name)
    if spec.kind == "mix":
        if not isinstance(value, dict) or not value or any(k not in PEDESTRIAN_TYPES for k in value):
            raise fail()
        weights = {k: float(v) for k, v in value.items() if _is_number(v)}
        if len(weights) != len(value) or min(weights.values()) < 0 or sum(weights.values()) <= 0:
            raise fail()
        return weights
    raise AssertionError(spec.kind)


def validate_table(values: Any, schema: dict[str, Field], prefix: str) -> dict:
    """Check a flat table of values (e.g. hyperparameters) against `schema`; returns the validated values."""
    if not isinstance(values, dict):
        raise ConfigError(f"{prefix} = {values!r} is invalid; allowed: a table of {', '.join(schema)}")
    out = {}
    for key, value in values.items():
        if key not in schema:
            raise ConfigError(f"unknown key '{prefix}.{key}'; allowed: {', '.join(schema)}")
        out[key] = _validate(f"{prefix}.{key}", value, schema[key])
    return out


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def parse_svo(value: Any, name: str = "svo") -> float:
    """An SVO angle in degrees from a number or a preset name."""
    if isinstance(value, str):
        key = value.strip().lower()
        if key in SVO_PRESETS:
            return SVO_PRESETS[key]
        try:
            value = float(key)
        except ValueError:
            raise ConfigError(
                f"{name} = {value!r} is invalid; allowed: degrees in [-90, 90] or one of {', '.join(SVO_PRESETS)}"
            ) from None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not -90.0 <= value <= 90.0:
        raise ConfigError(
            f"{name} = {value!r} is invalid; allowed: degrees in [-90, 90] or one of {', '.join(SVO_PRESETS)}"
        )
    return float(value)


def parse_actions(value: Any, name: str = "action.accelerations_mps2") -> list[float]:
    """A list of accelerations from a list or a preset name."""
    if isinstance(value, str) and value in ACTION_PRESETS:
        return list(ACTION_PRESETS[value])
    ok = (
        isinstance(value, (list, tuple))
        and len(value) > 0
        and all(isinstance(a, (int, float)) and not isinstance(a, bool) and -10 <= a <= 10 for a in value)
    )
    if not ok:
        raise ConfigError(
            f"{name} = {value!r} is invalid; allowed: a non-empty list of accelerations in [-10, 10] m/s^2 "
            f"or one of {', '.join(ACTION_PRESETS)}"
        )
    return [float(a) for a in value]


def _check_consistency(config: dict) -> None:
    road, crosswalk, ego = config["road"], config["crosswalk"], config["ego"]
    if config["simulation_frequency"] % config["policy_frequency"]:
        raise ConfigError(
            f"simulation_frequency = {config['simulation_frequency']} is invalid; allowed: a multiple of "
            f"policy_frequency ({config['policy_frequency']})"
        )
    half = crosswalk["width_m"] / 2
    if not half <= crosswalk["position_m"] <= road["length_m"] - half:
        raise ConfigError(
            f"crosswalk.position_m = {crosswalk['position_m']:g} is invalid; allowed: within the road, "
            f"[{half:g}, {road['length_m'] - half:g}] for road.length_m = {road['length_m']:g}"
        )
    if not ego["start_m"] < crosswalk["position_m"] - half:
        raise ConfigError(
            f"ego.start_m = {ego['start_m']:g} is invalid; allowed: upstream of the crosswalk "
            f"(< {crosswalk['position_m'] - half:g})"
        )
    vmax = road["speed_limit_kmh"] / 3.6
    if ego["initial_speed_mps"][1] > vmax:
        raise ConfigError(
            f"ego.initial_speed_mps = {ego['initial_speed_mps']} is invalid; allowed: at most the speed limit "
            f"({vmax:.2f} m/s)"
        )
    low, high = config["pedestrians"]["count"]
    if low != int(low) or high != int(high):
        raise ConfigError(f"pedestrians.count = {[low, high]} is invalid; allowed: a [low, high] pair of integers")


def load_scenario(source: str | Path | None, overrides: dict | None = None, extra_keys: dict | None = None) -> dict:
    """Load a scenario TOML (a path, or a name in ``scenarios/``), then apply `overrides`."""
    data = scenario_overrides(source) if source is not None else {}
    config = resolve_config(data, extra_keys=extra_keys)
    return resolve_config(overrides, base=config, extra_keys=extra_keys) if overrides else config


def scenario_overrides(source: str | Path) -> dict:
    """A scenario file's config keys (without its ``name`` and ``description``)."""
    path = scenario_path(source)
    data = load_toml(path, "scenario file")
    for key in ("name", "description"):
        if not isinstance(data.pop(key, ""), str):
            raise ConfigError(f"scenario file {path}: {key} is invalid; allowed: a string")
    return data


def load_toml(path: Path, what: str) -> dict:
    """A TOML file as a dict, with a one-line error for anything that is not plain TOML data."""
    try:
        text = Path(path).read_bytes().decode("utf-8")
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise ConfigError(f"{what} {path}: file not found") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{what} {path}: not UTF-8 text; allowed: a UTF-8 TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} {path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise ConfigError(f"{what} {path}: cannot be read ({exc.strerror or exc})") from None
    _refuse_datetimes(data, f"{what} {path}", "")
    return data


def _refuse_datetimes(value: Any, where: str, key: str) -> None:
    if isinstance(value, (datetime.date, datetime.time)):
        raise ConfigError(f"{where}: {key} = {value.isoformat()} is invalid; allowed: numbers, strings, lists and tables (no dates)")
    if isinstance(value, dict):
        for k, v in value.items():
            _refuse_datetimes(v, where, f"{key}.{k}" if key else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _refuse_datetimes(v, where, f"{key}[{i}]")


def scenario_path(source: str | Path) -> Path:
    """Resolve a scenario name (``crosswalk``) or path to an existing file."""
    path = Path(source)
    if not path.exists() and not path.suffix:
        path = SCENARIO_DIR / f"{source}.toml"
    if not path.is_file():
        names = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))
        raise ConfigError(f"scenario '{source}' not found; allowed: a TOML path or one of {names}")
    return path


def speed_limit_mps(config: dict) -> float:
    return config["road"]["speed_limit_kmh"] / 3.6
