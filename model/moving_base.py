"""The ``swaying`` gyrocompass: alignment on a moored (swaying) base from delta angles and velocities.

On a swaying base the static estimators fail: the sway's attitude changes swamp the horizontal
Earth rate.  This method removes the sway instead of averaging it.  The increments of the IMU
(:mod:`fogcompass.model.strapdown`) are integrated into the attitude ``C_b^b0`` of the body
relative to its own initial attitude b0 and into the specific force integrated in b0: the
velocity ``v^b0`` and, by the trapezoid rule at the block ends, the position ``p^b0``.  For a
base that stays at its mooring (it sways about a fixed point)

    p^b0(t) = M P_g(t) + (sway and initial-offset terms) + (errors of the integration),

``M = C_i0^b0`` the unknown constant attitude of the frozen initial NED frame i0 in b0 and
``P_g(t)`` the double integral of the specific force of a point fixed on the turning Earth,
known in closed form (:func:`gravity_position`).  The model is linear in the nine elements of
M, so a linear Kalman filter estimates them from power-on with no initial heading (no coarse
stage, no linearisation about a guessed heading), together with the small errors of the
integration:

===================  ====  =========================================================================
state                size  model
===================  ====  =========================================================================
m = vec(M)           9     constant, diffuse prior (:data:`M_PRIOR_VAR`)
phi                  3     attitude error of ``C_b^b0`` in b0 (``C_hat = (I - [phi x]) C``):
                           ``phi' = -C_b^b0 (gyro bias + white gyro noise)``, phi(0) = 0
V                    3     velocity error in b0: ``V' = [f^b0 x] phi + C_b^b0 (accel bias + white
                           accelerometer noise)``; V(0) = the base's initial velocity
P                    3     position error in b0: ``P' = V``; P(0) = the base's initial offset
gyro bias            3 G   per axis the noise prior's low-frequency model: its Gauss-Markov
                           components (the flicker floor) and one random walk started from the
                           run-to-run bias (rate random walk + turn-on)
accelerometer bias   3     constant, prior from the noise profile
===================  ====  =========================================================================

The measurement, one per epoch of :data:`EPOCH_S` on the sample clock (at the end of the first
block that reaches it), is ``p^b0``; the sway position about the mooring is its noise
(``position_sigma_m`` per axis, treated as white: the sway is periodic and far faster than the
heading signal, which grows as ``t^3``).  The gyro noise enters as process noise on phi with the
prior's white density, so the filter's covariance is the GLS bound of this model for the
trajectory flown: on a static base the heading sigma tends to the static white-noise bound
``N / (U cos(lat) sqrt(T))`` with the bias floor of the static GLS, and a turning table
(the IMU's rotation is in its increments) makes the horizontal bias observable, as the
``indexed`` method does on a static base.

The heading at the end of a block is that of ``C_b^n = C_i0^n(t) C0 (I + [phi x]) C_b^b0``, C0
from the estimate of M orthonormalised (its down column first, then east: the north column is
the one the data determine least), and its sigma is the filter's covariance mapped through the
heading's first-order dependence on m and phi.  Validity: the mean normalised innovation
squared per measurement since power-on must stay at most :data:`NIS_LIMIT` (a base that sails
off, or inputs that are not an IMU on a moored base, break the model); it is decided after
:data:`~fogcompass.model.gyrocompass.MIN_DECISION_BLOCKS` epochs.  Memory is fixed (the filter
of ``18 + 3 (G + 1)`` states); the work per block is one quaternion step, per epoch one filter
step.

Theory and the measured figures: docs/swaying.md.

References
----------
.. [1] D. Gu, N. El-Sheimy, T. Hassan, Z. Syed, Proc. IEEE/ION PLANS 2008, 961-965 (alignment in
   the inertial frame on a swaying base).
.. [2] P. S. Maybeck, "Stochastic Models, Estimation, and Control", vol. 1, Academic Press
   (1979), ch. 5 (the Kalman filter of a linear model; its covariance as the bound).
.. [3] D. H. Titterton, J. L. Weston, "Strapdown Inertial Navigation Technology", 2nd ed., IET
   (2004), ch. 12 (the error equations of phi and V).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fogcompass.model.covariance import NoiseCovariance
from fogcompass.model.earth import EARTH_RATE, euler_from_dcm, normal_gravity
from fogcompass.model.gyrocompass import LEVELLING_SPECIFIC_FORCE, MIN_DECISION_BLOCKS, check_latitude
from fogcompass.model.gyrocompass import required_accuracy as _default_requirement
from fogcompass.model.noise import ImuProfile
from fogcompass.model.strapdown import quat_dcm

from fogcompass.model._numba import jit

__all__ = ["EPOCH_S", "NIS_LIMIT", "M_PRIOR_VAR", "DEFAULT_POSITION_SIGMA_M", "DEFAULT_VELOCITY_SIGMA_M_S",
           "SwayingDesign", "SwayingResult", "SwayingGyrocompass", "AutoGyrocompass", "swaying_design",
           "gravity_position", "nav_from_inertial", "heading_of", "heading_bound"]

#: filter epoch on the sample clock [s]: one position measurement per epoch
EPOCH_S = 1.0
#: largest mean normalised innovation squared per measurement for the model to hold
NIS_LIMIT = 3.0
#: prior variance of each element of M (diffuse: the elements of a rotation are within +-1)
M_PRIOR_VAR = 100.0
#: default 1-sigma of the base's position about its mooring, per axis [m]
DEFAULT_POSITION_SIGMA_M = 0.5
#: the sway model: a band-pass process (no power at zero frequency: a moored base does not drift), the rate
#: y' of a damped oscillator y'' + 2 zeta w0 y' + w0^2 y = white, centred on 9 s (IMO test periods 6-15 s)
SWAY_W0 = 2.0 * math.pi / 9.0
SWAY_DAMPING = 0.7
#: white measurement noise on top of the sway model [m] (what the sway model leaves)
MEASUREMENT_SIGMA_M = 0.05
#: 1-sigma of the base's velocity at power-on, per axis [m/s]
DEFAULT_VELOCITY_SIGMA_M_S = 1.0
#: state layout
_IM, _IPHI, _IV, _IP, _IS, _IB = 0, 6, 9, 12, 15, 21
#: rows of the transition that are not diagonal (phi, V, P, sway)
_ND = _IB - _IPHI



def _one_minus_cos(x: float) -> float:
    s = math.sin(0.5 * x)
    return 2.0 * s * s


def _x_minus_sin(x: float) -> float:
    if abs(x) < 0.01:
        x2 = x * x
        return x * x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0)))
    return x - math.sin(x)


def gravity_position(latitude: float, t: float, gravity: float) -> np.ndarray:
    """``P_g(t) = int_0^t int_0^s R(u, U r) [0, 0, -g] dr ds``: the specific force of a point fixed on the
    Earth integrated twice in the initial NED frame i0 [m], shape (3,).  Closed form, cancellation-free
    for small ``U t`` (the native build evaluates the same expressions)."""
    u = (math.cos(latitude), 0.0, -math.sin(latitude))
    x = EARTH_RATE * t
    u2 = EARTH_RATE * EARTH_RATE
    # int int cos = (1 - cos x) / U^2, int int sin = (x - sin x) / U^2, int int (1 - cos) = t^2/2 - (1 - cos x)/U^2
    i_cos = _one_minus_cos(x) / u2
    i_sin = _x_minus_sin(x) / u2
    i_one = 0.5 * t * t - i_cos
    # X = [0, 0, -g]: u x X = [0 * (-g) - u2z * 0, u_z * 0 - u_x * (-g), 0] = [0, g cos(lat), 0]; u.X = -g u_z
    cross = (0.0, gravity * u[0], 0.0)
    ud = -gravity * u[2]
    return np.array([i_cos * 0.0 + i_sin * cross[0] + i_one * u[0] * ud,
                     i_cos * 0.0 + i_sin * cross[1] + i_one * u[1] * ud,
                     i_cos * -gravity + i_sin * cross[2] + i_one * u[2] * ud])


def nav_from_inertial(latitude: float, t: float) -> np.ndarray:
    """``C_i0^n(t)``: the frozen initial NED frame in the NED frame at time t, shape (3, 3)."""
    u = np.array([math.cos(latitude), 0.0, -math.sin(latitude)])
    a = EARTH_RATE * t
    s, c = math.sin(a), math.cos(a)
    ux = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    return (c * np.eye(3) + s * ux + (1.0 - c) * np.outer(u, u)).T


@dataclass(frozen=True)
class SwayingDesign:
    """The filter's noise model (arrays per body axis) and its settings.

    gm_decay : (3, G) per-sample decay of the bias states (1 for the random walk)
    gm_var : (3, G) stationary variance of the Gauss-Markov states (0 for the random walk) [rad^2/s^2]
    rw_q : (3, G) per-sample variance of the random-walk state's step (0 for the others) [rad^2/s^2]
    bias_p0 : (3, G) prior variance of the bias states [rad^2/s^2]
    gyro_white : (3,) white rate-noise density squared, N^2 [rad^2/s]
    accel_white : (3,) white acceleration-noise density squared [m^2/s^3]
    accel_bias_var : (3,) prior variance of the accelerometer bias [m^2/s^4]
    position_var : sway position variance (measurement noise and P(0) prior) [m^2]
    velocity_var : V(0) prior variance [m^2/s^2]
    """

    gm_decay: np.ndarray
    gm_var: np.ndarray
    rw_q: np.ndarray
    bias_p0: np.ndarray
    gyro_white: np.ndarray
    accel_white: np.ndarray
    accel_bias_var: np.ndarray
    position_var: float
    velocity_var: float

    @property
    def bias_states(self) -> int:
        return int(self.gm_decay.shape[1])

    @property
    def size(self) -> int:
        return _IB + 3 * self.bias_states + 3


def swaying_design(profile: ImuProfile, sample_rate_hz: float, position_sigma_m: float = DEFAULT_POSITION_SIGMA_M,
                   velocity_sigma_m_s: float = DEFAULT_VELOCITY_SIGMA_M_S) -> SwayingDesign:
    """The filter design from a noise profile (its three gyro and accelerometer axes) at the sample rate."""
    if not (math.isfinite(position_sigma_m) and position_sigma_m > 0):
        raise ValueError(f"position_sigma_m must be a finite number > 0 [m], got {position_sigma_m!r}")
    fs = float(sample_rate_hz)
    covs = [NoiseCovariance.from_gyro_noise(g, fs) for g in profile.gyro]
    g_states = max(len(c.gm_sigma) for c in covs) + 1
    dec = np.zeros((3, g_states))
    var = np.zeros((3, g_states))
    rwq = np.zeros((3, g_states))
    p0 = np.zeros((3, g_states))
    white = np.zeros(3)
    for ax, c in enumerate(covs):
        for i, (s, t) in enumerate(zip(c.gm_sigma, c.gm_correlation_times_s)):
            dec[ax, i] = math.exp(-1.0 / (fs * t))
            var[ax, i] = s * s
            p0[ax, i] = s * s
        dec[ax, g_states - 1] = 1.0
        rwq[ax, g_states - 1] = c.rrw_step ** 2
        p0[ax, g_states - 1] = c.turn_on_sigma ** 2
        white[ax] = c.white_density ** 2
    acc_white = np.array([(a.vrw_m_s_sqrt_h / 60.0) ** 2 for a in profile.accel])
    acc_bias = np.array([a.bias_m_s2 ** 2 + a.bias_sigma_m_s2 ** 2 for a in profile.accel])
    return SwayingDesign(dec, var, rwq, p0, white, acc_white, acc_bias, float(position_sigma_m) ** 2,
                         float(velocity_sigma_m_s) ** 2)


@jit
def _epoch_kernel(x, P, F, T, h, nsamp, cbar, fbar, z, pg, dec, var, rwq, gw, aw, r, sway, nis):  # pragma: no cover
    """One filter epoch: propagate x, P over h [s] (nsamp samples) with the mean attitude cbar (3, 3) and mean
    specific force fbar (3,) in b0, then update with the position z (3,) against the regressor pg (3,).
    F (_ND, n) and T (n, n) are scratch; sway (2, 2, 2): [transition, process noise] of one axis' sway.  nis (2,): [sum of normalised innovations squared, count] += ."""
    n = x.shape[0]
    gs = dec.shape[1]
    ia = _IB + 3 * gs
    # skew of fbar
    fx = np.zeros((3, 3))
    fx[0, 1] = -fbar[2]
    fx[0, 2] = fbar[1]
    fx[1, 0] = fbar[2]
    fx[1, 2] = -fbar[0]
    fx[2, 0] = -fbar[1]
    fx[2, 1] = fbar[0]
    # fb = fx @ (-cbar)
    fb = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc -= fx[i, k] * cbar[k, j]
            fb[i, j] = acc
    h2 = h * h
    h3 = h2 * h
    # transition rows of phi (0..2), V (3..5), P (6..8) of the state; the others are diagonal
    for i in range(_ND):
        for c in range(n):
            F[i, c] = 0.0
    for r_ in range(3):
        # the sway oscillator of axis r_: states y (position integral) and y' (the sway position)
        F[9 + r_, _IS + r_] = sway[0, 0, 0]
        F[9 + r_, _IS + 3 + r_] = sway[0, 0, 1]
        F[12 + r_, _IS + r_] = sway[0, 1, 0]
        F[12 + r_, _IS + 3 + r_] = sway[0, 1, 1]
        F[r_, _IPHI + r_] = 1.0
        F[3 + r_, _IV + r_] = 1.0
        F[6 + r_, _IP + r_] = 1.0
        F[6 + r_, _IV + r_] = h
        for c in range(3):
            F[3 + r_, _IPHI + c] = fx[r_, c] * h
            F[6 + r_, _IPHI + c] = fx[r_, c] * 0.5 * h2
            F[3 + r_, ia + c] = cbar[r_, c] * h
            F[6 + r_, ia + c] = cbar[r_, c] * 0.5 * h2
        for ax in range(3):
            for g in range(gs):
                col = _IB + ax * gs + g
                F[r_, col] = -cbar[r_, ax] * h
                F[3 + r_, col] = fb[r_, ax] * 0.5 * h2
                F[6 + r_, col] = fb[r_, ax] * h3 / 6.0
    d = np.ones(n)
    for ax in range(3):
        for g in range(gs):
            d[_IB + ax * gs + g] = dec[ax, g] ** nsamp
    # T = F P (rows 9..17 from F, the others scaled)
    for rr in range(n):
        if _IPHI <= rr < _IB:
            fi = rr - _IPHI
            for c in range(n):
                acc = 0.0
                for k in range(n):
                    fk = F[fi, k]
                    if fk != 0.0:
                        acc += fk * P[k, c]
                T[rr, c] = acc
        else:
            for c in range(n):
                T[rr, c] = d[rr] * P[rr, c]
    # P = T F^T
    for rr in range(n):
        for s in range(n):
            if _IPHI <= s < _IB:
                fi = s - _IPHI
                acc = 0.0
                for k in range(n):
                    fk = F[fi, k]
                    if fk != 0.0:
                        acc += T[rr, k] * fk
                P[rr, s] = acc
            else:
                P[rr, s] = T[rr, s] * d[s]
    # state
    xn = np.zeros(_ND)
    for i in range(_ND):
        acc = 0.0
        for k in range(n):
            acc += F[i, k] * x[k]
        xn[i] = acc
    for i in range(n):
        if not (_IPHI <= i < _IB):
            x[i] *= d[i]
    for i in range(_ND):
        x[_IPHI + i] = xn[i]
    # process noise: W = cbar diag(gw) cbar^T, Wa likewise; the F-weighted blocks of phi, V, P
    w = np.zeros((3, 3))
    wa = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            a1 = 0.0
            a2 = 0.0
            for k in range(3):
                a1 += cbar[i, k] * gw[k] * cbar[j, k]
                a2 += cbar[i, k] * aw[k] * cbar[j, k]
            w[i, j] = a1
            wa[i, j] = a2
    fw = np.zeros((3, 3))  # fx w
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += fx[i, k] * w[k, j]
            fw[i, j] = acc
    fwf = np.zeros((3, 3))  # fx w fx^T
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += fw[i, k] * fx[j, k]
            fwf[i, j] = acc
    h4 = h2 * h2
    h5 = h4 * h
    for i in range(3):
        for j in range(3):
            qpp = w[i, j] * h
            qvp = fw[i, j] * 0.5 * h2
            qvv = fwf[i, j] * h3 / 3.0 + wa[i, j] * h
            qxp = fw[i, j] * h3 / 6.0
            qxv = fwf[i, j] * h4 / 8.0 + wa[i, j] * 0.5 * h2
            qxx = fwf[i, j] * h5 / 20.0 + wa[i, j] * h3 / 3.0
            P[_IPHI + i, _IPHI + j] += qpp
            P[_IV + i, _IPHI + j] += qvp
            P[_IPHI + j, _IV + i] += qvp
            P[_IV + i, _IV + j] += qvv
            P[_IP + i, _IPHI + j] += qxp
            P[_IPHI + j, _IP + i] += qxp
            P[_IP + i, _IV + j] += qxv
            P[_IV + j, _IP + i] += qxv
            P[_IP + i, _IP + j] += qxx
    for i in range(3):
        P[_IS + i, _IS + i] += sway[1, 0, 0]
        P[_IS + i, _IS + 3 + i] += sway[1, 0, 1]
        P[_IS + 3 + i, _IS + i] += sway[1, 1, 0]
        P[_IS + 3 + i, _IS + 3 + i] += sway[1, 1, 1]
    for ax in range(3):
        for g in range(gs):
            k = _IB + ax * gs + g
            a_n = dec[ax, g] ** nsamp
            P[k, k] += var[ax, g] * (1.0 - a_n * a_n) + rwq[ax, g] * nsamp
    # measurement update: z_i = N_i pg_N + E_i pg_E + D_i pg_D + P_i with N = E x D, linearised about the
    # estimate before the update (E, D the east and down columns of M, states 0..2 and 3..5)
    e0, e1, e2 = x[0], x[1], x[2]
    d0, d1, d2 = x[3], x[4], x[5]
    nb0 = e1 * d2 - e2 * d1
    nb1 = e2 * d0 - e0 * d2
    nb2 = e0 * d1 - e1 * d0
    xbar = x.copy()
    gbar = np.zeros(3)
    gbar[0] = nb0 * pg[0] + e0 * pg[1] + d0 * pg[2] + x[_IP] + x[_IS + 3]
    gbar[1] = nb1 * pg[0] + e1 * pg[1] + d1 * pg[2] + x[_IP + 1] + x[_IS + 4]
    gbar[2] = nb2 * pg[0] + e2 * pg[1] + d2 * pg[2] + x[_IP + 2] + x[_IS + 5]
    # dN/dE = -[D x], dN/dD = [E x]
    sd = np.zeros((3, 3))
    sd[0, 1] = -d2
    sd[0, 2] = d1
    sd[1, 0] = d2
    sd[1, 2] = -d0
    sd[2, 0] = -d1
    sd[2, 1] = d0
    se = np.zeros((3, 3))
    se[0, 1] = -e2
    se[0, 2] = e1
    se[1, 0] = e2
    se[1, 2] = -e0
    se[2, 0] = -e1
    se[2, 1] = e0
    hrow = np.zeros(n)
    ph = np.zeros(n)
    for i in range(3):
        for c in range(n):
            hrow[c] = 0.0
        for j in range(3):
            hrow[j] = -sd[i, j] * pg[0]
            hrow[3 + j] = se[i, j] * pg[0]
        hrow[i] += pg[1]
        hrow[3 + i] += pg[2]
        hrow[_IP + i] = 1.0
        hrow[_IS + 3 + i] = 1.0
        for rr in range(n):
            acc = 0.0
            for c in range(_IB):
                hc = hrow[c]
                if hc != 0.0:
                    acc += P[rr, c] * hc
            ph[rr] = acc
        sv = r
        pred = gbar[i]
        for c in range(_IB):
            sv += hrow[c] * ph[c]
            pred += hrow[c] * (x[c] - xbar[c])
        nu = z[i] - pred
        nis[0] += nu * nu / sv
        nis[1] += 1.0
        for rr in range(n):
            x[rr] += ph[rr] * nu / sv
        for rr in range(n):
            kr = ph[rr] / sv
            for c in range(n):
                P[rr, c] -= kr * ph[c]
        for rr in range(n):
            for c in range(rr + 1, n):
                m_ = 0.5 * (P[rr, c] + P[c, rr])
                P[rr, c] = m_
                P[c, rr] = m_


