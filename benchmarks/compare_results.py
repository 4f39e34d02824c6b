"""Whether two results folders hold the same results: episodes.csv and training.csv compared as
text, row by row, in the columns both have, with run_id's content-hash suffix and eval_id set aside (they hash the content,
which a refactor may spell differently) and an older `scenario` column read as `scene`.

    for s in highway sumo variants native; do
      hcdqn run benchmarks/parity/$s.toml --out before/$s --no-progress   # on the old code
      hcdqn run benchmarks/parity/$s.toml --out after/$s --no-progress    # on the new code
    done
    python benchmarks/compare_results.py before after highway sumo variants native
"""

from __future__ import annotations

import argparse
import re
import sys

import pandas as pd


def load(path: str) -> pd.DataFrame:
    frame = pd.read_csv(path, dtype=str, keep_default_na=False).rename(columns={"scenario": "scene"})
    if "run_id" in frame:
        frame["run_id"] = [re.sub(r"__[0-9a-f]{8}$", "", r) for r in frame["run_id"]]
    frame = frame.drop(columns=[c for c in ("eval_id",) if c in frame])
    keys = ["run_id", "env_id", "scene", "svo_deg", "episode"] if path.endswith("episodes.csv") else ["run_id", "episode", "step"]
    return frame.sort_values(keys).reset_index(drop=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before")
    parser.add_argument("after")
    parser.add_argument("folders", nargs="+", help="subfolders present in both")
    args = parser.parse_args()
    same = True
    for folder in args.folders:
        for name in ("episodes.csv", "training.csv"):
            a, b = load(f"{args.before}/{folder}/{name}"), load(f"{args.after}/{folder}/{name}")
            only = sorted(set(a.columns) ^ set(b.columns))
            if len(a) != len(b):
                print(f"{folder} {name}: {len(a)} rows before, {len(b)} after")
                same = False
                continue
            if only:
                print(f"{folder} {name}: columns in one folder only (not compared): {only}")
            common = [c for c in a.columns if c in b.columns]
            a, b = a[common], b[common]
            diff = a != b
            rows, columns = diff.any(axis=1), diff.any()
            print(f"{folder:10s} {name:13s} rows {len(a):5d}  differing {int(rows.sum()):5d}  in {list(columns[columns].index)}")
            for column in list(columns[columns].index)[:3]:
                changed = diff[column]
                pairs = list(zip(a.loc[changed, "run_id"].head(2), a.loc[changed, column].head(2), b.loc[changed, column].head(2)))
                print(f"    {column}: e.g. (run, before, after) {pairs}")
            same &= not rows.any()
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
