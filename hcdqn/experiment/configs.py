"""Env configs and scenes of an experiment: a cell's training config, the scenes it is evaluated
in, and each scene's identity (the hash of its resolved keys)."""

from __future__ import annotations

import copy
import functools
import json
from pathlib import Path

import gymnasium as gym

from hcdqn.errors import ConfigError
from hcdqn.registration import BACKENDS, env_class
from hcdqn.scenario import SCHEMA, default_config, resolve_config, scenario_overrides
from hcdqn.store import canonical, content_key
from hcdqn.task import CrossingEnv

# the config sections that define the task (kept when a run is evaluated on another env)
TASK_SECTIONS = ("policy_frequency", "duration_s", "ego", "pedestrians", "occlusion", "signal", "observation", "action", "svo", "reward", "risk")
# the sections that define what the agent sees, does and is scored on: kept from its training
# config in every evaluation scene, whose keys go over the env's default scene
AGENT_SECTIONS = ("policy_frequency", "observation", "action", "svo", "reward", "risk")
DEFAULT_SCENE = "default"  # the scene column of an env's own default scene
_DEFAULTS = default_config()
KEYS_ADDED_LATER = (  # (section, key or None for the whole section, the value that plays as before the key existed)
    ("occlusion", None, _DEFAULTS["occlusion"]),  # no parked cars
    ("perception", None, _DEFAULTS["perception"]),  # exact perception
    ("observation", "layout", 1),
    *(("pedestrians", key, _DEFAULTS["pedestrians"][key]) for key in ("group_fraction", "group_size", "group_speed_drop_mps")),
    ("signal", None, _DEFAULTS["signal"]),  # no signal
    ("signal", "end_on_red_light_run", False),  # after the whole section: a scene without a signal is still matched whole
    ("pedestrians", "red_light_fraction", 0.0),
    ("reward", "red_light_penalty", _DEFAULTS["reward"]["red_light_penalty"]),  # without a signal it never applies
)


