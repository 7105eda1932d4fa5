"""The IMU's sample clock and the master's step count, written once (the native build's generated tables carry
the clock as ``FC_SAMPLES_DUE`` with ``FC_SAMPLE_CLOCK_TOLERANCE`` and ``FC_SAMPLE_CLOCK_SLACK``).

An IMU sampling at ``fs`` from power-on ``t0`` has produced ``samples_due(t, t0, fs)`` samples by time ``t``: the
samples whose intervals end at or before ``t``.  The product ``(t - t0) * fs`` of a communication point that lands
on a sample boundary can come out a few ulps short of the integer (0.3 s at 10 Hz is 2.9999999999999996 samples);
:data:`SAMPLE_CLOCK_TOLERANCE` (1e-7 of a sample) counts such a boundary as reached.  A master's run of
``duration`` at ``step`` takes ``step_count(duration, step)`` communication steps, the last one shorter when the
step does not divide the run (a remainder below :data:`STEP_TOLERANCE` of a step is rounding, not a step).
A block's sums are added in sample order (:func:`accumulate_rows`), the native build's order, so both builds give
bit-identical step means.
"""

from __future__ import annotations

import math

import numpy as np

from fogcompass.model._numba import jit

__all__ = ["SAMPLE_CLOCK_TOLERANCE", "STEP_TOLERANCE", "SAMPLE_CLOCK_SLACK", "samples_due", "step_count",
           "accumulate_rows"]

#: a sample boundary is reached when the clock is within this fraction of a sample of it
SAMPLE_CLOCK_TOLERANCE = 1e-7
#: a run's remainder shorter than this fraction of a step is rounding, not one more step
STEP_TOLERANCE = 1e-9
#: samples a consumer (the Gyrocompass, the SWAKF) accepts beyond its own clock's count: a source whose clock
#: rounds the other way at a boundary
SAMPLE_CLOCK_SLACK = 1


def samples_due(t: float, t0: float, fs: float) -> int:
    """Samples an IMU at ``fs`` [Hz] powered on at ``t0`` [s] has produced by ``t`` [s]."""
    return int(math.floor((t - t0) * fs + SAMPLE_CLOCK_TOLERANCE))


def step_count(duration: float, step: float) -> int:
    """Communication steps of ``step`` [s] that cover ``duration`` [s] (at least one; the last may be shorter)."""
    return max(1, int(math.ceil(duration / step - STEP_TOLERANCE)))


@jit(cache=False)  # the Python FMUs carry this module: their folder may be read-only
def _accumulate(acc, a, b):  # pragma: no cover - compiled
    for i in range(a.shape[0]):
        for j in range(3):
            acc[j] += a[i, j]
        for j in range(3):
            acc[3 + j] += b[i, j]


def accumulate_rows(acc: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
    """``acc[:3] += a[i]`` and ``acc[3:] += b[i]`` for i = 0, 1, ... in order (each sum sequential, the
    native build's summation order), for (n, 3) arrays ``a`` and ``b``."""
    _accumulate(acc, np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float))
