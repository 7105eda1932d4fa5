"""Worker processes for Monte Carlo work: one BLAS thread each.

Each worker runs single-threaded numerical code; letting every process also
run a multi-threaded BLAS oversubscribes the cores (measured here: two
workers ran four times slower than with one BLAS thread each).  Workers are
forked and limit their BLAS/OpenMP pools to one thread (threadpoolctl) before
the first task.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

__all__ = ["process_pool", "max_workers"]

_LIMITS = None


def _single_threaded():
    global _LIMITS
    from threadpoolctl import threadpool_limits

    _LIMITS = threadpool_limits(limits=1)  # kept for the life of the worker


def max_workers() -> int:
    """The most worker processes a pool may have: 4 per CPU this process may run on, at least 8 (more only
    oversubscribe the cores, and each one is a whole Python process)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        cpus = os.cpu_count() or 1
    return max(8, 4 * cpus)


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` forked, single-threaded processes (at most :func:`max_workers`)."""
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if workers > max_workers():
        raise ValueError(f"workers = {workers} is more than {max_workers()} (4 per CPU of this machine, at least 8): "
                         "more processes only oversubscribe the cores")
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(method),
                               initializer=_single_threaded)
