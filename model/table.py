"""Table schedules: the angle of a table turning the IMU about its vertical (z) axis, as a function of time.

A rotation-modulated gyrocompass (:mod:`fogcompass.model.rotation`) mounts the IMU on a table whose
angle theta is known (an encoder).  theta is measured clockwise seen from above -- a positive rotation
about the body's down axis z -- from the table's zero mark, the vehicle's forward direction; the IMU's
body axes are the vehicle's turned by theta: ``C_b^v = Rz(theta)``.

Kinds
-----
==============  =======================================================================================
``static``      theta = 0 throughout (one position).
``positions``   ``positions`` equally spaced positions ``0, 360/N, 2 x 360/N, ...`` deg (N = 2: 0/180,
                N = 4: 0/90/180/270), each held ``dwell_s``, turning between them in the same sense
                (a carousel: after the last position the table goes on to the first, 360 deg on) with a
                cosine rate profile of peak ``slew_rate`` (rate continuous, zero at the ends; a slew
                of step Delta lasts ``pi/2 Delta / slew_rate``).
``continuous``  theta = rate t.
``user``        a list of (time, angle) points: the angle holds before the first and after the last,
                and moves between neighbouring points with the same cosine profile (zero rate at
                every point).
==============  =======================================================================================

:meth:`TableSchedule.angle` is the unwrapped angle (it grows past 2 pi); the table encoder's reading is
that angle modulo 360 deg.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["TableKind", "TableSchedule", "MAX_USER_POINTS"]

#: most points of a user schedule
MAX_USER_POINTS = 100_000


class TableKind(str, enum.Enum):
    """How the table turns (module docstring)."""

    STATIC = "static"
    POSITIONS = "positions"
    CONTINUOUS = "continuous"
    USER = "user"


def _finite(name, value, positive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class TableSchedule:
    """The table angle over time.

    Attributes
    ----------
    kind : TableKind or str
    positions : int
        Number of positions of ``positions`` (>= 2).
    dwell_s : float
        Time held at each position [s].
    slew_rate : float
        Peak slew rate between positions [rad/s].
    rate : float
        Rotation rate of ``continuous`` [rad/s] (non-zero; negative turns anticlockwise).
    points : tuple of (float, float)
        The (time [s], angle [rad]) points of ``user``, times strictly increasing.
    """

    kind: TableKind = TableKind.STATIC
    positions: int = 4
    dwell_s: float = 30.0
    slew_rate: float = math.radians(10.0)
    rate: float = math.radians(6.0)
    points: tuple = ()

    def __post_init__(self):
        try:
            object.__setattr__(self, "kind", TableKind(self.kind))
        except ValueError:
            raise ValueError(f"kind must be one of {', '.join(k.value for k in TableKind)}, "
                             f"got {self.kind!r}") from None
        if self.kind is TableKind.POSITIONS:
            if isinstance(self.positions, bool) or not isinstance(self.positions, (int, np.integer)) \
                    or not 2 <= self.positions <= 360:
                raise ValueError(f"positions must be an integer 2..360, got {self.positions!r}")
            _finite("dwell_s", self.dwell_s, positive=True)
            _finite("slew_rate", self.slew_rate, positive=True)
        if self.kind is TableKind.CONTINUOUS:
            if _finite("rate", self.rate) == 0.0:
                raise ValueError("rate must be non-zero for a continuous rotation (use kind='static')")
        if self.kind is TableKind.USER:
            pts = np.asarray(self.points, dtype=float) if len(self.points) else np.zeros((0, 2))
            if pts.ndim != 2 or pts.shape[1] != 2 or not 1 <= pts.shape[0] <= MAX_USER_POINTS:
                raise ValueError(f"points must be 1..{MAX_USER_POINTS} (time [s], angle [rad]) pairs, "
                                 f"got shape {pts.shape}")
            if not np.all(np.isfinite(pts)):
                raise ValueError("points must be finite")
            if np.any(np.diff(pts[:, 0]) <= 0):
                i = int(np.flatnonzero(np.diff(pts[:, 0]) <= 0)[0])
                raise ValueError(f"point times must increase strictly, got {pts[i, 0]:g} s then {pts[i + 1, 0]:g} s")
            object.__setattr__(self, "points", tuple((float(t), float(a)) for t, a in pts))

    # --- derived ---------------------------------------------------------------------------
    @property
    def step(self) -> float:
        """Angle between neighbouring positions of ``positions`` [rad]."""
        return 2.0 * math.pi / self.positions

    @property
    def slew_time_s(self) -> float:
        """Duration of one slew between positions [s] (cosine profile of peak ``slew_rate``)."""
        return math.pi / 2.0 * self.step / self.slew_rate

    @property
    def turns(self) -> bool:
        """Whether the table ever moves."""
        if self.kind is TableKind.USER:
            return len({a for _, a in self.points}) > 1
        return self.kind is not TableKind.STATIC

    def angle(self, t) -> np.ndarray:
        """Unwrapped table angle [rad] at times ``t`` [s], shape of ``t``."""
        return self._evaluate(t)[0]

    def rate_at(self, t) -> np.ndarray:
        """Table rate [rad/s] at times ``t`` [s], shape of ``t``."""
        return self._evaluate(t)[1]

    def _evaluate(self, t):
        t = np.asarray(t, dtype=float)
        zero = np.zeros_like(t)
        if self.kind is TableKind.STATIC:
            return zero, zero.copy()
        if self.kind is TableKind.CONTINUOUS:
            return self.rate * t, np.full_like(t, self.rate)
        if self.kind is TableKind.POSITIONS:
            period = self.dwell_s + self.slew_time_s
            tt = np.maximum(t, 0.0)
            k = np.floor(tt / period)
            local = tt - k * period
            moving = local > self.dwell_s
            frac = np.where(moving, (local - self.dwell_s) / self.slew_time_s, 0.0)
            angle = self.step * (k + 0.5 * (1.0 - np.cos(math.pi * frac)))
            rate = np.where(moving, self.step * 0.5 * math.pi * np.sin(math.pi * frac) / self.slew_time_s, 0.0)
            return angle, rate
        pts = np.asarray(self.points)
        times, angles = pts[:, 0], pts[:, 1]
        i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, max(len(times) - 2, 0))
        if len(times) == 1:
            return np.full_like(t, angles[0]), zero.copy()
        t0, t1 = times[i], times[i + 1]
        a0, a1 = angles[i], angles[i + 1]
        frac = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
        angle = a0 + (a1 - a0) * 0.5 * (1.0 - np.cos(math.pi * frac))
        inside = (t > t0) & (t < t1)
        rate = np.where(inside, (a1 - a0) * 0.5 * math.pi * np.sin(math.pi * frac) / (t1 - t0), 0.0)
        return angle, rate

    def describe(self) -> str:
        """One line, units included."""
        if self.kind is TableKind.STATIC:
            return "static table (one position)"
        if self.kind is TableKind.CONTINUOUS:
            return f"continuous rotation at {math.degrees(self.rate):g} deg/s"
        if self.kind is TableKind.POSITIONS:
            return (f"{self.positions}-position indexing, {self.dwell_s:g} s dwell, slews at "
                    f"{math.degrees(self.slew_rate):g} deg/s peak ({self.slew_time_s:.3g} s each)")
        return f"user schedule of {len(self.points)} points over {self.points[-1][0] - self.points[0][0]:g} s"