@jit
def _sway_matrices(h, w0, zeta, svar, out):  # pragma: no cover - compiled; tested via results
    """out[0] = transition, out[1] = process noise over h [s] of one axis' sway oscillator
    y'' + 2 zeta w0 y' + w0^2 y = w, stationary var(y') = svar (closed form; Q = P_inf - Phi P_inf Phi^T)."""
    a = zeta * w0
    wd = w0 * math.sqrt(1.0 - zeta * zeta)
    e = math.exp(-a * h)
    c = math.cos(wd * h)
    sn = math.sin(wd * h)
    f00 = e * (c + a / wd * sn)
    f01 = e * sn / wd
    f10 = -e * w0 * w0 * sn / wd
    f11 = e * (c - a / wd * sn)
    vy = svar / (w0 * w0)
    out[0, 0, 0] = f00
    out[0, 0, 1] = f01
    out[0, 1, 0] = f10
    out[0, 1, 1] = f11
    out[1, 0, 0] = vy - (f00 * f00 * vy + f01 * f01 * svar)
    out[1, 0, 1] = -(f00 * f10 * vy + f01 * f11 * svar)
    out[1, 1, 0] = out[1, 0, 1]
    out[1, 1, 1] = svar - (f10 * f10 * vy + f11 * f11 * svar)


