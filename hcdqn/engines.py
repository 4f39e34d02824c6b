"""Where the cells of an experiment run: inline, in local worker processes, or on Ray.

Each cell runs in its own worker process (libsumo runs one simulation per
process), so SUMO cells parallelise safely. A failing cell is retried
``retries`` times, then recorded in ``failed.csv`` with its error; the sweep goes on.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from hcdqn.errors import ConfigError, require_extra
from hcdqn.experiment import Cell, ExperimentRunner, ExperimentSpec, format_error, run_cell

ENGINES = ("local", "ray")


def _cell_worker(cell: Cell, spec: ExperimentSpec, out: str) -> dict:
    import torch

    torch.set_num_threads(1)
    return run_cell(cell, spec, Path(out))


def run_experiment(
    spec: ExperimentSpec,
    out: Path,
    *,
    engine: str = "local",
    workers: int = 1,
    retries: int = 1,
    resume: bool = False,
    ray_address: str | None = None,
    show_progress: bool = True,
) -> pd.DataFrame:
    """Run every cell of `spec` into `out` and return the summary table."""
    if engine not in ENGINES:
        raise ConfigError(f"--engine = {engine!r} is invalid; allowed: one of {', '.join(ENGINES)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers = {workers!r} is invalid; allowed: an integer >= 1")
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ConfigError(f"--retries = {retries!r} is invalid; allowed: an integer >= 0")
    runner = ExperimentRunner(spec, out, resume=resume)
    bar = tqdm(total=len(runner.cells), desc=f"{spec.name} cells", unit="cell", disable=not show_progress)
    try:
        if engine == "ray":
            _run_ray(runner, retries, ray_address, workers, bar)
        elif workers == 1:
            _run_inline(runner, retries, bar, show_progress)
        else:
            _run_pool(runner, retries, workers, bar)
    finally:
        bar.close()
        summary = runner.finish()
    return summary


def _run_inline(runner: ExperimentRunner, retries: int, bar, show_progress: bool) -> None:
    for cell in runner.cells:
        for attempt in range(retries + 1):
            steps = tqdm(total=runner.spec.train_steps, desc=cell.run_id, unit="step", leave=False, disable=not show_progress)
            try:
                result = run_cell(cell, runner.spec, runner.out, progress=steps.update)
            except ConfigError:
                raise
            except Exception as exc:  # recorded, and the sweep goes on
                if attempt == retries:
                    runner.record_failure(cell.run_id, format_error(exc))
                continue
            finally:
                steps.close()
            runner.record(result)
            break
        bar.update(1)


def _run_pool(runner: ExperimentRunner, retries: int, workers: int, bar) -> None:
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, max_tasks_per_child=1) as pool:
        attempts = {cell: 0 for cell in runner.cells}
        futures = {pool.submit(_cell_worker, cell, runner.spec, str(runner.out)): cell for cell in runner.cells}
        try:
            while futures:
                finished, _ = wait(futures, return_when=FIRST_COMPLETED)
                for future in finished:
                    cell = futures.pop(future)
                    try:
                        runner.record(future.result())
                    except Exception as exc:  # includes a worker process that died
                        attempts[cell] += 1
                        if attempts[cell] <= retries:
                            futures[pool.submit(_cell_worker, cell, runner.spec, str(runner.out))] = cell
                            continue
                        runner.record_failure(cell.run_id, format_error(exc))
                    bar.update(1)
        except KeyboardInterrupt:
            for future in futures:
                future.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _run_ray(runner: ExperimentRunner, retries: int, address: str | None, workers: int, bar) -> None:
    ray = require_extra("ray", "ray")
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, log_to_driver=False, include_dashboard=False)
    # one process per task (max_calls=1): libsumo runs one simulation per process
    remote = ray.remote(num_cpus=1, max_calls=1, max_retries=retries, retry_exceptions=True)(_cell_worker)
    pending = {remote.remote(cell, runner.spec, str(runner.out.resolve())): cell for cell in runner.cells}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            cell = pending.pop(ref)
            try:
                runner.record(ray.get(ref))
            except Exception as exc:
                cause = getattr(exc, "cause", None) or exc
                runner.record_failure(cell.run_id, format_error(cause))
            bar.update(1)
