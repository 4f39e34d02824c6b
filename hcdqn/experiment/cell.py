"""One cell: train its agent (for a learning kind), then evaluate it in every evaluation scene."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable

from hcdqn.experiment.configs import (
    env_config,
    resolved_env_config,
    scene_identity,
    scene_name,
    task_config,
)
from hcdqn.experiment.evaluation import (
    EPISODE_SEED_BASES,
    evaluate_cell,
    evaluation_record,
)
from hcdqn.experiment.folder import CellFolder
from hcdqn.experiment.kinds import Training, agent_kind
from hcdqn.experiment.spec import Cell, ExperimentSpec


def run_cell(
    cell: Cell, spec: ExperimentSpec, out: Path, progress: Callable[[int], None] | None = None, resume: bool = False,
    device: str = "cpu",
) -> dict:
    """Train (for learning agents) and evaluate one cell. Returns its records for the store
    (``ExperimentRunner.record``); raises on failure.

    With `resume`, a DQN continues from the cell's last checkpoint (written every
    ``checkpoint_interval`` steps): its step count and epsilon go on, and its training log goes on
    from the episodes that checkpoint had seen."""
    start = time.perf_counter()
    kind = agent_kind(cell.agent)
    folder = CellFolder.of(out, cell.run_id).create()
    config = env_config(cell.env_id, spec.training_overrides(cell.variant), cell.svo_deg)
    runs_in = kind.env_config(config)  # config with what the kind adds (SUMO's driver)
    resolved = resolved_env_config(cell.env_id, runs_in)
    run_info = {"cell": asdict(cell), "run_id": cell.run_id, "cell_key": cell.key, "train_scene": scene_name(spec.train_scene_of(cell.variant)),
                "task_config": task_config(resolved), "config": config}  # fmt: skip
    also = {env_id: env_config(env_id, spec.training_overrides(cell.variant), cell.svo_deg) for env_id in cell.also_train_on}
    if also:
        run_info["also_train_configs"] = also
    job = Training(cell, spec, runs_in, resolved, folder, run_info, progress, resume, device, tuple(map(kind.env_config, also.values())))
    policy, training_rows = kind.train(job)
    folder.write_info(run_info)
    evaluations, seed_base = [], EPISODE_SEED_BASES[spec.episode_seeds]
    for eval_env, scene, scene_config in spec.evaluations_of(cell):
        rows = evaluate_cell(kind, cell, policy, eval_env, scene_config, spec.eval_episodes, folder.path, seed_base, scene=scene,
                             tag_scene=bool(spec.eval_scenes))  # fmt: skip
        identity = scene_identity(eval_env, scene, kind.env_config(scene_config))
        evaluations.append(evaluation_record(cell, eval_env, identity, spec.eval_episodes, seed_base, rows))
    return {"cell_key": cell.key, "run_id": cell.run_id, "evaluations": evaluations, "training": training_rows,
            "wall_s": time.perf_counter() - start}  # fmt: skip
