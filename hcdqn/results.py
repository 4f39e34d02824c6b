"""Result files: tidy CSVs appended row by row, the summary table, and config.json."""

from __future__ import annotations

import csv
import fcntl
import io
import json
import math
import os
import platform
import subprocess
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from hcdqn.errors import ConfigError
from hcdqn.metrics import METRIC_NAMES

EPISODE_COLUMNS = ["run_id", "env_id", "backend", "agent", "svo_deg", "seed", "scenario", "episode", *METRIC_NAMES]
TRAINING_COLUMNS = ["run_id", "step", "episode", "return", "collision", "length", "epsilon", "loss", "q_mean"]
SUMMARY_KEYS = ["env_id", "scenario", "agent", "svo_deg"]
FAILED_COLUMNS = ["run_id", "error"]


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
    """Appends rows to a CSV with a fixed header, fsynced after each write, so a killed run keeps them.

    Rows are written whole or not at all: a write that fails (a full disk) is cut back, and a
    torn last line left by a crash is cut off when the file is opened again."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        self.path, self.columns = Path(path), columns
        if self.path.is_dir():
            raise ConfigError(f"{self.path}: is a folder; allowed: a CSV file (move the folder away)")
        self.file = open(self.path, "a+", newline="")
        try:
            self._check_header()
        except BaseException:
            self.file.close()
            raise

    def _check_header(self) -> None:
        self.file.seek(0)
        first = self.file.readline()
        if not first:
            self._append([self.columns])
            return
        if first.rstrip("\r\n") != ",".join(self.columns):
            raise ConfigError(
                f"{self.path}: its header is not hcdqn's ({first.strip()[:60]!r}...); allowed: a file written by this "
                "hcdqn version (use another --out, or move the file away)"
            )
        repair_tail(self.file)

    def write(self, rows: list[dict]) -> None:
        self._append([[_cell(row.get(k)) for k in self.columns] for row in rows])

    def _append(self, rows: list[list]) -> None:
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerows(rows)
        self.file.seek(0, os.SEEK_END)
        start = self.file.tell()
        try:
            self.file.write(buffer.getvalue())
            self.file.flush()
            os.fsync(self.file.fileno())
        except BaseException:
            self.file.truncate(start)  # whole rows or none
            raise

    def close(self) -> None:
        self.file.close()


def repair_tail(file) -> None:
    """Cut a text file opened for update back to its last complete line."""
    raw = file.buffer
    end = pos = raw.seek(0, os.SEEK_END)
    while pos > 0:
        start = max(0, pos - 65536)
        raw.seek(start)
        chunk = raw.read(pos - start)
        if pos == end and chunk.endswith(b"\n"):
            return
        cut = chunk.rfind(b"\n")
        if cut >= 0:
            file.truncate(start + cut + 1)
            return
        pos = start
    file.truncate(0)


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
    """Write `text` to `path` through a fsynced temporary file and a rename: never half a file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, FILE_MODE)  # mkstemp's 0600 would hide results from a group on shared storage
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class FolderLock:
    """An exclusive lock on a results folder, held for a whole run; a second run is refused."""

    def __init__(self, folder: Path) -> None:
        self.path = Path(folder) / ".hcdqn.lock"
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


def keep_rows(path: Path, keep: Callable[[list[str]], bool]) -> None:
    """Keep the rows of a results CSV for which `keep(fields)` holds, byte for byte, dropping a torn last line."""
    if not path.is_file() or not path.stat().st_size:
        return
    lines = read_text(path).splitlines(keepends=True)
    header, rows = lines[0], lines[1:]
    if header.rstrip("\r\n").split(",")[0] != "run_id":
        raise ConfigError(f"{path}: not an hcdqn results file; allowed: a file written by hcdqn (move it away)")
    if rows and not rows[-1].endswith("\n"):
        rows = rows[:-1]  # torn by a crash mid-write
    kept = [line for line in rows if keep(next(csv.reader([line]), [""]))]
    atomic_write_text(path, header.rstrip("\r\n") + "\n" + "".join(line.rstrip("\r\n") + "\n" for line in kept))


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
    """Per (env_id, scenario, agent, svo_deg): n, mean, std and a 95% CI half-width of each metric,
    and the collision rate with its Wilson 95% interval."""
    rows = []
    for keys, group in episodes.groupby(SUMMARY_KEYS, sort=True):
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
    return pd.DataFrame(rows)


def summary_columns() -> list[str]:
    stats = [f"{m}_{s}" for m in METRIC_NAMES for s in ("mean", "std", "ci95")]
    return [*SUMMARY_KEYS, "n", *stats, "collision_rate", "collision_wilson_low", "collision_wilson_high"]


def write_summary(out: Path) -> pd.DataFrame:
    path = out / "episodes.csv"
    episodes = pd.read_csv(path) if path.exists() and path.stat().st_size else pd.DataFrame(columns=EPISODE_COLUMNS)
    summary = summarize(episodes) if len(episodes) else pd.DataFrame(columns=summary_columns())
    atomic_write_text(out / "summary.csv", summary.reindex(columns=summary_columns()).to_csv(index=False))
    return summary


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in ("hcdqn", "gymnasium", "highway-env", "libsumo", "torch", "numpy", "pandas"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def git_commit() -> str:
    try:
        root = Path(__file__).resolve().parent.parent
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def write_config(out: Path, resolved: dict) -> None:
    payload = {"experiment": resolved, "versions": package_versions(), "git_commit": git_commit()}
    atomic_write_text(out / "config.json", json.dumps(payload, indent=2, default=str))
