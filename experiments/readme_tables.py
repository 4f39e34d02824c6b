"""Markdown tables for the README from results folders' summary.csv.

    python experiments/readme_tables.py results/paper_table2 results/svo_sweep ...
    python experiments/readme_tables.py --by-scene results/generalisation results/generalisation_rules

--by-scene: one table per env, a row per scene and a column per policy (agent @ angle), each
cell "collisions [Wilson 95%] / success / ego travel time", over every folder given.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

COLUMNS = [
    ("collision_rate", "collision rate", "{:.1%}"),
    ("mean_risk_mean", "avg collision risk", "{:.1%}"),
    ("episode_length_s_mean", "episode length [s]", "{:.1f}"),
    ("success_mean", "success", "{:.1%}"),
    ("ego_travel_time_s_mean", "ego travel time [s]", "{:.1f}"),
    ("ped_wait_s_mean", "ped. waiting [s]", "{:.2f}"),
    ("min_distance_m_mean", "min distance [m]", "{:.2f}"),
]


def table(folder: Path) -> str:
    summary = pd.read_csv(folder / "summary.csv")
    head = "| env | agent | SVO [deg] | n | " + " | ".join(name for _, name, _ in COLUMNS) + " |"
    rule = "|" + "---|" * (4 + len(COLUMNS))
    rows = []
    for _, r in summary.iterrows():
        cells = [r["env_id"], r["agent"], f"{r['svo_deg']:g}", str(int(r["n"]))]
        for column, _, fmt in COLUMNS:
            value = fmt.format(r[column]) if pd.notna(r[column]) else "n/a"
            if column == "collision_rate":
                value += f" [{r['collision_wilson_low']:.1%}, {r['collision_wilson_high']:.1%}]"
            cells.append(value)
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join([f"`{folder}`", "", head, rule, *rows])


def scene_tables(folders: list[Path]) -> str:
    summary = pd.concat([pd.read_csv(f / "summary.csv") for f in folders], ignore_index=True)
    out = []
    for env_id, rows in summary.groupby("env_id", sort=False):
        policies = list(dict.fromkeys(f"{a} @ {s:g}" for a, s in zip(rows["agent"], rows["svo_deg"])))
        out += [f"`{env_id}` (n per cell: {int(rows['n'].min())}-{int(rows['n'].max())})", "",
                "| scene | " + " | ".join(policies) + " |", "|" + "---|" * (1 + len(policies))]  # fmt: skip
        for scene, group in rows.groupby("scenario", sort=False):
            cells = []
            for policy in policies:
                match = group[[f"{a} @ {s:g}" == policy for a, s in zip(group["agent"], group["svo_deg"])]]
                if not len(match):
                    cells.append("")
                    continue
                r = match.iloc[0]
                cells.append(f"{r['collision_rate']:.1%} [{r['collision_wilson_low']:.1%}, {r['collision_wilson_high']:.1%}] / "
                             f"{r['success_mean']:.1%} / {r['ego_travel_time_s_mean']:.1f} s")  # fmt: skip
            out.append(f"| {scene} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--by-scene", action="store_true", help="one table per env, a row per scene")
    parser.add_argument("folders", nargs="+", type=Path, help="results folders, each with a summary.csv")
    args = parser.parse_args()
    missing = [str(f) for f in args.folders if not (f / "summary.csv").is_file()]
    if missing:
        sys.exit(f"readme_tables: no summary.csv in {', '.join(missing)}; allowed: results folders of hcdqn run or compare")
    if args.by_scene:
        print(scene_tables(args.folders))
    else:
        for folder in args.folders:
            print(table(folder))
            print()
