"""Faults against the results store: kills at random moments, concurrent writers, a full disk.

    python benchmarks/faults.py                 # 30 moments each, 10 file-size limits
    python benchmarks/faults.py --moments 5     # a quick pass

1. SIGKILL or SIGTERM (alternating) at a random moment of ``hcdqn compare --workers 2``, then
   the same command with ``--resume``;
2. the same for ``hcdqn evaluate`` into the run's own folder, then the same command again;
3. two ``hcdqn evaluate`` commands into one ``--out`` at once: of two cells (both land), and of
   one cell twice (one evaluation lands, once);
4. ``ulimit -f`` at 10 sizes during a ``compare``, then the same command with ``--resume``
   without the limit.

Each is compared with an undisturbed reference run: it prints the rows lost and the rows
duplicated (both must be 0) and whether every CSV reads back with no NaN the reference has not.
"""

from __future__ import annotations

import argparse
import random
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

HCDQN = [sys.executable, "-m", "hcdqn.cli"]
COMPARE = ["compare", "--agents", "dqn,yield,ttc,constant", "--svo", "0,45", "--seeds", "0,1", "--steps", "400", "--episodes", "20",
           "--workers", "2", "--no-progress", "--no-plots"]  # fmt: skip
KEY = ["run_id", "eval_id", "env_id", "svo_deg", "scene", "scene_id", "episode"]
CSVS = ("episodes.csv", "summary.csv", "training.csv", "cells.csv")


