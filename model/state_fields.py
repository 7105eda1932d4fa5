"""Checked fields of a restored state (an FMU state's internal dictionary, a stream's ``get_state``): each read
names the field that is missing, of the wrong kind or shape, not finite or out of range (a ValueError), so a
damaged or foreign state is refused before anything of it is used."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["state_array", "state_number"]


def state_array(internal: dict, key: str, shape=None, dtype=float) -> np.ndarray:
    """``internal[key]`` as a finite array of ``shape`` (ValueError naming the key otherwise)."""
    if key not in internal:
        raise ValueError(f"the FMU state lacks {key!r}")
    arr = internal[key]
    if not isinstance(arr, np.ndarray):
        raise ValueError(f"the FMU state's {key!r} is not an array")
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"the FMU state's {key!r} has shape {arr.shape}, expected {tuple(shape)}")
    arr = arr.astype(dtype)
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ValueError(f"the FMU state's {key!r} holds non-finite values")
    return arr


def state_number(internal: dict, key: str, kind=float, low=None, high=None):
    """``internal[key]`` as a finite ``kind`` number within [low, high] (ValueError naming the key otherwise)."""
    if key not in internal:
        raise ValueError(f"the FMU state lacks {key!r}")
    x = internal[key]
    if isinstance(x, bool) or not isinstance(x, (int, float)) or (kind is int and not isinstance(x, int)):
        raise ValueError(f"the FMU state's {key!r} is not a {kind.__name__}")
    x = kind(x)
    if kind is float and not math.isfinite(x):
        raise ValueError(f"the FMU state's {key!r} is not finite")
    if (low is not None and x < low) or (high is not None and x > high):
        raise ValueError(f"the FMU state's {key!r} = {x} is out of range")
    return x
