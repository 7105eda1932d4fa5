"""Earth rate, normal gravity, attitude matrices and ideal IMU readings.

All angles in radians, rates in rad/s, accelerations in m/s^2 (SI inside
:mod:`fogcompass.model`; see the package docstring for the frames).

References
----------
.. [1] NIMA TR8350.2, "Department of Defense World Geodetic System 1984",
   3rd ed. (2000): eq. 3-1 (a, f), Table 3.1 (omega), eq. 4-1 (Somigliana
   normal gravity on the ellipsoid), eq. 4-3 (height correction).
.. [2] D. H. Titterton, J. L. Weston, "Strapdown Inertial Navigation
   Technology", 2nd ed., IET (2004), sec. 3.6 (Euler angles, ZYX sequence).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fogcompass.model._numba import jit

__all__ = [
    "EARTH_RATE",
    "WGS84_A",
    "WGS84_F",
    "earth_rate_ned",
    "normal_gravity",
    "dcm_body_to_nav",
    "euler_from_dcm",
    "ideal_imu",
    "ideal_imu_sequential",
    "IdealImu",
]

#: WGS-84 Earth rotation rate omega_ie [rad/s] ([1], Table 3.1)
EARTH_RATE = 7.292115e-5
#: WGS-84 semi-major axis [m]
WGS84_A = 6378137.0
#: WGS-84 flattening
WGS84_F = 1.0 / 298.257223563
#: WGS-84 normal gravity at the equator [m/s^2] ([1], Table 3.4)
GAMMA_E = 9.7803253359
#: Somigliana constant k = (b gamma_p)/(a gamma_e) - 1 ([1], eq. 4-1)
SOMIGLIANA_K = 0.00193185265241
#: first eccentricity squared
E2 = 0.00669437999014
#: m = omega^2 a^2 b / GM ([1], eq. 4-3)
M_RATIO = 0.00344978650684


def _as_float_array(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def earth_rate_ned(latitude):
    """Earth rotation rate resolved in the local NED frame.

    Parameters
    ----------
    latitude : float or array_like, shape (...)
        Geodetic latitude [rad].

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        ``U * [cos(lat), 0, -sin(lat)]`` [rad/s], U = :data:`EARTH_RATE`.
    """
    lat = _as_float_array(latitude, "latitude")
    return EARTH_RATE * np.stack([np.cos(lat), np.zeros_like(lat), -np.sin(lat)], axis=-1)


def normal_gravity(latitude, height=0.0):
    """Normal gravity magnitude of the WGS-84 ellipsoid.

    Somigliana's closed formula on the ellipsoid ([1], eq. 4-1) with the
    second-order free-air height correction ([1], eq. 4-3).

    Parameters
    ----------
    latitude : float or array_like
        Geodetic latitude [rad].
    height : float or array_like, optional
        Ellipsoidal height [m] (default 0).

    Returns
    -------
    float or numpy.ndarray
        Normal gravity [m/s^2] (9.7803 at the equator, 9.8322 at the poles).
    """
    lat = _as_float_array(latitude, "latitude")
    h = _as_float_array(height, "height")
    s2 = np.sin(lat) ** 2
    gamma = GAMMA_E * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - E2 * s2)
    a = WGS84_A
    correction = 1.0 - 2.0 / a * (1.0 + WGS84_F + M_RATIO - 2.0 * WGS84_F * s2) * h + 3.0 * h**2 / a**2
    result = gamma * correction
    return float(result) if result.ndim == 0 else result


def dcm_body_to_nav(roll, pitch, heading):
    """Direction cosine matrix C_b^n from FRD body axes to NED axes.

    ``C_b^n = Rz(heading) @ Ry(pitch) @ Rx(roll)`` ([2], sec. 3.6.2): heading
    clockwise from north, pitch nose-up, roll right-wing-down.

    Parameters
    ----------
    roll, pitch, heading : float or array_like, shape (...)
        Euler angles [rad]; broadcast against each other.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)
        ``v_n = C @ v_b``.
    """
    r, p, h = np.broadcast_arrays(
        _as_float_array(roll, "roll"), _as_float_array(pitch, "pitch"), _as_float_array(heading, "heading")
    )
    cr, sr = np.cos(r), np.sin(r)
    cp, sp = np.cos(p), np.sin(p)
    ch, sh = np.cos(h), np.sin(h)
    c = np.empty(r.shape + (3, 3))
    c[..., 0, 0] = ch * cp
    c[..., 0, 1] = ch * sp * sr - sh * cr
    c[..., 0, 2] = ch * sp * cr + sh * sr
    c[..., 1, 0] = sh * cp
    c[..., 1, 1] = sh * sp * sr + ch * cr
    c[..., 1, 2] = sh * sp * cr - ch * sr
    c[..., 2, 0] = -sp
    c[..., 2, 1] = cp * sr
    c[..., 2, 2] = cp * cr
    return c


class Euler(NamedTuple):
    """Roll, pitch, heading [rad]; heading wrapped to [0, 2 pi)."""

    roll: np.ndarray
    pitch: np.ndarray
    heading: np.ndarray


def euler_from_dcm(c) -> Euler:
    """Inverse of :func:`dcm_body_to_nav` (valid for ``|pitch| < 90 deg``).

    Parameters
    ----------
    c : array_like, shape (..., 3, 3)
        Body-to-NED direction cosine matrix.

    Returns
    -------
    Euler
        roll, pitch, heading [rad], heading in [0, 2 pi).
    """
    c = np.asarray(c, dtype=float)
    roll = np.arctan2(c[..., 2, 1], c[..., 2, 2])
    pitch = -np.arcsin(np.clip(c[..., 2, 0], -1.0, 1.0))
    heading = np.mod(np.arctan2(c[..., 1, 0], c[..., 0, 0]), 2.0 * np.pi)
    return Euler(roll, pitch, heading)


class IdealImu(NamedTuple):
    """Error-free IMU readings in the body frame.

    gyro : (..., 3) angular rate of the body w.r.t. inertial space [rad/s]
    accel : (..., 3) specific force [m/s^2]
    """

    gyro: np.ndarray
    accel: np.ndarray


def ideal_imu(latitude, roll, pitch, heading, body_rate=(0.0, 0.0, 0.0), height=0.0) -> IdealImu:
    """Readings of a perfect IMU at rest (or rotating) on the Earth's surface.

    ``gyro = C_n^b @ omega_ie^n + omega_nb^b`` and
    ``accel = C_n^b @ [0, 0, -g]``: the transport rate and the platform's
    linear acceleration are neglected (a fixed site; a turntable or a moored
    ship whose lever-arm accelerations are below the accelerometer noise).

    Parameters
    ----------
    latitude : float
        Geodetic latitude [rad].
    roll, pitch, heading : float or array_like, shape (n,)
        Attitude of the body [rad].
    body_rate : array_like, shape (3,) or (n, 3), optional
        Angular rate of the body relative to the navigation frame, in body
        axes [rad/s] (zero for a static platform).
    height : float, optional
        Ellipsoidal height [m].

    Returns
    -------
    IdealImu
        ``gyro`` and ``accel``, shape (3,) for scalar attitude, else (n, 3).
    """
    c_bn = dcm_body_to_nav(roll, pitch, heading)
    c_nb = np.swapaxes(c_bn, -1, -2)
    w_ie = earth_rate_ned(latitude)
    g = normal_gravity(latitude, height)
    f_n = np.array([0.0, 0.0, -g])
    gyro = c_nb @ w_ie + _as_float_array(body_rate, "body_rate")
    accel = c_nb @ f_n
    return IdealImu(gyro, accel)


def _ideal_kernel(w_ie, g, att_deg, deg_to_rad, gyro, accel):  # pragma: no cover - compiled; tested via results
    for k in range(att_deg.shape[0]):
        r = att_deg[k, 0] * deg_to_rad
        p = att_deg[k, 1] * deg_to_rad
        h = att_deg[k, 2] * deg_to_rad
        cr, sr, cp, sp, ch, sh = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(h), math.sin(h)
        c00 = ch * cp
        c01 = ch * sp * sr - sh * cr
        c02 = ch * sp * cr + sh * sr
        c10 = sh * cp
        c11 = sh * sp * sr + ch * cr
        c12 = sh * sp * cr - ch * sr
        c20 = -sp
        c21 = cp * sr
        c22 = cp * cr
        gyro[k, 0] = (c00 * w_ie[0] + c10 * w_ie[1] + c20 * w_ie[2]) + att_deg[k, 3] * deg_to_rad
        gyro[k, 1] = (c01 * w_ie[0] + c11 * w_ie[1] + c21 * w_ie[2]) + att_deg[k, 4] * deg_to_rad
        gyro[k, 2] = (c02 * w_ie[0] + c12 * w_ie[1] + c22 * w_ie[2]) + att_deg[k, 5] * deg_to_rad
        # f = C_n^b (a - g), g = [0, 0, g]; a = 0 without acceleration columns (the sums then equal c2j * -g)
        a_n = att_deg[k, 6] if att_deg.shape[1] > 6 else 0.0
        a_e = att_deg[k, 7] if att_deg.shape[1] > 6 else 0.0
        a_d = att_deg[k, 8] if att_deg.shape[1] > 6 else 0.0
        accel[k, 0] = (c00 * a_n + c10 * a_e) + c20 * (a_d - g)
        accel[k, 1] = (c01 * a_n + c11 * a_e) + c21 * (a_d - g)
        accel[k, 2] = (c02 * a_n + c12 * a_e) + c22 * (a_d - g)


_ideal_kernel = jit(_ideal_kernel)


def ideal_imu_sequential(latitude: float, attitude_deg, height: float = 0.0) -> IdealImu:
    """:func:`ideal_imu` sample by sample with scalar libm calls, from attitudes and rates in degrees.

    The FogImu FMU's truth: the same expressions as :func:`ideal_imu`, evaluated one sample at a
    time in the operation order of the native FogImu (``fmu/native/src/fc_earth.c``), so the two
    builds agree to the last bit where they share a libm (numpy's vectorised trigonometry may
    differ from libm in the last bit).

    Parameters
    ----------
    latitude : float
        Geodetic latitude [rad].
    attitude_deg : array_like, shape (n, 6) or (n, 9)
        Roll, pitch, heading [deg] and the body rate relative to NED [deg/s] of each sample, and optionally the
        IMU's acceleration relative to the Earth, NED [m/s^2] (the accelerometers then read ``C_n^b (a - g)``;
        the Coriolis term ``2 w_ie x v`` is left out: 1e-5 m/s^2 at 0.1 m/s).
    height : float
        Ellipsoidal height [m].

    Returns
    -------
    IdealImu
        gyro (n, 3) [rad/s], accel (n, 3) [m/s^2].
    """
    att = np.ascontiguousarray(attitude_deg, dtype=float)
    if att.ndim != 2 or att.shape[1] not in (6, 9):
        raise ValueError(f"attitude_deg must have shape (n, 6) or (n, 9), got {att.shape}")
    lat = float(latitude)
    w_ie = np.array([EARTH_RATE * math.cos(lat), EARTH_RATE * 0.0, EARTH_RATE * -math.sin(lat)])
    s = math.sin(lat)
    s2 = s * s
    gamma = GAMMA_E * (1.0 + SOMIGLIANA_K * s2) / math.sqrt(1.0 - E2 * s2)
    h = float(height)
    a = WGS84_A
    correction = 1.0 - 2.0 / a * (1.0 + WGS84_F + M_RATIO - 2.0 * WGS84_F * s2) * h + 3.0 * (h * h) / (a * a)
    g = gamma * correction
    gyro = np.empty((att.shape[0], 3))
    accel = np.empty((att.shape[0], 3))
    _ideal_kernel(w_ie, g, att, math.pi / 180.0, gyro, accel)
    return IdealImu(gyro, accel)
