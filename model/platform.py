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
    heave_amplitude_m, surge_amplitude_m, lateral_amplitude_m : float
        Mode sway: harmonic displacement of the vehicle's roll/pitch centre down (heave), along the mean heading
        (surge) and to its right (lateral) [m] (default 0: none); ``x(t) = A sin(2 pi t / T)``.
    heave_period_s, surge_period_s, lateral_period_s : float
        Their periods [s].
    lever_arm_m : (3,) tuple
        The IMU's position from the vehicle's roll/pitch centre in vehicle axes (FRD) [m] (default 0): a rolling
        vehicle carries an IMU above its roll axis on an arc (the IMO dynamic test's horizontal acceleration).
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
    heave_amplitude_m: float = 0.0
    heave_period_s: float = 10.0
    surge_amplitude_m: float = 0.0
    surge_period_s: float = 10.0
    lateral_amplitude_m: float = 0.0
    lateral_period_s: float = 10.0
    lever_arm_m: tuple = (0.0, 0.0, 0.0)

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
        for name in ("heave", "surge", "lateral"):
            amp, per = getattr(self, f"{name}_amplitude_m"), getattr(self, f"{name}_period_s")
            if not (isinstance(amp, (int, float)) and math.isfinite(amp)):
                raise ValueError(f"{name}_amplitude_m must be a finite number [m], got {amp!r}")
            if not (isinstance(per, (int, float)) and math.isfinite(per) and per > 0):
                raise ValueError(f"{name}_period_s must be a finite number > 0 [s], got {per!r}")
        if len(self.lever_arm_m) != 3 or not all(math.isfinite(x) for x in self.lever_arm_m):
            raise ValueError(f"lever_arm_m must be three finite numbers [m], got {self.lever_arm_m!r}")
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
    accel : (n, 3) acceleration of the IMU relative to the Earth, NED [m/s^2] (heave, surge, lateral motion and
    the lever arm's tangential and centripetal terms; zeros at rest)
    """

    roll: np.ndarray
    pitch: np.ndarray
    heading: np.ndarray
    body_rate: np.ndarray
    table_angle: np.ndarray | None = None
    vehicle_heading: np.ndarray | None = None
    accel: np.ndarray | None = None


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
    dd_roll = np.zeros(n)
    dd_pitch = np.zeros(n)
    dd_heading = np.zeros(n)
    accel = np.zeros((n, 3))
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
        dd_heading = np.where(slewing, config.step * 0.5 * math.pi * math.pi * np.cos(math.pi * frac)
                              / (config.slew_time_s * config.slew_time_s), 0.0)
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
        dd_roll = -amp[0] * w[0] * w[0] * np.sin(arg[:, 0])
        dd_pitch = -amp[1] * w[1] * w[1] * np.sin(arg[:, 1])
        dd_heading = -amp[2] * w[2] * w[2] * np.sin(arg[:, 2])
        accel = _linear_accel(config, t)
    rate = body_rates_from_euler(roll, pitch, d_roll, d_pitch, d_heading)
    if any(config.lever_arm_m):
        wdot = _body_rate_derivative(roll, pitch, d_roll, d_pitch, d_heading, dd_roll, dd_pitch, dd_heading)
        accel = accel + _lever_arm_accel(roll, pitch, heading, rate, wdot, np.asarray(config.lever_arm_m, float))
    heading = np.mod(heading, 2.0 * math.pi)
    table = config.table
    if table is None or table.kind is TableKind.STATIC:
        return Motion(roll, pitch, heading, rate, np.zeros(n), heading, accel)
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
    return Motion(imu.roll, imu.pitch, imu.heading, body, theta, heading, accel)


def _linear_accel(config: PlatformConfig, t) -> np.ndarray:
    """(n, 3) NED acceleration [m/s^2] of the roll/pitch centre's heave, surge and lateral harmonic motion (surge and
    lateral along and across the mean heading)."""
    out = np.zeros((t.size, 3))
    along = np.zeros(t.size)
    across = np.zeros(t.size)
    for name, target in (("surge", along), ("lateral", across), ("heave", out[:, 2])):
        amp = getattr(config, f"{name}_amplitude_m")
        if amp:
            w = 2.0 * math.pi / getattr(config, f"{name}_period_s")
            target += -amp * w * w * np.sin(w * t)
    ch, sh = math.cos(config.heading), math.sin(config.heading)
    out[:, 0] = ch * along - sh * across
    out[:, 1] = sh * along + ch * across
    return out


def _body_rate_derivative(roll, pitch, d_roll, d_pitch, d_heading, dd_roll, dd_pitch, dd_heading) -> np.ndarray:
    """(n, 3) time derivative [rad/s^2] of :func:`body_rates_from_euler` from the Euler angles' first and second
    derivatives."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    return np.stack([dd_roll - dd_heading * sp - d_heading * cp * d_pitch,
                     dd_pitch * cr - d_pitch * sr * d_roll + dd_heading * cp * sr - d_heading * sp * d_pitch * sr
                     + d_heading * cp * cr * d_roll,
                     -dd_pitch * sr - d_pitch * cr * d_roll + dd_heading * cp * cr - d_heading * sp * d_pitch * cr
                     - d_heading * cp * sr * d_roll], axis=-1)


def _lever_arm_accel(roll, pitch, heading, rate, wdot, lever) -> np.ndarray:
    """(n, 3) NED acceleration [m/s^2] of a point at ``lever`` (vehicle FRD) [m] from the roll/pitch centre:
    ``C_v^n (w' x r + w x (w x r))`` with w the vehicle's body rate relative to NED (the Earth's rotation is left
    out: 1e-8 m/s^2 for a few metres)."""
    a_v = np.cross(wdot, lever) + np.cross(rate, np.cross(rate, lever))
    return np.einsum("nij,nj->ni", dcm_body_to_nav(roll, pitch, heading), a_v)
