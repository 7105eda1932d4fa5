"""Platform motion: static, a turntable stepping in heading, or a swaying (moored) base; a table on it.

Attitude and body rates [rad, rad/s] as functions of time, for the Platform FMU
and the scenarios.  Body rates are the angular rate of the body relative to the
NED frame in body (FRD) axes, from the Euler-angle rates::

    w_b = [roll' - heading' sin(pitch),
           pitch' cos(roll) + heading' cos(pitch) sin(roll),
           -pitch' sin(roll) + heading' cos(pitch) cos(roll)]

Turntable: ``positions`` headings ``heading + k step``, each held ``dwell_s``,
the table slewing between them at ``slew_rate`` (a smooth cosine profile, so
the rate is continuous).  Sway: sinusoidal roll, pitch and yaw oscillations
``A sin(2 pi t / T + phase)`` about the mean attitude.

Table: any of these motions may carry a table turning the IMU about the vehicle's z (down) axis by the
angle theta of a :class:`~fogcompass.model.table.TableSchedule` (clockwise seen from above, 0 at the
vehicle's forward mark).  The IMU's attitude is then ``C_b^n = C_v^n Rz(theta)`` (the vehicle's attitude
above, the table's on top; roll, pitch, heading are the IMU's, from that matrix) and its body rate
``Rz(theta)^T w_v + [0, 0, theta']``.  On a tilted vehicle the IMU's own roll and pitch change as the table
turns.  (The ``turntable`` mode instead turns the platform itself about the local vertical: its heading
output is the turntable's, its table angle 0.)

References
----------
.. [1] D. H. Titterton, J. L. Weston, "Strapdown Inertial Navigation
   Technology", 2nd ed., IET (2004), eq. 3.52 (Euler-angle rates).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fogcompass.model.earth import dcm_body_to_nav, euler_from_dcm
from fogcompass.model.table import TableKind, TableSchedule

__all__ = ["PlatformMode", "PlatformConfig", "Motion", "platform_motion", "body_rates_from_euler"]


class PlatformMode(str, enum.Enum):
    """Kind of platform motion."""

    STATIC = "static"
    TURNTABLE = "turntable"
    SWAY = "sway"


@dataclass(frozen=True)
class PlatformConfig:
    """Platform motion parameters (angles rad, times s).

    Attributes
    ----------
    mode : PlatformMode or str
    heading, pitch, roll : float
        Mean (or initial) attitude [rad].
    step : float
        Turntable heading step [rad] (default 10 deg).
    dwell_s : float
        Time at each turntable position [s].
    slew_rate : float
        Peak turntable slew rate [rad/s] (default 10 deg/s).
    positions : int
        Number of turntable positions (default 36).
    sway_amplitude : (3,) tuple
        Roll, pitch, yaw amplitudes [rad].
    sway_period_s : (3,) tuple
        Roll, pitch, yaw periods [s].
    sway_phase : (3,) tuple
        Phases [rad].
    table : TableSchedule or None
        A table on the platform turning the IMU about the vehicle's z axis (None: no table).
    """

    mode: PlatformMode = PlatformMode.STATIC
    heading: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0
    step: float = math.radians(10.0)
    dwell_s: float = 180.0
    slew_rate: float = math.radians(10.0)
    positions: int = 36
    sway_amplitude: tuple = (math.radians(2.0), math.radians(1.0), math.radians(0.5))
    sway_period_s: tuple = (8.0, 6.0, 15.0)
    sway_phase: tuple = (0.0, 0.0, 0.0)
    table: TableSchedule | None = None

    def __post_init__(self):
        try:
            object.__setattr__(self, "mode", PlatformMode(self.mode))
        except ValueError:
            raise ValueError(f"mode must be one of static, turntable, sway, got {self.mode!r}") from None
        for name in ("heading", "pitch", "roll", "step"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"{name} must be a finite number [rad], got {v!r}")
        if abs(self.pitch) >= math.pi / 2:
            raise ValueError(f"pitch must satisfy |pitch| < 90 deg, got {math.degrees(self.pitch):g} deg")
        for name in ("dwell_s", "slew_rate"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.positions, int) and self.positions >= 1):
            raise ValueError(f"positions must be an integer >= 1, got {self.positions!r}")
        for name in ("sway_amplitude", "sway_period_s", "sway_phase"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"{name} must be three finite numbers, got {v!r}")
        if any(p <= 0 for p in self.sway_period_s):
            raise ValueError(f"sway_period_s must be > 0, got {self.sway_period_s!r}")
        if self.table is not None and not isinstance(self.table, TableSchedule):
            raise ValueError(f"table must be a TableSchedule or None, got {self.table!r}")

    @property
    def slew_time_s(self) -> float:
        """Duration of one turntable slew [s] (cosine profile with peak rate ``slew_rate``)."""
        return math.pi / 2.0 * abs(self.step) / self.slew_rate

    @property
    def position_period_s(self) -> float:
        """Dwell plus slew [s]."""
        return self.dwell_s + self.slew_time_s


class Motion(NamedTuple):
    """Attitude of the IMU [rad] and its body rate relative to NED in body axes [rad/s]; shapes (n,), (n, 3).

    table_angle : (n,) unwrapped table angle [rad] (zeros without a table)
    vehicle_heading : (n,) heading of the vehicle, the table's zero mark [rad, 0..2 pi)
    """

    roll: np.ndarray
    pitch: np.ndarray
    heading: np.ndarray
    body_rate: np.ndarray
    table_angle: np.ndarray | None = None
    vehicle_heading: np.ndarray | None = None


def body_rates_from_euler(roll, pitch, d_roll, d_pitch, d_heading) -> np.ndarray:
    """Body rates (n, 3) [rad/s] from Euler angles [rad] and their rates [rad/s]."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    return np.stack([d_roll - d_heading * sp,
                     d_pitch * cr + d_heading * cp * sr,
                     -d_pitch * sr + d_heading * cp * cr], axis=-1)