def merge_tables(base: dict, over: dict) -> dict:
    """`over`'s keys over `base`'s, table by table."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        nested = isinstance(value, dict) and isinstance(out.get(key), dict) and key != "scenes"  # a mixture is replaced whole
        out[key] = merge_tables(out[key], value) if nested else copy.deepcopy(value)
    return out


def with_scene(overrides: dict, scene: str, env_id: str | None = None) -> dict:
    """A training config evaluated on `scene`: without its mixture, the scene's keys over it.
    A scene with sumo keys is refused on `env_id` if that is a highway env (which drops them)."""
    keys = scenario_overrides(scene)
    if env_id is not None and BACKENDS[env_id] == "highway" and "sumo" in keys:
        raise ConfigError(f"scene '{scene}' sets sumo keys ({', '.join(keys['sumo'])}), which {env_id} has not; allowed: a scene without a [sumo] table")
    return merge_tables({k: v for k, v in overrides.items() if k != "scenes"}, keys)


def scene_name(source: str) -> str:
    """A scene's display name: its file's stem ("default" for the env's own scene)."""
    return Path(source).stem if source else DEFAULT_SCENE


def agent_sections(config: dict) -> dict:
    """The sections of `config` that define the agent's interface and reward (``AGENT_SECTIONS``)."""
    return {k: copy.deepcopy(v) for k, v in config.items() if k in AGENT_SECTIONS}


def env_config(env_id: str, overrides: dict, svo_deg: float) -> dict:
    """The user config for `env_id`: `overrides` plus the cell's SVO angle; validated."""
    resolve_config(overrides)  # every key, the sumo section too, even where this backend drops it
    config = copy.deepcopy(overrides or {})
    config.setdefault("svo", {})["angle_deg"] = svo_deg
    if BACKENDS[env_id] == "highway" and "sumo" in config:
        config = {k: v for k, v in config.items() if k != "sumo"}
    resolve_config(config)
    return config


def task_config(resolved: dict) -> dict:
    """The task sections of a resolved env config (portable to another backend)."""
    return {k: resolved[k] for k in TASK_SECTIONS if k in resolved and k in SCHEMA}


def resolved_env_config(env_id: str, config: dict) -> dict:
    """The config of `env_id` made with `config`, checked, without building the env."""
    return env_class(env_id).resolved_config(config)


def scene_keys(env_id: str, config: dict) -> dict:
    """The resolved keys of the scene `config` makes on `env_id`, without the SVO angle and SUMO's
    driver (which belong to the agent): what a scene's identity hashes."""
    return json.loads(_scene_keys(env_id, json.dumps(canonical(config), sort_keys=True)))


@functools.lru_cache(maxsize=512)
def _scene_keys(env_id: str, config_json: str) -> str:
    resolved = resolved_env_config(env_id, env_config(env_id, json.loads(config_json), 0.0))
    keys = {k: copy.deepcopy(v) for k, v in resolved.items() if k in SCHEMA}
    keys.get("svo", {}).pop("angle_deg", None)
    keys.get("sumo", {}).pop("driver", None)
    return json.dumps(canonical(without_keys_added_later(keys)), sort_keys=True)  # scenes of before keep their ids


def without_keys_added_later(config: dict) -> dict:
    """`config` without the keys added later (``KEYS_ADDED_LATER``) where they hold the value that
    plays as before they existed, or are absent (a config recorded before them): a section whose
    other keys are their defaults goes whole."""
    def without_added_keys(tables: dict) -> dict:
        out = copy.deepcopy(tables)
        for section, key, before in KEYS_ADDED_LATER:
            if key is not None and isinstance(out.get(section), dict) and out[section].get(key, before) == before:
                out[section].pop(key, None)
        return out

    out = without_added_keys(config)
    for section, key, before in KEYS_ADDED_LATER:
        if key is None and section in out and out[section] == without_added_keys({section: before})[section]:
            del out[section]
    return out


def with_keys_added_later(config: dict) -> dict:
    """`config` with each key added later (``KEYS_ADDED_LATER``) that it lacks (a config recorded
    before the key existed) at the value that plays as before it: whole sections first, then keys,
    so that a config of before and one of now compare key by key."""
    out = copy.deepcopy(config)
    for section, key, before in KEYS_ADDED_LATER:
        if key is None:
            out.setdefault(section, copy.deepcopy(before))
    for section, key, before in KEYS_ADDED_LATER:
        if key is not None and isinstance(out.get(section), dict):
            out[section].setdefault(key, copy.deepcopy(before))
    return out


def scene_identity(env_id: str, name: str, config: dict) -> dict:
    """A scene of an evaluation: its name, its keys and their hash (``scene_id``)."""
    keys = scene_keys(env_id, config)
    return {"name": name, "keys": keys, "scene_id": content_key({"env_id": env_id, "keys": keys})}


def refuse_same_scenes(sources: list[str], scenes: list[tuple[str, dict]], env_id: str) -> None:
    """Evaluation scenes must differ in name and in keys: a repeat would be evaluated twice, and two
    scenes of one name would be reported as one."""
    by_name, by_id = {}, {}
    for source, (name, config) in zip(sources, scenes):
        scene_id = scene_identity(env_id, name, config)["scene_id"]
        twin, what = (by_name[name], "have the same name") if name in by_name else (by_id.get(scene_id), "are the same scene")
        if twin is not None:
            raise ConfigError(
                f"eval_scenes: '{twin}' and '{source}' {what} on {env_id}; allowed: scenes that differ in name and in keys"
            )
        by_name[name] = by_id[scene_id] = source


def crossing_env(env: gym.Env) -> CrossingEnv:
    """`env`'s hcdqn env, through its wrappers."""
    inner = env.unwrapped
    if not isinstance(inner, CrossingEnv):
        raise TypeError(f"{type(inner).__name__} is not an hcdqn env (it lacks config, task, last_snapshot or resolved_config)")
    return inner


def make_env(env_id: str, config: dict, render_mode: str | None = None) -> gym.Env:
    if render_mode is None:
        return gym.make(env_id, config=config)
    if BACKENDS[env_id] != "highway":
        raise ConfigError(f"--video is invalid on {env_id}; allowed: crosswalk-v0 (SUMO envs have no rgb_array frames)")
    return gym.make(env_id, config=config, render_mode=render_mode)
