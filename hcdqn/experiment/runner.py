"""The whole experiment: its resolved form (what a results folder holds) and the runner that
commits each cell's records to the folder's store as it completes."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pandas as pd

from hcdqn.agents.dqn import resolve_device
from hcdqn.errors import ConfigError
from hcdqn.experiment.configs import env_config, resolved_env_config, scene_identity, with_keys_added_later
from hcdqn.experiment.evaluation import with_source
from hcdqn.experiment.kinds import AGENT_KINDS
from hcdqn.experiment.spec import Cell, ExperimentSpec
from hcdqn.results import FolderLock, atomic_write_text, ensure_writable
from hcdqn.scenario import SCHEMA
from hcdqn.store import STORE_NAME, ResultsStore, canonical


def resolved_experiment(spec: ExperimentSpec) -> dict:
    """The spec, its cells, every env's fully resolved config (the SVO angle varies per cell)
    and every agent kind's resolved hyperparameters in each variant."""
    envs = {}
    for env_id in dict.fromkeys([*spec.envs, *spec.eval_envs, *spec.also_train_on]):
        resolved = resolved_env_config(env_id, env_config(env_id, spec.training_overrides(), 0.0))
        envs[env_id] = {k: v for k, v in resolved.items() if k in SCHEMA}
    agents = {}
    for variant in [""] + [v["name"] for v in spec.variants]:
        configs = {name: kind.config(spec, Cell(spec.envs[0], name, 0.0, 0, variant=variant)) for name, kind in AGENT_KINDS.items()}
        agents[variant or "default"] = {name: asdict(config) for name, config in configs.items() if config is not None}
    cells = [{**cell_fields(c), "run_id": c.run_id, "content": spec.cell_content(c),
              "evaluations": [[env, name, scene_identity(env, name, config)["scene_id"]] for env, name, config in spec.evaluations_of(c)]}
             for c in spec.expand()]  # fmt: skip
    recorded_spec = asdict(spec)
    if spec.validation_selection == "fixed":  # the rule before the key existed: folders of then still resume
        del recorded_spec["validation_selection"]
    if not spec.also_train_on:  # likewise
        del recorded_spec["also_train_on"]
    return {"spec": recorded_spec, "cells": cells, "env_configs": envs, "agents": agents}


def cell_fields(cell: Cell) -> dict:
    """`cell`'s fields, without ``also_train_on`` where it has none (folders of before the key resume)."""
    fields = asdict(cell)
    if not cell.also_train_on:
        del fields["also_train_on"]
    return fields


class ExperimentRunner:
    """Runs cells (inline or in worker processes) and commits each one's records to the folder's
    store as it completes. It holds a lock on the folder from start to ``finish``: a second run on
    the same ``--out`` is refused.

    A folder holds one experiment. Running it again reruns every cell (each one's old records
    stay until its new ones are committed); ``resume`` runs only the cells not yet completed."""

    def __init__(self, spec: ExperimentSpec, out: str | Path, resume: bool = False, command: list[str] | None = None,
                 device: str = "cpu") -> None:  # fmt: skip
        resolve_device(device)  # a bad one refused before anything runs
        self.spec, self.out, self.resume, self.device = spec, ensure_writable(out), resume, device
        self.lock = FolderLock(self.out)
        try:
            self._open(command)
        except BaseException:
            self.lock.release()
            raise

    def _open(self, command: list[str] | None) -> None:
        spec, out = self.spec, self.out
        # an empty folder (a run killed before it began) resumes as a fresh start
        resumable = (out / STORE_NAME).is_file() or not any(p.name != FolderLock.NAME for p in out.iterdir())
        if self.resume and not resumable:
            raise ConfigError(f"--resume: {out} has no {STORE_NAME}; allowed: the --out of an earlier run of this experiment")
        self.store = ResultsStore.open(out, "experiment")
        try:
            resolved = resolved_experiment(spec)
            recorded = self.store.experiment()
            if recorded is not None:
                check_same_experiment(recorded, resolved, out, self.resume)
            self.store.set_experiment(resolved)
            self.store.begin_invocation(resolved, command)
            done = self.store.done_cells() if self.resume else set()
            self.cells = [c for c in spec.expand() if c.key not in done]
            self.contents = {c.key: spec.cell_content(c) for c in self.cells}
            atomic_write_text(out / "config.json", json.dumps({"experiment": resolved, **provenance(self.store)}, indent=2, default=str))
            self.store.export()
        except BaseException:
            self.store.close()
            raise

    def record(self, result: dict) -> None:
        evaluations = [with_source(e, "") for e in result["evaluations"]]
        self.store.record_cell(result["cell_key"], result["run_id"], self.contents[result["cell_key"]], result["training"], evaluations,
                               result["wall_s"])  # fmt: skip
        self.store.export()

    def record_failure(self, cell: Cell, error: str) -> None:
        self.store.record_failure(cell.key, cell.run_id, self.contents[cell.key], error)
        self.store.export()

    def finish(self) -> pd.DataFrame:
        try:
            return self.store.export()
        finally:
            self.store.close()
            self.lock.release()


def provenance(store: ResultsStore) -> dict:
    """The latest invocation of `store`: its command line, code version, package versions and time."""
    last = store.invocations().iloc[-1]
    return {"command": json.loads(last["command"]), "code": json.loads(last["code"]), "versions": json.loads(last["versions"]),
            "started": last["started"]}  # fmt: skip


def comparable(experiment: dict) -> dict:
    """`experiment` (``resolved_experiment``, recorded or new) with the keys added later that its env
    configs lack at the value that plays as before them (``with_keys_added_later``): a folder of
    before resumes, and a difference is named by its key."""
    configs = experiment.get("env_configs", {})
    return {**experiment, "env_configs": {env: with_keys_added_later(config) for env, config in configs.items()}}


def check_same_experiment(recorded: dict, resolved: dict, out: Path, resume: bool) -> None:
    """Refuse a run whose experiment differs from the one the folder holds."""
    key = first_difference(comparable(recorded), comparable(canonical(json.loads(json.dumps(resolved, default=str)))))
    if key is not None:
        flag = "--resume" if resume else "--out"
        raise ConfigError(
            f"{flag} {out}: holds another experiment (it differs at '{key}'); allowed: the same spec and flags as its "
            "first run, with the defaults it ran under (a default changed since, in CHANGELOG.md, makes another one), or a new --out"
        )


def first_difference(a, b, path: str = "") -> str | None:
    """The first key path where two JSON values differ, or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in [*a, *(k for k in b if k not in a)]:
            where = f"{path}.{key}" if path else str(key)
            found = where if key not in a or key not in b else first_difference(a[key], b[key], where)
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return next((f for i, (x, y) in enumerate(zip(a, b)) if (f := first_difference(x, y, f"{path}[{i}]"))), None)
    return None if a == b else (path or "(top level)")


def format_error(exc: BaseException) -> str:
    """One line: the exception's type and message."""
    return f"{type(exc).__name__}: {exc}".splitlines()[0]
