"""Gyrocompassing on a rotating or indexed table: the dense GLS reference.

The IMU sits level on a table turning about the vertical with a known angle theta_k (clockwise seen from
above, 0 at the vehicle's forward mark).  Its horizontal gyros read the vehicle-levelled horizontal Earth
rate ``h = U cos(lat) [cos(psi), -sin(psi)]`` (psi the vehicle heading) rotated by the table angle, plus a
body-fixed bias b and coloured noise:

    z_x,k =  cos(theta_k) h_n + sin(theta_k) h_e + b_x + n_x,k
    z_y,k = -sin(theta_k) h_n + cos(theta_k) h_e + b_y + n_y,k

Turning moves the Earth-rate signal away from zero frequency, where the bias and the flicker live, so h and
b separate (they cannot in one position).  :func:`table_gls` is the best linear unbiased estimate of
(h, b) in the modelled noise, with its covariance, by dense linear algebra -- O(n^2) memory, so it is the
readable reference for a recursive estimator, limited to :data:`MAX_SAMPLES` samples (use block means).
The run-to-run bias is part of b here, not of the noise.

References
----------
.. [1] D. H. Titterton, J. L. Weston, "Strapdown Inertial Navigation Technology", 2nd ed., IET (2004),
   sec. 10.2 (gyrocompassing, indexing).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular

from fogcompass.model.covariance import NoiseCovariance

__all__ = ["MAX_SAMPLES", "TableEstimate", "noise_matrix", "table_gls"]

#: longest record :func:`table_gls` takes (two n x n matrices of doubles: 256 MiB at 4096)
MAX_SAMPLES = 4096


@dataclass(frozen=True)
class TableEstimate:
    """Result of :func:`table_gls`.

    heading : vehicle heading (the table's zero mark) [rad, 0..2 pi)
    heading_sigma : its 1-sigma from the GLS covariance [rad]
    earth_rate : (2,) the horizontal Earth rate [h_n, h_e] in the vehicle-levelled frame [rad/s]
    bias : (2,) the body-fixed horizontal gyro bias [b_x, b_y] [rad/s]
    covariance : (4, 4) covariance of [h_n, h_e, b_x, b_y] [rad^2/s^2]
    """

    heading: float
    heading_sigma: float
    earth_rate: np.ndarray
    bias: np.ndarray
    covariance: np.ndarray


def noise_matrix(cov: NoiseCovariance, n: int, *, turn_on: bool = True) -> np.ndarray:
    """The n x n covariance of n samples of ``cov`` (white MA(1), Gauss-Markov terms, RRW, turn-on bias).

    Entry (i, j): ``s_e^2 (1 + theta^2)`` on the diagonal and ``s_e^2 theta`` beside it, ``sum_j s_j^2 a_j^|i-j|``,
    ``q^2 (min(i, j) + 1)`` and the turn-on variance (when ``turn_on``) [rad^2/s^2].
    """
    i = np.arange(n)
    lag = np.abs(i[:, None] - i[None, :])
    c = np.zeros((n, n))
    s2 = cov.white_sigma**2
    c[lag == 0] += s2 * (1.0 + cov.theta**2)
    c[lag == 1] += s2 * cov.theta
    for s, a in zip(cov.gm_sigma, cov.gm_coefficients()):
        c += (s * s * a ** np.arange(n, dtype=float))[lag]  # s^2 a^|i-j|, n powers instead of n^2
    if cov.rrw_step > 0:
        c += cov.rrw_step**2 * (np.minimum(i[:, None], i[None, :]) + 1)
    if turn_on and cov.turn_on_sigma > 0:
        c += cov.turn_on_sigma**2
    return c


@functools.lru_cache(maxsize=2)
def _whitening_factor(cov: NoiseCovariance, n: int) -> np.ndarray:
    """Lower Cholesky factor of :func:`noise_matrix` without the turn-on term (read-only; the last two kept:
    at most 2 x 128 MiB at :data:`MAX_SAMPLES`)."""
    factor = np.linalg.cholesky(noise_matrix(cov, n, turn_on=False))
    factor.flags.writeable = False
    return factor


def table_gls(gyro_xy, table_angle, cov: NoiseCovariance) -> TableEstimate:
    """GLS of the horizontal Earth rate and the body-fixed bias from a level IMU on a turning table.

    Parameters
    ----------
    gyro_xy : array_like, shape (n, 2)
        The levelled x and y gyro rates, body axes [rad/s].
    table_angle : array_like, shape (n,)
        The table angle of each sample [rad], clockwise seen from above.
    cov : NoiseCovariance
        Noise of one horizontal gyro axis at the samples' rate (the two axes independent and alike); its
        turn-on bias is not used (b is estimated).

    Returns
    -------
    TableEstimate

    Raises
    ------
    ValueError
        Shapes, non-finite values, more than :data:`MAX_SAMPLES` samples, or a table angle that does not turn
        enough to separate the Earth rate from the bias (one position).
    """
    z = np.asarray(gyro_xy, dtype=float)
    theta = np.asarray(table_angle, dtype=float)
    if z.ndim != 2 or z.shape[1] != 2:
        raise ValueError(f"gyro_xy must have shape (n, 2), got {z.shape}")
    n = z.shape[0]
    if theta.shape != (n,):
        raise ValueError(f"table_angle must have shape ({n},), got {theta.shape}")
    if not 4 <= n <= MAX_SAMPLES:
        raise ValueError(f"table_gls takes 4..{MAX_SAMPLES} samples (block means for longer records), got {n}")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(theta))):
        raise ValueError("gyro_xy and table_angle must be finite")
    c, s = np.cos(theta), np.sin(theta)
    zeros, ones = np.zeros(n), np.ones(n)
    a_x = np.stack([c, s, ones, zeros], axis=1)
    a_y = np.stack([-s, c, zeros, ones], axis=1)
    factor = _whitening_factor(cov, n)
    wx, wy, vx, vy = (solve_triangular(factor, m, lower=True) for m in (a_x, a_y, z[:, 0], z[:, 1]))  # whitened
    info = wx.T @ wx + wy.T @ wy
    if np.linalg.cond(info) > 1e12:
        raise ValueError("table_angle does not turn enough to separate the Earth rate from the gyro bias "
                         f"(range {math.degrees(np.ptp(theta)):.3g} deg); one position needs a bias prior")
    p = np.linalg.inv(info)
    x = p @ (wx.T @ vx + wy.T @ vy)
    h_n, h_e = x[0], x[1]
    r2 = h_n * h_n + h_e * h_e
    jac = np.array([h_e / r2, -h_n / r2])  # d atan2(-h_e, h_n) / d(h_n, h_e)
    heading = math.atan2(-h_e, h_n) % (2.0 * math.pi)
    return TableEstimate(heading, math.sqrt(float(jac @ p[:2, :2] @ jac)), x[:2].copy(), x[2:].copy(), p)
