"""Alignment on a swaying base: inertial-frame (gravity-in-inertial-space) coarse alignment.

On a moored ship the sway's net attitude change over the window (up to ``2 A / T``) swamps
the horizontal Earth rate, so static gyrocompassing (:mod:`fogcompass.model.gyrocompass`)
fails.  The inertial-frame method removes the sway instead of averaging it: with
``C_b^n(t) = C_i0^n(t) C_b0^i0 C_b^b0(t)``, ``C_b^b0`` integrated from the gyros (coning- and
sculling-compensated strapdown) and ``C_i0^n`` known from the Earth rate, the constant
``C_b0^i0`` is the solution of Wahba's problem between the integrated specific force in the
initial body frame and the analytically known integrated gravity in the initial inertial frame
(SVD, Markley 1988), optionally with an unknown constant velocity offset (Kabsch form; an
extension of the cited method).  The heading reported is that of ``C_b^n`` at the end of the
window.  White gyro noise gives ``sigma_psi = k N / (U cos(lat) sqrt(T))`` with
``k = sqrt(10 / 7)`` (:data:`WHITE_NOISE_FACTOR`; ``sqrt(760 / 567)`` without the offset,
:data:`WHITE_NOISE_FACTOR_NO_OFFSET`); a gyro bias leaves the static bias floor;
``|lat| > 80 deg`` is refused.

Theory, the error model and its limits: docs/swaying.md

References
----------
.. [1] D. Gu, N. El-Sheimy, T. Hassan, Z. Syed, Proc. IEEE/ION PLANS 2008, 961-965
   (the inertial-frame alignment used here).
.. [2] Y. Qin, G. Yan, D. Gu, J. Zheng, J. Northwestern Polytechnical Univ. 23(5) (2005)
   681-684 (the original two-vector form).
.. [3] Y. Wu, X. Pan, IEEE Trans. Aerosp. Electron. Syst. 49(2) (2013) 1006-1023.
.. [4] F. L. Markley, J. Astronaut. Sci. 36(3) (1988) 245-258; G. Wahba, SIAM Review 7(3)
   (1965) 409.
.. [5] P. G. Savage, J. Guid. Control Dyn. 21(1) (1998) 19-28 and 21(2) (1998) 208-221;
   D. H. Titterton, J. L. Weston, "Strapdown Inertial Navigation Technology", 2nd ed.,
   IET (2004), ch. 11.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fogcompass.model.earth import EARTH_RATE, dcm_body_to_nav, euler_from_dcm, normal_gravity
from fogcompass.model.gyrocompass import DEFAULT_MAX_LATITUDE_DEG, check_latitude
from fogcompass.model.gyrocompass import _check_record as _check_static_record

from fogcompass.model._numba import HAVE_NUMBA, jit

__all__ = [
    "HAVE_NUMBA",
    "WHITE_NOISE_FACTOR",
    "WHITE_NOISE_FACTOR_NO_OFFSET",
    "StrapdownIntegrals",
    "InertialAlignment",
    "InertialAlignmentCurve",
    "earth_axis_ned",
    "nav_to_inertial",
    "inertial_gravity_velocity",
    "strapdown_integrals",
    "solve_wahba",
    "inertial_alignment",
    "inertial_alignment_curve",
]


#: sigma of the heading from white gyro noise over the static white-noise bound
#: N / (U cos(lat) sqrt(T)), vectors spread uniformly over [0, T], velocity offset estimated
#: (see the module docstring)
WHITE_NOISE_FACTOR = math.sqrt(10.0 / 7.0)
#: the same without the velocity offset (the method as published)
WHITE_NOISE_FACTOR_NO_OFFSET = math.sqrt(760.0 / 567.0)



@jit
def _strapdown_kernel(gyro, accel, dt, compensate, quat, vel):  # pragma: no cover - compiled; tested via results
    n = gyro.shape[0]
    q0, q1, q2, q3 = 1.0, 0.0, 0.0, 0.0
    vx, vy, vz = 0.0, 0.0, 0.0
    quat[0, 0] = 1.0
    quat[0, 1] = 0.0
    quat[0, 2] = 0.0
    quat[0, 3] = 0.0
    vel[0, 0] = 0.0
    vel[0, 1] = 0.0
    vel[0, 2] = 0.0
    pax, pay, paz = 0.0, 0.0, 0.0  # previous dtheta
    pvx, pvy, pvz = 0.0, 0.0, 0.0  # previous dv
    for k in range(n):
        ax = gyro[k, 0] * dt
        ay = gyro[k, 1] * dt
        az = gyro[k, 2] * dt
        dvx = accel[k, 0] * dt
        dvy = accel[k, 1] * dt
        dvz = accel[k, 2] * dt
        # velocity increment in the body frame at the start of the interval
        ux, uy, uz = dvx, dvy, dvz
        if compensate:
            # rotation compensation dtheta x dv / 2
            ux += 0.5 * (ay * dvz - az * dvy)
            uy += 0.5 * (az * dvx - ax * dvz)
            uz += 0.5 * (ax * dvy - ay * dvx)
            if k > 0:
                # sculling: (dtheta_prev x dv + dv_prev x dtheta) / 12
                ux += ((pay * dvz - paz * dvy) + (pvy * az - pvz * ay)) / 12.0
                uy += ((paz * dvx - pax * dvz) + (pvz * ax - pvx * az)) / 12.0
                uz += ((pax * dvy - pay * dvx) + (pvx * ay - pvy * ax)) / 12.0
        # rotate by the attitude at the start of the interval (q: body -> b0)
        r00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
        r01 = 2.0 * (q1 * q2 - q0 * q3)
        r02 = 2.0 * (q1 * q3 + q0 * q2)
        r10 = 2.0 * (q1 * q2 + q0 * q3)
        r11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
        r12 = 2.0 * (q2 * q3 - q0 * q1)
        r20 = 2.0 * (q1 * q3 - q0 * q2)
        r21 = 2.0 * (q2 * q3 + q0 * q1)
        r22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
        vx += r00 * ux + r01 * uy + r02 * uz
        vy += r10 * ux + r11 * uy + r12 * uz
        vz += r20 * ux + r21 * uy + r22 * uz
        vel[k + 1, 0] = vx
        vel[k + 1, 1] = vy
        vel[k + 1, 2] = vz
        # attitude update with the coning-corrected rotation vector
        px, py, pz = ax, ay, az
        if compensate and k > 0:
            px += (pay * az - paz * ay) / 12.0
            py += (paz * ax - pax * az) / 12.0
            pz += (pax * ay - pay * ax) / 12.0
        ang = math.sqrt(px * px + py * py + pz * pz)
        if ang > 1e-12:
            s = math.sin(0.5 * ang) / ang
            c = math.cos(0.5 * ang)
        else:
            s = 0.5 - ang * ang / 48.0
            c = 1.0 - ang * ang / 8.0
        d0, d1, d2, d3 = c, s * px, s * py, s * pz
        n0 = q0 * d0 - q1 * d1 - q2 * d2 - q3 * d3
        n1 = q0 * d1 + q1 * d0 + q2 * d3 - q3 * d2
        n2 = q0 * d2 - q1 * d3 + q2 * d0 + q3 * d1
        n3 = q0 * d3 + q1 * d2 - q2 * d1 + q3 * d0
        norm = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
        q0, q1, q2, q3 = n0 / norm, n1 / norm, n2 / norm, n3 / norm
        quat[k + 1, 0] = q0
        quat[k + 1, 1] = q1
        quat[k + 1, 2] = q2
        quat[k + 1, 3] = q3
        pax, pay, paz = ax, ay, az
        pvx, pvy, pvz = dvx, dvy, dvz


def _quat_to_dcm(q):
    q = np.asarray(q, dtype=float)
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    c = np.empty(q.shape[:-1] + (3, 3))
    c[..., 0, 0] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    c[..., 0, 1] = 2.0 * (q1 * q2 - q0 * q3)
    c[..., 0, 2] = 2.0 * (q1 * q3 + q0 * q2)
    c[..., 1, 0] = 2.0 * (q1 * q2 + q0 * q3)
    c[..., 1, 1] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    c[..., 1, 2] = 2.0 * (q2 * q3 - q0 * q1)
    c[..., 2, 0] = 2.0 * (q1 * q3 - q0 * q2)
    c[..., 2, 1] = 2.0 * (q2 * q3 + q0 * q1)
    c[..., 2, 2] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    return c


def earth_axis_ned(latitude: float) -> np.ndarray:
    """Unit vector of the Earth's rotation axis in NED, ``[cos(lat), 0, -sin(lat)]``, shape (3,)."""
    return np.array([math.cos(latitude), 0.0, -math.sin(latitude)])