@jit
def _blocks_kernel(dth, dvs, counts, fs, epoch_n, lat, grav, nav, ic, x, P, F, T, dec, var, rwq, gw, aw, r,
                   w0, zeta, svar, nis):  # pragma: no cover - compiled; tested via results
    """Integrate blocks (k, 3), (k, 3), counts (k,); run an epoch wherever the sample clock reaches one.
    nav: [q (4), v (3), p (3), sumC (9), v at the epoch's start (3), |mean specific force| of the last epoch];
    ic: [samples, samples in the epoch,
    epochs]."""
    pg = np.zeros(3)
    sway = np.zeros((2, 2, 2))
    cbar = np.zeros((3, 3))
    fbar = np.zeros(3)
    z = np.zeros(3)
    for b in range(counts.shape[0]):
        m = counts[b]
        hb = m / fs
        q0, q1, q2, q3 = nav[0], nav[1], nav[2], nav[3]
        c00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
        c01 = 2.0 * (q1 * q2 - q0 * q3)
        c02 = 2.0 * (q1 * q3 + q0 * q2)
        c10 = 2.0 * (q1 * q2 + q0 * q3)
        c11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
        c12 = 2.0 * (q2 * q3 - q0 * q1)
        c20 = 2.0 * (q1 * q3 - q0 * q2)
        c21 = 2.0 * (q2 * q3 + q0 * q1)
        c22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
        ux, uy, uz = dvs[b, 0], dvs[b, 1], dvs[b, 2]
        vx = nav[4] + c00 * ux + c01 * uy + c02 * uz
        vy = nav[5] + c10 * ux + c11 * uy + c12 * uz
        vz = nav[6] + c20 * ux + c21 * uy + c22 * uz
        nav[7] += 0.5 * (nav[4] + vx) * hb
        nav[8] += 0.5 * (nav[5] + vy) * hb
        nav[9] += 0.5 * (nav[6] + vz) * hb
        nav[4], nav[5], nav[6] = vx, vy, vz
        px, py, pz = dth[b, 0], dth[b, 1], dth[b, 2]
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
        nav[0], nav[1], nav[2], nav[3] = q0, q1, q2, q3
        e00 = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
        e01 = 2.0 * (q1 * q2 - q0 * q3)
        e02 = 2.0 * (q1 * q3 + q0 * q2)
        e10 = 2.0 * (q1 * q2 + q0 * q3)
        e11 = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
        e12 = 2.0 * (q2 * q3 - q0 * q1)
        e20 = 2.0 * (q1 * q3 - q0 * q2)
        e21 = 2.0 * (q2 * q3 + q0 * q1)
        e22 = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
        hh = 0.5 * hb
        nav[10] += (c00 + e00) * hh
        nav[11] += (c01 + e01) * hh
        nav[12] += (c02 + e02) * hh
        nav[13] += (c10 + e10) * hh
        nav[14] += (c11 + e11) * hh
        nav[15] += (c12 + e12) * hh
        nav[16] += (c20 + e20) * hh
        nav[17] += (c21 + e21) * hh
        nav[18] += (c22 + e22) * hh
        ic[0] += m
        ic[1] += m
        if ic[1] >= epoch_n:
            ne = ic[1]
            he = ne / fs
            for i in range(3):
                for j in range(3):
                    cbar[i, j] = nav[10 + 3 * i + j] / he
                fbar[i] = (nav[4 + i] - nav[19 + i]) / he
                z[i] = nav[7 + i]
            t = ic[0] / fs
            # gravity_position(lat, t, grav), the same expressions
            u0 = math.cos(lat)
            u2z = -math.sin(lat)
            xx = 7.292115e-5 * t
            uu = 7.292115e-5 * 7.292115e-5
            sh = math.sin(0.5 * xx)
            i_cos = 2.0 * sh * sh / uu
            if abs(xx) < 0.01:
                x2 = xx * xx
                xs = xx * x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0)))
            else:
                xs = xx - math.sin(xx)
            i_sin = xs / uu
            i_one = 0.5 * t * t - i_cos
            ud = -grav * u2z
            pg[0] = i_one * u0 * ud
            pg[1] = i_sin * grav * u0
            pg[2] = i_cos * -grav + i_one * u2z * ud
            _sway_matrices(he, w0, zeta, svar, sway)
            _epoch_kernel(x, P, F, T, he, ne, cbar, fbar, z, pg, dec, var, rwq, gw, aw, r, sway, nis)
            nav[22] = math.sqrt(fbar[0] * fbar[0] + fbar[1] * fbar[1] + fbar[2] * fbar[2])
            for i in range(9):
                nav[10 + i] = 0.0
            for i in range(3):
                nav[19 + i] = nav[4 + i]
            ic[1] = 0
            ic[2] += 1


