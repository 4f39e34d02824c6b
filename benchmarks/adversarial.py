"""Retry the adversarial inputs, each in a fresh process, and count the clean answers.

    python benchmarks/adversarial.py [--only SUBSTRING] [--jobs 2]

The cases: the bad-input table of the tests (``tests/bad_inputs.py``), plus, generated from the
schemas, a wrong type and an out-of-range value for every scenario key (through ``--scene``),
every DQN and Q-learning hyperparameter and every spec key (through a spec file), and every
field of a scripted pedestrian on both backends (``reset(options=...)``).

Each case runs in its own process, forked from a warm server (so a segfault or a hang shows
up as such). Clean means: a non-zero exit (not a signal) within the time limit, exactly one
line on stderr, no traceback, and the expected text (table cases) or the key's name
(generated cases) in that line. API cases (gym.make, reset) count as clean when they raise a
one-line ConfigError.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import pickle
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.bad_inputs import CASES, damage_cell, fill, write_files  # noqa: E402

TIMEOUT_S = 120


def wrong_values(field) -> list:
    """A wrong type and an out-of-range value for one schema field."""
    kind = field.kind
    if kind == "int":
        return ["x", (field.high or 0) + 1 if field.high is not None else -(10**9)]
    if kind == "float":
        return ["x", (field.low - 1.0) if field.low is not None else float("nan")]
    if kind == "bool":
        return [3, "yes"]
    if kind == "str":
        return [5, "bogus"] if field.choices else [5, ["a"]]
    if kind == "range":
        return [5, [2.0, 1.0]]
    if kind == "ints":
        return [64, [(field.low or 0) - 1]]
    if kind == "mix":
        return [1, {"zombie": 1.0}]
    if kind == "svo":
        return [[45], 400]
    if kind == "actions":
        return [5, [20.0]]
    if kind == "strs":
        return [5, [5]]
    if kind == "svos":
        return [45, ["x"]]
    if kind == "table":
        return [5]
    if kind == "tables":
        return ["x", [1]]
    if kind == "scenes":
        return [5, {"nowhere": 1.0}]
    raise ValueError(kind)


def toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float) and value != value:
        return "nan"
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    return repr(value)


def generated_cases() -> list[tuple]:
    from hcdqn.agents.dqn import DQN_SCHEMA
    from hcdqn.agents.dqn_svo import SvoDQNConfig
    from hcdqn.agents.qlearning import QLEARNING_SCHEMA
    from hcdqn.experiment import ExperimentSpec
    from hcdqn.pedestrian_model import pedestrian_fields
    from hcdqn.scenario import SCHEMA, default_config, schema_of

    cases = []

    def leaves(schema, prefix=""):
        for key, value in schema.items():
            if isinstance(value, dict):
                yield from leaves(value, f"{prefix}{key}.")
            else:
                yield prefix + key, value

    for key, field in leaves(SCHEMA):
        env = "sumo-crosswalk-v0" if key.startswith("sumo.") else "crosswalk-v0"
        for i, value in enumerate(wrong_values(field)):
            args = ["compare", "--env", env, "--agents", "yield", "--episodes", "1", "--scene", "{d}/s.toml", "--out", "{d}/o"]
            cases.append((f"scenario-{key}-{i}", "cli", (args, {"s.toml": f"{key} = {toml_value(value)}\n"}), key))
    spec = 'envs = ["crosswalk-v0"]\nagents = ["yield"]\nsvo = [45]\neval_episodes = 1\n'
    svo_schema = {k: f for k, f in schema_of(SvoDQNConfig).items() if k not in DQN_SCHEMA}
    for section, schema in (("dqn", DQN_SCHEMA), ("dqn_svo", svo_schema), ("qlearning", QLEARNING_SCHEMA)):
        for key, field in schema.items():
            for i, value in enumerate(wrong_values(field)):
                text = spec + f"[{section}]\n{key} = {toml_value(value)}\n"
                args = ["run", "{d}/spec.toml", "--out", "{d}/o", "--no-plots", "--no-progress"]
                cases.append((f"{section}-{key}-{i}", "cli", (args, {"spec.toml": text}), f"{section}.{key}"))
    for key, field in schema_of(ExperimentSpec).items():
        for i, value in enumerate(wrong_values(field)):
            text = f"{key} = {toml_value(value)}\n" + ("" if key == "envs" else 'envs = ["crosswalk-v0"]\n')
            args = ["run", "{d}/spec.toml", "--out", "{d}/o", "--no-plots", "--no-progress"]
            cases.append((f"spec-{key}-{i}", "cli", (args, {"spec.toml": text}), key))
    for env in ("crosswalk-v0", "sumo-crosswalk-v0"):
        for key, field in pedestrian_fields(default_config()).items():
            for i, value in enumerate(wrong_values(field)):
                cases.append((f"pedestrian-{key}-{i}-{env}", "reset", (env, {"pedestrians": [{key: value}]}), key))
    return cases


def run_case(case: tuple, folder: str, run: str, log: str) -> None:
    """In the child: run one case with stdout and stderr in `log`; exit with its status."""
    os.dup2(os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), 1)
    os.dup2(os.open(log + ".err", os.O_WRONLY | os.O_CREAT | os.O_TRUNC), 2)
    os.environ.pop("DISPLAY", None)
    os.environ.pop("WAYLAND_DISPLAY", None)
    _, kind, payload, _ = case
    payload = fill(payload, folder, run)
    write_files(Path(folder), payload[1] if kind == "cli" else {})
    if kind in ("cli", "cell"):
        from hcdqn.cli import main

        if kind == "cell":
            cell, how, *names = payload
            damage_cell(Path(run) / "cells" / cell, Path(folder) / cell, how, names)
            sys.exit(main(["evaluate", f"{folder}/{cell}", "--env", "crosswalk-v0", "--episodes", "1", "--out", f"{folder}/ev"]))
        sys.exit(main(payload[0]))
    import gymnasium as gym

    import hcdqn  # noqa: F401
    from hcdqn.errors import ConfigError

    env_id, arg = payload
    try:
        env = gym.make(env_id, **arg) if kind == "make" else gym.make(env_id)
        if kind == "reset":
            env.reset(seed=0, options=arg)
        env.close()
    except ConfigError as exc:
        print(f"ConfigError: {exc}", file=sys.stderr)
        sys.exit(2)
    sys.exit(0)  # accepted: not clean


def judge(case: tuple, code: int | None, err: str, folder: str, run: str) -> str:
    """'' if clean, else why not."""
    expected = fill(case[3], folder, run)
    lines = [line for line in err.splitlines() if line.strip()]
    if code is None:
        return "hang"
    if code < 0:
        return f"killed by signal {-code}"
    if code == 0:
        return "exit 0"
    if "Traceback" in err:
        return "traceback: " + (lines[-1] if lines else "")
    if case[1] in ("make", "reset"):  # the answer is the exception; gymnasium may warn before it
        lines = [line for line in lines if line.startswith("ConfigError: ")]
    if len(lines) != 1:
        return f"{len(lines)} lines on stderr"
    if expected not in lines[0]:
        return f"message does not name {expected!r}: {lines[0][:120]}"
    return ""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="run the cases whose id contains this")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--save-cases", help="write the cases to this file (pickle) and stop")
    parser.add_argument("--load-cases", help="run the cases of this file (to try an older checkout)")
    parser.add_argument("--any-message", action="store_true", help="judge the exit and the line count only, not the text")
    args = parser.parse_args()
    if args.load_cases:
        cases = pickle.loads(Path(args.load_cases).read_bytes())
    else:
        cases = [*CASES, *generated_cases()]
    if args.save_cases:
        Path(args.save_cases).write_bytes(pickle.dumps(cases))
        return
    cases = [c for c in cases if args.only in c[0]]
    if args.any_message:
        cases = [(cid, kind, payload, "") for cid, kind, payload, _ in cases]
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["hcdqn.cli", "hcdqn.experiment", "hcdqn.backends.highway_crosswalk", "hcdqn.backends.sumo_env"])
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        run = f"{tmp}/trained"
        from hcdqn.cli import main as cli

        assert cli(["compare", "--agents", "dqn,qlearning,yield", "--svo", "45", "--steps", "300", "--episodes", "1",
                    "--out", run, "--no-progress", "--no-plots"]) == 0  # fmt: skip
        results, running, queue = [], {}, list(enumerate(cases))
        while queue or running:
            while queue and len(running) < args.jobs:
                i, case = queue.pop(0)
                folder = f"{tmp}/case{i}"
                os.makedirs(folder)
                process = context.Process(target=run_case, args=(case, folder, run, f"{folder}/.log"))
                process.start()
                running[process] = (case, folder, time.perf_counter())
            for process, (case, folder, t0) in list(running.items()):
                process.join(0.05)
                timed_out = process.exitcode is None and time.perf_counter() - t0 > TIMEOUT_S
                if process.exitcode is None and not timed_out:
                    continue
                if timed_out:
                    process.kill()
                    process.join()
                err = Path(f"{folder}/.log.err").read_text(errors="replace")
                results.append((case[0], judge(case, None if timed_out else process.exitcode, err, folder, run), err))
                del running[process]
    unclean = [(cid, why) for cid, why, _ in results if why]
    for cid, why in sorted(unclean):
        print(f"NOT CLEAN {cid}: {why}")
    table_ids = {c[0] for c in CASES}
    table = sum(1 for c in cases if c[0] in table_ids)
    print(f"tried {len(results)} bad inputs ({table} from the test table, {len(results) - table} generated); "
          f"answered with one line, a non-zero exit and no traceback: {len(results) - len(unclean)} "
          f"({time.perf_counter() - start:.0f} s)")  # fmt: skip


if __name__ == "__main__":
    main()
