"""A suite's independent runs on worker processes: the same numbers, on every CPU.

An evaluation run's env step is mostly Python (the TG, the estimator, the observation, the
policy on one torch thread) over a small batch of envs, so a suite of many small runs is bound by
one core. Threads would share the interpreter lock; forked processes do not. Each task runs in a
worker exactly as it would in this process (the same function, arguments and seed), so the
numbers do not depend on the number of workers (tested for the robust and the steer suite).
Unlike MuJoCo's threads, which meet at every control step (a thread more than the free cores
waits for a core each time: ``protocol.physics_threads``), the workers never wait for each
other: a busy core costs them only its share, so there is one per usable CPU.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

#: (function, args, kwargs) of the tasks the workers run (set before they fork: they inherit it,
#: so policies and robots need not be pickled; results travel back pickled).
_TASKS: list[tuple[Callable, tuple, dict]] = []


def _call(k: int) -> Any:
    f, args, kwargs = _TASKS[k]
    return f(*args, **kwargs)


def task_workers(n_tasks: int) -> int:
    """One worker per CPU this process may use, at most one per task."""
    from hopftrack.cores import usable_cpus

    return max(1, min(len(usable_cpus()), n_tasks))


def run_tasks(tasks: list[tuple[Callable, tuple, dict]], workers: int | None = None) -> Iterator[tuple[int, Any]]:
    """(index, result) of each task as it finishes: on ``workers`` forked processes (None:
    :func:`task_workers`), or in this process, in order, for 1 worker or 1 task."""
    workers = task_workers(len(tasks)) if workers is None else workers
    if workers <= 1 or len(tasks) < 2:
        for k, (f, args, kwargs) in enumerate(tasks):
            yield k, f(*args, **kwargs)
        return
    _TASKS[:] = tasks
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"))
    try:
        futures = {pool.submit(_call, k): k for k in range(len(tasks))}
        for f in as_completed(futures):
            yield futures[f], f.result()  # a task's error is raised here
    finally:  # also on an error or an early stop: the tasks not started are dropped
        pool.shutdown(wait=True, cancel_futures=True)
        _TASKS.clear()


def in_order(results: Iterator[tuple[int, Any]], on_next: Callable[[int, dict[int, Any]], None]) -> dict[int, Any]:
    """Collects :func:`run_tasks`' results by index, calling ``on_next(k, done)`` in the tasks'
    order, each as soon as task ``k`` and those before it are in ``done`` (a progress report in
    order); returns ``done``."""
    done: dict[int, Any] = {}
    nxt = 0
    for k, r in results:
        done[k] = r
        while nxt in done:
            on_next(nxt, done)
            nxt += 1
    return done
