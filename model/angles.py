"""Angle wrapping, written once.

>>> wrap(190.0, 360.0)
-170.0
>>> float(wrap(3 * math.pi / 2))  # doctest: +ELLIPSIS
-1.5707963...
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["wrap", "wrap_deg"]

_TURN = 2.0 * math.pi


def wrap(angle, period: float = _TURN):
    """``angle`` wrapped into ``[-period/2, period/2)``: the signed difference of two headings.

    Parameters
    ----------
    angle : float or array_like
        In the unit of ``period`` (default radians, 2 pi; pass 360.0 for degrees).
    period : float
        One full turn in that unit.

    Returns
    -------
    float or numpy.ndarray
        A Python float for a scalar input, an array otherwise.
    """
    half = 0.5 * period
    if isinstance(angle, (int, float)):
        return (float(angle) + half) % period - half
    return (np.asarray(angle, dtype=float) + half) % period - half


def wrap_deg(angle_deg):
    """``angle_deg`` [deg] wrapped into [-180, 180) [deg]: :func:`wrap` with a 360 deg period."""
    return wrap(angle_deg, 360.0)
