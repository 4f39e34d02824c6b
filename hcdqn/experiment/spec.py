"""An experiment spec and its cells: agents x SVO angles x seeds x envs (or explicit cells), each
named by its content."""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from hcdqn.errors import ConfigError, deprecated
from hcdqn.experiment.configs import (
    DEFAULT_SCENE,
    agent_sections,
    env_config,
    merge_tables,
    refuse_same_scenes,
    resolved_env_config,
    scene_keys,
    scene_name,
    task_config,
    with_scene,
)  # fmt: skip
from hcdqn.experiment.evaluation import EPISODE_SEED_BASES
from hcdqn.experiment.kinds import AGENT_KINDS, agent_kind, vector_training_kinds
from hcdqn.registration import BACKENDS, ENV_IDS
from hcdqn.scenario import (
    Settings,
    load_toml,
    parse_svo,
    scenario_overrides,
    schema_of,
    setting,
)
from hcdqn.store import content_key

MAX_SEED = 2**32 - 1  # numpy's legacy seeding stops there
VARIANT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+=-]*")
VALIDATION_SCORES = ("return", "safety")
VALIDATION_SELECTIONS = ("paired", "fixed")
DEPRECATED_KEYS = {"scenario": "scene", "train_scenario": "train_scene", "eval_scenarios": "eval_scenes"}
# the keys an experiment sets itself, and where a spec sets them instead
SET_BY_SPEC = {"total_steps": "train_steps", "seed": "seeds", "validation_interval": "validation_interval",
               "checkpoint_interval": "checkpoint_interval"}  # fmt: skip


@dataclass(frozen=True)
class Cell:
    env_id: str
    agent: str
    svo_deg: float
    seed: int
    eval_envs: tuple[str, ...] = ()
    variant: str = ""  # a named set of hyperparameter overrides (spec ``variants``)
    eval_svo: tuple[float, ...] = ()  # an all-angle cell's angles (its rows); svo_deg is the first
    also_train_on: tuple[str, ...] = ()  # envs its vector envs take in turn with env_id (spec ``also_train_on``)
    key: str = field(default="", compare=False)  # its content's hash (ExperimentSpec.cell_content)

    @property
    def label(self) -> str:
        return f"{self.agent}[{self.variant}]" if self.variant else self.agent

    @property
    def angles(self) -> tuple[float, ...]:
        """The SVO angles of its rows."""
        return self.eval_svo or (self.svo_deg,)

    @property
    def train_envs(self) -> tuple[str, ...]:
        """The envs it trains on: its own, then ``also_train_on``."""
        return (self.env_id, *self.also_train_on)

    @property
    def run_id(self) -> str:
        """Its name: readable (its training envs joined by +), and unique by content (the key's first 8 hex digits)."""
        angle = "" if agent_kind(self.agent).all_angles else f"__svo{self.svo_deg:g}"
        return f"{'+'.join(self.train_envs)}__{self.label}{angle}__seed{self.seed}" + (f"__{self.key[:8]}" if self.key else "")

    def label_on(self, env_id: str) -> str:
        """The agent column of its episodes on `env_id`: ``dqn<-crosswalk-v0`` where it was trained
        elsewhere, ``dqn<-crosswalk-v0+sumo-crosswalk-v0`` wherever it was trained on several envs."""
        return self.label if self.train_envs == (env_id,) else f"{self.label}<-{'+'.join(self.train_envs)}"

    def episode_rows(self, env_id: str, results: list[dict], svo_deg: float, run_id: str | None = None,
                     scene: str = DEFAULT_SCENE) -> list[dict]:  # fmt: skip
        """``episodes.csv`` rows of its evaluation on `env_id` (in `scene`) at `svo_deg`, one per metrics dict
        (the store adds eval_id and scene_id)."""
        head = {"run_id": run_id or self.run_id, "env_id": env_id, "backend": BACKENDS[env_id], "agent": self.label_on(env_id),
                "svo_deg": svo_deg, "seed": self.seed, "scene": str(scene)}  # fmt: skip
        return [{**head, "episode": i, **metrics} for i, metrics in enumerate(results)]