@dataclass(frozen=True)
class SwayingResult:
    """The swaying gyrocompass at the end of the last block.

    heading, heading_sigma, pitch, roll : [rad] (the IMU's attitude; sigma inf: no estimate)
    valid : the model holds (decided and the innovation test passed)
    decided : enough epochs to decide (:data:`~fogcompass.model.gyrocompass.MIN_DECISION_BLOCKS`)
    nis : mean normalised innovation squared per measurement so far (nan before the first epoch)
    epochs : filter epochs so far
    aligned : sigma within the requirement and valid
    """

    heading: float
    heading_sigma: float
    pitch: float
    roll: float
    valid: bool
    decided: bool
    nis: float
    epochs: int
    aligned: bool
    requirement: float
    method: str = "swaying"

    @property
    def static(self) -> bool:
        """The Gyrocompass FMU's ``static`` output: the method's model holds (here: the innovation test)."""
        return self.valid


class SwayingGyrocompass:
    """The ``swaying`` method fed block by block with increments (see the module docstring).

    Parameters
    ----------
    latitude : float
        [rad], ``|lat| <= 80 deg``.
    profile : ImuProfile
        Noise prior (gyro and accelerometer terms).
    sample_rate_hz : float
        The IMU's sample rate [Hz]: the clock of the epochs.
    required_accuracy : float, optional
        Heading requirement [rad] (default 0.3 deg sec(lat)).
    position_sigma_m : float
        1-sigma of the base's position about its mooring [m].
    height : float
        Ellipsoidal height [m] (for g; the filter's free M absorbs an error of g).
    measurement_sigma_m : float
        White noise of the position measurement on top of the sway model [m] (:data:`MEASUREMENT_SIGMA_M`; the
        FMU uses the default; :func:`heading_bound` a small one).
    """

    def __init__(self, latitude: float, profile: ImuProfile, sample_rate_hz: float, *,
                 required_accuracy: float | None = None, position_sigma_m: float = DEFAULT_POSITION_SIGMA_M,
                 height: float = 0.0, measurement_sigma_m: float = MEASUREMENT_SIGMA_M):
        check_latitude(latitude)
        if not (isinstance(sample_rate_hz, (int, float)) and math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
            raise ValueError(f"sample_rate_hz must be a finite number > 0, got {sample_rate_hz!r}")
        self.latitude = float(latitude)
        self.sample_rate_hz = fs = float(sample_rate_hz)
        self.requirement = _default_requirement(latitude) if required_accuracy is None else float(required_accuracy)
        self.design = dz = swaying_design(profile, fs, position_sigma_m)
        if not (math.isfinite(measurement_sigma_m) and measurement_sigma_m > 0):
            raise ValueError(f"measurement_sigma_m must be a finite number > 0 [m], got {measurement_sigma_m!r}")
        self._r = float(measurement_sigma_m) ** 2
        self.gravity = normal_gravity(latitude, height)
        self.epoch_n = max(1, int(round(EPOCH_S * fs)))
        n = dz.size
        self._nav = np.zeros(23)
        self._nav[0] = 1.0
        self._ic = np.zeros(3, dtype=np.int64)
        self._x = np.zeros(n)
        p = np.zeros((n, n))
        for i in range(6):
            p[i, i] = M_PRIOR_VAR
        for i in range(3):
            p[_IV + i, _IV + i] = dz.velocity_var
            # the sway oscillator stationary; the position error P(0) = -(sway position at power-on)
            p[_IS + i, _IS + i] = dz.position_var / SWAY_W0 ** 2
            p[_IS + 3 + i, _IS + 3 + i] = dz.position_var
            p[_IP + i, _IP + i] = dz.position_var
            p[_IP + i, _IS + 3 + i] = p[_IS + 3 + i, _IP + i] = -dz.position_var
        gs = dz.bias_states
        for ax in range(3):
            for g in range(gs):
                k = _IB + ax * gs + g
                p[k, k] = dz.bias_p0[ax, g]
            p[_IB + 3 * gs + ax, _IB + 3 * gs + ax] = dz.accel_bias_var[ax]
        self._P = p
        self._nis = np.zeros(2)
        self._F = np.zeros((_ND, n))
        self._T = np.zeros((n, n))
        self._table = 0.0

    # --- input -------------------------------------------------------------------------
    @property
    def samples(self) -> int:
        return int(self._ic[0])

    @property
    def received(self) -> int:
        return int(self._ic[0])

    @property
    def epochs(self) -> int:
        return int(self._ic[2])

    @property
    def _gravity_ok(self) -> bool:
        """The specific force of the last epoch looks like gravity (the increments are connected)."""
        lo, hi = LEVELLING_SPECIFIC_FORCE
        return bool(lo <= self._nav[22] <= hi)

    def push_block(self, delta_angle, delta_velocity, count: int) -> None:
        """Add one increment (:mod:`fogcompass.model.strapdown`) of ``count`` samples.

        Raises
        ------
        ValueError
            On a non-finite value, a wrong shape or a count that is not an integer >= 1 (nothing added).
        """
        a = np.asarray(delta_angle, dtype=float).reshape(-1)
        v = np.asarray(delta_velocity, dtype=float).reshape(-1)
        if a.shape != (3,) or v.shape != (3,):
            raise ValueError(f"delta_angle and delta_velocity must have shape (3,), got {a.shape} and {v.shape}")
        if not (isinstance(count, (int, np.integer)) and not isinstance(count, bool) and count >= 1):
            raise ValueError(f"count must be an integer >= 1, got {count!r}")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(v))):
            raise ValueError(f"increment at sample {self.samples} is not finite: delta_angle {a.tolist()}, "
                             f"delta_velocity {v.tolist()}")
        self.push_blocks(a[None, :], v[None, :], np.array([count], dtype=np.int64))

    def push_blocks(self, delta_angles, delta_velocities, counts) -> None:
        """Add many increments (k, 3), (k, 3) of ``counts`` (k,) samples (checked as :meth:`push_block`)."""
        a = np.ascontiguousarray(delta_angles, dtype=float).reshape(-1, 3)
        v = np.ascontiguousarray(delta_velocities, dtype=float).reshape(-1, 3)
        c = np.ascontiguousarray(counts, dtype=np.int64).reshape(-1)
        if a.shape != v.shape or c.shape[0] != a.shape[0]:
            raise ValueError(f"increments and counts disagree: {a.shape}, {v.shape}, {c.shape}")
        if np.any(c < 1) or not (np.all(np.isfinite(a)) and np.all(np.isfinite(v))):
            raise ValueError("increments must be finite with counts >= 1")
        dz = self.design
        _blocks_kernel(a, v, c, self.sample_rate_hz, self.epoch_n, self.latitude, self.gravity, self._nav, self._ic,
                       self._x, self._P, self._F, self._T, dz.gm_decay, dz.gm_var, dz.rw_q, dz.gyro_white,
                       dz.accel_white, self._r, SWAY_W0, SWAY_DAMPING, dz.position_var, self._nis)

    # --- output ------------------------------------------------------------------------
    def result(self, table_angle: float = 0.0) -> SwayingResult | None:
        """The estimate at the end of the last block (None before the first epoch).

        ``table_angle`` [rad]: the IMU's angle on its table then (about the vehicle's z axis, clockwise seen
        from above); heading, pitch and roll are the vehicle's (``C_v^n = C_b^n R_z(angle)^T``), exact also
        when the vehicle is tilted.
        """
        if self.epochs < 1:
            return None
        h, sig, pitch, roll = heading_of(self._x, self._P, self._nav[:4], self.samples / self.sample_rate_hz,
                                         self.latitude, table_angle)
        nis = self._nis[0] / self._nis[1]
        decided = self.epochs >= MIN_DECISION_BLOCKS
        valid = decided and nis <= NIS_LIMIT
        gravity = self._gravity_ok
        valid = valid and gravity
        if not valid:
            sig = math.inf
        return SwayingResult(h, sig, pitch, roll, bool(valid), bool(decided), float(nis), self.epochs,
                             bool(valid and sig <= self.requirement), self.requirement)

    def get_state(self) -> dict:
        return {"nav": self._nav.copy(), "ic": self._ic.copy(), "x": self._x.copy(), "P": self._P.copy(),
                "nis": self._nis.copy()}

    def set_state(self, state: dict) -> None:
        n = self.design.size
        shapes = {"nav": (23,), "ic": (3,), "x": (n,), "P": (n, n), "nis": (2,)}
        new = {}
        for k, shape in shapes.items():
            if not isinstance(state, dict) or k not in state:
                raise ValueError(f"swaying state has no {k!r}")
            arr = np.asarray(state[k], dtype=np.int64 if k == "ic" else float)
            if arr.shape != shape or (arr.dtype.kind == "f" and not np.all(np.isfinite(arr))):
                raise ValueError(f"swaying state {k!r} must be finite with shape {shape}")
            new[k] = arr.copy()
        if new["ic"][0] < 0 or new["ic"][1] < 0 or new["ic"][2] < 0:
            raise ValueError("swaying state counters must be >= 0")
        self._nav, self._ic, self._x, self._P, self._nis = new["nav"], new["ic"], new["x"], new["P"], new["nis"]


