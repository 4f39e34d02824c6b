"""Result files: the column layouts, the summary statistics, atomic writes, the folder lock and the
code version (the records themselves live in ``hcdqn.store``)."""

from __future__ import annotations

import csv
import fcntl
import math
import os
import platform
import subprocess
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd

from hcdqn.errors import ConfigError
from hcdqn.metrics import METRIC_NAMES

EPISODE_COLUMNS = ["run_id", "eval_id", "env_id", "backend", "agent", "svo_deg", "seed", "scene", "scene_id", "episode",
                   *METRIC_NAMES]  # fmt: skip
TRAINING_COLUMNS = ["run_id", "env_id", "step", "episode", "svo_deg", "return", "collision", "length", "epsilon", "loss", "q_mean"]
SUMMARY_KEYS = ["env_id", "scene", "scene_id", "agent", "svo_deg"]


def env_of_unnamed_rows(env_ids) -> str:
    """The ``env_id`` of training rows logged before each row named its env: the cell's env, or
    its training envs joined by '+' (the episode ran in one of them)."""
    return "+".join(env_ids)


def ensure_writable(folder: str | Path, flag: str = "--out") -> Path:
    """Create `folder` and check it is writable, with a one-line error otherwise."""
    if str(folder).strip() == "":
        raise ConfigError(f"{flag} = '' is invalid; allowed: a folder path")
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".write_test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"{flag} {folder}: not writable ({exc.strerror or exc})") from None
    return folder


class CsvAppender:
    """A live log: rows appended to a CSV with a fixed header and flushed after each write, so that
    a running cell can be watched (the results themselves are committed to the store)."""

    def __init__(self, path: Path, columns: list[str], rows: list[dict] = ()) -> None:
        self.path, self.columns = Path(path), columns
        if self.path.is_dir():
            raise ConfigError(f"{self.path}: is a folder; allowed: a CSV file (move the folder away)")
        atomic_write_text(self.path, pd.DataFrame(list(rows), columns=columns).to_csv(index=False))
        self.file = open(self.path, "a", newline="")

    def write(self, rows: list[dict]) -> None:
        csv.writer(self.file, lineterminator="\n").writerows([[_cell(row.get(k)) for k in self.columns] for row in rows])
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def _cell(value):
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(round(value, 10))
    if isinstance(value, (np.floating, np.integer)):
        return _cell(value.item())
    return value


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


FILE_MODE = 0o666 & ~_umask()  # what open() would give a new file


def atomic_write_text(path: Path, text: str) -> None:
    """Write `text` to `path` through a fsynced temporary file and a rename: never half a file.
    An error names `path`, not the temporary file."""
    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, FILE_MODE)  # mkstemp's 0600 would hide results from a group on shared storage
        os.replace(tmp, path)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)


class FolderLock:
    """An exclusive lock on a results folder, held for a whole run; a second run is refused."""

    NAME = ".hcdqn.lock"

    def __init__(self, folder: Path) -> None:
        self.path = Path(folder) / self.NAME
        self.file = open(self.path, "a+")
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.file.seek(0)
            owner = self.file.read().strip() or "?"
            self.file.close()
            raise ConfigError(
                f"--out {folder}: in use by another hcdqn run (pid {owner}); allowed: a folder no other run is writing"
            ) from None
        self.file.seek(0)
        self.file.truncate()
        self.file.write(str(os.getpid()))
        self.file.flush()

    def release(self) -> None:
        if not self.file.closed:
            fcntl.flock(self.file, fcntl.LOCK_UN)
            self.file.close()


def read_text(path: Path) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not UTF-8 text; allowed: a file written by hcdqn (move it away)") from None


def angle_label(degrees: float) -> str:
    """An SVO angle as short as it reads back exactly: 45, -22.5, 45.0000001."""
    short = f"{degrees:g}"
    return short if float(short) == degrees else repr(float(degrees))


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends, not 1e-17 past them
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def summarize(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per (env_id, scene, agent, svo_deg): n, mean, std and a 95% CI half-width of each metric,
    and the collision rate with its Wilson 95% interval."""
    rows = []
    for keys, group in episodes.groupby(SUMMARY_KEYS, sort=True, dropna=False):
        row = dict(zip(SUMMARY_KEYS, keys))
        row["n"] = len(group)
        for metric in METRIC_NAMES:
            values = pd.to_numeric(group[metric], errors="coerce").dropna()
            n = len(values)
            row[f"{metric}_mean"] = float(values.mean()) if n else math.nan
            row[f"{metric}_std"] = float(values.std(ddof=1)) if n > 1 else math.nan
            row[f"{metric}_ci95"] = 1.96 * row[f"{metric}_std"] / math.sqrt(n) if n > 1 else math.nan
        collisions = int(group["collision"].sum())
        row["collision_rate"] = collisions / len(group)
        row["collision_wilson_low"], row["collision_wilson_high"] = wilson_interval(collisions, len(group))
        rows.append(row)
    return pd.DataFrame(rows).reindex(columns=summary_columns())


def summary_columns() -> list[str]:
    stats = [f"{m}_{s}" for m in METRIC_NAMES for s in ("mean", "std", "ci95")]
    return [*SUMMARY_KEYS, "n", *stats, "collision_rate", "collision_wilson_low", "collision_wilson_high"]


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in ("hcdqn", "gymnasium", "highway-env", "libsumo", "torch", "numpy", "pandas"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def code_version() -> dict:
    """The code that ran: the package version, and where hcdqn runs from a git checkout, its
    commit and whether the tree had uncommitted changes."""
    version = {"hcdqn": package_versions()["hcdqn"], "commit": "unknown", "dirty": None}
    root = Path(__file__).resolve().parent.parent
    try:
        run = lambda *args: subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)  # noqa: E731
        head = run("rev-parse", "HEAD")
        if head.returncode == 0 and head.stdout.strip():
            version["commit"] = head.stdout.strip()
            version["dirty"] = bool(run("status", "--porcelain", "--untracked-files=no").stdout.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    return version