def hyperparameter_sections() -> tuple[str, ...]:
    """The spec tables of every agent kind's hyperparameters."""
    return tuple(dict.fromkeys(s for kind in AGENT_KINDS.values() for s in kind.sections))


@dataclass
class ExperimentSpec(Settings):
    """An experiment: every key checked on construction (``hcdqn.scenario.setting``), the rules
    between keys and every env's config (without building an env) in ``check``."""

    name: str = setting("experiment", "str")
    envs: list[str] = setting(["crosswalk-v0"], "strs", help="training envs")
    agents: list[str] = setting(["dqn"], "strs")
    svo: list[float] = setting([0.0, 45.0], "svos")
    seeds: list[int] = setting([0], "ints", 0, MAX_SEED)
    train_steps: int = setting(20_000, "int", 0)
    eval_episodes: int = setting(100, "int", 1)
    eval_envs: list[str] = setting([], "strs", help="empty: evaluate on the training env")
    also_train_on: list[str] = setting([], "strs", help="DQN, dqn-svo and PQN: envs each learning cell also trains on, in its "
                                       "training scene; its vector envs take its own env and these in turn, and its validation "
                                       "episodes are split over them")  # fmt: skip
    cells: list[dict] = setting([], "tables", help="explicit cells instead of the product")
    scene: dict = setting({}, "table", help="config overrides for every env (over train_scene)")
    train_scene: str = setting("", "str", help="a scene file (a name in scenarios/ or a path) every cell trains on; empty: the env's default")
    eval_scenes: list[str] = setting([], "strs", help="scenes every cell is evaluated on (each over the env's default); empty: the training scene")
    dqn: dict = setting({}, "table", help="DQN hyperparameters (hcdqn.agents.dqn.DQNConfig), for dqn and dqn-svo")
    dqn_svo: dict = setting({}, "table", help="dqn-svo's own keys (hcdqn.agents.dqn_svo.SvoDQNConfig), over dqn")
    pqn: dict = setting({}, "table", help="PQN hyperparameters (hcdqn.agents.pqn.PQNConfig)")
    qlearning: dict = setting({}, "table")
    sb3_ppo: dict = setting({}, "table", help="keyword arguments of stable_baselines3.PPO, for sb3-ppo")
    sb3_dqn: dict = setting({}, "table", help="keyword arguments of stable_baselines3.DQN, for sb3-dqn")
    sb3_qrdqn: dict = setting({}, "table", help="keyword arguments of sb3_contrib.QRDQN, for sb3-qrdqn")
    variants: list[dict] = setting([], "tables", help="[{name, dqn = {...}, dqn_svo = {...}, pqn = {...}, qlearning = {...}, train_scene = ...}], learning agents only")
    per_env: dict = setting({}, "table", help="{env id = {dqn = {...}, ...}}: one training env's hyperparameters, over the spec's, under a variant's")
    validation_episodes: int = setting(100, "int", 0, 1_000_000, help="DQN: greedy episodes per validation; the best network is evaluated (0: the last)")
    validation_interval: int = setting(10_000, "int", 1, help="DQN: env steps between validations")
    validation_score: str = setting("return", "str", choices=VALIDATION_SCORES,
                                    help="DQN: how validations rank networks: the mean return, or safety: success >= validation_min_success first, then the fewest collisions, then the mean return")  # fmt: skip
    validation_min_success: float = setting(0.95, "float", 0.0, 1.0, help="validation_score = safety: the success rate a network must reach first")
    validation_selection: str = setting("paired", "str", choices=VALIDATION_SELECTIONS,
                                        help="DQN: paired: each validation plays the network and the best one so far on the same fresh episodes; fixed: the same episodes every time, against the best score so far")  # fmt: skip
    checkpoint_interval: int = setting(10_000, "int", 1, help="DQN: env steps between checkpoints (with the replay buffer, for --resume)")
    episode_seeds: str = setting("evaluation", "str", choices=tuple(EPISODE_SEED_BASES),
                                 help="validation: evaluate on seeds 3,000,000 + i, to choose a recipe without the evaluation seeds")  # fmt: skip
    description: str = setting("", "str")

    def check(self) -> None:
        self._check_lists()
        self._check_cell_tables()
        self._check_variants()
        self._check_hyperparameters()
        self._check_scenes()
        self._check_cells()

    def _check_lists(self) -> None:
        for key, env_ids in (("env", [*self.envs, *self.eval_envs]), ("also_train_on", self.also_train_on)):
            unknown = next((e for e in env_ids if e not in ENV_IDS), None)
            if unknown is not None:
                raise ConfigError(f"{key} = {unknown!r} is invalid; allowed: one of {', '.join(ENV_IDS)}")
        if not self.envs:
            raise ConfigError("envs = [] is invalid; allowed: a non-empty list of env ids")
        if not self.cells:
            for key in ("agents", "svo"):
                if not getattr(self, key):
                    raise ConfigError(f"{key} = [] is invalid; allowed: a non-empty list (or explicit cells)")
        for agent in self.agents + [c.get("agent", "") for c in self.cells]:
            agent_kind(agent)
        for key in ("envs", "agents", "svo", "seeds", "eval_envs", "eval_scenes"):
            _refuse_repeats(key, getattr(self, key))
        _refuse_repeats("also_train_on", self.also_train_on, "each env once")
        both = next((e for e in self.also_train_on if e in self.envs), None)
        if both:
            raise ConfigError(f"also_train_on = {self.also_train_on!r} is invalid; allowed: envs not in envs ({both} is a training env already)")
        if self.also_train_on and not any(agent_kind(a).vector_training for a in self.cell_agents()):
            kinds = ", ".join(vector_training_kinds())
            raise ConfigError(f"also_train_on is invalid without an agent that trains on it; allowed: with one of {kinds}")

    def _check_cell_tables(self) -> None:
        names = [v.get("name") for v in self.variants]
        for i, cell in enumerate(self.cells):
            unknown = set(cell) - {"agent", "svo", "variant"}
            if unknown:
                raise ConfigError(f"unknown key 'cells.{sorted(unknown)[0]}'; allowed: agent, svo, variant")
            cell["svo"] = parse_svo(cell.get("svo", 0.0), f"cells[{i}].svo")
            if "variant" in cell and (cell["variant"] not in names or not agent_kind(cell["agent"]).learns):
                raise ConfigError(
                    f"cells[{i}].variant = {cell['variant']!r} is invalid; allowed: one of the variants' names "
                    f"({', '.join(map(str, names)) or 'none'}), on a learning agent"
                )

    def _check_variants(self) -> None:
        sections = hyperparameter_sections()
        for variant in self.variants:
            if "train_scenario" in variant:
                if "train_scene" in variant:
                    raise ConfigError("variants.train_scenario and variants.train_scene are one key given twice; allowed: train_scene alone")
                deprecated("variants.train_scenario", "variants.train_scene")
                variant["train_scene"] = variant.pop("train_scenario")
            allowed = ("name", *sections, "train_scene")
            unknown = set(variant) - set(allowed)
            if unknown:
                raise ConfigError(f"unknown key 'variants.{sorted(unknown)[0]}'; allowed: {', '.join(allowed)}")
            if not isinstance(variant.get("train_scene", ""), str):
                raise ConfigError(f"variants.train_scene = {variant['train_scene']!r} is invalid; allowed: a scene name or path")
            name = variant.get("name")
            if not isinstance(name, str) or not VARIANT_NAME.fullmatch(name):
                raise ConfigError(
                    f"variants.name = {name!r} is invalid; allowed: letters, digits and _ - . + =, starting "
                    "with a letter or digit (it names a folder in cells/)"
                )
            for key in sections:
                if not isinstance(variant.get(key, {}), dict):
                    raise ConfigError(f"variants.{key} = {variant[key]!r} is invalid; allowed: a table")
        _refuse_repeats("variants.name", [v["name"] for v in self.variants])
        for env_id, table in self.per_env.items():
            if env_id not in ENV_IDS:  # an env the spec does not train on is allowed (a narrowed --envs)
                raise ConfigError(f"per_env.{env_id} is invalid; allowed: one of {', '.join(ENV_IDS)}")
            unknown = set(table) - set(sections) if isinstance(table, dict) else {""}
            if unknown or not all(isinstance(t, dict) for t in table.values()):
                tables = " and ".join(f"{s} = {{...}}" for s in sections)
                raise ConfigError(f"per_env.{env_id} = {table!r} is invalid; allowed: a table of {tables}")

    def _check_hyperparameters(self) -> None:
        for section in hyperparameter_sections():
            for table in [getattr(self, section, {}), *(v.get(section, {}) for v in [*self.variants, *self.per_env.values()])]:
                for key, instead in SET_BY_SPEC.items():
                    if key in table:
                        raise ConfigError(
                            f"{section}.{key} = {table[key]!r} is invalid in an experiment; allowed: leave it out (set by "
                            f"the spec's {instead})"
                        )
        for env_id in dict.fromkeys([*self.envs, *self.per_env]):
            for variant in ["", *(v["name"] for v in self.variants)]:
                for kind in AGENT_KINDS.values():
                    kind.config(self, Cell(env_id, kind.name, 0.0, 0, (env_id,), variant))

    def _check_scenes(self) -> None:
        for where, table in [("scene", self.scene), *((f"scene '{s}'", scenario_overrides(s)) for s in self.scenes())]:
            svo = table.get("svo")
            if isinstance(svo, dict) and "angle_deg" in svo:
                raise ConfigError(
                    f"{where} svo.angle_deg = {svo['angle_deg']!r} is invalid in an experiment; allowed: leave it out (each "
                    "cell's angle comes from svo, --svo or cells)"
                )
        trained_in = [s for s in (self.train_scene, *(v.get("train_scene", "") for v in self.variants)) if s]
        # an env of also_train_on is one of the learners' training envs, not the other agents'
        trained_there = self.also_train_on if all(agent_kind(a).learns for a in self.cell_agents()) else []
        elsewhere = [(a, b) for a in self.envs for b in self.eval_envs if a != b and b not in trained_there]
        if trained_in and elsewhere and not self.eval_scenes:
            raise ConfigError(
                f"eval_envs: cells trained in scene '{trained_in[0]}' on {elsewhere[0][0]} evaluated on {elsewhere[0][1]} need "
                "eval_scenes; allowed: eval_scenes naming the scenes to evaluate in (a training scene does not carry "
                "over to another env)"
            )
        for env_id in self.also_train_on:
            for variant in ["", *(v["name"] for v in self.variants if v.get("train_scene"))]:
                try:
                    if self.train_scene_of(variant):
                        with_scene({}, self.train_scene_of(variant), env_id)
                    resolved_env_config(env_id, env_config(env_id, self.training_overrides(variant), 0.0))
                except ConfigError as exc:
                    raise ConfigError(f"also_train_on: {env_id} in the training scene: {exc}") from None
        for env_id in dict.fromkeys([*self.envs, *(self.eval_envs or self.also_train_on)]):  # every env a cell is evaluated on
            for variant in ["", *(v["name"] for v in self.variants if v.get("train_scene"))]:
                trained_on = self.train_scene_of(variant)
                if trained_on:
                    with_scene({}, trained_on, env_id)  # a highway env would drop its sumo keys
                overrides = self.training_overrides(variant)
                resolved_env_config(env_id, env_config(env_id, overrides, 0.0))  # every config error, up front
                scenes = []
                for source in self.eval_scenes or [trained_on]:
                    try:
                        scenes += self.evaluation_scenes(overrides, env_id, variant, only=source if self.eval_scenes else None)
                        resolved_env_config(env_id, env_config(env_id, scenes[-1][1], 0.0))
                    except ConfigError as exc:
                        raise ConfigError(f"eval_scenes: scene '{source}' on {env_id}: {exc}") from None
                refuse_same_scenes(self.eval_scenes or [scene_name(trained_on)], scenes, env_id)

    def _check_cells(self) -> None:
        cells: dict[str, Cell] = {}
        for cell in self.expand():
            agent_kind(cell.agent).check(self, cell)
            if cell.key in cells:
                first = cells[cell.key]
                raise ConfigError(
                    f"cells: {first.label} at {first.svo_deg:g} deg and {cell.label} at {cell.svo_deg:g} deg on {cell.env_id}, "
                    f"seed {cell.seed}, have the same content (agent, angle, hyperparameters, training scene); allowed: "
                    "cells that differ (one of them would run twice)"
                )
            cells[cell.key] = cell
            repeated = [a for i, a in enumerate(cell.angles) if a in cell.angles[:i]]
            if repeated:
                raise ConfigError(
                    f"cells: {cell.label} at {repeated[0]:g} deg twice is invalid; allowed: distinct angles for an agent "
                    "(its rows would be counted twice)"
                )

    def expand(self) -> list[Cell]:
        every = [v["name"] for v in self.variants] or [""]
        pairs = [(c["agent"], c["svo"], c.get("variant")) for c in self.cells] or [
            (a, s, None) for a in self.agents for s in self.svo
        ]
        angles: dict[str, tuple[float, ...]] = {}  # an all-angle agent's angles, in the order given
        for agent, svo, _ in pairs:
            if agent_kind(agent).all_angles:
                angles[agent] = (*angles.get(agent, ()), svo)
        runs = []  # (agent, angle, eval_svo, variants): an all-angle agent once, where it first appears
        for agent, svo, variant in pairs:
            kind = agent_kind(agent)
            variants = [variant] if variant else every if kind.learns else [""]
            if not kind.all_angles:
                runs.append((agent, svo, (), variants))
            elif svo == angles[agent][0]:
                runs.append((agent, svo, angles[agent], variants))
        cells = [
            Cell(env_id, agent, svo, seed, tuple(self.eval_envs) or (env_id, *also), variant, eval_svo, also)
            for env_id in self.envs
            for agent, svo, eval_svo, variants in runs
            for variant in variants
            for seed in (self.seeds if agent_kind(agent).learns else self.seeds[:1])  # a rule is the same at every seed
            for also in [tuple(self.also_train_on) if agent_kind(agent).learns else ()]
        ]
        return [replace(cell, key=content_key(self.cell_content(cell))) for cell in cells]

    def cell_agents(self) -> list[str]:
        """The agents of its cells: the explicit cells' where it has any, else ``agents``."""
        return [c.get("agent", "") for c in self.cells] if self.cells else self.agents

    def cell_content(self, cell: Cell) -> dict:
        """What defines a cell: its training env, agent, exact angle (an all-angle cell: its angles),
        seed (learning agents), its kind's hyperparameters and its training scene's resolved keys
        (and each other env it trains on, with its keys there). Not its variant's name: two names
        for one content are one cell."""
        kind = agent_kind(cell.agent)
        overrides = kind.env_config(self.training_overrides(cell.variant))
        content = {"env_id": cell.env_id, "agent": cell.agent, "svo_deg": float(cell.svo_deg), "angles": list(cell.angles),
                   "seed": cell.seed if kind.learns else None, "scene": scene_keys(cell.env_id, overrides), **kind.content(self, cell)}  # fmt: skip
        if cell.also_train_on:  # absent otherwise: the cells of before keep their keys
            content["also_train_on"] = [{"env_id": e, "scene": scene_keys(e, overrides)} for e in cell.also_train_on]
        return content

    def scenes(self) -> list[str]:
        """The scene files the spec names."""
        trained = [v.get("train_scene", "") for v in self.variants]
        return list(dict.fromkeys(s for s in (self.train_scene, *trained, *self.eval_scenes) if s))

    def variant(self, name: str) -> dict:
        """The variant table named `name` ({} for none)."""
        return next((v for v in self.variants if v["name"] == name), {})

    def train_scene_of(self, variant: str = "") -> str:
        """The scene file a cell of `variant` trains on: the variant's train_scene, else the spec's."""
        return self.variant(variant).get("train_scene") or self.train_scene

    def training_overrides(self, variant: str = "") -> dict:
        """The env config a cell of `variant` trains on: its scene file's keys, then the scene table's."""
        source = self.train_scene_of(variant)
        return merge_tables(scenario_overrides(source), self.scene) if source else self.scene

    def evaluation_scenes(self, overrides: dict, env_id: str, variant: str = "", only: str | None = None) -> list[tuple[str, dict]]:
        """(scene name, env config) of each scene the cells are evaluated on, from the training
        config `overrides`: the training scene itself, or each of eval_scenes over the env's
        default scene (with the spec's scene table and the agent's sections of `overrides`)."""
        if not self.eval_scenes:
            return [(scene_name(self.train_scene_of(variant)), overrides)]
        base = merge_tables(agent_sections(overrides), self.scene)
        return [(scene_name(s), with_scene(base, s, env_id)) for s in ([only] if only else self.eval_scenes)]

    def evaluations_of(self, cell: Cell) -> list[tuple[str, str, dict]]:
        """(eval env, scene name, env config) of each evaluation of `cell`: on an env it trained on,
        its training config there or each eval scene; on another env, its task's sections there."""
        kind = agent_kind(cell.agent)
        overrides = self.training_overrides(cell.variant)
        config = env_config(cell.env_id, overrides, cell.svo_deg)
        task = task_config(resolved_env_config(cell.env_id, kind.env_config(config)))

        def trained_config(eval_env: str) -> dict:
            return env_config(eval_env, overrides, cell.svo_deg) if eval_env in cell.train_envs else task

        return [(eval_env, scene, scene_config) for eval_env in cell.eval_envs
                for scene, scene_config in self.evaluation_scenes(trained_config(eval_env), eval_env, cell.variant)]  # fmt: skip

    def overrides(self, cell: Cell, section: str) -> dict:
        """The hyperparameter overrides of `section` (a spec table such as "dqn") for `cell`: the
        spec's, its training env's (``per_env``), then its variant's."""
        per_env = self.per_env.get(cell.env_id, {}).get(section, {})
        return {**getattr(self, section, {}), **per_env, **self.variant(cell.variant).get(section, {})}  # a kind's own table: in variants

    def score(self, episodes: list[dict], returns: list[float]) -> tuple:
        """How a validation ranks a network (``validation_score``), compared element by element."""
        mean_return = float(np.mean(returns))
        if self.validation_score == "return":
            return (mean_return,)
        success, collisions = float(np.mean([m["success"] for m in episodes])), float(np.mean([m["collision"] for m in episodes]))
        return (float(success >= self.validation_min_success), -collisions, mean_return)


def _refuse_repeats(key: str, values: list, why: str = "a cell would run twice") -> None:
    seen = set()
    for value in values:
        if value in seen:
            raise ConfigError(f"{key} = {values!r} is invalid; allowed: distinct values ({value!r} repeats; {why})")
        seen.add(value)


def load_spec(path: str | Path) -> ExperimentSpec:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"experiment spec {path}: file not found")
    data = load_toml(path, "experiment spec")
    known = schema_of(ExperimentSpec)
    for key in data:
        if key not in known and key not in DEPRECATED_KEYS:
            raise ConfigError(f"unknown key '{key}' in {path.name}; allowed: {', '.join(sorted(known))}")
    for old, new in DEPRECATED_KEYS.items():
        if old in data:
            if new in data:
                raise ConfigError(f"'{old}' and '{new}' in {path.name} are one key given twice; allowed: '{new}' alone")
            deprecated(f"'{old}' in {path.name}", f"'{new}'")
            data[new] = data.pop(old)
    data.setdefault("name", path.stem)
    return ExperimentSpec(**data)
