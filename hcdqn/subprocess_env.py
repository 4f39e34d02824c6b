"""Envs in their own processes: the processes' start method, and one env behind the
``gymnasium.Env`` API.

libsumo runs one simulation per process. A SUMO cell steps its training env in the worker
itself (several times faster than through a pipe) and keeps the rarely used validation env in
a subprocess, through gymnasium's ``AsyncVectorEnv`` with one env and no autoreset.
"""

from __future__ import annotations

import ast
import functools
import importlib.machinery
import json
import multiprocessing
import os
import subprocess
import sys
import types
from multiprocessing import forkserver, spawn, util
from pathlib import Path
from typing import Callable

import gymnasium as gym
import numpy as np


def worker_start_method(*fns: Callable) -> str:
    """The start method for processes that run `fns`: a fork server that has imported their
    modules once (where the platform has one; else "spawn"), so that each process forks from it
    in milliseconds instead of importing them afresh, as a spawned one does (seconds each: torch,
    pandas, highway-env). The server starts no simulation, so each process still starts its own.
    The server starts at the first call here, or earlier with another library's first fork-server
    process (stable-baselines3's ``SubprocVecEnv`` uses one by default), once per process: later
    processes get the environment variables and preloaded modules of that moment."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"
    # read when the server starts (once per process): a module named later is imported by each process instead
    multiprocessing.set_forkserver_preload(preload_modules(*fns))
    forkserver.ensure_running()  # now, in the working directory the preload was checked in
    return "forkserver"


def preload_modules(*fns: Callable) -> list[str]:
    """The modules a fork server imports for `fns`, in the order this process imported them: each
    fn's module; for a script's function (``__main__``, a lambda too) the modules of what it names;
    and, where ``__main__`` is a script, the modules its top-level import statements name, as
    each process runs the script's imports again (multiprocessing's own preload of ``__main__``
    does nothing on Python 3.11: the server never gets the script's path, CPython issue
    gh-126631). A module the server would find in another file than this process did is left to
    each worker (``_importable``)."""
    wanted = {"__main__"}  # the script itself, on a Python whose server can import it
    for fn in fns:
        while isinstance(fn, functools.partial):
            fn = fn.func
        module = getattr(fn, "__module__", None) or "__main__"
        wanted.add(module)
        if module == "__main__":
            wanted |= _modules_named(fn)
    script = getattr(sys.modules.get("__main__"), "__file__", None)
    if script:
        wanted |= _imports_of(script)
    order = {name: i for i, name in enumerate(sys.modules)}
    return sorted((m for m in wanted if m == "__main__" or _importable(m)), key=lambda m: order.get(m, -1))


def _modules_named(fn: Callable, depth: int = 3) -> set[str]:
    """The modules of the globals a function's code names, and of its closure's values."""
    code, names = getattr(fn, "__code__", None), getattr(fn, "__globals__", {})
    if code is None:
        return set()
    found = _modules_of(names[name] for name in code.co_names if name in names)
    for cell in getattr(fn, "__closure__", None) or ():
        try:
            value = cell.cell_contents
        except ValueError:  # an empty cell
            continue
        found |= _modules_of([value])
        if depth and callable(value) and getattr(value, "__module__", None) == "__main__":
            found |= _modules_named(value, depth - 1)
    return found


def _imports_of(path: str) -> set[str]:
    """The modules a script's top-level import statements name (``import a.b`` binds only ``a``),
    outside its functions and classes; none if it cannot be read."""
    try:
        tree = ast.parse(Path(path).read_bytes())
    except (OSError, SyntaxError, ValueError):
        return set()
    found, todo = set(), list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found |= {node.module, *(f"{node.module}.{alias.name}" for alias in node.names if f"{node.module}.{alias.name}" in sys.modules)}
        elif not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            todo.extend(child for child in ast.iter_child_nodes(node) if isinstance(child, ast.stmt))
    return found


def _modules_of(values) -> set[str]:
    """The modules that define `values` (a module: itself)."""
    found = set()
    for value in values:
        name = value.__name__ if isinstance(value, types.ModuleType) else getattr(value, "__module__", None)
        if isinstance(name, str) and name != "__main__":
            found.add(name)
    return found


@functools.cache
def server_search_path(cwd: str) -> tuple[str, ...]:
    """The search path of a fork server started in `cwd`: that of ``python -c`` there, with this
    process's interpreter, flags and environment (not this process's path, nor entries a script
    added to it); empty if it cannot be read."""
    command = [spawn.get_executable(), *util._args_from_interpreter_flags(), "-c", "import json, sys; print(json.dumps(sys.path))"]
    try:
        done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=60, check=True)
        return tuple(os.path.join(cwd, p) for p in json.loads(done.stdout))  # "" is the working directory
    except (OSError, subprocess.SubprocessError, ValueError):
        return ()


def _importable(name: str) -> bool:
    """Whether a fork server started here would import `name` from the file this process did. Its
    search path is not this process's (on Python 3.11 the server does not take it: CPython issue
    gh-117378; ``server_search_path``), and a module it found elsewhere would stand in for this
    process's own in every worker."""
    module, top = sys.modules.get(name), sys.modules.get(name.partition(".")[0])
    if getattr(module, "__file__", None) is None or getattr(top, "__file__", None) is None:
        return False
    path = list(server_search_path(os.getcwd()))
    for finder in sys.meta_path:  # as the server's import would look, on its own search path
        if not hasattr(finder, "find_spec"):
            continue
        try:
            found = finder.find_spec(top.__name__, path if finder is importlib.machinery.PathFinder else None)
        except Exception:  # noqa: BLE001 - a third-party import hook: leave the module to the workers
            return False
        if found is not None:
            origin = getattr(found, "origin", None)
            return origin is not None and os.path.realpath(origin) == os.path.realpath(top.__file__)
    return False


def info_of(infos: dict, i: int) -> dict:
    """Env `i`'s ``info`` from a vector env's batched one (masks dropped, nested dicts too)."""
    return {k: _pick(v, i) for k, v in infos.items() if not k.startswith("_")}


def _pick(value, i):
    if isinstance(value, dict):
        return info_of(value, i)
    return value[i].item() if hasattr(value[i], "item") else value[i]


class SubprocessEnv(gym.Env):
    """``env_fn()`` built and stepped in a spawned process; ``reset`` starts every episode."""

    def __init__(self, env_fn: Callable[[], gym.Env]) -> None:
        mode = gym.vector.AutoresetMode.DISABLED
        self.vector = gym.vector.AsyncVectorEnv([env_fn], context="spawn", autoreset_mode=mode)
        self.observation_space = self.vector.single_observation_space
        self.action_space = self.vector.single_action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, infos = self.vector.reset(seed=None if seed is None else [seed], options=options)
        return obs[0], info_of(infos, 0)

    def step(self, action):
        obs, rewards, terminated, truncated, infos = self.vector.step(np.array([action]))
        return obs[0], float(rewards[0]), bool(terminated[0]), bool(truncated[0]), info_of(infos, 0)

    def close(self) -> None:
        self.vector.close()
