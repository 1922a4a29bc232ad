"""Independent games in parallel processes.

Each game is a pure function of its task (a seed, or a picklable description of the game),
so the games run in any order on any number of processes and the results, returned in task
order, are the same as a serial run's.

Worker processes are started with ``forkserver`` (or ``spawn`` where there is none), never
with a plain ``fork``: a forked child inherits the parent's threads' locks in whatever
state they were in (pygame, tqdm's monitor thread, BLAS pools) and can deadlock.

A SIGTERM (``kill``, a CI timeout) stops the workers too: by default it would end only this
process and leave them running their jobs, orphaned.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

from tqdm import tqdm

T = TypeVar("T")
R = TypeVar("R")


def start_method() -> str:
    """The start method worker processes use: ``forkserver`` where the OS has it."""
    return "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"


def run_parallel(
    fn: Callable[..., R],
    seeds: Iterable[T],
    processes: int | None = 2,
    progress: bool = False,
    desc: str | None = None,
    **kwargs: Any,
) -> list[R]:
    """Call ``fn(seed, **kwargs)`` for every item of ``seeds`` in worker processes.

    ``seeds`` holds one item per independent job: an int seed or any picklable task. ``fn``
    must be importable by name (a module-level function) for the workers to find it.
    ``processes=None`` uses every core; ``processes<=1`` runs in this process, which is
    handy under a debugger and gives the same results. With ``progress`` a tqdm bar counts
    finished jobs. Returns the results in the order of ``seeds``, whatever order they finish.
    An exception in a job is raised here once the other jobs are stopped.
    """
    tasks = list(seeds)
    call = functools.partial(fn, **kwargs) if kwargs else fn
    if processes is None:
        processes = os.cpu_count() or 1
    processes = max(1, min(int(processes), len(tasks)))
    bar = tqdm(total=len(tasks), desc=desc, disable=not progress, unit="job")
    results: list[Any] = [None] * len(tasks)
    try:
        if processes == 1:
            for i, task in enumerate(tasks):
                results[i] = call(task)
                bar.update()
            return results
        ctx = mp.get_context(start_method())
        pool = ProcessPoolExecutor(max_workers=processes, mp_context=ctx)
        try:
            with _sigterm_raises():
                futures = {pool.submit(call, task): i for i, task in enumerate(tasks)}
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update()
        except BaseException:
            # Do not wait for the rest of a failed or interrupted batch.
            _stop(pool)
            raise
        pool.shutdown()
        return results
    finally:
        bar.close()


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the workers now (a running job may take minutes)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # no public API in 3.11
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(timeout=10)


@contextlib.contextmanager
def _sigterm_raises():
    """Within: SIGTERM raises SystemExit(143) in the main thread, so that the caller's
    cleanup (stopping the workers) runs; elsewhere nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _raise(signum, _frame):
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
