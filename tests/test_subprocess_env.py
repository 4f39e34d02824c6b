"""Worker processes' start method: the fork server imports what the workers' functions need."""

import functools
import multiprocessing
import os
import subprocess
import sys
import textwrap

import pytest

from hcdqn.experiment import make_env
from hcdqn.subprocess_env import preload_modules


def script_function(source: str, **names):
    """A function defined as a script defines it (its module ``__main__``)."""
    namespace = {"__name__": "__main__", **names}
    exec(source, namespace)
    return namespace["fn"]


def test_preload_holds_a_functions_module_and_those_a_scripts_function_names():
    assert make_env.__module__ in preload_modules(functools.partial(make_env, "crosswalk-v0", {}))
    fn = script_function("fn = lambda: make_env('crosswalk-v0', {})", make_env=make_env)
    assert fn.__module__ == "__main__" and make_env.__module__ in preload_modules(fn)
    closure = script_function("def outer(f):\n    return lambda: f('crosswalk-v0', {})\nfn = outer(make_env)", make_env=make_env)
    assert make_env.__module__ in preload_modules(closure)
    uses_module = script_function("fn = lambda: textwrap.dedent('x')", textwrap=textwrap)
    assert "textwrap" in preload_modules(uses_module)


FORK_SERVER = pytest.mark.skipif("forkserver" not in multiprocessing.get_all_start_methods(), reason="no fork server on this platform")


def write_script(folder, record):
    """A script that steps a vector env built from its lambda, and a module beside it that
    appends the pid and its own path to `record` when imported."""
    (folder / "probe_module.py").write_text(textwrap.dedent(f"""
        import os
        with open({str(record)!r}, "a") as f:
            f.write(f"{{os.getpid()}} {{__file__}}\\n")
        def make():
            import gymnasium as gym
            return gym.make("CartPole-v1")
    """))
    (folder / "script.py").write_text(textwrap.dedent("""
        import os
        import gymnasium as gym
        import probe_module
        from hcdqn.subprocess_env import worker_start_method

        if __name__ == "__main__":
            fn = lambda: probe_module.make()
            envs = gym.vector.AsyncVectorEnv([fn] * 2, context=worker_start_method(fn))
            envs.reset(seed=0)
            envs.close()
            print(os.getpid())
    """))


def run_script(script, cwd) -> str:
    done = subprocess.run([sys.executable, str(script)], cwd=cwd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()[-1]  # the script's pid


@FORK_SERVER
def test_a_scripts_lambda_workers_fork_from_a_server_that_imported_its_modules(tmp_path):
    """Each worker of a vector env built from a script's lambda imports nothing the script
    imported: a module that records the processes importing it is imported by the script and
    the fork server only, not by the two workers."""
    write_script(tmp_path, tmp_path / "imports.txt")
    pid = run_script(tmp_path / "script.py", cwd=tmp_path)
    importers = [line.split()[0] for line in (tmp_path / "imports.txt").read_text().splitlines()]
    assert pid in importers and len(importers) == 2, importers  # the script, the server


@FORK_SERVER
def test_a_module_the_server_would_find_elsewhere_is_left_to_the_workers(tmp_path):
    """Run from a folder holding another module of the same name (one that raises on import),
    the workers still get the script's own module, and nothing stops the server."""
    (tmp_path / "app").mkdir()
    (tmp_path / "elsewhere").mkdir()
    write_script(tmp_path / "app", tmp_path / "imports.txt")
    (tmp_path / "elsewhere" / "probe_module.py").write_text("raise RuntimeError('not the script module')\n")
    run_script(tmp_path / "app" / "script.py", cwd=tmp_path / "elsewhere")
    files = {line.split()[1] for line in (tmp_path / "imports.txt").read_text().splitlines()}
    assert files == {str(tmp_path / "app" / "probe_module.py")}
    assert len((tmp_path / "imports.txt").read_text().splitlines()) == 3  # the script and each worker


@FORK_SERVER
def test_a_module_on_a_path_the_script_added_is_not_taken_from_the_servers_path(tmp_path):
    """A script that puts its module's folder on sys.path itself, where the server's own path
    (here PYTHONPATH) holds another module of that name: the workers get the script's."""
    for folder in ("app", "lib", "decoy"):
        (tmp_path / folder).mkdir()
    write_script(tmp_path / "lib", tmp_path / "imports.txt")
    script = (tmp_path / "lib" / "script.py").read_text()
    (tmp_path / "lib" / "script.py").unlink()
    (tmp_path / "app" / "script.py").write_text(f"import sys\nsys.path.insert(0, {str(tmp_path / 'lib')!r})\n" + script)
    (tmp_path / "decoy" / "probe_module.py").write_text("raise RuntimeError('not the script module')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path / "decoy"), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, str(tmp_path / "app" / "script.py")], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    files = {line.split()[1] for line in (tmp_path / "imports.txt").read_text().splitlines()}
    assert files == {str(tmp_path / "lib" / "probe_module.py")}


def test_a_scripts_dotted_imports_are_preloaded_and_those_in_its_functions_are_not(tmp_path):
    """``import a.b`` binds only ``a``: the preload reads the script's top-level import statements."""
    (tmp_path / "script.py").write_text(textwrap.dedent("""
        import json.decoder
        if True:
            from email import message
        from hcdqn.subprocess_env import preload_modules

        def later():
            import csv

        if __name__ == "__main__":
            print(" ".join(preload_modules(lambda: None)))
    """))
    done = subprocess.run([sys.executable, str(tmp_path / "script.py")], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    preload = done.stdout.split()
    assert {"json.decoder", "email.message", "hcdqn.subprocess_env"} <= set(preload) and "csv" not in preload