def nav_to_inertial(latitude: float, t) -> np.ndarray:
    """``C_n(t)^i0 = R(u, U t)``: the NED frame at time t in the frozen initial NED frame.

    Parameters
    ----------
    latitude : float
        [rad].
    t : float or array_like, shape (k,)
        Time since the start [s].

    Returns
    -------
    numpy.ndarray, shape (3, 3) or (k, 3, 3)
    """
    u = earth_axis_ned(latitude)
    a = EARTH_RATE * np.asarray(t, dtype=float)
    ux = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    s, c = np.sin(a)[..., None, None], np.cos(a)[..., None, None]
    return c * np.eye(3) + s * ux + (1.0 - c) * np.outer(u, u)


def inertial_gravity_velocity(latitude: float, t, gravity: float) -> np.ndarray:
    """``v^i0(t) = int_0^t R(u, U s) [0, 0, -g] ds`` in closed form.

    Parameters
    ----------
    latitude : float
        [rad].
    t : array_like, shape (k,)
        Times [s].
    gravity : float
        g [m/s^2].

    Returns
    -------
    numpy.ndarray, shape (k, 3)
        [m/s], i0 (initial NED) axes.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    u = earth_axis_ned(latitude)
    x = np.array([0.0, 0.0, -gravity])
    ut = EARTH_RATE * t
    # int cos(U s) = sin(U t)/U, int sin(U s) = (1 - cos(U t))/U, int (1 - cos) = t - sin(U t)/U
    i_cos = np.sin(ut) / EARTH_RATE
    i_sin = (1.0 - np.cos(ut)) / EARTH_RATE
    i_one = t - i_cos
    return (i_cos[:, None] * x[None, :] + i_sin[:, None] * np.cross(u, x)[None, :]
            + i_one[:, None] * (u * np.dot(u, x))[None, :])


@dataclass(frozen=True)
class StrapdownIntegrals:
    """Attitude and integrated specific force relative to the initial body frame b0.

    Attributes
    ----------
    time_s : (n + 1,) sample-interval boundaries from the start [s]
    quaternion : (n + 1, 4) ``C_b(t)^b0`` as a scalar-first unit quaternion
    velocity : (n + 1, 3) ``v^b0(t) = int_0^t C_b^b0 f^b`` [m/s]
    """

    time_s: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray

    def dcm(self, index) -> np.ndarray:
        """``C_b^b0`` at boundary ``index`` (int or array), shape (3, 3) or (k, 3, 3)."""
        return _quat_to_dcm(self.quaternion[index])


def _check_record(gyro, accel, sample_rate_hz):
    """The gyrocompass's record checks (shapes, rate, finite samples), as contiguous arrays."""
    gyro, accel = _check_static_record(gyro, accel, sample_rate_hz)
    return np.ascontiguousarray(gyro), np.ascontiguousarray(accel)