def heading_of(x, P, quat, t: float, latitude: float, table_angle: float = 0.0) -> tuple:
    """(heading and its sigma of the vehicle, pitch and roll of the IMU) [rad] from the filter state x, P, the attitude quaternion
    ``quat`` of ``C_b^b0`` at time t and the IMU's table angle [rad]; sigma inf when the estimate of M has no
    usable down or east column."""
    col_e = np.asarray(x[0:3], dtype=float)
    col_d = np.asarray(x[3:6], dtype=float)
    nd = math.sqrt(float(col_d @ col_d))
    if not nd > 0:
        return 0.0, math.inf, 0.0, 0.0
    d = col_d / nd
    e0 = col_e - float(d @ col_e) * d
    ne = math.sqrt(float(e0 @ e0))
    if not ne > 1e-12 * nd:
        return 0.0, math.inf, 0.0, 0.0
    e = e0 / ne
    nn = np.cross(e, d)
    c0 = np.array([nn, e, d])  # C_b0^i0: rows are the i0 axes in b0
    phi = np.asarray(x[_IPHI:_IPHI + 3], dtype=float)
    skew = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    cb = (np.eye(3) + skew) @ quat_dcm(quat)
    cin = nav_from_inertial(latitude, t)
    ct, st = math.cos(table_angle), math.sin(table_angle)
    cimu = cin @ c0 @ cb
    imu = euler_from_dcm(cimu)
    cbn = cimu @ np.array([[ct, st, 0.0], [-st, ct, 0.0], [0.0, 0.0, 1.0]])  # C_v^n = C_b^n C_v^b
    eul = euler_from_dcm(cbn)
    # first-order dependence of the heading on the errors of m and phi
    h2 = cbn[0, 0] ** 2 + cbn[1, 0] ** 2
    jpsi = np.array([cbn[0, 0] * cbn[2, 0] / h2, cbn[1, 0] * cbn[2, 0] / h2, -1.0])
    j_i0 = jpsi @ cin  # d heading / d Psi_i0
    jm = np.zeros(6)
    # Theta_N = -e . dcolD / |colD|, Theta_E = n . dcolD / |colD|, Theta_D = -n . dcolE / |e0|
    for i in range(3):
        jm[3 + i] = (j_i0[0] * -e[i] + j_i0[1] * nn[i]) / nd
        jm[i] = j_i0[2] * -nn[i] / ne
    jphi = -(j_i0 @ c0)
    j = np.concatenate([jm, jphi])
    var = float(j @ P[:9, :9] @ j)
    sig = math.sqrt(var) if var > 0 else 0.0
    return float(eul.heading) % (2.0 * math.pi), sig, float(imu.pitch), float(imu.roll)


