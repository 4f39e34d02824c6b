"""Experiments: agents x SVO angles x seeds x envs, each cell trained then evaluated.

A results folder holds ``results.sqlite`` (``hcdqn.store``: every cell, evaluation and
episode, and what ran), the CSVs exported from it (``episodes.csv``, ``training.csv``,
``summary.csv``, ``cells.csv``), ``config.json`` and ``cells/<run_id>/`` (``folder``). A cell is
named by its content (``Cell.key``): a cell's rows are committed together when it completes, so
``resume`` skips the completed cells and nothing else is ever deleted.

spec        the spec and its cells         kinds       what each agent kind does
configs     env configs and scenes         evaluation  lockstep episodes and their rows
cell        one cell, trained and evaluated
runner      the whole experiment, resumable
folder      a cell's folder                saved       ``hcdqn evaluate`` of a saved cell
sb3_kinds   stable-baselines3 agent kinds  benchmark   ``hcdqn benchmark`` (policies, edge_cases, leaderboard)
"""

from hcdqn.experiment.cell import run_cell
from hcdqn.experiment.configs import (
    DEFAULT_SCENE,
    env_config,
    make_env,
    resolved_env_config,
    scene_name,
)
from hcdqn.experiment.evaluation import (
    EVAL_SEED_BASE,
    VALIDATION_SEED_BASE,
    evaluate,
    evaluate_cell,
    play_episodes,
    run_episode,
)
from hcdqn.experiment.folder import CellFolder
from hcdqn.experiment.kinds import AGENT_KINDS, AgentKind, agent_kind, register
from hcdqn.experiment.sb3_kinds import SB3_KINDS  # noqa: F401  (registers sb3-ppo, sb3-dqn, sb3-qrdqn)
from hcdqn.experiment.runner import ExperimentRunner, format_error, resolved_experiment
from hcdqn.experiment.saved import evaluate_run
from hcdqn.experiment.spec import Cell, ExperimentSpec, load_spec

__all__ = [
    "AGENT_KINDS", "AgentKind", "Cell", "CellFolder", "DEFAULT_SCENE", "EVAL_SEED_BASE", "ExperimentRunner", "ExperimentSpec",
    "VALIDATION_SEED_BASE", "agent_kind", "env_config", "evaluate", "evaluate_cell", "evaluate_run", "format_error", "load_spec",
    "make_env", "register", "resolved_env_config", "resolved_experiment", "play_episodes", "run_cell", "run_episode", "scene_name",
]  # fmt: skip
