"""Independent runs shared out over worker processes (the 2 cores), results in job order.

Each job is seeded on its own, so a run's result does not depend on which process ran it or
when: one worker or two give the same numbers. Workers are started with ``spawn`` (a fresh
interpreter: torch's threads do not survive a ``fork``) and run one thread of torch each.
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from tqdm import tqdm


def run_parallel(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    workers: int,
    on_done: Callable[[Any, Any], None] | None = None,
    desc: str = "runs",
) -> list[Any]:
    """``[fn(job) for job in jobs]`` in up to ``workers`` processes; ``fn`` must be a module
    level function. ``on_done(job, result)`` runs in this process as each job finishes (to
    save it at once). A failed job raises here, after the others were cancelled."""
    results: list[Any] = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc=desc, unit="run", file=sys.stderr)
    try:
        if workers <= 1 or len(jobs) <= 1:
            for i, job in enumerate(jobs):
                results[i] = fn(job)
                if on_done is not None:
                    on_done(job, results[i])
                bar.update()
            return results
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx) as pool:
            futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
            try:
                for future in as_completed(futures):
                    i = futures[future]
                    results[i] = future.result()
                    if on_done is not None:
                        on_done(jobs[i], results[i])
                    bar.update()
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
        return results
    finally:
        bar.close()
