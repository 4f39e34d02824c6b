"""Where the cells of an experiment run: inline, in local worker processes, or on Ray.

Workers are processes that run one cell at a time and stay warm between cells
(libsumo runs one simulation per process, so SUMO cells parallelise safely; a
cell's simulation is closed before the next starts). A worker that dies is
replaced. A failing cell is retried up to ``retries`` times (not again once it fails twice
with the same error: that failure is deterministic), then recorded as failed with its error
(the store's cells table, exported to ``failed.csv``); the sweep goes on.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import socket
import sys
from multiprocessing import connection
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from hcdqn.errors import ConfigError, require_extra
from hcdqn.experiment import Cell, ExperimentRunner, ExperimentSpec, format_error, run_cell

ENGINES = ("local", "ray")
FAULT_KILL_AGENT_ENV = "HCDQN_FAULT_KILL_AGENT"  # a local worker of this agent kills itself (tests only)
PR_SET_PDEATHSIG = 1


def _cell_worker(cell: Cell, spec: ExperimentSpec, out: str, resume: bool = False, device: str = "cpu") -> dict:
    """One cell in a worker process (local or Ray)."""
    if os.environ.get(FAULT_KILL_AGENT_ENV) == cell.agent:
        os.kill(os.getpid(), signal.SIGKILL)  # fault injection, for the tests of worker death
    import torch

    torch.set_num_threads(1)
    try:
        return run_cell(cell, spec, Path(out), resume=resume, device=device)
    finally:
        release_simulators()  # the worker stays warm for its next cell


def exit_with_parent(parent: int) -> None:
    """Linux: the kernel sends SIGTERM to this worker when its parent dies, so that no orphan
    keeps writing into cells/."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):  # not Linux: best effort
        return
    if os.getppid() != parent:  # the parent died before prctl (while this worker imported)
        os._exit(1)


def _process_main(conn, parent: int) -> None:
    """A local worker process: runs cells until told to stop (``None``), sending back
    ("ok", result) or ("error", message) for each."""
    exit_with_parent(parent)
    while True:
        try:
            task = conn.recv()
        except EOFError:  # the parent is gone
            break
        if task is None:
            break
        try:
            conn.send(("ok", _cell_worker(*task)))
        except BaseException as exc:  # reported to the parent, which records or retries it
            conn.send(("error", format_error(exc)))
    conn.close()


def release_simulators() -> None:
    """Close a libsumo simulation a cell left running, so that the next cell can start one."""
    sumo = sys.modules.get("hcdqn.backends.sumo_env")
    if sumo is not None:
        sumo.close_running_simulation()


def run_experiment(
    spec: ExperimentSpec,
    out: str | Path,
    *,
    engine: str = "local",
    workers: int = 1,
    retries: int = 1,
    resume: bool = False,
    device: str = "cpu",
    ray_address: str | None = None,
    show_progress: bool = True,
    command: list[str] | None = None,
) -> pd.DataFrame:
    """Run every cell of `spec` into `out` and return the summary table."""
    if engine not in ENGINES:
        raise ConfigError(f"--engine = {engine!r} is invalid; allowed: one of {', '.join(ENGINES)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers = {workers!r} is invalid; allowed: an integer >= 1")
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ConfigError(f"--retries = {retries!r} is invalid; allowed: an integer >= 0")
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # with two threads, updates slowed 20-60x whenever the other core was busy
    try:
        runner = ExperimentRunner(spec, out, resume=resume, command=command, device=device)
        return _run_cells(runner, engine, workers, retries, ray_address, show_progress)
    finally:
        torch.set_num_threads(threads)  # the caller's setting back


def _run_cells(runner: ExperimentRunner, engine: str, workers: int, retries: int, ray_address: str | None,
               show_progress: bool) -> pd.DataFrame:  # fmt: skip
    bar = tqdm(total=len(runner.cells), desc=f"{runner.spec.name} cells", unit="cell", disable=not show_progress)
    try:
        if engine == "ray":
            _run_ray(runner, retries, ray_address, workers, bar)
        elif workers == 1:
            _run_inline(runner, retries, bar, show_progress)
        else:
            _run_processes(runner, retries, workers, bar)
    finally:
        bar.close()
        summary = runner.finish()
    return summary


def _run_inline(runner: ExperimentRunner, retries: int, bar, show_progress: bool) -> None:
    for cell in runner.cells:
        errors: list[str] = []
        for attempt in range(retries + 1):
            steps = tqdm(total=runner.spec.train_steps, desc=cell.run_id, unit="step", leave=False, disable=not show_progress)
            try:
                result = run_cell(cell, runner.spec, runner.out, progress=steps.update, resume=runner.resume or attempt > 0,
                                  device=runner.device)  # fmt: skip
            except ConfigError:
                raise
            except Exception as exc:  # recorded, and the sweep goes on
                errors.append(format_error(exc))
                if attempt == retries or not worth_retrying(errors):
                    runner.record_failure(cell, errors[-1])
                    break
                continue
            finally:
                steps.close()
            runner.record(result)
            break
        bar.update(1)


