"""The ``hcdqn`` command line: train, evaluate, compare, run, plot, report, demo."""

from __future__ import annotations

import argparse
import sqlite3
import sys
from pathlib import Path

from hcdqn.errors import ConfigError, MissingExtraError, deprecated

BACKEND_ENVS = {"highway": "crosswalk-v0", "sumo": "sumo-crosswalk-v0"}
SUMMARY_VIEW = [
    ("collision_rate", "collision"),
    ("success_mean", "success"),
    ("mean_risk_mean", "mean_risk"),
    ("ego_travel_time_s_mean", "travel_s"),
    ("episode_length_s_mean", "length_s"),
    ("ped_wait_s_mean", "ped_wait_s"),
    ("min_distance_m_mean", "min_dist_m"),
    ("return_mean", "return"),
]


VALUE_FLAGS = ("--svo", "--seeds", "--agents", "--env")
DEPRECATED_FLAGS = {"--scenario": "--scene", "--eval-scenarios": "--eval-scenes"}


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """--help appends each option's default; an unset (None) default or an off flag is left to the help text."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.required:
            return action.help
        return super()._get_help_string(action)


class OneLineParser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _list(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def _ints(text: str, flag: str) -> list[int]:
    try:
        return [int(x) for x in _list(text)]
    except ValueError:
        raise ConfigError(f"{flag} = {text!r} is invalid; allowed: comma-separated integers, e.g. 0,1,2") from None


def _add_cell_options(p: argparse.ArgumentParser, *, one_cell: bool, svo_default: str) -> None:
    """The options of train (`one_cell`: one value each) and compare (comma-separated lists)."""
    s, many = ("", "") if one_cell else ("s", ", comma-separated")
    p.add_argument("--env", default=None,
                   help=f"env id{s}{many}: crosswalk-v0, sumo-crosswalk-v0, sumo-intersection-v0 (default: crosswalk-v0)")  # fmt: skip
    p.add_argument("--backend", choices=sorted(BACKEND_ENVS), help="instead of --env: highway = crosswalk-v0, sumo = sumo-crosswalk-v0")
    p.add_argument("--svo", default=svo_default, help=f"SVO angle{s} in degrees or preset name{s}{many}")
    p.add_argument("--agents", default="dqn", help=f"agent{s}{many}: dqn, dqn-svo (one network for every --svo angle), "
                   "pqn (parallel Q-learning, no replay), qlearning, constant, ttc, yield, autoware, native (SUMO), "
                   "sb3-ppo, sb3-dqn, sb3-qrdqn (stable-baselines3, the bench extra)")  # fmt: skip
    p.add_argument("--seeds", default="0", help=f"training seed{s}{many}")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per cell")
    p.add_argument("--steps", type=int, default=20_000, help="training env steps per learning cell")
    p.add_argument("--scene", "--scenario", default=None, help="a scene to train on (a name in scenarios/, e.g. train_mix, or a TOML path); "
                   "its keys go over the env's default (default: the env's default scene)")  # fmt: skip
    p.add_argument("--eval-scenes", "--eval-scenarios", default=None, help="scenes to evaluate on, comma-separated (default: the training scene)")
    p.add_argument("--also-train-on", default=None, help="envs each DQN, dqn-svo or PQN also trains on, comma-separated; its "
                   "num_envs vector envs take them in turn with its own (default: none)")  # fmt: skip
    p.add_argument("--dqn", default=None, metavar="KEY=VALUE,...",
                   help="DQN hyperparameters over the defaults, e.g. encoder=mlp,n_steps=3 (values in TOML syntax; default: none)")  # fmt: skip
    p.add_argument("--dqn-svo", default=None, metavar="KEY=VALUE,...",
                   help="dqn-svo's own keys over --dqn, e.g. svo_range_ends=0.2 (default: none)")  # fmt: skip
    p.add_argument("--pqn", default=None, metavar="KEY=VALUE,...",
                   help="PQN hyperparameters over the defaults, e.g. num_envs=32,td_lambda=0.8 (default: none)")  # fmt: skip
    _add_run_options(p)


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--workers", type=int, default=1, help="worker processes (local engine), or CPUs of a local Ray instance")
    p.add_argument("--engine", default="local", help="local (process pool) or ray")
    p.add_argument("--ray-address", default=None, help="Ray cluster address, auto or host:port (default: none; starts a local one)")
    p.add_argument("--retries", type=int, default=1, help="retries of a failing cell before it is recorded as failed")
    p.add_argument("--resume", action="store_true", help="skip cells already completed in --out")
    p.add_argument("--device", default="cpu", help="torch device of the DQN cells: cpu, cuda or auto (cuda when there is one)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.add_argument("--no-plots", action="store_true", help="do not write plots")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="hcdqn", description="SVO-shaped DQN driving decisions at pedestrian crossings.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    p = sub.add_parser("train", help="train one agent on one env, then evaluate it")
    _add_cell_options(p, one_cell=True, svo_default="prosocial")

    p = sub.add_parser("compare", help="agents x SVO angles x seeds x envs")
    _add_cell_options(p, one_cell=False, svo_default="egoistic,prosocial")

    p = sub.add_parser("run", help="run an experiment spec (experiments/*.toml)")
    p.add_argument("spec", help="the spec TOML")
    p.add_argument("--steps", type=int, default=None, help="training env steps per learning cell (default: the spec's train_steps)")
    p.add_argument("--episodes", type=int, default=None, help="evaluation episodes per cell (default: the spec's eval_episodes)")
    p.add_argument("--seeds", default=None, help="training seeds, comma-separated (default: the spec's seeds)")
    _add_run_options(p)

    p = sub.add_parser("evaluate", help="evaluate a saved run (a cells/<run_id> folder) on any env")
    p.add_argument("run", help="a cell folder: RESULTS/cells/<run_id>")
    p.add_argument("--env", required=True, help="env id to evaluate on (any backend)")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes")
    p.add_argument("--out", required=True, help="results folder for episodes.csv and summary.csv")
    p.add_argument("--video", help="record the first episode as MP4 in this folder (crosswalk-v0, video extra; default: none)")
    p.add_argument("--scene", "--scenario", default=None, help="a scene to evaluate in (a name in scenarios/ or a TOML path), its keys over the run's "
                   "(default: the run's training scene)")  # fmt: skip

    p = sub.add_parser("benchmark", help="any policy on a named suite of scenes: an hcdqn cell, an SB3 .zip, TorchScript, module:callable")
    p.add_argument("policy", help="an hcdqn cell folder, an SB3 model .zip, a TorchScript file (.pt, .ts), module:callable or rule:NAME")
    p.add_argument("--out", required=True, help="results folder (a rerun into it skips the env-scene pairs it holds)")
    p.add_argument("--suite", default="suite-v2", help="the suite: suite-v2 (every crossing scene on every env it runs on, and "
                   "the scripted edge cases on the crosswalk envs), suite-v1 (without the edge cases), suite-v3 "
                   "(suite-v2, the occluded, noisy and groups scenes on every env, and edge:occluded) or suite-v4 (suite-v3 "
                   "and the signalised scenes on the crosswalk envs)")  # fmt: skip
    p.add_argument("--envs", default=None, help="only these envs of the suite, comma-separated (default: all)")
    p.add_argument("--episodes", type=int, default=None, help="random episodes per env and scene (default: the suite's, 500; edge cases play all theirs)")
    p.add_argument("--name", default=None, help="the policy's name in the results (default: from POLICY)")
    p.add_argument("--seed", type=int, default=None, help="the policy's training seed, for results across seeds (default: an hcdqn cell's, else 0)")
    p.add_argument("--sb3-class", default=None, help="the SB3 algorithm of a .zip, e.g. PPO (default: found from the zip)")
    p.add_argument("--workers", type=int, default=1, help="worker processes, one env-scene pair each at a time")

    p = sub.add_parser("plot", help="write the figures of a results folder to RESULTS/plots")
    p.add_argument("results", help="a results folder")

    p = sub.add_parser("report", help="markdown tables of results folders, each with what ran (spec, command, commit, date)")
    p.add_argument("results", nargs="+", help="results folders")
    p.add_argument("--by-scene", action="store_true", help="one table per env: a row per scene, a column per agent and angle")
    p.add_argument("--leaderboard", action="store_true", help="folders of hcdqn benchmark: a row per policy (IQM and probability of "
                   "improvement through rliable, the stats extra) and a table per env; with --out, its CSVs and figure beside it")  # fmt: skip
    p.add_argument("--baseline", default=None, help="--leaderboard: the policy to compare against (default: yield, where present)")
    p.add_argument("--title", default=None, help="a heading over the tables (default: none)")
    p.add_argument("--out", default=None, help="write the markdown to this file (default: print it)")

    p = sub.add_parser("demo", help="the README's main job: egoistic vs prosocial DQN on crosswalk-v0")
    p.add_argument("--steps", type=int, default=12_000, help="training env steps per DQN (under a minute on 2 cores)")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per agent")
    p.add_argument("--out", default="results/demo", help="results folder")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    return parser


def _envs(args) -> list[str]:
    if args.env and args.backend:
        raise ConfigError("--env and --backend are exclusive; allowed: one of them")
    if args.backend:
        return [BACKEND_ENVS[args.backend]]
    return _list(args.env or "crosswalk-v0")


def key_values(text: str | None, flag: str) -> dict:
    """``a=1,b=deep-sets,c=[64,64]`` as a table: each value read as TOML, else as a string."""
    import tomllib

    table, parts = {}, []
    for part in (text or "").split(","):  # commas inside [...] belong to a list
        if parts and parts[-1].count("[") > parts[-1].count("]"):
            parts[-1] += "," + part
        else:
            parts.append(part)
    for part in filter(str.strip, parts):
        key, sep, value = part.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{flag} = {text!r} is invalid; allowed: KEY=VALUE pairs, comma-separated, e.g. gamma=0.95")
        try:
            table[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            table[key.strip()] = value.strip()
    return table


def _spec_from_flags(args, name: str):
    from hcdqn.experiment import ExperimentSpec

    return ExperimentSpec(
        name=name,
        envs=_envs(args),
        agents=_list(args.agents),
        svo=_list(args.svo),
        seeds=_ints(args.seeds, "--seeds"),
        train_steps=args.steps,
        eval_episodes=args.episodes,
        train_scene=args.scene or "",
        eval_scenes=_list(args.eval_scenes or ""),
        also_train_on=_list(args.also_train_on or ""),
        dqn=key_values(args.dqn, "--dqn"),
        dqn_svo=key_values(args.dqn_svo, "--dqn-svo"),
        pqn=key_values(args.pqn, "--pqn"),
    )


def print_summary(summary) -> None:
    if summary is None or not len(summary):
        print("no completed cells")
        return
    view = summary[["env_id", "scene", "agent", "svo_deg", "n"] + [c for c, _ in SUMMARY_VIEW]].copy()
    view.columns = ["env", "scene", "agent", "svo", "n"] + [name for _, name in SUMMARY_VIEW]
    from hcdqn.results import angle_label

    view["svo"] = [angle_label(s) for s in summary["svo_deg"]]
    low, high = summary["collision_wilson_low"], summary["collision_wilson_high"]
    view["collision"] = [f"{r:.3f} [{lo:.3f},{hi:.3f}]" for r, lo, hi in zip(summary["collision_rate"], low, high)]
    print(view.to_string(index=False, float_format=lambda x: f"{x:.3f}"))


def _count_failed(out: Path) -> int:
    from hcdqn.results import read_text

    path = out / "failed.csv"
    return max(0, len(read_text(path).splitlines()) - 1) if path.is_file() else 0


def _run(spec, args) -> int:
    from hcdqn.engines import run_experiment

    summary = run_experiment(
        spec,
        args.out,  # checked there, an empty one included
        engine=args.engine,
        workers=args.workers,
        retries=args.retries,
        resume=args.resume,
        device=args.device,
        ray_address=args.ray_address,
        show_progress=not args.no_progress,
        command=COMMAND,
    )
    print_summary(summary)
    out = Path(args.out)
    if not args.no_plots:
        from hcdqn.plots import plot_results

        try:
            plot_results(out)
        except Exception as exc:  # the results are committed: a figure that fails does not undo them
            print(f"hcdqn: warning: plots not written ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})", file=sys.stderr)
    print(f"results: {out}/ (results.sqlite; episodes.csv, training.csv, summary.csv, cells.csv, config.json{'' if args.no_plots else ', plots/'})")
    failed = _count_failed(out)
    if failed:
        print(f"hcdqn: error: {failed} cell(s) failed; their errors are in {out / 'failed.csv'}", file=sys.stderr)
        return 1
    return 0


def cmd_run(args) -> int:
    from dataclasses import replace

    from hcdqn.experiment import load_spec

    spec = load_spec(args.spec)
    changes = {}
    if args.steps is not None:
        changes["train_steps"] = args.steps
    if args.episodes is not None:
        changes["eval_episodes"] = args.episodes
    if args.seeds is not None:
        changes["seeds"] = _ints(args.seeds, "--seeds")
    return _run(replace(spec, **changes) if changes else spec, args)


def cmd_evaluate(args) -> int:
    from hcdqn.experiment import evaluate_run

    if args.episodes < 1:
        raise ConfigError(f"--episodes = {args.episodes} is invalid; allowed: an integer >= 1")
    print_summary(evaluate_run(Path(args.run), args.env, args.episodes, args.out, args.video, args.scene, command=COMMAND))
    return 0


def cmd_benchmark(args) -> int:
    from hcdqn.experiment.benchmark import run_benchmark

    envs = [e.strip() for e in args.envs.split(",") if e.strip()] if args.envs else None
    summary = run_benchmark(args.policy, args.out, args.suite, envs, args.episodes, args.name, args.seed, args.sb3_class,
                            args.workers, command=COMMAND)  # fmt: skip
    print_summary(summary)
    return 0


def cmd_report(args) -> int:
    from hcdqn.report import report

    if args.leaderboard:
        from hcdqn.experiment.leaderboard import leaderboard

        if args.by_scene:
            raise ConfigError("--by-scene is not for --leaderboard (it has a table per env already); allowed: one of them")
        text = leaderboard([Path(r) for r in args.results], args.baseline, Path(args.out) if args.out else None, args.title, COMMAND)
        if not args.out:
            print(text, end="")
        return 0
    if args.baseline:
        raise ConfigError("--baseline is only for --leaderboard; allowed: --leaderboard --baseline NAME")
    text = report([Path(r) for r in args.results], by_scene=args.by_scene, title=args.title, command=COMMAND)
    if args.out:
        from hcdqn.results import atomic_write_text

        try:
            atomic_write_text(Path(args.out), text)
        except OSError as exc:
            raise ConfigError(f"--out {args.out}: cannot be written ({exc.strerror or exc}); allowed: a file in a writable folder") from None
    else:
        print(text, end="")
    return 0


def cmd_plot(args) -> int:
    from hcdqn.plots import plot_results

    for path in plot_results(Path(args.results)):
        print(path)
    return 0


def cmd_demo(args) -> int:
    from hcdqn.experiment import ExperimentSpec

    spec = ExperimentSpec(
        name="demo",
        description="egoistic (0 deg) vs prosocial (45 deg) SVO-DQN on crosswalk-v0, with the yield rule for reference",
        envs=["crosswalk-v0"],
        cells=[{"agent": "dqn", "svo": 0.0}, {"agent": "dqn", "svo": 45.0}, {"agent": "yield", "svo": 45.0}],
        seeds=[0],
        train_steps=args.steps,
        eval_episodes=args.episodes,
        validation_episodes=30,  # the validation of its published table
        validation_selection="fixed",
        scene={"observation": {"layout": 1}},  # and its observation
    )
    print(f"hcdqn demo: {spec.description}; {args.steps} training steps per DQN, {args.episodes} evaluation episodes")
    args.engine, args.retries, args.resume, args.ray_address, args.no_plots, args.device = "local", 1, False, None, False, "cpu"
    return _run(spec, args)


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--svo -45,0`` as ``--svo=-45,0``: argparse would take the negative angle for a flag."""
    out = []
    for arg in argv:
        if out and out[-1] in VALUE_FLAGS and arg.startswith("-") and arg[1:2].isdigit():
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


