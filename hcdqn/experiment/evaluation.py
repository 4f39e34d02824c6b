"""Greedy evaluation: episodes on the shared seeds, envs stepped in lockstep, and the rows and
store records they give."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import gymnasium as gym
import numpy as np
import pandas as pd

from hcdqn.discretiser import StateDiscretiser
from hcdqn.experiment.configs import (
    crossing_env,
    env_config,
    make_env,
    resolved_env_config,
)
from hcdqn.registration import BACKENDS
from hcdqn.store import content_key
from hcdqn.svo import svo_mix
from hcdqn.video import record_video

if TYPE_CHECKING:
    from hcdqn.experiment.kinds import AgentKind
    from hcdqn.experiment.spec import Cell

EVAL_SEED_BASE = 1_000_000  # evaluation episode i uses seed EVAL_SEED_BASE + i, the same for every cell
VALIDATION_SEED_BASE = 2_000_000  # DQN validation episodes (best-checkpoint selection), disjoint from evaluation
RECIPE_SEED_BASE = 3_000_000  # episode_seeds = "validation": for choosing recipes, disjoint from both
EPISODE_SEED_BASES = {"evaluation": EVAL_SEED_BASE, "validation": RECIPE_SEED_BASE}


def validation_seed_base(episode_set: int, episodes: int) -> int:
    """The first seed of validation episode set `episode_set` of `episodes` episodes: consecutive
    sets, within the validation seeds (they repeat after about a million episodes)."""
    return VALIDATION_SEED_BASE + episode_set * episodes % (RECIPE_SEED_BASE - VALIDATION_SEED_BASE - episodes + 1)
Act = Callable[[list[int], np.ndarray], np.ndarray]  # (indices of the runs or episodes still going, their observations) -> actions


def split(total: int, parts: int) -> list[int]:
    """`total` in `parts` counts as equal as they go, the larger ones first."""
    return [total // parts + (i < total % parts) for i in range(parts)]


def run_episode(env: gym.Env, policy, seed: int) -> dict:
    """One episode of `policy` from ``reset(seed)``; its metrics."""
    obs, info = env.reset(seed=seed)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        done = terminated or truncated
    return info["metrics"]


def act_in_blocks(act: Callable[..., np.ndarray], block: int, *columns: np.ndarray) -> np.ndarray:
    """`act` on aligned arrays `columns` (a row per observation) in blocks of `block` rows, the last
    padded with zeros: a network's last bits depend on its batch's rows, so a fixed block keeps each
    row's action whatever is played beside it."""
    n = len(columns[0])
    rows = -(-n // block) * block
    padded = []
    for column in columns:
        padded.append(np.zeros((rows, *column.shape[1:]), dtype=column.dtype))
        padded[-1][:n] = column
    return np.concatenate([act(*(p[i : i + block] for p in padded)) for i in range(0, rows, block)])[:n]


def play_episodes(act: Act, envs: list[gym.Env], episodes: int, seed_base: int, options: list[dict] | None = None) -> list[dict]:
    """The metrics of `episodes` greedy episodes (episode i: seed `seed_base` + i, and reset
    options `options[i]` if given), in episode order, played on `envs` in lockstep: each env takes
    the next episode when it finishes one, and `act(episode indices, observations)` acts for the
    episodes still going, in one call."""
    if episodes and not envs:
        raise ValueError("play_episodes needs at least one env")
    if options is not None and len(options) != episodes:
        raise ValueError(f"play_episodes got {len(options)} reset options for {episodes} episodes")

    def reset(env: gym.Env, i: int) -> np.ndarray:
        return env.reset(seed=seed_base + i, options=options[i] if options is not None else None)[0]

    playing, obs, results = [], [], {}
    for env in envs[:episodes]:
        playing.append(len(playing))
        obs.append(reset(env, playing[-1]))
    slots = list(range(len(playing)))  # the envs still playing
    following = len(playing)
    while slots:
        actions = act([playing[k] for k in slots], np.stack([obs[k] for k in slots]))
        if len(actions) != len(slots):
            raise ValueError(f"act gave {len(actions)} actions for {len(slots)} observations")
        for k, action in zip(list(slots), actions):
            obs[k], _, terminated, truncated, info = envs[k].step(int(action))
            if terminated or truncated:
                results[playing[k]] = info["metrics"]
                if following < episodes:
                    playing[k], following = following, following + 1
                    obs[k] = reset(envs[k], playing[k])
                else:
                    slots.remove(k)
    return [results[i] for i in range(episodes)]


class EvaluationRun:
    """One env's evaluation episodes: their metrics, the first one's trajectory (a row per
    pedestrian, or one without, per policy step) and the state-action visit counts."""

    def __init__(self, env: gym.Env, tag: str) -> None:
        self.env, self.tag = env, tag
        self.discretiser = StateDiscretiser(crossing_env(env).config)
        self.visits = np.zeros((self.discretiser.n_states, int(env.action_space.n)), dtype=np.int64)
        self.results, self.trajectory = [], []
        self.obs = None

    def reset(self, seed: int) -> None:
        self.obs, _ = self.env.reset(seed=seed)

    def step(self, action: int) -> bool:
        """One policy step; True when the episode ended."""
        self.visits[self.discretiser.state(self.obs), action] += 1
        self.obs, _, terminated, truncated, info = self.env.step(action)
        if not self.results:
            snap = crossing_env(self.env).last_snapshot
            ego = {"time_s": snap.time_s, "ego_s": snap.ego.s, "ego_speed": snap.ego.speed}
            rows = [{**ego, "ped": p.id, "ped_s": snap.ego.s + p.lon, "ped_lat": p.lat} for p in snap.pedestrians]
            self.trajectory += rows or [{**ego, "ped": "", "ped_s": math.nan, "ped_lat": math.nan}]
        if terminated or truncated:
            self.results.append(info["metrics"])
        return terminated or truncated

    def save(self, cell_dir: Path) -> None:
        pd.DataFrame(self.trajectory).to_csv(cell_dir / f"trajectory_{self.tag}.csv", index=False)
        np.save(cell_dir / f"eval_visits_{self.tag}.npy", self.visits)


def run_lockstep(act: Act, runs: list[EvaluationRun], episodes: int, seed_base: int) -> None:
    """`episodes` episodes on every run's env (episode i: seed `seed_base` + i), the envs stepped
    together: `act(indices, observations)` acts for the runs still going, in one call."""
    for run in runs:
        run.reset(seed_base)
    active = list(range(len(runs)))
    while active:
        actions = act(active, np.stack([runs[k].obs for k in active]))
        for k, action in zip(list(active), actions):
            run = runs[k]
            if run.step(int(action)):
                if len(run.results) < episodes:
                    run.reset(seed_base + len(run.results))
                else:
                    active.remove(k)


def evaluate(
    act: Act, env_id: str, configs: list[dict], tags: list[str], episodes: int, seed_base: int = EVAL_SEED_BASE,
    cell_dir: Path | None = None, video_dir: Path | None = None,
) -> list[list[dict]]:  # fmt: skip
    """The metrics of `episodes` greedy episodes in each of `configs` (episode i: seed `seed_base`
    + i), the envs stepped together; on SUMO, which runs one libsumo simulation per process, one
    after another. `video_dir` records each env's first episode; `cell_dir` gets its trajectory
    and visit counts, named by its tag."""
    groups = [[i] for i in range(len(configs))] if BACKENDS[env_id] == "sumo" else [list(range(len(configs)))]
    results = [None] * len(configs)
    for group in groups:
        with contextlib.ExitStack() as cleanup:
            runs = []
            for i in group:
                env = make_env(env_id, configs[i], render_mode="rgb_array" if video_dir else None)
                env = record_video(env, video_dir, episodes=1, name_prefix=tags[i]) if video_dir else env
                cleanup.callback(env.close)  # the recorder's close writes its video
                runs.append(EvaluationRun(env, tags[i]))
            run_lockstep(lambda active, obs, group=group: act([group[k] for k in active], obs), runs, episodes, seed_base)
        for i, run in zip(group, runs):
            results[i] = run.results
            if cell_dir is not None:
                run.save(cell_dir)
    return results


def evaluate_cell(
    kind: AgentKind, cell: Cell, policy, env_id: str, config: dict, episodes: int, cell_dir: Path | None = None,
    seed_base: int = EVAL_SEED_BASE, run_id: str | None = None, video_dir: Path | None = None, scene: str = "default",
    tag_scene: bool = False,
) -> list[dict]:  # fmt: skip
    """``episodes.csv`` rows of `policy` (the cell's) on `env_id` in `scene` at each of the cell's angles.

    An agent that acts the same at every angle (``kind.angle_blind``) plays once; every row's
    return is its episode's return at the row's angle, mixed from ``return_ego`` and
    ``return_ped``. With `tag_scene`, the trajectory and visit files are named by the scene too."""
    resolved = resolved_env_config(env_id, kind.env_config(env_config(env_id, config, cell.svo_deg)))
    policy = kind.policy_in(policy, resolved)
    played = (cell.svo_deg,) if kind.angle_blind else cell.angles
    base_tag = f"{env_id}_{scene}" if tag_scene else env_id
    tags = [f"{base_tag}_svo{angle:g}" if len(played) > 1 else base_tag for angle in played]
    configs = [kind.env_config(env_config(env_id, config, angle)) for angle in played]
    angles = np.asarray(played, dtype=np.float64)
    per_run = evaluate(lambda runs, obs: kind.act(policy, obs, angles[runs]), env_id, configs, tags, episodes, seed_base,
                       cell_dir, video_dir)  # fmt: skip
    rows = []
    for angle in cell.angles:
        results = per_run[0 if kind.angle_blind else played.index(angle)]
        returns = [{**m, "return": svo_mix(m["return_ego"], m["return_ped"], angle)} for m in results]
        rows += cell.episode_rows(env_id, returns, angle, run_id, scene)
    return rows


def evaluation_record(cell: Cell, env_id: str, scene: dict, episodes: int, seed_base: int, rows: list[dict]) -> dict:
    """An evaluation for the store, without its source (``with_source`` adds it and the key)."""
    return {"cell_key": cell.key, "run_id": cell.run_id, "env_id": env_id, "scene": scene, "episodes": episodes,
            "seed_base": seed_base, "angles": list(cell.angles), "rows": rows}  # fmt: skip


def with_source(evaluation: dict, source: str) -> dict:
    """`evaluation` of a cell from `source` (another results folder's store id; "" for a cell of
    the folder written): its identity is the cell, its source, the env, the scene, the episode
    count, the seed base and the angles, so the same run gives the same keys in any folder."""
    content = {k: evaluation[k] for k in ("cell_key", "env_id", "episodes", "seed_base", "angles")}
    content.update(source=source, scene_id=evaluation["scene"]["scene_id"])
    return {**evaluation, "source": source, "content": content, "eval_key": content_key(content)}
