"""The task maps of a scenario run: record them, and re-run some of their tasks alone in this process.

A scenario's results do not depend on the worker count when (a) :meth:`Context.map` returns results in task
order whatever the workers (``test_scenario_runner``) and (b) every task is a pure function of its arguments:
the same result in a pool process among other tasks as alone in this process, in any order.  The scenario
tests check (b) on the tasks of their module's run instead of running the whole scenario a second time.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from fogcompass.scenarios.runner import Context


@contextlib.contextmanager
def recorded_maps():
    """Within the block every :meth:`Context.map` call is recorded as ``(label, func, tasks, results)``."""
    calls = []
    original = Context.map

    def map_and_record(self, func, tasks, label="tasks"):
        tasks = list(tasks)
        results = original(self, func, tasks, label=label)
        calls.append((label, func, tasks, results))
        return results

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Context, "map", map_and_record)
        yield calls


def same(a, b) -> bool:
    """Exact equality of nested results (dicts, sequences, arrays, numbers; NaN equals NaN)."""
    if isinstance(a, dict) or isinstance(b, dict):
        return isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if hasattr(a, "_asdict") and hasattr(b, "_asdict"):
        return type(a) is type(b) and same(a._asdict(), b._asdict())
    if hasattr(a, "__dataclass_fields__") and type(a) is type(b):
        return all(same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    return bool(a == b)


def rerun_alone(calls) -> list:
    """Re-run the last and the first task of every recorded map, in that order, here (one thread, as the
    ``workers=1`` path does); returns ``(label, task index)`` of every task whose result differs."""
    assert calls, "the scenario run made no Context.map call"
    differ = []
    with threadpool_limits(limits=1):
        for label, func, tasks, results in calls:
            for i in sorted({0, len(tasks) - 1}, reverse=True):
                if not same(func(tasks[i]), results[i]):
                    differ.append((label, i))
    return differ
