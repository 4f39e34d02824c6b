"""Wall time of one 4-cell sweep under local with 1 worker, local with 2 workers and Ray with
2 CPUs, in one run (each into its own results folder). Needs the ray extra:
pip install -e '.[ray]'.

    python benchmarks/bench_sweep_engines.py [--steps 5000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd
from _extras import require

from hcdqn.engines import run_experiment
from hcdqn.experiment import ExperimentSpec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="DQN training steps per cell")
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    require("ray", "ray")
    spec = ExperimentSpec(
        name="bench", envs=["crosswalk-v0", "sumo-crosswalk-v0"], agents=["dqn"], svo=[0.0, 45.0], seeds=[0],
        train_steps=args.steps, eval_episodes=args.episodes,
    ).validate()  # fmt: skip
    runs = [("local, 1 worker", "local", 1), ("local, 2 workers", "local", 2), ("ray, 2 CPUs", "ray", 2)]
    times, frames = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, engine, workers in runs:
            out = Path(tmp) / name.replace(" ", "_").replace(",", "")
            start = time.perf_counter()
            run_experiment(spec, out, engine=engine, workers=workers, show_progress=False)
            times[name] = time.perf_counter() - start
            frames[name] = pd.read_csv(out / "episodes.csv").sort_values(["run_id", "episode"]).reset_index(drop=True)
    print(f"4-cell sweep (2 envs x 2 SVO angles, {args.steps} DQN steps + {args.episodes} evaluation episodes per cell)")
    base = times["local, 1 worker"]
    for name, wall in times.items():
        same = frames[name].equals(frames["local, 1 worker"])
        print(f"  {name:18s} {wall:7.1f} s   speed-up {base / wall:4.2f}x   rows identical to local/1: {same}")


if __name__ == "__main__":
    main()