class AutoGyrocompass:
    """Method ``auto``: the static ``best`` stream while its motion test finds the base static (or cannot decide
    yet), the swaying method once it decides the base moves -- latched: the base that swayed once is treated as
    swaying from then on.  Both run from power-on on every block, so the switch takes no time to settle.

    Parameters
    ----------
    static : fogcompass.model.alignment_stream.GyrocompassStream
        The ``best`` stream.
    swaying : SwayingGyrocompass
    """

    def __init__(self, static, swaying: SwayingGyrocompass):
        self.static_stream = static
        self.swaying = swaying
        self.moving = False

    @property
    def samples(self) -> int:
        return self.static_stream.samples

    @property
    def received(self) -> int:
        return self.static_stream.received

    def push_block(self, gyro_mean, accel_mean, count: int, delta_angle, delta_velocity) -> None:
        self.swaying.push_block(delta_angle, delta_velocity, count)  # checked first: nothing added on bad input
        self.static_stream.push_block(gyro_mean, accel_mean, count)

    def result(self, table_angle: float = 0.0):
        """The result of the stream in use (``method`` says which: 'best' or 'swaying'), or None."""
        st = self.static_stream.result()
        if not self.moving and st is not None and st.motion_decided and not st.static:
            self.moving = True
        if self.moving:
            return self.swaying.result(table_angle)
        return st

    def get_state(self) -> dict:
        return {"static": self.static_stream.get_state(), "swaying": self.swaying.get_state(),
                "moving": bool(self.moving)}

    def set_state(self, state: dict) -> None:
        if not isinstance(state, dict) or "moving" not in state:
            raise ValueError("auto state must be a dict with 'static', 'swaying' and 'moving'")
        self.static_stream.set_state(state.get("static"))
        self.swaying.set_state(state.get("swaying"))
        self.moving = bool(state["moving"])


