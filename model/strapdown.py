"""Delta angles and delta velocities: a block of IMU samples as one coning- and sculling-compensated increment.

A strapdown IMU hands its host one increment per output interval: the rotation of the body
over the interval (a rotation vector, ``delta_angle``) and the specific force integrated over
it in the body frame at the interval's start (``delta_velocity``).  Composed from the
samples with the coning, rotation and sculling corrections of the inertial-frame alignment's
integration (:mod:`fogcompass.model.swaying`), an increment of any length carries what the
samples carry to second order: a host that composes the increments
(:func:`compose`) follows the attitude and velocity that the sample-by-sample integration
gives, whatever its step.  The FogImu FMU outputs one increment per communication step
(both builds, the same arithmetic); the Gyrocompass's ``swaying`` method integrates them.

The corrections of a sample use the previous sample's increments (``carry``), so a stream
split into blocks anywhere gives the same samples' corrections: block boundaries change only
the rounding.

References
----------
.. [1] P. G. Savage, "Strapdown inertial navigation integration algorithm design", J. Guid.
   Control Dyn. 21(1) (1998) 19-28 (attitude, coning) and 21(2) (1998) 208-221 (velocity,
   sculling).
"""

from __future__ import annotations

import math

import numpy as np

from fogcompass.model._numba import jit

__all__ = ["CARRY_SIZE", "Increments", "increments", "block_increments", "compose", "quat_dcm", "quat_from_rotvec"]

#: size of the carry between blocks: [has previous sample, its delta angle (3), its delta velocity (3)]
CARRY_SIZE = 7



@jit
def _increments_kernel(gyro, accel, dt, carry, acc, out):  # pragma: no cover - compiled; tested via results
    """Compose the samples ``gyro`` (n, 3) [rad/s], ``accel`` (n, 3) [m/s^2] of interval dt onto the running
    increment acc (7,) = [quaternion (4), velocity (3)] (from the identity and 0 at a step's start), and write
    out[:3] (its rotation vector, rad) and out[3:] (velocity increment in the body frame at the step's start,
    m/s); carry (7,) is read and updated."""
    q0, q1, q2, q3 = acc[0], acc[1], acc[2], acc[3]
    vx, vy, vz = acc[4], acc[5], acc[6]
    have = carry[0] != 0.0
    pax, pay, paz = carry[1], carry[2], carry[3]
    pvx, pvy, pvz = carry[4], carry[5], carry[6]
    n = gyro.shape[0]
    for k in range(n):
        ax = gyro[k, 0] * dt
        ay = gyro[k, 1] * dt
        az = gyro[k, 2] * dt
        dvx = accel[k, 0] * dt
        dvy = accel[k, 1] * dt
        dvz = accel[k, 2] * dt
        ux = dvx + 0.5 * (ay * dvz - az * dvy)
        uy = dvy + 0.5 * (az * dvx - ax * dvz)
        uz = dvz + 0.5 * (ax * dvy - ay * dvx)
        px, py, pz = ax, ay, az
        if have:
            ux += ((pay * dvz - paz * dvy) + (pvy * az - pvz * ay)) / 12.0
            uy += ((paz * dvx - pax * dvz) + (pvz * ax - pvx * az)) / 12.0
            uz += ((pax * dvy - pay * dvx) + (pvx * ay - pvy * ax)) / 12.0
            px += (pay * az - paz * ay) / 12.0
            py += (paz * ax - pax * az) / 12.0
            pz += (pax * ay - pay * ax) / 12.0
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
        nrm = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
        q0, q1, q2, q3 = n0 / nrm, n1 / nrm, n2 / nrm, n3 / nrm
        pax, pay, paz = ax, ay, az
        pvx, pvy, pvz = dvx, dvy, dvz
        have = True
    acc[0], acc[1], acc[2], acc[3] = q0, q1, q2, q3
    acc[4], acc[5], acc[6] = vx, vy, vz
    # rotation vector of q (q0 >= 0 after the sign choice: the shorter rotation)
    if q0 < 0.0:
        q0, q1, q2, q3 = -q0, -q1, -q2, -q3
    sv = math.sqrt(q1 * q1 + q2 * q2 + q3 * q3)
    if sv > 1e-300:
        f = 2.0 * math.atan2(sv, q0) / sv
    else:
        f = 2.0
    out[0] = f * q1
    out[1] = f * q2
    out[2] = f * q3
    out[3] = vx
    out[4] = vy
    out[5] = vz
    if n > 0:
        carry[0] = 1.0
        carry[1], carry[2], carry[3] = pax, pay, paz
        carry[4], carry[5], carry[6] = pvx, pvy, pvz


@jit
def _blocks_kernel(gyro, accel, dt, m, out):  # pragma: no cover - compiled; tested via results
    carry = np.zeros(7)
    acc = np.zeros(7)
    o = np.zeros(6)
    for b in range(out.shape[0]):
        acc[0] = 1.0
        for i in range(1, 7):
            acc[i] = 0.0
        _increments_kernel(gyro[b * m:(b + 1) * m], accel[b * m:(b + 1) * m], dt, carry, acc, o)
        for i in range(6):
            out[b, i] = o[i]


