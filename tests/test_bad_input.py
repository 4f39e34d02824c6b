"""Every bad input of ``tests/bad_inputs.py`` gets a one-line error naming the key and what is
allowed: from the CLI a non-zero exit with no traceback, from the API a ConfigError."""

import shutil
from pathlib import Path

import gymnasium as gym
import pytest
import torch

import hcdqn  # noqa: F401
from hcdqn.cli import main
from hcdqn.errors import ConfigError
from tests.bad_inputs import BAD_NET, CASES


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("trained")
    args = ["compare", "--agents", "dqn,qlearning,yield", "--svo", "45", "--steps", "300", "--episodes", "1",
            "--out", str(out), "--no-progress", "--no-plots"]  # fmt: skip
    assert main(args) == 0
    return out


def fill(value, d: str, run: str):
    if isinstance(value, str):
        return value.replace("{d}", d).replace("{run}", run)
    if isinstance(value, dict):
        return {k: fill(v, d, run) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(fill(v, d, run) for v in value)
    return value


def write_files(folder: Path, files: dict) -> None:
    for name, text in {**BAD_NET, **files}.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(text if isinstance(text, bytes) else text.encode())


def damage_cell(source: Path, target: Path, how: str, names: tuple[str, ...]) -> None:
    shutil.copytree(source, target)
    for name in names:
        path = target / name
        if how == "delete":
            path.unlink()
        elif how == "garble":
            path.write_bytes(b"\x00garbage")
        elif how == "drop_keys":
            state = torch.load(path, weights_only=False)
            del state["q"], state["target"]
            torch.save(state, path)


def one_line_cli_error(args, capsys) -> str:
    code = main(args)
    err = capsys.readouterr().err
    assert code != 0, f"exit 0 for {args}"
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("cid,kind,payload,expected", CASES, ids=[c[0] for c in CASES])
def test_bad_input_gets_a_one_line_answer(cid, kind, payload, expected, tmp_path, trained, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    d, run = str(tmp_path), str(trained)
    payload, expected = fill(payload, d, run), fill(expected, d, run)
    write_files(tmp_path, {})
    if kind == "cli":
        args, files = payload
        write_files(tmp_path, {k: fill(v, d, run) if isinstance(v, str) else v for k, v in files.items()})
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
    for what in ("--scenario", "spec.toml", "evaluate", "--resume", "plot", "--ray-address"):
        assert any(what in a for a in args), what
    assert len(CASES) >= 120
