"""Configuration: one schema, one loader, shared by every backend.

A scenario is a nested dict (the env's ``config``), or a TOML file in ``scenarios/``
with the same sections. ``resolve_config`` merges user values over the defaults
and validates each key; any problem raises a one-line ``ConfigError`` naming
the key and what is allowed.

Every key of every configuration (scenario, hyperparameters, experiment specs) is a
``Field``: its default, kind and bounds, checked by ``Field.parse``. A ``Settings``
dataclass declares its fields with ``setting`` and is checked on construction.

A scene key in ``VARYING_KEYS`` may instead hold a distribution, drawn at each reset
(``hcdqn.scene_distribution``): ``{ uniform = [low, high] }`` (numbers) or
``{ choice = [a, b, ...] }`` (any value the key allows). The top-level ``scenes`` key
makes a mixture of named scenes: ``scenes = { crowd = 1, runners = 2 }``.

The rules between keys (``check_consistency``) hold for every scene a draw can give, not
only for the values written: each rule is checked at its worst case over the varying keys'
values (a uniform's two ends, every value of a choice), so a config that resolves never
fails at a reset. A draw gives only values its key's ``Field`` allows: a distribution's
values are each checked by it, and nothing drawn is clipped afterwards.
"""

from __future__ import annotations

import copy
import dataclasses
import datetime
import math
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from hcdqn.errors import ConfigError, deprecated

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"

SVO_PRESETS = {"competitive": -45.0, "egoistic": 0.0, "prosocial": 45.0, "altruistic": 90.0}
ACTION_PRESETS = {
    "default": [-6.0, -3.0, -1.0, 0.0, 1.0, 2.0],
    "paper": [-6.0, 2.0],  # the seed paper's two actions: brake and accelerate
}
PEDESTRIAN_TYPES = ("cautious", "average", "distracted")
# the keys that may change from one episode to the next (the others define the spaces, the
# timing, the reward or what the rules assume); "section.*" is every key of a section
VARYING_KEYS = (
    "duration_s", "crosswalk.*", "ego.start_m", "ego.initial_speed_mps", "pedestrians.*", "occlusion.*", "perception.*", "signal.*", "traffic.*",
    "sumo.net", "sumo.route", "sumo.background_vehicles",
)  # fmt: skip
DISTRIBUTIONS = ("uniform", "choice")
CURB_OFFSET_M = 0.6  # where pedestrians wait, beyond the curb (crosswalk-v0's geometry)


SVO_ALLOWED = f"degrees in [-90, 90] or one of {', '.join(SVO_PRESETS)}"
ACTIONS_ALLOWED = f"a non-empty list of accelerations in [-10, 10] m/s^2 or one of {', '.join(ACTION_PRESETS)}"
MIX_ALLOWED = f"a table of finite non-negative weights over {', '.join(PEDESTRIAN_TYPES)} with a finite positive sum"
KIND_TEXT = {
    "int": "an integer", "float": "a number", "bool": "true or false", "str": "a string",
    "range": "a [low, high] pair of numbers", "ints": "a non-empty list of integers", "strs": "a list of strings",
    "table": "a table", "tables": "a list of tables", "svo": SVO_ALLOWED,
    "svos": "a list of angles (degrees or preset names)", "actions": ACTIONS_ALLOWED, "mix": MIX_ALLOWED,
    "scenes": "a table of scene names (files in scenarios/) to finite non-negative weights with a finite positive sum",
}  # fmt: skip


