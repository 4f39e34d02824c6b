"""Hand-built snapshots for the core tests."""

import math

from hcdqn.interface import CROSSING, DONE, WAITING, EgoState, PedestrianState, Snapshot
from hcdqn.scenario import default_config


def ego(s=100.0, speed=10.0, accel=0.0):
    return EgoState(s=s, speed=speed, accel=accel, heading=0.0, length=4.5, width=1.8)


def ped(pid="p", lon=10.0, lat=0.0, v_lon=0.0, v_lat=1.3, heading=math.pi / 2, state=CROSSING, wait=0.0):
    return PedestrianState(pid, lon, lat, v_lon, v_lat, heading, state, wait)


def snapshot(peds=(), s=100.0, speed=10.0, time_s=0.0, collision=False, accel=0.0):
    return Snapshot(time_s, ego(s, speed, accel), list(peds), [(118.0, 122.0)], 200.0, collision)


CONFIG = default_config()
__all__ = ["CONFIG", "CROSSING", "DONE", "WAITING", "cell_dir", "ego", "one_line_cli_error", "ped", "run_name", "snapshot", "stored_episodes"]


def stored_episodes(out):
    """Every episode row of the results store in folder `out`."""
    from hcdqn.store import ResultsStore

    store = ResultsStore.open(out, create=False)
    try:
        return store.episodes()
    finally:
        store.close()


def cell_dir(out, name: str):
    """The folder of the cell `name` (its run id without the content hash) in results folder `out`."""
    from pathlib import Path

    (found,) = Path(out, "cells").glob(f"{name}__????????")
    return found


def run_name(run_id: str) -> str:
    """A run id without its content hash."""
    return run_id.rsplit("__", 1)[0]


def one_line_cli_error(args, capsys) -> str:
    """The stderr of ``hcdqn ARGS``, checked to be one line with a non-zero exit and no traceback."""
    from hcdqn.cli import main

    code = main(args)
    err = capsys.readouterr().err
    assert code != 0, f"exit 0 for {args}"
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err
