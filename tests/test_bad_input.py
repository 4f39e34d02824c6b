"""Every bad input of ``tests/bad_inputs.py`` gets a one-line error naming the key and what is
allowed: from the CLI a non-zero exit with no traceback, from the API a ConfigError."""

import importlib.util
from pathlib import Path

import gymnasium as gym
import pytest

import hcdqn  # noqa: F401
from hcdqn.cli import main
from hcdqn.errors import ConfigError
from helpers import one_line_cli_error
from bad_inputs import CASES, damage_cell, fill, needs_extra, write_files


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("trained")
    args = ["compare", "--agents", "dqn,qlearning,yield", "--svo", "45", "--steps", "300", "--episodes", "1",
            "--out", str(out), "--no-progress", "--no-plots"]  # fmt: skip
    assert main(args) == 0
    return out


def row(case):
    """A case of the table, skipped where it needs an optional extra that is not installed."""
    module, extra = needs_extra(case) or (None, None)
    missing = module is not None and importlib.util.find_spec(module) is None
    skip = pytest.mark.skipif(missing, reason=f"the {extra} extra is not installed: pip install 'hcdqn[{extra}]'")
    return pytest.param(*case, id=case[0], marks=skip)


@pytest.mark.parametrize("cid,kind,payload,expected", [row(case) for case in CASES])
def test_bad_input_gets_a_one_line_answer(cid, kind, payload, expected, tmp_path, trained, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    d, run = str(tmp_path), str(trained)
    payload, expected = fill(payload, d, run), fill(expected, d, run)
    write_files(tmp_path, {})
    if kind == "cli":
        args, files = payload
        write_files(tmp_path, fill(files, d, run))
        assert expected in one_line_cli_error(args, capsys)
    elif kind == "cell":
        cell, how, *names = payload
        damage_cell(trained / "cells" / cell, tmp_path / cell, how, tuple(names))
        args = ["evaluate", str(tmp_path / cell), "--env", "crosswalk-v0", "--episodes", "1", "--out", str(tmp_path / "ev")]
        assert expected in one_line_cli_error(args, capsys)
    else:
        env_id, arg = payload
        env = None
        with pytest.raises(ConfigError) as err:
            if kind == "make":
                env = gym.make(env_id, **arg)
            else:
                env = gym.make(env_id)
                env.reset(seed=0, options=arg)
        if env is not None:
            env.close()
        assert expected in str(err.value) and "\n" not in str(err.value)


def test_the_table_covers_every_kind_of_input():
    kinds = {kind for _, kind, _, _ in CASES}
    assert kinds == {"cli", "cell", "make", "reset"}
    args = [" ".join(payload[0]) for _, kind, payload, _ in CASES if kind == "cli"]
    for what in ("--scene", "spec.toml", "evaluate", "--resume", "plot", "--ray-address"):
        assert any(what in a for a in args), what
    assert len(CASES) >= 120