def strapdown_integrals(gyro, accel, sample_rate_hz: float, compensate: bool = True) -> StrapdownIntegrals:
    """Integrate attitude and specific force relative to the initial body frame.

    Parameters
    ----------
    gyro : array_like, shape (n, 3)
        Angular rate relative to inertial space, body FRD, mean over each
        sample interval [rad/s].
    accel : array_like, shape (n, 3)
        Specific force, body FRD, mean over each interval [m/s^2].
    sample_rate_hz : float
        [Hz].
    compensate : bool
        Apply the coning, rotation and sculling corrections (default True);
        False: first-order rectangular integration.

    Returns
    -------
    StrapdownIntegrals
    """
    gyro, accel = _check_record(gyro, accel, sample_rate_hz)
    n = gyro.shape[0]
    dt = 1.0 / float(sample_rate_hz)
    quat = np.empty((n + 1, 4))
    vel = np.empty((n + 1, 3))
    _strapdown_kernel(gyro, accel, dt, bool(compensate), quat, vel)
    return StrapdownIntegrals(np.arange(n + 1) * dt, quat, vel)


def solve_wahba(reference, body, weights=None, offset: bool = False) -> np.ndarray:
    """Rotation C minimising ``sum_k w_k |reference_k - C body_k - c|^2`` (SVD, Markley 1988).

    Parameters
    ----------
    reference, body : array_like, shape (k, 3)
        Vector pairs, k >= 2 (k >= 3 with ``offset``), not all parallel.
    weights : array_like, shape (k,), optional
        Non-negative weights (default 1).
    offset : bool
        Estimate an unknown constant vector c as well (the weighted means of
        both sets are removed first, Kabsch); default False (c = 0).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        Proper rotation (det +1) with ``reference_k ~ C body_k``.

    Raises
    ------
    ValueError
        On shape mismatch, non-finite input, fewer than two vectors or
        (near-)parallel vectors (the rotation about them is undetermined).
    """
    r = np.asarray(reference, dtype=float)
    b = np.asarray(body, dtype=float)
    if r.ndim != 2 or r.shape[1] != 3 or b.shape != r.shape:
        raise ValueError(f"reference and body must both have shape (k, 3), got {r.shape} and {b.shape}")
    if r.shape[0] < 2:
        raise ValueError(f"Wahba's problem needs at least 2 vector pairs, got {r.shape[0]}")
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(b))):
        raise ValueError("reference and body vectors must be finite")
    w = np.ones(r.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (r.shape[0],) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(f"weights must be {r.shape[0]} finite non-negative numbers, got shape {w.shape}")
    if offset:
        if r.shape[0] < 3:
            raise ValueError(f"Wahba's problem with an offset needs at least 3 vector pairs, got {r.shape[0]}")
        if not w.sum() > 0:
            raise ValueError("weights must not all be zero")
        r = r - (w @ r) / w.sum()
        b = b - (w @ b) / w.sum()
    B = (w[:, None] * r).T @ b
    u, s, vt = np.linalg.svd(B)
    if not s[0] > 0 or s[1] <= 1e-12 * s[0]:
        raise ValueError(f"the vectors are (nearly) parallel (singular values {s.tolist()}): "
                         "the rotation about them is undetermined")
    d = np.linalg.det(u) * np.linalg.det(vt)
    return u @ np.diag([1.0, 1.0, d]) @ vt


@dataclass(frozen=True)
class InertialAlignmentCurve:
    """Inertial-frame alignment at several window lengths from one record.

    Attributes
    ----------
    times_s : (k,) window lengths T from the start of the record [s]
    heading, pitch, roll : (k,) attitude at the end of each window [rad] (heading 0..2 pi)
    initial_heading, initial_pitch, initial_roll : (k,) attitude at the start, ``C_b0^i0`` [rad]
    dcm_b0_i0 : (k, 3, 3) ``C_b0^i0``
    residual_rms : (k,) rms of ``|v^i0 - C v^b0 - c|`` over the vectors [m/s]
    n_vectors : (k,) vectors used
    """

    times_s: np.ndarray
    heading: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    initial_heading: np.ndarray
    initial_pitch: np.ndarray
    initial_roll: np.ndarray
    dcm_b0_i0: np.ndarray
    residual_rms: np.ndarray
    n_vectors: np.ndarray


@dataclass(frozen=True)
class InertialAlignment:
    """Inertial-frame alignment over one window.

    heading, pitch, roll : attitude at the end of the window [rad]
    initial_heading, initial_pitch, initial_roll : attitude at the start [rad]
    dcm_body_to_nav : (3, 3) ``C_b^n`` at the end
    dcm_b0_i0 : (3, 3) ``C_b0^i0`` (= ``C_b^n`` at the start)
    duration_s : window length [s]
    residual_rms : [m/s]
    n_vectors : int
    """

    heading: float
    pitch: float
    roll: float
    initial_heading: float
    initial_pitch: float
    initial_roll: float
    dcm_body_to_nav: np.ndarray
    dcm_b0_i0: np.ndarray
    duration_s: float
    residual_rms: float
    n_vectors: int


def inertial_alignment_curve(gyro, accel, sample_rate_hz: float, latitude: float, times_s, *,
                             vector_interval_s: float = 1.0, height: float = 0.0, compensate: bool = True,
                             velocity_offset: bool = True,
                             max_latitude_deg: float = DEFAULT_MAX_LATITUDE_DEG) -> InertialAlignmentCurve:
    """Inertial-frame coarse alignment for windows [0, T] of one record, every T in ``times_s``.

    Parameters
    ----------
    gyro : array_like, shape (n, 3)
        Angular rate relative to inertial space, body FRD [rad/s] (mean over
        each sample interval; full sample rate: the method integrates the
        attitude through the sway).
    accel : array_like, shape (n, 3)
        Specific force, body FRD [m/s^2].
    sample_rate_hz : float
        [Hz].
    latitude : float
        Site latitude [rad], ``|lat| <= max_latitude_deg``.
    times_s : array_like, shape (k,)
        Window lengths T [s], each a whole number of samples in
        ``[3 vector_interval_s, n / fs]``.
    vector_interval_s : float
        Spacing of the vector times ``t_j = j * vector_interval_s`` (rounded to
        samples), j = 1 .. floor(T / interval) [s].
    height : float
        Ellipsoidal height [m] (for g).
    compensate : bool
        Coning/rotation/sculling corrections in the integration.
    velocity_offset : bool
        Estimate the base's unknown initial velocity as a constant offset of
        the vectors (default True; False: the method as published, which
        assumes the base at rest at t = 0).
    max_latitude_deg : float

    Returns
    -------
    InertialAlignmentCurve
    """
    check_latitude(latitude, max_latitude_deg)
    gyro, accel = _check_record(gyro, accel, sample_rate_hz)
    fs = float(sample_rate_hz)
    n = gyro.shape[0]
    if not (isinstance(vector_interval_s, (int, float)) and math.isfinite(vector_interval_s) and vector_interval_s > 0):
        raise ValueError(f"vector_interval_s must be a finite number > 0 [s], got {vector_interval_s!r}")
    step = int(round(vector_interval_s * fs))
    if step < 1:
        raise ValueError(f"vector_interval_s = {vector_interval_s!r} s is shorter than one sample at {fs:g} Hz")
    times = np.atleast_1d(np.asarray(times_s, dtype=float))
    if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)):
        raise ValueError(f"times_s must be finite window lengths [s], got {times_s!r}")
    counts = np.round(times * fs).astype(int)
    if np.any(counts < 3 * step) or np.any(counts > n):
        raise ValueError(f"times_s must lie in [{3 * step / fs:g}, {n / fs:g}] s for this record "
                         f"(at least three vector intervals of {step / fs:g} s), got {times.tolist()}")
    n_max = int(counts.max())
    integ = strapdown_integrals(gyro[:n_max], accel[:n_max], fs, compensate)
    g = normal_gravity(latitude, height)
    grid = np.arange(step, n_max + 1, step)
    v_b0 = integ.velocity[grid]
    v_i0 = inertial_gravity_velocity(latitude, grid / fs, g)
    k = len(times)
    out = {name: np.empty(k) for name in ("heading", "pitch", "roll", "h0", "p0", "r0", "res")}
    dcms = np.empty((k, 3, 3))
    n_vec = np.empty(k, dtype=int)
    for i, c_n in enumerate(counts):
        m = int(np.searchsorted(grid, c_n, side="right"))
        c = solve_wahba(v_i0[:m], v_b0[:m], offset=velocity_offset)
        dcms[i] = c
        resid = v_i0[:m] - v_b0[:m] @ c.T
        if velocity_offset:
            resid = resid - resid.mean(axis=0)
        out["res"][i] = math.sqrt(float(np.mean(np.sum(resid * resid, axis=1))))
        n_vec[i] = m
        e0 = euler_from_dcm(c)
        out["h0"][i], out["p0"][i], out["r0"][i] = float(e0.heading), float(e0.pitch), float(e0.roll)
        t_end = c_n / fs
        c_bn = nav_to_inertial(latitude, t_end).T @ c @ integ.dcm(int(c_n))
        e = euler_from_dcm(c_bn)
        out["heading"][i], out["pitch"][i], out["roll"][i] = float(e.heading), float(e.pitch), float(e.roll)
    return InertialAlignmentCurve(times, out["heading"], out["pitch"], out["roll"], out["h0"], out["p0"], out["r0"],
                                  dcms, out["res"], n_vec)


def inertial_alignment(gyro, accel, sample_rate_hz: float, latitude: float, duration_s: float | None = None,
                       **kwargs) -> InertialAlignment:
    """Inertial-frame coarse alignment over the first ``duration_s`` of a record (default: all of it).

    Parameters as :func:`inertial_alignment_curve` (keyword arguments passed on).

    Returns
    -------
    InertialAlignment
    """
    gyro, accel = _check_record(gyro, accel, sample_rate_hz)
    if duration_s is None:
        duration_s = gyro.shape[0] / float(sample_rate_hz)
    curve = inertial_alignment_curve(gyro, accel, sample_rate_hz, latitude, [duration_s], **kwargs)
    c_end = dcm_body_to_nav(curve.roll[0], curve.pitch[0], curve.heading[0])
    return InertialAlignment(float(curve.heading[0]), float(curve.pitch[0]), float(curve.roll[0]),
                             float(curve.initial_heading[0]), float(curve.initial_pitch[0]),
                             float(curve.initial_roll[0]), c_end, curve.dcm_b0_i0[0], float(curve.times_s[0]),
                             float(curve.residual_rms[0]), int(curve.n_vectors[0]))