def block_increments(gyro, accel, sample_rate_hz: float, m: int) -> np.ndarray:
    """The increments of consecutive blocks of ``m`` samples from power-on, shape (n // m, 6) (the FogImu's
    outputs at a step of m samples; a last partial block is left out)."""
    g = np.ascontiguousarray(gyro, dtype=float).reshape(-1, 3)
    a = np.ascontiguousarray(accel, dtype=float).reshape(-1, 3)
    if g.shape != a.shape or not (isinstance(m, (int, np.integer)) and m >= 1):
        raise ValueError(f"gyro and accel must have the same shape (n, 3) and m >= 1, got {g.shape}, {a.shape}, {m!r}")
    out = np.zeros((g.shape[0] // int(m), 6))
    _blocks_kernel(g, a, 1.0 / float(sample_rate_hz), int(m), out)
    return out


def increments(gyro, accel, sample_rate_hz: float, carry=None) -> np.ndarray:
    """One block of samples as its increment: ``[delta_angle (3) rad, delta_velocity (3) m/s]``.

    Parameters
    ----------
    gyro, accel : array_like, shape (n, 3)
        Angular rate relative to inertial space [rad/s] and specific force [m/s^2], body FRD, the
        mean over each sample interval.
    sample_rate_hz : float
    carry : numpy.ndarray, shape (7,), optional
        The previous block's last sample (:data:`CARRY_SIZE`), updated in place; None: the block is
        the first.

    Returns
    -------
    numpy.ndarray, shape (6,)
        Zeros for an empty block.
    """
    g = np.ascontiguousarray(gyro, dtype=float).reshape(-1, 3)
    a = np.ascontiguousarray(accel, dtype=float).reshape(-1, 3)
    if g.shape != a.shape:
        raise ValueError(f"gyro and accel must have the same shape (n, 3), got {g.shape} and {a.shape}")
    if carry is None:
        carry = np.zeros(CARRY_SIZE)
    out = np.zeros(6)
    _increments_kernel(g, a, 1.0 / float(sample_rate_hz), carry, np.array([1.0, 0, 0, 0, 0, 0, 0]), out)
    return out


class Increments:
    """A stream's increment accumulator: the carry between steps and the running increment of one step.

    ``begin()`` starts a step; ``add(gyro, accel)`` composes samples onto it (any number of calls per step, in
    sample order) and returns the step's increment so far, ``[delta_angle (3), delta_velocity (3)]``;
    ``state``/``restore`` serialise the carry (7 numbers; a step's running part does not outlive the step).
    """

    def __init__(self, sample_rate_hz: float):
        self.sample_rate_hz = float(sample_rate_hz)
        self.carry = np.zeros(CARRY_SIZE)
        self._acc = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        self._out = np.zeros(6)

    def begin(self) -> None:
        self._acc[:] = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._out[:] = 0.0

    def add(self, gyro, accel) -> np.ndarray:
        g = np.ascontiguousarray(gyro, dtype=float).reshape(-1, 3)
        a = np.ascontiguousarray(accel, dtype=float).reshape(-1, 3)
        _increments_kernel(g, a, 1.0 / self.sample_rate_hz, self.carry, self._acc, self._out)
        return self._out.copy()

    def state(self) -> np.ndarray:
        return self.carry.copy()

    def restore(self, carry) -> None:
        c = np.asarray(carry, dtype=float).reshape(-1)
        if c.shape != (CARRY_SIZE,) or not np.all(np.isfinite(c)):
            raise ValueError(f"increment carry must be {CARRY_SIZE} finite numbers, got {carry!r}")
        self.carry = c.copy()


def quat_from_rotvec(r) -> np.ndarray:
    """Unit quaternion (scalar first) of a rotation vector [rad], the kernels' expressions."""
    px, py, pz = (float(v) for v in r)
    ang = math.sqrt(px * px + py * py + pz * pz)
    if ang > 1e-12:
        s = math.sin(0.5 * ang) / ang
        c = math.cos(0.5 * ang)
    else:
        s = 0.5 - ang * ang / 48.0
        c = 1.0 - ang * ang / 8.0
    return np.array([c, s * px, s * py, s * pz])


def quat_dcm(q) -> np.ndarray:
    """The DCM of a unit quaternion (scalar first): body -> reference, shape (3, 3)."""
    q0, q1, q2, q3 = (float(v) for v in q)
    return np.array([
        [q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2.0 * (q1 * q2 - q0 * q3), 2.0 * (q1 * q3 + q0 * q2)],
        [2.0 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2.0 * (q2 * q3 - q0 * q1)],
        [2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3],
    ])


def compose(blocks) -> tuple:
    """Attitude quaternion and velocity after the increments ``blocks`` (k, 6) from the identity and rest:
    the host side of :func:`increments` (the Gyrocompass ``swaying`` method's integration)."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    v = np.zeros(3)
    for b in np.asarray(blocks, dtype=float).reshape(-1, 6):
        v = v + quat_dcm(q) @ b[3:]
        d = quat_from_rotvec(b[:3])
        q = np.array([q[0] * d[0] - q[1] * d[1] - q[2] * d[2] - q[3] * d[3],
                      q[0] * d[1] + q[1] * d[0] + q[2] * d[3] - q[3] * d[2],
                      q[0] * d[2] - q[1] * d[3] + q[2] * d[0] + q[3] * d[1],
                      q[0] * d[3] + q[1] * d[2] - q[2] * d[1] + q[3] * d[0]])
        q = q / math.sqrt(float(q @ q))
    return q, v