def worth_retrying(errors: list[str]) -> bool:
    """Whether a cell that failed with `errors` (oldest first) may be run again: not after a
    configuration error, nor after the same error twice in a row (a deterministic failure)."""
    return not errors[-1].startswith("ConfigError") and not (len(errors) > 1 and errors[-1] == errors[-2])


class _Worker:
    """A warm local worker process and the cell it is running, if any."""

    def __init__(self, context) -> None:
        self.conn, child = context.Pipe(duplex=True)
        self.process = context.Process(target=_process_main, args=(child, os.getpid()))
        self.process.start()
        child.close()
        self.task: tuple[Cell, int] | None = None

    def start(self, cell: Cell, attempt: int, runner: ExperimentRunner) -> None:
        self.task = (cell, attempt)
        self.conn.send((cell, runner.spec, str(runner.out), runner.resume or attempt > 0, runner.device))

    def outcome(self) -> tuple[str, str | dict] | None:
        """("ok", result) or ("error", message) once its cell ended, else None."""
        if self.conn.poll():
            try:
                return self.conn.recv()
            except EOFError:  # the process ended without sending anything
                pass
        elif self.process.is_alive():
            return None
        self.process.join(30)
        return "error", f"worker process died (exit code {self.process.exitcode})"

    def stop(self, wait: bool) -> None:
        if wait and self.process.is_alive():
            with contextlib.suppress(OSError):
                self.conn.send(None)
            self.process.join(10)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5)
        self.conn.close()


def _run_processes(runner: ExperimentRunner, retries: int, workers: int, bar) -> None:
    """At most `workers` spawned worker processes, each running cell after cell. A process that
    dies (killed, out of memory, a crashed simulator) is noticed through its sentinel, so nothing
    hangs, and replaced by a fresh one."""
    context = multiprocessing.get_context("spawn")
    queue = [(cell, 0) for cell in runner.cells]
    errors: dict[str, list[str]] = {cell.key: [] for cell in runner.cells}
    pool: list[_Worker] = []
    try:
        while queue or any(w.task for w in pool):
            for worker in [w for w in pool if w.task is None] + [None] * (workers - len(pool)):
                if not queue:
                    break
                if worker is None:
                    worker = _Worker(context)
                    pool.append(worker)
                worker.start(*queue.pop(0), runner)
            busy = [w for w in pool if w.task]
            connection.wait([w.process.sentinel for w in busy] + [w.conn for w in busy], timeout=5.0)
            for worker in busy:
                result = worker.outcome()
                if result is None:
                    continue
                (cell, attempt), worker.task = worker.task, None
                if not worker.process.is_alive():
                    pool.remove(worker)
                    worker.stop(wait=False)
                status, payload = result
                if status == "ok":
                    runner.record(payload)
                else:
                    errors[cell.key].append(payload)
                    if attempt < retries and worth_retrying(errors[cell.key]):
                        queue.append((cell, attempt + 1))
                        continue
                    runner.record_failure(cell, payload)
                bar.update(1)
    finally:
        for worker in pool:
            worker.stop(wait=not any(w.task for w in pool))


def check_ray_address(address: str) -> None:
    """A quick look before ``ray.init``, which retries an unreachable address for a minute or more."""
    allowed = "allowed: auto (a cluster started with `ray start`), HOST:PORT or ray://HOST:PORT"
    if address == "auto":
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--ray-address = {address!r} is invalid; {allowed}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=3).close()
    except OSError as exc:
        raise ConfigError(f"--ray-address = {address!r}: cannot connect ({exc.strerror or exc}); {allowed}") from None


def _run_ray(runner: ExperimentRunner, retries: int, address: str | None, workers: int, bar) -> None:
    ray = require_extra("ray", "ray")
    if not ray.is_initialized():
        if address:
            check_ray_address(address)
            try:
                ray.init(address=address, log_to_driver=False)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise ConfigError(f"--ray-address = {address!r}: no Ray cluster there ({str(exc).splitlines()[0][:160]})") from None
        else:
            ray.init(num_cpus=workers, log_to_driver=False, include_dashboard=False)
    # Ray reuses its worker processes (warm, as the local ones); each cell closes its simulation
    options = {"num_cpus": 1, "max_retries": retries, "retry_exceptions": True}
    if os.environ.get(FAULT_KILL_AGENT_ENV):
        options["runtime_env"] = {"env_vars": {FAULT_KILL_AGENT_ENV: os.environ[FAULT_KILL_AGENT_ENV]}}
    remote = ray.remote(**options)(_cell_worker)
    out = str(runner.out.resolve())
    pending = {remote.remote(cell, runner.spec, out, runner.resume, runner.device): cell for cell in runner.cells}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            cell = pending.pop(ref)
            try:
                runner.record(ray.get(ref))
            except Exception as exc:
                cause = getattr(exc, "cause", None) or exc
                runner.record_failure(cell, format_error(cause))
            bar.update(1)