def run(args: list[str], **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([*HCDQN, *args], capture_output=True, text=True, timeout=900, **kwargs)


def read(folder: Path, name: str) -> pd.DataFrame:
    path = folder / name
    if not path.is_file():
        return pd.DataFrame()
    return pd.read_csv(path, dtype={"scene": str, "run_id": str}, keep_default_na=False, na_values=[""])


def compare_with(reference: Path, folder: Path) -> tuple[int, int, list[str]]:
    """(rows lost, rows duplicated, CSVs with a NaN the reference has not) of `folder`'s episodes."""
    ref, got = read(reference, "episodes.csv"), read(folder, "episodes.csv")
    ref_keys = set(map(tuple, ref[KEY].astype(str).values))
    got_keys = list(map(tuple, got[KEY].astype(str).values)) if len(got) else []
    lost = len(ref_keys - set(got_keys))
    duplicated = len(got_keys) - len(set(got_keys))
    nan = []  # a column with a NaN where the reference's column has none (a torn row gives that)
    for name in CSVS:
        a, b = read(reference, name), read(folder, name)
        if len(b) and any(b[c].isna().any() and not a[c].isna().any() for c in b.columns if c in a.columns):
            nan.append(name)
        if len(b) and set(b.columns) != set(a.columns):
            nan.append(f"{name} (columns)")
    return lost, duplicated, nan


def killed_then_again(args: list[str], again: list[str], moment: float, sig: int, cwd: Path | None = None) -> None:
    proc = subprocess.Popen([*HCDQN, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=cwd, start_new_session=True)
    time.sleep(moment)
    if proc.poll() is None:
        proc.send_signal(sig)
        if sig == signal.SIGKILL:  # as a crashed machine would: the workers too
            subprocess.run(["pkill", "-KILL", "-s", str(proc.pid)], capture_output=True)
    proc.wait(60)
    done = run(again)
    if done.returncode != 0:
        raise SystemExit(f"faults: the run after the fault failed: {done.stderr.strip()[-300:]}")


def report(name: str, trials: list[tuple[int, int, list[str]]]) -> bool:
    lost, dup = sum(t[0] for t in trials), sum(t[1] for t in trials)
    nan = sorted({n for t in trials for n in t[2]})
    ok = lost == 0 and dup == 0 and not nan
    print(f"{name}: {len(trials)} trials, rows lost {lost}, rows duplicated {dup}, other problems (a CSV with new NaN, a "
          f"failed command): {', '.join(nan) or 'none'}"
          f" -> {'ok' if ok else 'FAILED'}", flush=True)  # fmt: skip
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moments", type=int, default=30, help="random kill moments per command")
    parser.add_argument("--sizes", type=int, default=10, help="file-size limits (ulimit -f) tried")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random moments")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    tmp = Path(tempfile.mkdtemp(prefix="hcdqn_faults_"))
    ok = True
    try:
        ref = tmp / "reference"
        start = time.perf_counter()
        done = run([*COMPARE, "--out", str(ref)])
        if done.returncode != 0:
            raise SystemExit(f"faults: the reference run failed: {done.stderr.strip()[-300:]}")
        compare_s = time.perf_counter() - start
        cell = next((ref / "cells").glob("crosswalk-v0__yield__seed0__*"))
        print(f"reference: {len(read(ref, 'episodes.csv'))} episode rows in {compare_s:.1f} s", flush=True)

        trials = []
        for i in range(args.moments):
            folder = tmp / f"kill_{i}"
            sig = signal.SIGKILL if i % 2 == 0 else signal.SIGTERM
            killed_then_again([*COMPARE, "--out", str(folder)], [*COMPARE, "--out", str(folder), "--resume"],
                              rng.uniform(0.0, compare_s), sig)  # fmt: skip
            trials.append(compare_with(ref, folder))
            shutil.rmtree(folder)
        ok &= report("compare --workers 2 killed (SIGKILL/SIGTERM), then --resume", trials)

        trials = []
        for i in range(args.moments):
            folder = tmp / f"own_{i}"
            shutil.copytree(ref, folder)
            own = next((folder / "cells").glob("crosswalk-v0__yield__seed0__*"))
            command = ["evaluate", str(own), "--env", "crosswalk-v0", "--episodes", "20", "--out", str(folder)]
            sig = signal.SIGKILL if i % 2 == 0 else signal.SIGTERM
            killed_then_again(command, command, rng.uniform(0.0, 6.0), sig)
            trials.append(compare_with(ref, folder))
            shutil.rmtree(folder)
        ok &= report("evaluate into the run's own folder killed, then again", trials)

        other = tmp / "other"
        done = run(["compare", "--agents", "yield", "--svo", "0,45", "--episodes", "20", "--scene", "crowd", "--out", str(other),
                    "--no-progress", "--no-plots"])  # fmt: skip
        assert done.returncode == 0, done.stderr  # another run, whose yield cell has other content (its training scene)
        other_cell = next((other / "cells").glob("crosswalk-v0__yield__seed0__*"))
        trials = []
        for cells, expected in (((cell, other_cell), 2 * 2 * 20), ((cell, cell), 2 * 20)):  # evaluations x angles x episodes
            both = tmp / f"both_{expected}"
            procs = [subprocess.Popen([*HCDQN, "evaluate", str(c), "--env", "crosswalk-v0", "--episodes", "20", "--out", str(both)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for c in cells]  # fmt: skip
            codes = [p.wait(300) for p in procs]
            rows = read(both, "episodes.csv")
            unique = len(rows.drop_duplicates(KEY)) if len(rows) else 0
            trials.append((expected - unique, len(rows) - unique, [] if codes == [0, 0] else [f"exit codes {codes}"]))
        ok &= report("two evaluate commands into one --out at once (two cells; one cell twice)", trials)

        trials = []
        for i, size in enumerate(sorted(rng.sample(range(20, 2000), args.sizes))):
            folder = tmp / f"fsize_{i}"
            limit = size * 1024
            subprocess.run([*HCDQN, *COMPARE, "--out", str(folder)], capture_output=True, timeout=900,
                           preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit)))  # fmt: skip
            leftovers = [p.name for p in folder.rglob("*.tmp")]
            done = run([*COMPARE, "--out", str(folder), "--resume"])
            if done.returncode != 0 or leftovers:
                print(f"  ulimit -f {size}: resume exit {done.returncode}, temporary files left: {leftovers} {done.stderr.strip()[-200:]}")
                trials.append((1, 0, []))
            else:
                trials.append(compare_with(ref, folder))
            shutil.rmtree(folder)
        ok &= report(f"a full disk (ulimit -f at {args.sizes} sizes), then --resume", trials)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