def platform_motion(config: PlatformConfig, t) -> Motion:
    """Platform attitude and body rates at times ``t``.

    Parameters
    ----------
    config : PlatformConfig
    t : array_like, shape (n,)
        Time [s] from the start of the motion.

    Returns
    -------
    Motion
        Heading wrapped to [0, 2 pi).
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    n = t.size
    roll = np.full(n, config.roll)
    pitch = np.full(n, config.pitch)
    heading = np.full(n, config.heading)
    d_roll = np.zeros(n)
    d_pitch = np.zeros(n)
    d_heading = np.zeros(n)
    if config.mode is PlatformMode.TURNTABLE:
        period = config.position_period_s
        k = np.floor(t / period)
        k_clip = np.minimum(k, config.positions - 1)
        local = t - k * period
        slewing = (local > config.dwell_s) & (k < config.positions - 1)
        frac = np.where(slewing, (local - config.dwell_s) / config.slew_time_s, 0.0)
        shape = 0.5 * (1.0 - np.cos(math.pi * frac))
        heading = config.heading + config.step * (k_clip + shape)
        d_heading = np.where(slewing, config.step * 0.5 * math.pi * np.sin(math.pi * frac) / config.slew_time_s, 0.0)
    elif config.mode is PlatformMode.SWAY:
        amp, per, ph = (np.asarray(x, dtype=float) for x in (config.sway_amplitude, config.sway_period_s, config.sway_phase))
        w = 2.0 * math.pi / per
        arg = w[None, :] * t[:, None] + ph[None, :]
        roll = config.roll + amp[0] * np.sin(arg[:, 0])
        pitch = config.pitch + amp[1] * np.sin(arg[:, 1])
        heading = config.heading + amp[2] * np.sin(arg[:, 2])
        d_roll = amp[0] * w[0] * np.cos(arg[:, 0])
        d_pitch = amp[1] * w[1] * np.cos(arg[:, 1])
        d_heading = amp[2] * w[2] * np.cos(arg[:, 2])
    rate = body_rates_from_euler(roll, pitch, d_roll, d_pitch, d_heading)
    heading = np.mod(heading, 2.0 * math.pi)
    table = config.table
    if table is None or table.kind is TableKind.STATIC:
        return Motion(roll, pitch, heading, rate, np.zeros(n), heading)
    theta = table.angle(t)
    theta_rate = table.rate_at(t)
    c, s = np.cos(theta), np.sin(theta)
    rz = np.zeros((n, 3, 3))
    rz[:, 0, 0] = c
    rz[:, 0, 1] = -s
    rz[:, 1, 0] = s
    rz[:, 1, 1] = c
    rz[:, 2, 2] = 1.0
    imu = euler_from_dcm(dcm_body_to_nav(roll, pitch, heading) @ rz)  # C_b^n = C_v^n Rz(theta)
    body = np.einsum("nji,nj->ni", rz, rate)  # Rz^T w_v
    body[:, 2] += theta_rate
    return Motion(imu.roll, imu.pitch, imu.heading, body, theta, heading)
