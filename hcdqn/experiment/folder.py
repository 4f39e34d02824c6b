"""A cell's folder, ``RESULTS/cells/<run_id>/``, and the one place that knows its layout:

run.json                 what the cell is (its cell, key, scene, configs and hyperparameters)
agent.pt, agent_best.pt  a DQN's last checkpoint (with its replay buffer, for --resume) and its
                         best-validated network, the one evaluated
qtable.npz               a Q-table and its state-action visit counts
training.csv             the live training log (the store holds the committed one)
trajectory_<tag>.csv     the first evaluation episode of each evaluation, and
eval_visits_<tag>.npy    its state-action visit counts
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import pandas as pd

from hcdqn.agents.training import EpisodeLog
from hcdqn.errors import ConfigError
from hcdqn.registration import ENV_IDS
from hcdqn.results import TRAINING_COLUMNS, CsvAppender, atomic_write_text, env_of_unnamed_rows

CELLS = "cells"


class CellFolder:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    @classmethod
    def of(cls, results: str | Path, run_id: str) -> CellFolder:
        return cls(Path(results) / CELLS / run_id)

    @classmethod
    def all_in(cls, results: str | Path) -> Iterator[CellFolder]:
        """The cell folders of a results folder that have a run.json, by name."""
        for run_json in sorted((Path(results) / CELLS).glob("*/run.json")):
            yield cls(run_json.parent)

    @property
    def run_json(self) -> Path:
        return self.path / "run.json"

    @property
    def checkpoint(self) -> Path:
        return self.path / "agent.pt"

    @property
    def best_network(self) -> Path:
        return self.path / "agent_best.pt"

    @property
    def evaluated_checkpoint(self) -> Path:
        """The network a DQN is evaluated with: its best-validated one, else its last."""
        return self.best_network if self.best_network.exists() else self.checkpoint

    @property
    def qtable(self) -> Path:
        return self.path / "qtable.npz"

    @property
    def training_csv(self) -> Path:
        return self.path / "training.csv"

    def create(self) -> CellFolder:
        self.path.mkdir(parents=True, exist_ok=True)
        return self

    def write_info(self, info: dict) -> None:
        atomic_write_text(self.run_json, json.dumps(info, indent=2, default=str))

    def info(self, agents: tuple[str, ...] | None = None) -> dict:
        """Its run.json, checked: JSON with a cell of an agent in `agents` (None: any) on a known env, a
        task config and a plain run id; anything else gets one line naming the file."""
        if not self.run_json.is_file():
            raise ConfigError(f"run {self.path}: no run.json (expected a folder RESULTS/cells/<run_id>)")
        try:
            info = json.loads(self.run_json.read_bytes().decode("utf-8"))
        except UnicodeDecodeError:
            raise ConfigError(f"{self.run_json}: not UTF-8 text; allowed: a run.json as hcdqn wrote it") from None
        except json.JSONDecodeError as exc:
            raise self._damaged(f"not JSON: {exc}") from None
        except OSError as exc:
            raise ConfigError(f"{self.run_json}: cannot be read ({exc.strerror or exc})") from None
        cell = info.get("cell") if isinstance(info, dict) else None
        if not isinstance(cell, dict) or not isinstance(cell.get("agent"), str):
            raise self._damaged("no cell.agent")
        if not isinstance(info.get("task_config"), dict):
            raise self._damaged("no task_config table")
        try:
            float(cell["svo_deg"]), int(cell["seed"]), [float(angle) for angle in cell.get("eval_svo", ())]
        except (KeyError, TypeError, ValueError) as exc:
            raise self._damaged(f"cell: {type(exc).__name__}: {exc}") from None
        run_id = info.get("run_id")
        if not isinstance(run_id, str) or run_id in ("", ".", "..") or Path(run_id).name != run_id or "\\" in run_id:
            raise self._damaged(f"run_id = {run_id!r} is not a plain name")
        if agents is not None and cell["agent"] not in agents:
            raise ConfigError(f"{self.run_json}: agent = {cell['agent']!r} is invalid; allowed: one of {', '.join(agents)}")
        if cell.get("env_id") not in ENV_IDS:
            raise ConfigError(f"{self.run_json}: env_id = {cell.get('env_id')!r} is invalid; allowed: one of {', '.join(ENV_IDS)}")
        observed = info["task_config"].get("observation")  # the whole section, with every key, since layouts were versioned
        if isinstance(observed, dict):
            observed.setdefault("layout", 1)  # saved before: layout 1
            if isinstance(info.get("config"), dict):  # the user's keys, which a cell is rebuilt from: its own layout,
                info["config"].setdefault("observation", {}).setdefault("layout", observed["layout"])  # not today's default
        return info

    def _damaged(self, why: str) -> ConfigError:
        return ConfigError(f"{self.run_json}: damaged ({why}); allowed: the run.json hcdqn wrote (rerun the cell)")

    def training_log(self, run_id: str, svo_deg: float, env_ids: tuple[str, ...], rows: list[dict] = ()) -> TrainingLog:
        return TrainingLog(run_id, svo_deg, env_ids, self.training_csv, rows)

    def logged_rows(self, episodes: int, env_ids: tuple[str, ...]) -> list[dict] | None:
        """The first `episodes` rows of the live training log (written before a checkpoint that had
        seen `episodes` episodes), or None where it has fewer; a log from before rows named their
        env gets ``env_of_unnamed_rows(env_ids)``."""
        try:
            rows = pd.read_csv(self.training_csv, nrows=episodes, dtype={"run_id": str, "env_id": str}).to_dict("records")
        except (OSError, ValueError, pd.errors.ParserError):
            return None
        if len(rows) != episodes:
            return None
        if list(rows[0]) == TRAINING_COLUMNS:
            return rows
        if list(rows[0]) == [c for c in TRAINING_COLUMNS if c != "env_id"]:  # logged before rows named their env
            env_id = env_of_unnamed_rows(env_ids)
            return [{c: env_id if c == "env_id" else row[c] for c in TRAINING_COLUMNS} for row in rows]
        return None


class TrainingLog:
    """A cell's training rows: kept in memory, and appended to its training.csv as a live log,
    which starts with `rows` (a resumed cell's, ``CellFolder.logged_rows``)."""

    def __init__(self, run_id: str, svo_deg: float, env_ids: tuple[str, ...], path: Path, rows: list[dict] = ()) -> None:
        self.run_id, self.svo_deg = run_id, svo_deg  # the env's angle, for an episode of no angle of its own
        self.env_ids = env_ids  # the trainer's vector env i runs env_ids[i % len(env_ids)]
        self.rows = list(rows)
        self.file = CsvAppender(path, TRAINING_COLUMNS, self.rows)

    def __call__(self, log: EpisodeLog) -> None:
        row = {"run_id": self.run_id, "env_id": self.env_ids[log.env_index % len(self.env_ids)], "step": log.step,
               "episode": log.episode, "svo_deg": self.svo_deg if log.svo_deg is None else log.svo_deg, "return": log.ret,
               "collision": log.collision, "length": log.length, "epsilon": log.epsilon, "loss": log.loss, "q_mean": log.q_mean}  # fmt: skip
        self.rows.append(row)
        self.file.write([row])

    def close(self) -> None:
        self.file.close()
