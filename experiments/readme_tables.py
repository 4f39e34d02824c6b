"""Markdown tables for the README from results folders' summary.csv.

    python experiments/readme_tables.py results/paper_table2 results/svo_sweep ...
"""

from __future__ import annotations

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


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(table(Path(arg)))
        print()