def heading_bound(delta_angles, delta_velocities, counts, latitude: float, profile: ImuProfile,
                  sample_rate_hz: float, times_s, table_angles=None, *, position_sigma_m: float = 1e-2,
                  measurement_sigma_m: float = 1e-2) -> np.ndarray:
    """The sensor-noise bound of the heading for one trajectory: the sigma of the swaying filter along the
    trajectory's attitude with the base's own position known (sway and measurement sigma ``position_sigma_m`` and
    ``measurement_sigma_m``, 1 cm by default), i.e. the GLS / Cramer-Rao bound of the linear-Gaussian model for the
    gyro and accelerometer noise of ``profile`` -- what no estimator that does not know the base's position better
    can beat.  Its limit as the position is known exactly is set by the accelerometers' white noise (they alone
    tell the tilt of a base that may turn); with perfect accelerometers too it tends to the static GLS bound of the
    same gyro noise (``tests/test_moving_base.py``: the information budget in docs/swaying.md).  Feed it the noise-free increments of the attitude
    motion without the translation (heave, surge, lever arm): the filter's covariance depends on the data only
    through the attitude and the specific force, and data that fit the 1 cm model keep its linearisation exact.

    Returns
    -------
    numpy.ndarray, shape (len(times_s),)
        [rad] at the end of the block that ends at or after each time.
    """
    s = SwayingGyrocompass(latitude, profile, sample_rate_hz, position_sigma_m=position_sigma_m,
                           measurement_sigma_m=measurement_sigma_m)
    counts = np.asarray(counts, dtype=np.int64)
    ends = np.cumsum(counts) / float(sample_rate_hz)
    out = []
    done = 0
    for t in np.atleast_1d(times_s):
        k = int(np.searchsorted(ends, float(t) - 1e-9)) + 1
        s.push_blocks(delta_angles[done:k], delta_velocities[done:k], counts[done:k])
        done = k
        angle = 0.0 if table_angles is None else float(table_angles[k - 1])
        r = s.result(angle)
        out.append(math.inf if r is None else heading_of(s._x, s._P, s._nav[:4], s.samples / sample_rate_hz,
                                                         latitude, angle)[1])
    return np.array(out)
