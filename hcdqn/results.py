"""Result files: tidy CSVs appended row by row, the summary table, and config.json."""

from __future__ import annotations

import csv
import json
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

EPISODE_COLUMNS = ["run_id", "env_id", "backend", "agent", "svo_deg", "seed", "episode", *METRIC_NAMES]
TRAINING_COLUMNS = ["run_id", "step", "episode", "return", "collision", "length", "epsilon", "loss", "q_mean"]
SUMMARY_KEYS = ["env_id", "agent", "svo_deg"]
FAILED_COLUMNS = ["run_id", "error"]


def ensure_writable(folder: Path) -> Path:
    """Create `folder` and check it is writable, with a one-line error otherwise."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".write_test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"--out {folder}: not writable ({exc.strerror or exc})") from None
    return folder


class CsvAppender:
    """Appends rows to a CSV with a fixed header, flushing each row, so a killed run keeps them."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        self.path, self.columns = Path(path), columns
        new = not self.path.exists() or self.path.stat().st_size == 0
        self.file = open(self.path, "a", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=columns, extrasaction="ignore")
        if new:
            self.writer.writeheader()
            self.file.flush()

    def write(self, rows: list[dict]) -> None:
        for row in rows:
            self.writer.writerow({k: _cell(row.get(k)) for k in self.columns})
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        self.file.close()


def _cell(value):
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(round(value, 10))
    if isinstance(value, (np.floating, np.integer)):
        return _cell(value.item())
    return value


def atomic_write_text(path: Path, text: str) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def summarize(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per (env_id, agent, svo_deg): n, mean, std and a 95% CI half-width of each metric,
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
