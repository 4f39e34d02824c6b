"""Worker processes' start method: the fork server imports what the workers' functions need."""

import functools
import subprocess
import sys
import textwrap

import pytest

from hcdqn.experiment import make_env
from hcdqn.subprocess_env import preload_modules, worker_start_method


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


@pytest.mark.skipif(worker_start_method() != "forkserver", reason="no fork server on this platform")
def test_a_scripts_lambda_workers_fork_from_a_server_that_imported_its_modules(tmp_path):
    """Each worker of a vector env built from a script's lambda imports nothing the script
    imported: a module that records the processes importing it is imported by the script and
    the fork server only, not by the two workers."""
    (tmp_path / "probe_module.py").write_text(textwrap.dedent(f"""
        import os
        with open({str(tmp_path / "imports.txt")!r}, "a") as f:
            f.write(f"{{os.getpid()}}\\n")
        def make():
            import gymnasium as gym
            return gym.make("CartPole-v1")
    """))
    (tmp_path / "script.py").write_text(textwrap.dedent("""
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
    done = subprocess.run([sys.executable, str(tmp_path / "script.py")], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    importers = (tmp_path / "imports.txt").read_text().split()
    assert done.stdout.split()[-1] in importers and len(importers) == 2, importers  # the script, the server