COMMAND: list[str] = []  # this command line, recorded with the results it writes


def main(argv: list[str] | None = None) -> int:
    argv = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
    for old, new in DEPRECATED_FLAGS.items():
        given = [flag for flag in (old, new) if any(a == flag or a.startswith(flag + "=") for a in argv)]
        if len(given) == 2:
            print(f"hcdqn: error: {old} and {new} are one option given twice; allowed: {new} alone", file=sys.stderr)
            return 2
        if given == [old]:
            deprecated(old, new)
    COMMAND[:] = ["hcdqn", *argv]
    args = build_parser().parse_args(argv)
    try:
        if args.command in ("train", "compare"):
            spec = _spec_from_flags(args, args.command)
            if args.command == "train" and len(spec.expand()) != 1:
                raise ConfigError("train runs one agent, SVO angle, seed and env; allowed: use compare for more")
            return _run(spec, args)
        commands = {"run": cmd_run, "evaluate": cmd_evaluate, "benchmark": cmd_benchmark, "plot": cmd_plot, "report": cmd_report,
                    "demo": cmd_demo}  # fmt: skip
        return commands[args.command](args)
    except (ConfigError, MissingExtraError) as exc:
        print(f"hcdqn: error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk, a read-only folder, a file limit
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"hcdqn: error: {exc.strerror or exc}{where}; {KEPT}", file=sys.stderr)
        return 1
    except sqlite3.Error as exc:  # the results database: a full disk, a file size limit
        print(f"hcdqn: error: results.sqlite: {str(exc).splitlines()[0]} (a full disk or a file size limit?); {KEPT}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        out = getattr(args, "out", None)
        print(f"hcdqn: interrupted; {KEPT}{f' in {out}' if out else ''}", file=sys.stderr)
        return 130


KEPT = "every cell and evaluation committed before is kept"


if __name__ == "__main__":
    sys.exit(main())
