"""Saved cells: ``hcdqn evaluate`` of a cell folder on any env and scene."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import torch

from hcdqn.errors import ConfigError
from hcdqn.experiment.configs import (
    DEFAULT_SCENE,
    agent_sections,
    env_config,
    resolved_env_config,
    scene_identity,
    scene_name,
    with_scene,
)
from hcdqn.experiment.evaluation import (
    EVAL_SEED_BASE,
    evaluate_cell,
    evaluation_record,
    with_source,
)
from hcdqn.experiment.folder import CellFolder
from hcdqn.experiment.kinds import AGENT_KINDS, agent_kind
from hcdqn.experiment.spec import Cell
from hcdqn.interface import action_space, observation_space
from hcdqn.registration import ENV_IDS
from hcdqn.results import ensure_writable
from hcdqn.store import STORE_NAME, ResultsStore, content_key


def evaluate_run(
    run_dir: Path, env_id: str, episodes: int, out: str | Path, video: str | None = None, scene: str | None = None,
    command: list[str] | None = None,
) -> pd.DataFrame:
    """``hcdqn evaluate``: a saved cell on any env, in its training scene or in `scene` (over the
    env's default scene, with the agent's sections of its training config), for every agent kind.
    Its rows replace those of the same evaluation in one transaction; another run's cell, or
    another scene, is another evaluation."""
    if env_id not in ENV_IDS:
        raise ConfigError(f"--env = {env_id!r} is invalid; allowed: one of {', '.join(ENV_IDS)}")
    folder = CellFolder(run_dir)
    info = folder.info(tuple(AGENT_KINDS))
    saved = info["cell"]
    kind = agent_kind(saved["agent"])
    cell = Cell(saved["env_id"], saved["agent"], float(saved["svo_deg"]), int(saved["seed"]), (env_id,), saved.get("variant", ""),
                tuple(saved.get("eval_svo", ())), tuple(saved.get("also_train_on", ())), key=info.get("cell_key") or content_key(info))  # fmt: skip
    kind.check_env(env_id)
    trained = info.get("also_train_configs", {}).get(env_id) or info.get("config", info["task_config"])  # its config where it trained
    trained_in = info.get("train_scene", DEFAULT_SCENE)
    if not scene and env_id not in cell.train_envs and trained_in != DEFAULT_SCENE:
        raise ConfigError(
            f"--scene is needed to evaluate a cell trained in scene '{trained_in}' on {'+'.join(cell.train_envs)} on {env_id}; allowed: "
            f"--scene naming a scene of {env_id} (a training scene does not carry over to another env)"
        )
    scene_file = scene
    if scene_file:
        task, scene = with_scene(agent_sections(trained), scene_file, env_id), scene_name(scene_file)
    else:
        task, scene = (trained if env_id in cell.train_envs else info["task_config"]), trained_in
    resolved = resolved_env_config(env_id, kind.env_config(env_config(env_id, task, cell.svo_deg)))
    torch.set_num_threads(1)  # hcdqn's default: one thread per process
    policy = kind.load(folder, info, observation_space(resolved), action_space(resolved))
    store = ResultsStore.open(ensure_writable(out), "evaluations")
    try:
        identity = scene_identity(env_id, scene, kind.env_config(task))
        source = source_of(folder.path)
        evaluation = with_source({**evaluation_record(cell, env_id, identity, episodes, EVAL_SEED_BASE, []), "run_id": info["run_id"]},
                                 "" if source == store.store_id else source)  # fmt: skip
        store.check_evaluation(evaluation)  # before its episodes run
        evaluation["rows"] = evaluate_cell(kind, cell, policy, env_id, task, episodes, run_id=info["run_id"],
                                           video_dir=Path(video) if video else None, scene=scene)  # fmt: skip
        store.begin_invocation({"evaluate": {"run": str(folder.path.resolve()), "env_id": env_id, "episodes": episodes,
                                             "scene": scene_file, "env_config": resolved, "run_info": info}}, command)  # fmt: skip
        store.record_evaluation(evaluation)
        return store.export()
    finally:
        store.close()


def source_of(cell_dir: Path) -> str:
    """Where a cell folder came from: the store id of its results folder (RESULTS/cells/<run_id>),
    or, for a cell folder without one, its absolute path."""
    path = cell_dir.resolve().parent.parent / STORE_NAME
    if path.is_file():
        store = ResultsStore.open(path.parent, create=False)
        try:
            return store.store_id
        finally:
            store.close()
    return f"folder:{cell_dir.resolve()}"
