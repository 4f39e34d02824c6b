"""A results folder's records: an SQLite database (``results.sqlite``, WAL mode) that is the one
source of truth, and the CSVs every pandas reader uses, rewritten from it after each commit.

- A cell is keyed by its content (``content_key`` of what defines it); its rows, its training
  log and its evaluations enter in one transaction, or not at all.
- An evaluation is keyed by the cell, where the cell came from, the env, the scene, the episode
  count and the seed base. Evaluating the same thing again replaces its rows in one transaction:
  the old rows stay until the new ones are committed.
- A scene is a name for display and a hash of its resolved keys (``scene_id``); one scene has
  one name in a folder, and two scenes of one name are told apart by their ids.
- Every command that writes records what ran: the code version, the command line and its
  resolved configuration (``invocations``).

The driver process is the only writer of an experiment (its workers send their rows back);
several ``hcdqn evaluate`` commands may write into one folder at once.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import math
import sqlite3
import sys
import uuid
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from hcdqn.errors import ConfigError
from hcdqn.results import EPISODE_COLUMNS, TRAINING_COLUMNS, atomic_write_text, code_version, env_of_unnamed_rows, package_versions, summarize

STORE_NAME = "results.sqlite"
SCHEMA_VERSION = "5"  # 2: the scene column (was scenario), the training rows' svo_deg; 3: episodes' hidden_steps; 4: red_light_runs;
# 5: the training rows' env_id
EPISODE_COLUMNS_ADDED = {"3": "hidden_steps", "4": "red_light_runs"}  # schema -> the episode column it added
KINDS = ("experiment", "evaluations")  # a folder of `run`/`compare`/`train`, or of `evaluate` alone
TEXT_COLUMNS = ("run_id", "eval_id", "env_id", "backend", "agent", "scene", "scene_id")  # never parsed as numbers
CELLS_COLUMNS = ["run_id", "status", "error", "wall_s", "finished"]


def canonical(value):
    """`value` as plain JSON data, with each number in one spelling (45 and 45.0 are one angle)."""
    if isinstance(value, dict):
        return {str(k): canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, float, np.integer, np.floating)):
        value = float(value)
        if math.isfinite(value) and value.is_integer() and abs(value) < 2**53:
            return int(value)
        return value if math.isfinite(value) else repr(value)
    if value is None or isinstance(value, str):
        return value
    return str(value)


def content_key(content) -> str:
    """The SHA-256 of `content`'s canonical JSON: the identity of a cell, an evaluation or a scene."""
    text = json.dumps(canonical(content), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


EXACT_COLUMNS = ("svo_deg",)  # identity: stored as given (other floats to 10 decimals, for readable CSVs)


def _row_values(row: dict, columns: list[str]) -> list:
    out = []
    for column in columns:
        value = row.get(column)
        if isinstance(value, (np.floating, np.integer, np.bool_)):
            value = value.item()
        if isinstance(value, float):
            value = None if math.isnan(value) else value if column in EXACT_COLUMNS else round(value, 10)
        out.append(value)
    return out


def _quoted(column: str) -> str:
    return f'"{column}"'


def _columns_sql(columns: list[str]) -> str:
    return ", ".join(f'"{c}" TEXT' if c in TEXT_COLUMNS else f'"{c}"' for c in columns)


SCHEMA_SQL = f"""
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS invocations (
    id INTEGER PRIMARY KEY, started TEXT NOT NULL, command TEXT NOT NULL, code TEXT NOT NULL,
    versions TEXT NOT NULL, resolved TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS cells (
    cell_key TEXT PRIMARY KEY, run_id TEXT NOT NULL UNIQUE, content TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('done', 'failed')), error TEXT, wall_s REAL,
    invocation INTEGER NOT NULL REFERENCES invocations (id), finished TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS scenes (
    env_id TEXT NOT NULL, scene_id TEXT NOT NULL, name TEXT NOT NULL, keys TEXT NOT NULL,
    PRIMARY KEY (env_id, scene_id));
CREATE TABLE IF NOT EXISTS evaluations (
    eval_key TEXT PRIMARY KEY, cell_key TEXT NOT NULL, run_id TEXT NOT NULL, source TEXT NOT NULL,
    env_id TEXT NOT NULL, scene_id TEXT NOT NULL, episodes INTEGER NOT NULL, seed_base INTEGER NOT NULL,
    content TEXT NOT NULL, invocation INTEGER NOT NULL REFERENCES invocations (id), finished TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS episodes (eval_key TEXT NOT NULL REFERENCES evaluations (eval_key), {_columns_sql(EPISODE_COLUMNS)});
CREATE INDEX IF NOT EXISTS episodes_by_evaluation ON episodes (eval_key);
CREATE TABLE IF NOT EXISTS training (cell_key TEXT NOT NULL REFERENCES cells (cell_key), {_columns_sql(TRAINING_COLUMNS)});
CREATE INDEX IF NOT EXISTS training_by_cell ON training (cell_key);
"""


class ResultsStore:
    """The records of one results folder. Open it with ``ResultsStore.open(folder, kind)``."""

    def __init__(self, folder: Path, db: sqlite3.Connection) -> None:
        self.folder, self.db = Path(folder), db
        self.invocation: int | None = None

    # -- opening -----------------------------------------------------------------
    @classmethod
    def open(cls, folder: str | Path, kind: str | None = None, create: bool = True) -> ResultsStore:
        """The store of `folder`: created there (as a folder of `kind`) if `create`, else it must exist.
        An existing store of another kind, or a folder of older hcdqn CSVs, is refused."""
        folder = Path(folder)
        path = folder / STORE_NAME
        if path.is_dir():
            raise ConfigError(f"{path}: is a folder; allowed: hcdqn's results database (move the folder away)")
        exists = path.is_file()
        if not exists:
            if not create:
                raise ConfigError(f"{folder}: no {STORE_NAME}; allowed: a results folder written by hcdqn")
            legacy = [n for n in ("episodes.csv", "summary.csv", "completed.txt") if (folder / n).exists()]
            if legacy:
                raise ConfigError(
                    f"--out {folder}: holds {legacy[0]} of an older hcdqn, without {STORE_NAME}; allowed: a new or empty folder"
                )
        try:
            db = sqlite3.connect(path, timeout=60.0, isolation_level=None)
            db.execute("PRAGMA journal_mode = WAL")
            db.execute("PRAGMA synchronous = FULL")
            db.execute("PRAGMA foreign_keys = ON")
            store = cls(folder, db)
            tables = {name for (name,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if tables and "meta" not in tables:
                raise sqlite3.DatabaseError(f"file is not a database of hcdqn (its tables: {', '.join(sorted(tables))[:80]})")
            with store.transaction():
                for statement in filter(str.strip, SCHEMA_SQL.split(";")):
                    db.execute(statement)  # IF NOT EXISTS: two processes may create one store at once
                store._init_meta(kind)
        except sqlite3.DatabaseError as exc:
            if "not a database" not in str(exc) and "malformed" not in str(exc):
                raise  # a full disk or a file size limit: not the file's fault
            raise ConfigError(f"{path}: not an hcdqn results database ({exc}); allowed: one written by hcdqn (move it away)") from None
        return store

    def _init_meta(self, kind: str | None) -> None:
        meta = self.meta()
        if meta and (any(k not in meta for k in ("schema", "store_id", "kind")) or meta["kind"] not in KINDS):
            raise self.damaged("its meta table lacks the schema, store id or kind")
        if not meta:
            if kind is None:
                raise ConfigError(f"{self.folder}: an empty {STORE_NAME}; allowed: a results folder written by hcdqn")
            for key, value in (("schema", SCHEMA_VERSION), ("store_id", uuid.uuid4().hex), ("kind", kind)):
                self.db.execute("INSERT INTO meta VALUES (?, ?)", (key, value))
            return
        if meta.get("schema") == "1":  # schema 1 named the scene column `scenario` and had no training angle
            if "scenario" in [row[1] for row in self.db.execute("PRAGMA table_info(episodes)")]:
                self.db.execute("ALTER TABLE episodes RENAME COLUMN scenario TO scene")
            if "svo_deg" not in [row[1] for row in self.db.execute("PRAGMA table_info(training)")]:
                # schema 1 logged every return at the cell's own angle (dqn-svo's too): that is its angle
                self.db.execute("ALTER TABLE training ADD COLUMN svo_deg REAL")
                for cell_key, content in self.db.execute("SELECT cell_key, content FROM cells").fetchall():
                    self.db.execute("UPDATE training SET svo_deg = ? WHERE cell_key = ?", (json.loads(content)["svo_deg"], cell_key))
            self.db.execute("UPDATE meta SET value = '2' WHERE key = 'schema'")
            meta["schema"] = "2"
        for version, column in EPISODE_COLUMNS_ADDED.items():  # in order: a store of schema 2 or later gains each
            if meta.get("schema") == str(int(version) - 1):  # episode column added since, NULL (not measured) in its rows
                if column not in [row[1] for row in self.db.execute("PRAGMA table_info(episodes)")]:
                    self.db.execute(f"ALTER TABLE episodes ADD COLUMN {_quoted(column)}")
                self.db.execute("UPDATE meta SET value = ? WHERE key = 'schema'", (version,))
                meta["schema"] = version
        if meta.get("schema") == "4":  # training rows name their env since schema 5
            if "env_id" not in [row[1] for row in self.db.execute("PRAGMA table_info(training)")]:
                self.db.execute('ALTER TABLE training ADD COLUMN "env_id" TEXT')
            for cell_key, content in self.db.execute("SELECT cell_key, content FROM cells").fetchall():
                cell = json.loads(content)
                envs = [cell["env_id"], *(extra["env_id"] for extra in cell.get("also_train_on", []))]
                self.db.execute("UPDATE training SET env_id = ? WHERE cell_key = ? AND env_id IS NULL", (env_of_unnamed_rows(envs), cell_key))
            self.db.execute("UPDATE meta SET value = '5' WHERE key = 'schema'")
            meta["schema"] = "5"
        if meta.get("schema") != SCHEMA_VERSION:
            raise ConfigError(f"{self.folder / STORE_NAME}: schema {meta.get('schema')!r} is from another hcdqn; allowed: {SCHEMA_VERSION}")
        if kind == "experiment" and meta["kind"] != "experiment":
            raise ConfigError(
                f"--out {self.folder}: holds the results of hcdqn evaluate; allowed: a new folder, or the folder of the same experiment"
            )

    def damaged(self, why: str) -> ConfigError:
        return ConfigError(f"{self.folder / STORE_NAME}: damaged ({why}); allowed: a results database as hcdqn wrote it")

    def meta(self) -> dict[str, str]:
        return dict(self.db.execute("SELECT key, value FROM meta").fetchall())

    @property
    def store_id(self) -> str:
        return self.meta()["store_id"]

    def close(self) -> None:
        self.db.close()

    @contextmanager
    def transaction(self):
        """BEGIN IMMEDIATE ... COMMIT, or ROLLBACK on any exception (a kill leaves the last commit)."""
        self.db.execute("BEGIN IMMEDIATE")
        try:
            yield self.db
        except BaseException:
            self.db.execute("ROLLBACK")
            raise
        self.db.execute("COMMIT")

    # -- what ran ------------------------------------------------------------------
    def begin_invocation(self, resolved: dict, command: list[str] | None = None) -> int:
        """Record this command: its code version, command line and resolved configuration."""
        row = (_now(), json.dumps(command if command is not None else sys.argv), json.dumps(code_version()),
               json.dumps(package_versions()), json.dumps(canonical(resolved)))  # fmt: skip
        with self.transaction() as db:
            self.invocation = db.execute(
                "INSERT INTO invocations (started, command, code, versions, resolved) VALUES (?, ?, ?, ?, ?)", row
            ).lastrowid
        return self.invocation

    def experiment(self) -> dict | None:
        """The resolved experiment this folder holds (None before the first run)."""
        text = self.meta().get("experiment")
        try:
            return json.loads(text) if text else None
        except ValueError:
            raise self.damaged("its experiment is not JSON") from None

    def set_experiment(self, resolved: dict) -> None:
        with self.transaction() as db:
            db.execute("INSERT OR REPLACE INTO meta VALUES ('experiment', ?)", (json.dumps(canonical(resolved)),))

    def invocations(self) -> pd.DataFrame:
        return pd.read_sql_query("SELECT * FROM invocations ORDER BY id", self.db)

    # -- cells -----------------------------------------------------------------------
    def done_cells(self) -> set[str]:
        return {k for (k,) in self.db.execute("SELECT cell_key FROM cells WHERE status = 'done'")}

    def record_cell(self, cell_key: str, run_id: str, content: dict, training: list[dict], evaluations: list[dict],
                    wall_s: float) -> None:  # fmt: skip
        """A finished cell, its training log and its evaluations, in one transaction (replacing an earlier run of it)."""
        with self.transaction() as db:
            db.execute("DELETE FROM training WHERE cell_key = ?", (cell_key,))
            db.execute("DELETE FROM cells WHERE cell_key = ?", (cell_key,))
            db.execute("INSERT INTO cells VALUES (?, ?, ?, 'done', NULL, ?, ?, ?)",
                       (cell_key, run_id, json.dumps(canonical(content)), wall_s, self._invocation(), _now()))  # fmt: skip
            columns = ", ".join(map(_quoted, TRAINING_COLUMNS))  # by name: a migrated table has its columns in another order
            db.executemany(f"INSERT INTO training (cell_key, {columns}) VALUES (?, {', '.join('?' * len(TRAINING_COLUMNS))})",
                           [[cell_key, *_row_values(r, TRAINING_COLUMNS)] for r in training])  # fmt: skip
            for evaluation in evaluations:
                self._put_evaluation(db, evaluation)

    def record_failure(self, cell_key: str, run_id: str, content: dict, error: str) -> None:
        """A cell that failed: a row with its error (a done cell of the same content is kept)."""
        with self.transaction() as db:
            if db.execute("SELECT 1 FROM cells WHERE cell_key = ? AND status = 'done'", (cell_key,)).fetchone():
                return
            db.execute("INSERT OR REPLACE INTO cells VALUES (?, ?, ?, 'failed', ?, NULL, ?, ?)",
                       (cell_key, run_id, json.dumps(canonical(content)), error, self._invocation(), _now()))  # fmt: skip

    def failed(self) -> pd.DataFrame:
        return pd.read_sql_query("SELECT run_id, error FROM cells WHERE status = 'failed' ORDER BY run_id", self.db)

    # -- evaluations -----------------------------------------------------------------
    def record_evaluation(self, evaluation: dict) -> None:
        """One evaluation's rows, replacing those of the same evaluation in one transaction."""
        with self.transaction() as db:
            self._put_evaluation(db, evaluation)

    def check_evaluation(self, evaluation: dict) -> None:
        """Refuse `evaluation` (its rows not needed) before it runs, where recording it would be refused."""
        self._refuse_conflicts(self.db, evaluation)

    def _refuse_conflicts(self, db: sqlite3.Connection, evaluation: dict) -> bool:
        """Refuse a second name for a scene of this folder, or a second evaluation of one cell, env and
        scene with other episodes, seeds or source (the summary would pool them). True for a scene
        the folder does not hold yet."""
        scene = evaluation["scene"]
        named = db.execute("SELECT name FROM scenes WHERE env_id = ? AND scene_id = ?", (evaluation["env_id"], scene["scene_id"])).fetchone()
        if named is not None and named[0] != scene["name"]:
            raise ConfigError(
                f"scene '{scene['name']}' on {evaluation['env_id']} is the scene '{named[0]}' of this folder (the same resolved "
                f"keys, scene_id {scene['scene_id'][:12]}); allowed: one name per scene (use '{named[0]}', or another --out)"
            )
        overlap = db.execute(
            "SELECT source, episodes, seed_base FROM evaluations WHERE cell_key = ? AND env_id = ? AND scene_id = ? AND eval_key != ?",
            (evaluation["cell_key"], evaluation["env_id"], scene["scene_id"], evaluation["eval_key"]),
        ).fetchone()
        if overlap is not None:  # the summary would pool them: the same episodes twice, or evaluation with validation seeds
            source, episodes, seed_base = overlap
            where = ("this cell, from the same folder" if source == evaluation["source"] else "this folder's own cell" if not source
                     else "a cell of the same content from another results folder")  # fmt: skip
            raise ConfigError(
                f"{self.folder}: already holds {episodes} episodes (seeds from {seed_base:,}) of {where} {evaluation['run_id']} "
                f"on {evaluation['env_id']} in scene '{scene['name']}'; allowed: the same evaluation again (it replaces them), "
                "or another --out"
            )
        return named is None

    def _put_evaluation(self, db: sqlite3.Connection, evaluation: dict) -> None:
        """`evaluation`: eval_key, cell_key, run_id, source, env_id, scene (name, scene_id, keys),
        episodes, seed_base, content and rows (each with every EPISODE_COLUMNS key but eval_id and scene_id)."""
        scene, key = evaluation["scene"], evaluation["eval_key"]
        if self._refuse_conflicts(db, evaluation):
            db.execute("INSERT INTO scenes VALUES (?, ?, ?, ?)",
                       (evaluation["env_id"], scene["scene_id"], scene["name"], json.dumps(canonical(scene["keys"]))))  # fmt: skip
        db.execute("DELETE FROM episodes WHERE eval_key = ?", (key,))
        db.execute("DELETE FROM evaluations WHERE eval_key = ?", (key,))
        fields = ("eval_key", "cell_key", "run_id", "source", "env_id")
        db.execute("INSERT INTO evaluations VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                   (*(evaluation[f] for f in fields), scene["scene_id"], evaluation["episodes"], evaluation["seed_base"],
                    json.dumps(canonical(evaluation["content"])), self._invocation(), _now()))  # fmt: skip
        rows = [{**row, "eval_id": key[:12], "scene_id": scene["scene_id"][:12]} for row in evaluation["rows"]]
        columns = ", ".join(map(_quoted, EPISODE_COLUMNS))  # by name: a migrated table has its columns in another order
        db.executemany(f"INSERT INTO episodes (eval_key, {columns}) VALUES (?, {', '.join('?' * len(EPISODE_COLUMNS))})",
                       [[key, *_row_values(r, EPISODE_COLUMNS)] for r in rows])  # fmt: skip

    def evaluation_keys(self) -> set[str]:
        return {key for (key,) in self.db.execute("SELECT eval_key FROM evaluations")}

    def cells_named(self, agent: str, seed: int) -> dict[str, str]:
        """{cell_key: run_id} of the evaluations whose rows have this agent column and seed."""
        rows = self.db.execute(
            "SELECT DISTINCT e.cell_key, e.run_id FROM evaluations e JOIN episodes p ON p.eval_key = e.eval_key WHERE p.agent = ? AND p.seed = ?",
            (agent, seed),
        )
        return dict(rows.fetchall())

    def _invocation(self) -> int:
        if self.invocation is None:
            raise RuntimeError("begin_invocation first")
        return self.invocation

    # -- reading and exporting -----------------------------------------------------------
    def episodes(self) -> pd.DataFrame:
        order = "run_id, env_id, scene, scene_id, svo_deg, eval_id, episode"
        cols = ", ".join(f'"{c}"' for c in EPISODE_COLUMNS)
        return self._typed(pd.read_sql_query(f"SELECT {cols} FROM episodes ORDER BY {order}", self.db), EPISODE_COLUMNS)

    def training(self) -> pd.DataFrame:
        cols = ", ".join(f'"{c}"' for c in TRAINING_COLUMNS)
        return self._typed(pd.read_sql_query(f"SELECT {cols} FROM training ORDER BY run_id, step, episode", self.db), TRAINING_COLUMNS)

    def _typed(self, frame: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
        """`frame` with its identity columns checked: text where text (never parsed), numbers elsewhere."""
        frame = frame.reindex(columns=columns)
        for column in frame.columns:
            if column in TEXT_COLUMNS:
                if frame[column].isna().any() or not frame[column].map(lambda v: isinstance(v, str)).all():
                    raise self.damaged(f"a {column} that is not text")
                frame[column] = frame[column].astype(object)
            else:
                try:
                    frame[column] = pd.to_numeric(frame[column])
                except (ValueError, TypeError):
                    raise self.damaged(f"a {column} that is not a number") from None
        for column in ("svo_deg", "seed", "episode", "step", "collision"):
            if column in frame and frame[column].isna().any():
                raise self.damaged(f"a blank {column}")
        return frame

    def summary(self) -> pd.DataFrame:
        return summarize(self.episodes())

    def export(self) -> pd.DataFrame:
        """Rewrite episodes.csv, training.csv, summary.csv, cells.csv and failed.csv from the store
        (under a lock, reading after every commit so far: the last export has every row)."""
        with open(self.folder / ".export.lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            episodes = self.episodes()
            summary = summarize(episodes)
            atomic_write_text(self.folder / "episodes.csv", episodes.to_csv(index=False))
            atomic_write_text(self.folder / "training.csv", self.training().to_csv(index=False))
            atomic_write_text(self.folder / "summary.csv", summary.to_csv(index=False))
            cells = pd.read_sql_query(f"SELECT {', '.join(CELLS_COLUMNS)} FROM cells ORDER BY run_id", self.db)
            atomic_write_text(self.folder / "cells.csv", cells.to_csv(index=False))
            failed = self.failed()
            if len(failed):
                atomic_write_text(self.folder / "failed.csv", failed.to_csv(index=False))
            else:
                (self.folder / "failed.csv").unlink(missing_ok=True)
        return summary


def read_episodes(folder: str | Path) -> pd.DataFrame:
    """A results folder's episodes, from its store (text columns kept as text: a scene called NA stays NA)."""
    store = ResultsStore.open(folder, create=False)
    try:
        return store.episodes()
    finally:
        store.close()