@dataclass(frozen=True)
class Field:
    """One config key: its default, its kind (a key of ``KIND_TEXT``) and its allowed range."""

    default: Any
    kind: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    help: str = ""

    def allowed(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.low is not None and self.high is None:
            return f"{KIND_TEXT[self.kind]} >= {_bound(self.low)}"
        if self.low is not None or self.high is not None:
            low = "-inf" if self.low is None else _bound(self.low)
            return f"{KIND_TEXT[self.kind]} in [{low}, {_bound(self.high)}]"
        return KIND_TEXT[self.kind]

    def parse(self, name: str, value: Any) -> Any:
        """`value` checked and normalised (ints, floats, lists), or a one-line ``ConfigError``."""
        return _PARSERS[self.kind](self, name, value)


def _bound(x: float) -> str:
    return str(x) if isinstance(x, int) and abs(x) < 10**10 else f"{x:g}"  # seeds' 4294967295 in full


def _fail(spec: Field, name: str, value: Any) -> ConfigError:
    return ConfigError(f"{name} = {_short(value)!r} is invalid; allowed: {spec.allowed()}")


class _Digits(int):
    def __repr__(self) -> str:
        return f"<a {len(str(abs(int(self))))}-digit integer>"


def _short(value: Any) -> Any:
    """`value` with each integer too large for a float shown by its length (one line, short)."""
    if _is_int(value) and not _is_number(value):
        return _Digits(value)
    if isinstance(value, dict):
        return {k: _short(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_short(v) for v in value)
    return value


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    if _is_int(x):
        return -_FLOAT_MAX <= x <= _FLOAT_MAX  # an int too large for a float is not a finite number here
    return isinstance(x, float) and math.isfinite(x)


_FLOAT_MAX = sys.float_info.max


def _weights_ok(weights) -> bool:
    """Finite, non-negative weights whose sum is finite and positive (each is divided by it)."""
    weights = list(weights)
    return all(_is_number(w) and w >= 0 for w in weights) and 0 < sum(float(w) for w in weights) < math.inf


def _number(spec: Field, name: str, value: Any, x: Any) -> Any:
    """`x` (part of `value`) if it is a finite number within the field's bounds."""
    if not _is_number(x) or (spec.low is not None and x < spec.low) or (spec.high is not None and x > spec.high):
        raise _fail(spec, name, value)
    return x


def _parse_int(spec: Field, name: str, value: Any) -> int:
    if not _is_int(value):
        raise _fail(spec, name, value)
    return int(_number(spec, name, value, value))


def _parse_float(spec: Field, name: str, value: Any) -> float:
    return float(_number(spec, name, value, value))


def _of_type(kind: type):
    def parse(spec: Field, name: str, value: Any) -> Any:
        if not isinstance(value, kind):
            raise _fail(spec, name, value)
        return value

    return parse


def _parse_str(spec: Field, name: str, value: Any) -> str:
    if not isinstance(value, str) or (spec.choices and value not in spec.choices):
        raise _fail(spec, name, value)
    return value


def _parse_range(spec: Field, name: str, value: Any) -> list:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise _fail(spec, name, value)
    low, high = _number(spec, name, value, value[0]), _number(spec, name, value, value[1])
    if low > high:
        raise _fail(spec, name, value)
    return [low, high]


def _parse_ints(spec: Field, name: str, value: Any) -> list | tuple:
    if not isinstance(value, (list, tuple)) or not value or not all(_is_int(v) for v in value):
        raise _fail(spec, name, value)
    ints = [int(_number(spec, name, value, v)) for v in value]
    return tuple(ints) if isinstance(spec.default, tuple) else ints


def _parse_mix(spec: Field, name: str, value: Any) -> dict:
    if not isinstance(value, dict) or not value or any(k not in PEDESTRIAN_TYPES for k in value):
        raise _fail(spec, name, value)
    if not _weights_ok(value.values()):
        raise _fail(spec, name, value)
    return {k: float(v) for k, v in value.items()}


def _parse_scenes(spec: Field, name: str, value: Any) -> dict:
    if not isinstance(value, dict) or (value and not _weights_ok(value.values())):
        raise _fail(spec, name, value)
    for scene in value:
        try:
            scenario_path(scene)  # a one-line error naming the scenes there are
        except ConfigError as exc:
            raise ConfigError(f"{name}.{scene}: {exc}") from None
    return {str(k): float(v) for k, v in value.items()}


def may_vary(name: str) -> bool:
    """Whether the dotted key `name` may hold a per-episode distribution."""
    return name in VARYING_KEYS or f"{name.split('.')[0]}.*" in VARYING_KEYS


def is_distribution(value: Any) -> bool:
    return isinstance(value, dict) and len(value) == 1 and next(iter(value)) in DISTRIBUTIONS


def parse_distribution(spec: Field, name: str, value: dict) -> dict:
    """``{uniform = [low, high]}`` (a number key) or ``{choice = [...]}``, each value checked by `spec`."""
    if not may_vary(name):
        allowed = ", ".join(VARYING_KEYS)
        raise ConfigError(f"{name} = {value!r} is invalid: this key cannot vary per episode; allowed to vary: {allowed}")
    (kind, values), = value.items()
    if kind == "uniform":
        if spec.kind not in ("int", "float") or not isinstance(values, list) or len(values) != 2:
            what = "a [low, high] pair" if spec.kind in ("int", "float") else "choice (this key is not a number)"
            raise ConfigError(f"{name} = {value!r} is invalid; allowed: {what}, or {spec.allowed()}")
        low, high = (spec.parse(name, v) for v in values)
        if low > high:
            raise ConfigError(f"{name} = {value!r} is invalid; allowed: low <= high")
        return {"uniform": [low, high]}
    if not isinstance(values, list) or not values:
        raise ConfigError(f"{name} = {value!r} is invalid; allowed: {{choice = [...]}} with at least one value")
    return {"choice": [spec.parse(name, v) for v in values]}


def _list_of(check):
    def parse(spec: Field, name: str, value: Any) -> list:
        if not isinstance(value, list) or not all(check(x) for x in value):
            raise _fail(spec, name, value)
        return value

    return parse


def _parse_svos(spec: Field, name: str, value: Any) -> list[float]:
    if not isinstance(value, list) or not all(isinstance(x, (str, int, float)) and not isinstance(x, bool) for x in value):
        raise _fail(spec, name, value)
    return [parse_svo(v, name) for v in value]


_PARSERS = {
    "int": _parse_int,
    "float": _parse_float,
    "bool": _of_type(bool),
    "str": _parse_str,
    "range": _parse_range,
    "ints": _parse_ints,
    "mix": _parse_mix,
    "svo": lambda spec, name, value: parse_svo(value, name),
    "actions": lambda spec, name, value: parse_actions(value, name),
    "strs": _list_of(lambda x: isinstance(x, str)),
    "table": _of_type(dict),
    "tables": _list_of(lambda x: isinstance(x, dict)),
    "svos": _parse_svos,
    "scenes": _parse_scenes,
}


def setting(default: Any, kind: str, low: float | None = None, high: float | None = None, choices=None, help: str = ""):
    """A ``Settings`` dataclass field, checked against its ``Field``."""
    spec = Field(default, kind, low, high, choices, help)
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata={"field": spec})
    return dataclasses.field(default=default, metadata={"field": spec})


def schema_of(cls) -> dict[str, Field]:
    """The ``Field`` of each ``setting`` of a dataclass."""
    return {f.name: f.metadata["field"] for f in dataclasses.fields(cls) if "field" in f.metadata}


class Settings:
    """A dataclass mixin: every ``setting`` is checked, and normalised, on construction (and by
    ``validate``); ``check`` adds the rules between fields."""

    SECTION: ClassVar[str] = ""  # the keys' prefix in messages ("dqn" gives "dqn.gamma")

    def __post_init__(self) -> None:
        self.validate()

    def validate(self):
        for name, spec in schema_of(type(self)).items():
            setattr(self, name, spec.parse(f"{self.SECTION}.{name}" if self.SECTION else name, getattr(self, name)))
        self.check()
        return self

    def check(self) -> None:
        """Rules between fields; one-line ``ConfigError``s."""

    @classmethod
    def from_dict(cls, values: Any):
        """From a table (a TOML section), unknown keys refused."""
        check_keys(values, schema_of(cls), cls.SECTION)
        return cls(**values)


SCHEMA: dict[str, Any] = {
    "scenes": Field({}, "scenes", help="a mixture: each episode draws one of these scenes (by weight) and applies its keys"),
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
        "gap_model": Field("types", "str", choices=("types", "normal"), help="critical gaps: per type, or one normal for all"),
        "gap_mean_s": Field(4.0, "float", 0.0, 60.0, help="gap_model normal: mean critical gap [s]"),
        "gap_sd_s": Field(2.5, "float", 0.0, 60.0, help="gap_model normal: its standard deviation [s]"),
        "gap_min_s": Field(1.0, "float", 0.0, 60.0, help="gap_model normal: the smallest critical gap [s]"),
        "yield_cue": Field(False, "bool", help="step off in front of a car clearly braking to stop before the line"),
        "group_fraction": Field(0.0, "float", 0.0, 1.0, help="share of drawn pedestrians who lead a group (its followers join them)"),
        "group_size": Field([2, 5], "range", 2, 10, help="a group's size, leader included, drawn uniformly (integers)"),
        "group_speed_drop_mps": Field(0.15, "float", 0.0, 2.0, help="a group walks this much slower than its leader's drawn speed [m/s]"),
        "red_light_fraction": Field(0.0, "float", 0.0, 1.0, help="with a signal: share of pedestrians who cross outside WALK, judging the gap"),
    },
    "occlusion": {
        "parked_cars": Field([0, 0], "range", 0, 30, help="parked cars per occluded curb, drawn uniformly (integers)"),
        "sides": Field("right", "str", choices=("right", "left", "both"), help="the curbs cars park along"),
        "row_gap_m": Field([1.0, 5.0], "range", 0.0, 200.0, help="from the row's last car to the crosswalk's near edge [m]"),
        "car_length_m": Field([4.0, 5.0], "range", 2.0, 20.0, help="each parked car's length, drawn uniformly [m]"),
        "car_width_m": Field(1.8, "float", 1.0, 3.0, help="parked cars' width [m]"),
        "spacing_m": Field([0.5, 3.0], "range", 0.0, 100.0, help="the gap between two parked cars, drawn uniformly [m]"),
        "dart_out": Field(True, "bool", help="a pedestrian the driver cannot see cannot see the car, and crosses as if it were not there"),
    },
    "perception": {
        "position_noise_m": Field(0.0, "float", 0.0, 10.0, help="sd of the Gaussian noise on a perceived pedestrian's lon and lat [m]"),
        "speed_noise_mps": Field(0.0, "float", 0.0, 5.0, help="sd of the Gaussian noise on its v_lon and v_lat [m/s]"),
        "miss_probability": Field(0.0, "float", 0.0, 1.0, help="chance that a pedestrian is missed, per pedestrian and policy step"),
        "latency_steps": Field(0, "int", 0, 50, help="pedestrians are perceived as they were this many policy steps ago"),
    },
    "signal": {  # hcdqn.traffic_signal
        "enabled": Field(False, "bool", help="a fixed-time pedestrian signal at the route's first crosswalk"),
        "green_s": Field(20.0, "float", 1.0, 600.0, help="the cars' green [s]"),
        "yellow_s": Field(3.5, "float", 3.0, 20.0, help="the cars' yellow [s]; at least the MUTCD's 3 s"),
        "all_red_s": Field(1.0, "float", 0.0, 20.0, help="red for all before WALK [s]"),
        "walk_s": Field(7.0, "float", 1.0, 600.0, help="WALK: pedestrians may start (the cars have red) [s]"),
        "clearance_s": Field(8.0, "float", 0.0, 600.0, help="after WALK, the cars still red: nobody starts [s]"),
        "start_share": Field([0.0, 1.0], "range", 0.0, 1.0, help="where in its cycle an episode starts, a share drawn uniformly"),
        "end_on_red_light_run": Field(False, "bool", help="a red-light run ends the episode (terminated), as a collision does"),
    },
    "traffic": {
        "oncoming_vehicles": Field(0, "int", 0, 20, help="IDM vehicles in the opposite lane"),
    },
    "observation": {
        "pedestrians": Field(4, "int", 1, 32, help="K, the number of nearest pedestrians observed"),
        "layout": Field(3, "int", 1, 3, help="the observation layout's version (hcdqn.interface): 2 adds hidden_curb, 3 the signal"),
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
        "red_light_penalty": Field(5.0, "float", 0.0, 1000.0, help="in r_ego, once the ego runs a red light (hcdqn.traffic_signal)"),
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
        k: _defaults(v, f"{prefix}{k}.") if isinstance(v, dict) else v.parse(prefix + k, copy.deepcopy(v.default))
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
    check_consistency(config)  # for every scene its distributions can draw
    return config


def possible_values(value: Any) -> list:
    """The values of a key that a rule between keys must hold for: every value of a choice, a
    uniform's two ends (each rule is monotone in a number, so its worst case lies at an end),
    else the value itself."""
    if is_distribution(value):
        return list(next(iter(value.values())))
    return [value]


def lowest(value: Any) -> Any:
    return min(possible_values(value))


def highest(value: Any) -> Any:
    return max(possible_values(value))


def at_end(config: dict, end: int) -> dict:
    """`config` with every distribution at its low (or first) value, `end` = 0, or its high
    (or last) value, `end` = -1; `config` itself if nothing varies."""
    if not has_distribution(config):
        return config
    return map_distributions(config, lambda d: next(iter(d.values()))[end])


def has_distribution(table: dict) -> bool:
    """Whether a key of `table`, at any depth, holds a distribution."""
    return any(is_distribution(v) or (isinstance(v, dict) and has_distribution(v)) for v in table.values())


def map_distributions(config: dict, pick, schema: dict = SCHEMA) -> dict:
    """A copy of `config` with each distribution replaced by ``pick(distribution)``, in SCHEMA order."""
    out = {}
    for key, value in config.items():
        if is_distribution(value) and not isinstance(schema.get(key), dict):
            out[key] = copy.deepcopy(pick(value))
        elif isinstance(value, dict) and isinstance(schema.get(key), dict):
            out[key] = map_distributions(value, pick, schema[key])
        else:
            out[key] = value
    return out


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
        elif is_distribution(value) and spec.kind != "scenes":
            config[key] = parse_distribution(spec, name, value)
        else:
            config[key] = spec.parse(name, value)


def check_keys(values: Any, schema: dict[str, Field], prefix: str) -> None:
    """`values` is a table whose keys are all in `schema`."""
    where = prefix or "config"
    if not isinstance(values, dict):
        raise ConfigError(f"{where} = {values!r} is invalid; allowed: a table of {', '.join(schema)}")
    for key in values:
        if key not in schema:
            raise ConfigError(f"unknown key '{prefix + '.' if prefix else ''}{key}'; allowed: {', '.join(schema)}")


def validate_table(values: Any, schema: dict[str, Field], prefix: str) -> dict:
    """Check a flat table of values (e.g. a scripted pedestrian) against `schema`; returns the validated values."""
    check_keys(values, schema, prefix)
    return {key: schema[key].parse(f"{prefix}.{key}", value) for key, value in values.items()}


def scene_argument(scene: str | None, scenario: str | None) -> str | None:
    """An env's `scene` argument (a scene file's name or path), or its deprecated spelling `scenario`."""
    if scenario is None:
        return scene
    if scene is not None:
        raise ConfigError("scene= and scenario= are one argument given twice; allowed: scene= alone")
    deprecated("scenario=", "scene=")
    return scenario


def parse_svo(value: Any, name: str = "svo") -> float:
    """An SVO angle in degrees from a number or a preset name."""
    if isinstance(value, str):
        key = value.strip().lower()
        if key in SVO_PRESETS:
            return SVO_PRESETS[key]
        try:
            value = float(key)
        except ValueError:
            pass  # refused below, as it was written
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not -90.0 <= value <= 90.0:
        raise ConfigError(f"{name} = {_short(value)!r} is invalid; allowed: {SVO_ALLOWED}")
    return float(value)


def parse_actions(value: Any, name: str = "action.accelerations_mps2") -> list[float]:
    """A list of accelerations from a list or a preset name."""
    if isinstance(value, str) and value in ACTION_PRESETS:
        return list(ACTION_PRESETS[value])
    ok = isinstance(value, (list, tuple)) and len(value) > 0 and all(_is_number(a) and -10 <= a <= 10 for a in value)
    if not ok:
        raise ConfigError(f"{name} = {_short(value)!r} is invalid; allowed: {ACTIONS_ALLOWED}")
    return [float(a) for a in value]


def check_consistency(config: dict) -> None:
    """The rules between keys, for every scene a draw of `config` can give (a concrete config is
    the case where nothing varies): each holds at the worst combination of the varying keys'
    ``possible_values``. A one-line ``ConfigError`` names the key, the varying keys it was judged
    with, and what is allowed."""
    road, crosswalk, ego, peds = config["road"], config["crosswalk"], config["ego"], config["pedestrians"]
    if config["simulation_frequency"] % config["policy_frequency"]:
        raise ConfigError(
            f"simulation_frequency = {config['simulation_frequency']} is invalid; allowed: a multiple of "
            f"policy_frequency ({config['policy_frequency']})"
        )
    length, position, width = road["length_m"], crosswalk["position_m"], crosswalk["width_m"]
    half = highest(width) / 2  # the widest crosswalk a draw gives
    if not half <= lowest(position) <= highest(position) <= length - half:
        raise ConfigError(
            f"crosswalk.position_m = {shown(position)} is invalid{_with(width=width)}; allowed: within the road"
            f"{_every(position, width)}, [{half:g}, {length - half:g}] for road.length_m = {length:g}"
        )
    near = lowest(position) - half  # the nearest near edge a draw gives
    start = ego["start_m"]
    if not highest(start) < near:
        raise ConfigError(
            f"ego.start_m = {shown(start)} is invalid{_with(position=position, width=width)}; allowed: upstream of "
            f"the crosswalk{_every(start, position, width)} (< {near:g}"
            f"{', the nearest near edge a draw gives' if _every(position, width) else ''})"
        )
    vmax = speed_limit_mps(config)
    speeds = ego["initial_speed_mps"]
    if max(high for _, high in possible_values(speeds)) > vmax:
        raise ConfigError(
            f"ego.initial_speed_mps = {shown(speeds)} is invalid; allowed: at most the speed limit{_every(speeds)} "
            f"({vmax:.2f} m/s)"
        )
    counted = (("pedestrians.count", peds["count"]), ("pedestrians.group_size", peds["group_size"]),
               ("occlusion.parked_cars", config["occlusion"]["parked_cars"]))  # fmt: skip
    for name, counts in counted:
        for low, high in possible_values(counts):
            if low != int(low) or high != int(high):
                what = "a [low, high] pair of integers" if not is_distribution(counts) else "[low, high] pairs of integers"
                raise ConfigError(f"{name} = {shown(counts)} is invalid; allowed: {what}")
    fraction, offsets = peds["jaywalker_fraction"], peds["jaywalk_offset_m"]
    if highest(fraction) > 0:  # a jaywalker's line, the crosswalk's centre +- an offset, stays on the road
        room = min(lowest(position) - JAYWALK_LINE_MIN_M, length - JAYWALK_LINE_MIN_M - highest(position))
        if max(high for _, high in possible_values(offsets)) > room:
            raise ConfigError(
                f"pedestrians.jaywalk_offset_m = {shown(offsets)} is invalid with crosswalk.position_m = "
                f"{shown(position)} and pedestrians.jaywalker_fraction = {shown(fraction)}; allowed: offsets up to "
                f"{max(room, 0):g} m, so that every jaywalker's line stays on the road, within "
                f"[{JAYWALK_LINE_MIN_M:g}, {length - JAYWALK_LINE_MIN_M:g}]"
            )
    parked = config["occlusion"]
    if _most(parked["parked_cars"]) > 0:  # every row a draw gives fits before the nearest crosswalk
        longest = _most(parked["parked_cars"]) * (_most(parked["car_length_m"]) + _most(parked["spacing_m"]))
        room = near - _most(parked["row_gap_m"])
        if longest > room:
            raise ConfigError(
                f"occlusion.parked_cars = {shown(parked['parked_cars'])} is invalid with occlusion.row_gap_m = "
                f"{shown(parked['row_gap_m'])}, car_length_m and spacing_m; allowed: a row that fits between the road's "
                f"start and the crosswalk, at most {max(room, 0):g} m long (the longest row a draw gives is {longest:g} m)"
            )
    signalised = any(possible_values(config["signal"]["enabled"]))
    if highest(peds["red_light_fraction"]) > 0 and not signalised:
        raise ConfigError(
            f"pedestrians.red_light_fraction = {shown(peds['red_light_fraction'])} is invalid without a signal; allowed: 0, "
            "or signal.enabled = true"
        )
    if signalised and config["observation"]["layout"] < 3:
        raise ConfigError(
            f"signal.enabled = true is invalid with observation.layout = {config['observation']['layout']}; allowed: "
            "observation.layout = 3, whose observation holds the signal"
        )
    check_observation_scales(config)


def _most(ranges) -> float:
    """The largest upper end of a [low, high] key over every value a draw gives."""
    return max(high for _, high in possible_values(ranges))


JAYWALK_LINE_MIN_M = 1.0  # a jaywalker's line is at least this far inside either end of the road


def check_observation_scales(config: dict) -> None:
    """Refuse an observation scale below what the scene itself produces: the observation is
    clipped to [-1, 1], so such a scale would saturate (and a rule decoding it misjudge the
    scene). Each is checked for every draw of the scene; the time scale is left alone (a time
    to arrival beyond it reads as "far", by design)."""
    obs = config["observation"]
    vmax = speed_limit_mps(config)

    def at_least(key: str, needed: float, why: str) -> None:
        if obs[key] < needed - 1e-9:
            least = math.ceil(needed * 1000 - 1e-6) / 1000  # rounded up: the value shown is itself allowed
            raise ConfigError(f"observation.{key} = {obs[key]:g} is invalid; allowed: a number >= {least:g}, {why}")

    at_least("speed_scale_mps", vmax, f"the speed limit (road.speed_limit_kmh = {config['road']['speed_limit_kmh']:g}) in m/s")
    accels = config["action"]["accelerations_mps2"]
    at_least("accel_scale_mps2", max(abs(a) for a in accels), f"the largest |acceleration| of action.accelerations_mps2 ({accels})")
    hardest = -min(accels)
    if hardest > 0:  # without a braking action nothing the car sees lets it stop
        dt, width = 1.0 / config["policy_frequency"], highest(config["crosswalk"]["width_m"])
        needed = vmax * dt + vmax * vmax / (2 * hardest) + width
        at_least(
            "distance_scale_m", needed,
            f"what the ego needs in view to stop before the crosswalk: one policy step plus its braking distance from "
            f"the speed limit ({vmax:.2f} m/s) at its hardest action ({-hardest:g} m/s^2), plus crosswalk.width_m ({width:g})",
        )  # fmt: skip
    lane = config["road"]["lane_width_m"]
    at_least(
        "lateral_scale_m", 1.5 * lane + CURB_OFFSET_M,
        f"the far curb's offset from the ego's path, where pedestrians wait (1.5 road.lane_width_m + {CURB_OFFSET_M:g} m)",
    )  # fmt: skip
    walking = config["pedestrians"]["speed_range_mps"]
    at_least(
        "ped_speed_scale_mps", max(high for _, high in possible_values(walking)),
        f"the fastest walking speed of pedestrians.speed_range_mps ({shown(walking)})",
    )  # fmt: skip


def shown(value: Any) -> str:
    """A key's value as a message shows it: a number with :g, a distribution as written."""
    return f"{value:g}" if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)


def _with(**keys: Any) -> str:
    """" with KEY = VALUE, ..." for those of the crosswalk's `keys` that vary, else ""."""
    names = {"position": "crosswalk.position_m", "width": "crosswalk.width_m"}
    varying = [f"{names[k]} = {shown(v)}" for k, v in keys.items() if is_distribution(v)]
    return f" with {' and '.join(varying)}" if varying else ""


def _every(*values: Any) -> str:
    return " in every draw" if any(is_distribution(v) for v in values) else ""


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
        raise ConfigError(f"scene '{source}' not found; allowed: a TOML path or one of {names}")
    return path


def speed_limit_mps(config: dict) -> float:
    return config["road"]["speed_limit_kmh"] / 3.6
