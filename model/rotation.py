"""Gyrocompassing on a rotating or indexed table: the recursive GLS (method ``indexed``) and its dense reference.

The IMU sits level on a table turning about the vertical with a known angle theta_k (clockwise seen from
above, 0 at the vehicle's forward mark).  Its horizontal gyros read the vehicle-levelled horizontal Earth
rate ``h = U cos(lat) [cos(psi), -sin(psi)]`` (psi the vehicle heading) rotated by the table angle, plus a
body-fixed bias b and coloured noise:

    z_x,k =  cos(theta_k) h_n + sin(theta_k) h_e + b_x + n_x,k
    z_y,k = -sin(theta_k) h_n + cos(theta_k) h_e + b_y + n_y,k

Turning moves the Earth-rate signal away from zero frequency, where the bias and the flicker live, so h and
b separate (they cannot in one position).  :func:`table_gls` is the best linear unbiased estimate of
(h, b) in the modelled noise, with its covariance, by dense linear algebra -- O(n^2) memory, so it is the
readable reference for the recursive estimator, limited to :data:`MAX_SAMPLES` samples.
The run-to-run bias is part of b here, not of the noise.

The recursive estimator (:class:`TableFilter`, :class:`IndexedGyrocompass`)
---------------------------------------------------------------------------
h here is the horizontal Earth rate in the *vehicle* frame (the table's zero mark; x forward, y right):
the body axes are the vehicle's turned by theta about z, ``z_b = Rz(theta)^T w_v + b``, so the model above
holds on a tilted vehicle too, and the vehicle's levelling comes from the accelerometers the same way
(``f_b = Rz(theta)^T f_v + b_a``).  A Kalman filter on the state

    [h_x, h_y, b_x, b_y, m_x, m_y, (g_1 .. g_M, r, s)_x, (g_1 .. g_M, r, s)_y]

is the GLS of (h, b) recursively: the noise of each horizontal gyro is the model of
:mod:`fogcompass.model.covariance` -- Gauss-Markov states g_j (stationary from power-on), the rate random
walk r (zero before sample 0) and the MA(1) white noise ``e_k + theta e_{k-1}`` exactly, by the state
``s_k = theta e_k`` whose process noise is correlated with the measurement noise e_k (the predictor form of
the filter with correlated noises [2]) -- so with a diffuse prior on h (:data:`RATE_PRIOR_SCALE` U) and b
(``bias_sigma``) it reproduces :func:`table_gls` (the tests hold estimate and covariance to 1e-6 of the sigmas
with h at 100 U and b at 1000 deg/h; the default 10 U shrinks h by ~4e-5 sigma), and its covariance is the
GLS covariance: the bound the estimate attains when the noise model is right.  One filter step is O(D^2)
in the D = 6 + 2 (M + 2) states (22 for imu500) and memory is O(D^2) whatever the record length.

m couples the table rate into the horizontal gyros, ``z += m theta'``: the misalignment of the z gyro (or
of the table axis) towards x and y turns a slew of 10 deg/s into a horizontal rate of 3.6 deg/h per mrad,
far more than the Earth rate's resolution, so it is estimated (prior ``coupling_sigma``, default
:data:`DEFAULT_COUPLING_SIGMA`).  At a constant table rate it is indistinguishable from b and harmless.
Scale-factor errors of x and y scale the rotating Earth-rate signal alike (a heading error of second
order); the x-y misalignment turns it by at most its angle (0.34 arcmin per 0.1 mrad), which is not
estimated and stays in the error budget (the scenario ``rotation_startup`` runs with both).

Blocks of several samples (an FMU's communication step) are processed as ticks at the sensor rate
holding the block mean, the table angle of each tick interpolated linearly from the previous block's
angle to this one's at the tick's mid-time and the table rate their difference over the block, as the
FogImu interpolates its platform inputs.

References
----------
.. [1] D. H. Titterton, J. L. Weston, "Strapdown Inertial Navigation Technology", 2nd ed., IET (2004),
   sec. 10.2 (gyrocompassing, indexing).
.. [2] B. D. O. Anderson, J. B. Moore, "Optimal Filtering", Prentice-Hall (1979), sec. 5.5 (correlated
   process and measurement noise; the one-step predictor).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular

from fogcompass.model import units
from fogcompass.model.covariance import NoiseCovariance
from fogcompass.model.earth import EARTH_RATE

from fogcompass.model._numba import jit

__all__ = ["MAX_SAMPLES", "TableEstimate", "noise_matrix", "table_gls", "DEFAULT_BIAS_SIGMA",
           "DEFAULT_COUPLING_SIGMA", "RATE_PRIOR_SCALE", "TableDesign", "table_design", "TableFilter",
           "block_ticks", "derotate", "IndexedGyrocompass", "indexed_alignment", "vertical_rate"]

#: default prior 1-sigma of the body-fixed horizontal gyro bias b of the indexed method [rad/s] (1 deg/h:
#: uninformative for a navigation-grade FOG, whose run-to-run bias is ~0.01-0.1 deg/h)
DEFAULT_BIAS_SIGMA = 1.0 * units.DEG_PER_H
#: default prior 1-sigma of the coupling m of the table rate into each horizontal gyro [rad] (1 mrad)
DEFAULT_COUPLING_SIGMA = 1.0e-3
#: prior 1-sigma of each horizontal Earth-rate component, in units of the quantity's scale (diffuse)
RATE_PRIOR_SCALE = 10.0
#: smallest measurement variance used [of the measured quantity squared] (keeps a noise-free model regular)
MIN_VARIANCE = 1.0e-30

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


# --- the recursive GLS ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class TableDesign:
    """The state-space model of :class:`TableFilter` (module docstring), all (D,) but ``cross``.

    f : transition (diagonal) ; q : process-noise variances ; p0 : prior variances
    cross : (D,) covariance of each state's process noise with its axis' measurement noise (the MA(1) s)
    r : measurement (white innovation) variance ; block : first state of the y axis' noise block
    width : states per noise block
    """

    f: np.ndarray
    q: np.ndarray
    p0: np.ndarray
    cross: np.ndarray
    r: float
    width: int

    @property
    def size(self) -> int:
        return int(self.f.shape[0])


def table_design(cov: NoiseCovariance | None, *, bias_sigma: float, coupling_sigma: float = 0.0,
                 white_sigma: float | None = None, scale: float = EARTH_RATE) -> TableDesign:
    """The :class:`TableDesign` of one horizontal sensor pair.

    Parameters
    ----------
    cov : NoiseCovariance or None
        Noise of each horizontal gyro at the sample rate (its turn-on term is not used: b is a state);
        None: white noise of ``white_sigma`` only (the accelerometers).
    bias_sigma : float
        Prior 1-sigma of b (0: b is known to be 0) [unit of the measurement].
    coupling_sigma : float
        Prior 1-sigma of m [rad] (0: no coupling states take part).
    white_sigma : float, optional
        Per-sample white standard deviation when ``cov`` is None.
    scale : float
        Scale of the measured horizontal vector (U for the gyros, g for the accelerometers); the prior of h
        is ``RATE_PRIOR_SCALE * scale``.
    """
    for name, v in (("bias_sigma", bias_sigma), ("coupling_sigma", coupling_sigma), ("scale", scale)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    f = [1.0] * 6
    q = [0.0] * 6
    p0 = [(RATE_PRIOR_SCALE * scale) ** 2] * 2 + [bias_sigma**2] * 2 + [coupling_sigma**2] * 2
    cross = [0.0] * 6
    if cov is None:
        if white_sigma is None or not (math.isfinite(white_sigma) and white_sigma >= 0):
            raise ValueError(f"white_sigma must be a finite number >= 0 without a noise model, got {white_sigma!r}")
        return TableDesign(np.array(f), np.array(q), np.array(p0), np.array(cross),
                           max(float(white_sigma) ** 2, MIN_VARIANCE), 0)
    s2 = cov.white_sigma**2
    block_f, block_q, block_p0, block_c = [], [], [], []
    for s_j, a_j in zip(cov.gm_sigma, cov.gm_coefficients()):
        block_f.append(float(a_j))
        block_q.append(s_j * s_j * (1.0 - a_j * a_j))
        block_p0.append(s_j * s_j)
        block_c.append(0.0)
    if cov.rrw_step > 0:
        block_f.append(1.0)
        block_q.append(cov.rrw_step**2)
        block_p0.append(cov.rrw_step**2)
        block_c.append(0.0)
    if cov.theta != 0.0:
        block_f.append(0.0)
        block_q.append(cov.theta**2 * s2)
        block_p0.append(cov.theta**2 * s2)
        block_c.append(cov.theta * s2)
    width = len(block_f)
    return TableDesign(np.array(f + block_f * 2), np.array(q + block_q * 2), np.array(p0 + block_p0 * 2),
                       np.array(cross + block_c * 2), max(s2, MIN_VARIANCE), width)



@jit
def _table_kernel(P, x, z, cos_t, sin_t, rate, f, q, cross, r, width, snaps, out_x, out_p, ph, kg,
                  nis):  # pragma: no cover
    """Run n ticks of the filter: P (D, D) and x (R, D) updated in place.

    z (R, n, 2) measurements; cos_t, sin_t, rate (n,) of each tick's table angle and rate; snaps (S,) tick
    indices (increasing) after which x[:, :2] goes to out_x (R, S, 2) and P[:2, :2] to out_p (S, 2, 2);
    ph, kg (D, 2) scratch; nis (R,) gains each tick's normalised innovation squared ``v^T Sigma^-1 v``.
    """
    d = P.shape[0]
    runs = x.shape[0]
    n = z.shape[1]
    b0 = 6
    b1 = 6 + width
    si = 0
    for k in range(n):
        c = cos_t[k]
        s = sin_t[k]
        w = rate[k]
        # ph = P H^T; H row x: [c, s, 1, 0, w, 0, 1.. (block x), 0..], row y: [-s, c, 0, 1, 0, w, 0.., 1..]
        for i in range(d):
            p0 = P[i, 0]
            p1 = P[i, 1]
            ax = c * p0 + s * p1 + P[i, 2] + w * P[i, 4]
            ay = -s * p0 + c * p1 + P[i, 3] + w * P[i, 5]
            for j in range(width):
                ax += P[i, b0 + j]
                ay += P[i, b1 + j]
            ph[i, 0] = ax
            ph[i, 1] = ay
        # innovation covariance (2 x 2)
        sxx = c * ph[0, 0] + s * ph[1, 0] + ph[2, 0] + w * ph[4, 0] + r
        sxy = c * ph[0, 1] + s * ph[1, 1] + ph[2, 1] + w * ph[4, 1]
        syy = -s * ph[0, 1] + c * ph[1, 1] + ph[3, 1] + w * ph[5, 1] + r
        for j in range(width):
            sxx += ph[b0 + j, 0]
            sxy += ph[b0 + j, 1]
            syy += ph[b1 + j, 1]
        det = sxx * syy - sxy * sxy
        ixx = syy / det
        ixy = -sxy / det
        iyy = sxx / det
        # K = (F P H^T + S) Sigma^-1; the cross term S of the MA(1) state couples each axis' block to its own row
        for i in range(d):
            gx = f[i] * ph[i, 0]
            gy = f[i] * ph[i, 1]
            if cross[i] != 0.0:
                if i < b1:
                    gx += cross[i]
                else:
                    gy += cross[i]
            kg[i, 0] = gx * ixx + gy * ixy
            kg[i, 1] = gx * ixy + gy * iyy
        # states of every run
        for rr in range(runs):
            hx = c * x[rr, 0] + s * x[rr, 1] + x[rr, 2] + w * x[rr, 4]
            hy = -s * x[rr, 0] + c * x[rr, 1] + x[rr, 3] + w * x[rr, 5]
            for j in range(width):
                hx += x[rr, b0 + j]
                hy += x[rr, b1 + j]
            vx = z[rr, k, 0] - hx
            vy = z[rr, k, 1] - hy
            nis[rr] += vx * vx * ixx + 2.0 * vx * vy * ixy + vy * vy * iyy
            for i in range(d):
                x[rr, i] = f[i] * x[rr, i] + kg[i, 0] * vx + kg[i, 1] * vy
        # P <- F P F + Q - K Sigma K^T
        for i in range(d):
            ax = kg[i, 0] * sxx + kg[i, 1] * sxy
            ay = kg[i, 0] * sxy + kg[i, 1] * syy
            for j in range(i, d):
                v = f[i] * f[j] * P[i, j] - (ax * kg[j, 0] + ay * kg[j, 1])
                if i == j:
                    v += q[i]
                P[i, j] = v
                P[j, i] = v
        while si < snaps.shape[0] and snaps[si] == k:
            for rr in range(runs):
                out_x[rr, si, 0] = x[rr, 0]
                out_x[rr, si, 1] = x[rr, 1]
            out_p[si, 0, 0] = P[0, 0]
            out_p[si, 0, 1] = P[0, 1]
            out_p[si, 1, 0] = P[1, 0]
            out_p[si, 1, 1] = P[1, 1]
            si += 1


class TableFilter:
    """The recursive GLS of h and b (module docstring) for ``runs`` records sharing one table motion.

    The gains depend on the table motion and the noise model only, so runs of a Monte Carlo share one
    covariance recursion.  ``state`` is ``[h_x, h_y, b_x, b_y, m_x, m_y, noise states...]`` per run,
    ``covariance`` its (D, D) error covariance (the model's, the same for every run).

    Parameters
    ----------
    design : TableDesign
    runs : int
        Records processed side by side (>= 1).
    """

    def __init__(self, design: TableDesign, runs: int = 1):
        if not isinstance(design, TableDesign):
            raise ValueError(f"design must be a TableDesign, got {design!r}")
        if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
            raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
        self.design = design
        d = design.size
        self.covariance = np.diag(design.p0).astype(float)
        self.state = np.zeros((int(runs), d))
        #: per run, the sum over the ticks of the normalised innovation squared (2 per tick expected when the
        #: measurements fit the model: a static vehicle, the table as given, the prior's noise)
        self.nis = np.zeros(int(runs))
        self.ticks = 0
        self._ph = np.zeros((d, 2))
        self._kg = np.zeros((d, 2))

    @property
    def runs(self) -> int:
        return int(self.state.shape[0])

    def process(self, z, angle, rate, snapshots=None):
        """Add ticks; return the h estimates and covariances after the ticks of ``snapshots``.

        Parameters
        ----------
        z : array_like, shape (runs, n, 2) (or (n, 2) for one run)
            Horizontal body-axis measurements (x, y) [measured unit].
        angle, rate : array_like, shape (n,)
            Table angle [rad] and rate [rad/s] of each tick.
        snapshots : array_like of int, optional
            Tick indices 0..n-1 of this call (increasing) after which to report; default the last.

        Returns
        -------
        h : (runs, S, 2) ; covariance : (S, 2, 2)
        """
        z = np.asarray(z, dtype=float)
        if z.ndim == 2:
            z = z[None]
        angle = np.asarray(angle, dtype=float).reshape(-1)
        rate = np.asarray(rate, dtype=float).reshape(-1)
        n = angle.shape[0]
        if z.shape != (self.runs, n, 2) or rate.shape != (n,):
            raise ValueError(f"z must have shape ({self.runs}, {n}, 2) and rate ({n},), got {z.shape} and {rate.shape}")
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(angle)) and np.all(np.isfinite(rate))):
            raise ValueError("z, angle and rate must be finite")
        snaps = np.array([n - 1] if snapshots is None else snapshots, dtype=np.int64).reshape(-1)
        if snaps.size and (snaps.min() < 0 or snaps.max() >= n or np.any(np.diff(snaps) < 0)):
            raise ValueError(f"snapshots must be increasing tick indices 0..{n - 1}")
        out_x = np.zeros((self.runs, snaps.size, 2))
        out_p = np.zeros((snaps.size, 2, 2))
        d = self.design
        if n:
            _table_kernel(self.covariance, self.state, np.ascontiguousarray(z), np.cos(angle), np.sin(angle),
                          np.ascontiguousarray(rate), d.f, d.q, d.cross, d.r, d.width, snaps, out_x, out_p,
                          self._ph, self._kg, self.nis)
        self.ticks += n
        return out_x, out_p


# --- the gyrocompass ---------------------------------------------------------------------------------
def derotate(vectors, angle) -> np.ndarray:
    """Body-axis vectors turned into the vehicle frame, ``Rz(theta) v``: shape (..., n, 3) with ``angle`` (n,)
    the table angle of each [rad]; the z components unchanged."""
    v = np.asarray(vectors, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)


def block_ticks(previous_angle: float, angle: float, count: int, sample_rate_hz: float):
    """Table angle [rad] and rate [rad/s] of the ``count`` ticks of a block whose table angle goes from
    ``previous_angle`` (end of the previous block) to ``angle`` (end of this one), the shorter way round:
    linear at the ticks' mid-times, the rate the change over the block."""
    delta = (angle - previous_angle + math.pi) % (2.0 * math.pi) - math.pi
    frac = (np.arange(count) + 0.5) / count
    return previous_angle + delta * frac, np.full(count, delta * sample_rate_hz / count), previous_angle + delta


class IndexedGyrocompass:
    """The ``indexed`` gyrocompass fed block by block (or sample by sample), in bounded memory.

    The interface of :class:`~fogcompass.model.alignment_stream.GyrocompassStream`, plus the table angle.
    Its result's ``heading`` is the vehicle's (the table's zero mark), ``roll``/``pitch`` the vehicle's
    levelling and ``rate`` the Earth rate in vehicle axes [h_x, h_y, z]; ``heading_sigma`` comes from the
    filter's own covariance (the GLS covariance) and the levelling variances (module docstring).

    Parameters
    ----------
    config : GyrocompassConfig
        Its ``noise`` (a GyroNoise) is required: the filter is designed for it at ``sample_rate_hz``.
    sample_rate_hz : float
        [Hz].
    bias_sigma : float
        Prior 1-sigma of the horizontal gyro bias [rad/s].
    coupling_sigma : float
        Prior 1-sigma of the table-rate coupling [rad].
    initial_angle : float
        Table angle at power-on [rad] (where the first block starts).
    """

    def __init__(self, config, sample_rate_hz: float, *, bias_sigma: float = DEFAULT_BIAS_SIGMA,
                 coupling_sigma: float = DEFAULT_COUPLING_SIGMA, initial_angle: float = 0.0):
        from fogcompass.model.gyrocompass import GyrocompassConfig

        if not isinstance(config, GyrocompassConfig):
            raise ValueError(f"config must be a GyrocompassConfig, got {config!r}")
        if not (isinstance(sample_rate_hz, (int, float)) and math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
            raise ValueError(f"sample_rate_hz must be a finite number > 0, got {sample_rate_hz!r}")
        if config.noise is None:
            raise ValueError("method indexed needs a noise prior (config.noise) to design its filter")
        if not math.isfinite(initial_angle):
            raise ValueError(f"initial_angle must be finite, got {initial_angle!r}")
        self.config = config
        self.sample_rate_hz = float(sample_rate_hz)
        self.cov = NoiseCovariance.from_gyro_noise(config.noise, self.sample_rate_hz)
        self.design = table_design(self.cov, bias_sigma=bias_sigma, coupling_sigma=coupling_sigma)
        self._filter = TableFilter(self.design)
        self._angle = float(initial_angle)          # unwrapped, end of the last block
        self._sums = np.zeros(9)  # [n, sum z_z, sum rate, sum f_v (3), sum f_v^2 (3)] of the ticks
        self._received = 0
        self._h = np.zeros(2)
        self._p = np.diag(self.design.p0[:2]).copy()
        self._cached = None

    @property
    def samples(self) -> int:
        """Samples used."""
        return int(self._sums[0])

    @property
    def received(self) -> int:
        """Samples received."""
        return self._received

    @property
    def table_angle(self) -> float:
        """Unwrapped table angle at the end of the last block [rad]."""
        return self._angle

    def push_block(self, gyro_mean, accel_mean, count: int, table_angle: float) -> None:
        """Add the mean of ``count`` consecutive samples that end at table angle ``table_angle`` [rad].

        Raises
        ------
        ValueError
            On a non-finite value or a bad count (nothing is added then).
        """
        from fogcompass.model.alignment_stream import check_block

        z, f, m = check_block(gyro_mean, accel_mean, count, self.received)
        if not math.isfinite(table_angle):
            raise ValueError(f"table_angle input is {table_angle} at sample {self.received}; it must be finite")
        angle, rate, end = block_ticks(self._angle, float(table_angle), m, self.sample_rate_hz)
        before = float(self._filter.nis[0])
        self._ticks(np.tile(z, (m, 1)), np.tile(f, (m, 1)), angle, rate)
        # a held mean of m samples has 1/m of a sample's white variance: its ticks' innovations count m times, so
        # the model test keeps its sensitivity at any step (about 1 per component when the model holds)
        self._filter.nis[0] = before + m * (float(self._filter.nis[0]) - before)
        self._angle = end
        self._received += m

    def push(self, gyro, accel, table_angle) -> None:
        """Add samples one by one: shapes (n, 3), (n, 3) [rad/s], [m/s^2] and (n,) the table angle of each
        sample [rad], at the sample's mid-time (the rate of sample k is its angle's change from sample k - 1
        times the sample rate; the first sample after power-on takes the second's, or 0 alone in its call).
        One sample per call of :meth:`push_block` with the angle at the sample's end gives the same ticks.

        Raises
        ------
        ValueError
            On a non-finite value or a wrong shape (nothing of the call is added then).
        """
        from fogcompass.model.alignment_stream import check_samples

        g, a = check_samples(gyro, accel, self.received)
        th = np.atleast_1d(np.asarray(table_angle, dtype=float))
        if th.shape != (g.shape[0],):
            raise ValueError(f"table_angle must have shape ({g.shape[0]},), one angle per sample, got {th.shape}")
        if not np.all(np.isfinite(th)):
            i = int(np.flatnonzero(~np.isfinite(th))[0])
            raise ValueError(f"table_angle input is {th[i]} at sample {self.received + i}; it must be finite")
        if not g.shape[0]:
            return
        prev = th[0] if self._received == 0 else self._angle
        steps = (np.diff(np.concatenate([[prev], th])) + math.pi) % (2.0 * math.pi) - math.pi
        angle = prev + np.cumsum(steps)
        if self._received == 0 and steps.size > 1:
            steps[0] = steps[1]  # the rate at power-on: the first change (the table may turn from the start)
        self._ticks(g, a, angle, steps * self.sample_rate_hz)
        self._angle = float(angle[-1])
        self._received += g.shape[0]

    def _ticks(self, g, a, angle, rate):
        h, p = self._filter.process(g[:, :2], angle, rate)
        self._h = h[0, -1].copy()
        self._p = p[-1].copy()
        fv = derotate(a, angle)
        sums = self._sums
        sums[0] += g.shape[0]
        sums[1] += float(np.sum(g[:, 2]))
        sums[2] += float(np.sum(rate))
        sums[3:6] += fv.sum(axis=0)
        sums[6:9] += (fv * fv).sum(axis=0)
        self._cached = None

    def result(self):
        """The :class:`~fogcompass.model.gyrocompass.Alignment` so far (None before 4 samples)."""
        n = self.samples
        if n < 4:
            return None
        if self._cached is not None and self._cached[0] == n:
            return self._cached[1]
        res = indexed_alignment(self._h, self._p, self._sums, self.config, self.sample_rate_hz, self.cov,
                                nis=float(self._filter.nis[0]))
        self._cached = (n, res)
        return res

    # --- state --------------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything needed to continue exactly: plain arrays (copies)."""
        return {"covariance": self._filter.covariance.copy(), "state": self._filter.state.copy(),
                "nis": self._filter.nis.copy(),
                "sums": self._sums.copy(), "scalars": np.array([self._angle, self._received, self._filter.ticks],
                                                                 dtype=float),
                "h": self._h.copy(), "p": self._p.copy()}

    def set_state(self, state: dict) -> None:
        """Restore a state of :meth:`get_state` (of a stream of the same configuration); everything is checked
        before anything changes (ValueError names the field)."""
        if not isinstance(state, dict):
            raise ValueError("state must be a dict from get_state()")
        d = self.design.size
        shapes = {"covariance": (d, d), "state": (1, d), "nis": (1,), "sums": (9,), "scalars": (3,), "h": (2,),
                  "p": (2, 2)}
        from fogcompass.model.alignment_stream import checked_arrays

        arrays = checked_arrays(state, shapes)
        angle, received, ticks = arrays["scalars"]
        n = arrays["sums"][0]
        if not (received >= 0 and ticks == n and received == n and received == int(received)):
            raise ValueError(f"state counters (received {received:g}, ticks {ticks:g}, samples {n:g}) are impossible")
        self._filter.covariance[...] = arrays["covariance"]
        self._filter.state[...] = arrays["state"]
        self._filter.nis[...] = arrays["nis"]
        self._filter.ticks = int(ticks)
        self._sums[...] = arrays["sums"]
        self._angle = float(angle)
        self._received = int(received)
        self._h = arrays["h"]
        self._p = arrays["p"]
        self._cached = None


def vertical_rate(h, f_mean, latitude: float) -> float:
    """The vehicle-frame z component of the Earth rate that makes the levelled vertical ``-U sin(lat)``.

    The z gyro cannot give it on a turning table: it reads the table rate too, and its scale-factor error
    times the table rate (100 ppm of 6 deg/s = 2.2 deg/h) or a one-sample timing slip would leak into the
    levelled horizontal components through the tilt.  The vertical Earth rate is known from the latitude;
    with the vehicle's roll and pitch from ``f_mean`` (3,) [m/s^2] and the horizontal components ``h`` (2,)
    [rad/s] it fixes w_z [rad/s] (the inverse of the levelling rotation's last row).  Shapes (..., 2) and
    (..., 3) broadcast; a float for single vectors.
    """
    from fogcompass.model.gyrocompass import level

    h = np.asarray(h, dtype=float)
    roll, pitch = level(f_mean)
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    z1 = (-EARTH_RATE * math.sin(latitude) + sp * h[..., 0]) / cp  # z2 = -sp w_x + cp z1 = -U sin(lat)
    w_z = (z1 - sr * h[..., 1]) / cr                                 # z1 = sr w_y + cr w_z
    return float(w_z) if np.ndim(w_z) == 0 else w_z


#: the indexed method's model holds while the mean normalised innovation squared per measurement component stays
#: below this (1 expected; a swaying or moving vehicle gives thousands): its motion test
INDEXED_NIS_LIMIT = 3.0


def indexed_alignment(h, p, sums, config, sample_rate_hz: float, cov: NoiseCovariance, nis: float = 0.0):
    """The :class:`~fogcompass.model.gyrocompass.Alignment` of the indexed estimate.

    h (2,) vehicle-frame horizontal Earth rate [rad/s] and p (2, 2) its covariance; sums (9,) the ticks'
    [n, sum z gyro, sum table rate, sum f_v (3), sum f_v^2 (3)].  The vehicle-frame vertical rate comes from
    the known vertical Earth rate (:func:`vertical_rate`), not from the z gyro minus the table rate: besides
    the z scale-factor error times the table rate, a FogImu sample sees the platform's rate interpolated
    between step ends while the encoder gives angles, and over a slew the two differ by a few deg/h (3.3 deg/h
    over 150 s of 4-position indexing in 1 s steps), which a tilted vehicle turns into a heading error (17' at
    2 deg roll, 1 deg pitch); ``sums[1:3]`` are kept for information and ``cov`` for the signature.  sigma
    propagates the 2 x 2 covariance of h and the variances of the mean specific force (white scatter of the
    de-rotated samples over n, plus ``config.accel_bias_sigma``) through the heading formula by central
    differences.  ``nis``: the filter's summed normalised innovation squared; the model holds (``static``) while
    its mean per measurement component, ``nis / (2 n)``, is at most :data:`INDEXED_NIS_LIMIT`, and 'aligned' needs
    that and :data:`~fogcompass.model.gyrocompass.MIN_DECISION_BLOCKS` samples.
    """
    from fogcompass.model.gyrocompass import (
        MIN_DECISION_BLOCKS,
        Alignment,
        Formula,
        heading_acos,
        heading_from_means,
        level,
        sees_gravity,
    )

    n = float(sums[0])
    f_mean = sums[3:6] / n
    f_var = np.maximum(sums[6:9] / n - f_mean * f_mean, 0.0) / n + config.accel_bias_sigma**2
    lat = config.latitude

    def heading_of(hxy, f):
        return heading_from_means(config.formula, np.array([hxy[0], hxy[1], vertical_rate(hxy, f, lat)]), f, lat)

    h = np.asarray(h, dtype=float)
    heading = heading_of(h, f_mean)

    def diff(a, b):
        return (a - b + math.pi) % (2.0 * math.pi) - math.pi

    step = 1e-3 * EARTH_RATE
    jac = np.zeros(2)
    for i in range(2):
        up, dn = h.copy(), h.copy()
        up[i] += step
        dn[i] -= step
        jac[i] = diff(heading_of(up, f_mean), heading_of(dn, f_mean)) / (2.0 * step)
    var = max(float(jac @ p @ jac), 0.0)
    f_step = 1e-6 * 9.8
    for i in range(3):
        if f_var[i] > 0:
            up, dn = f_mean.copy(), f_mean.copy()
            up[i] += f_step
            dn[i] -= f_step
            var += (diff(heading_of(h, up), heading_of(h, dn)) / (2.0 * f_step)) ** 2 * f_var[i]
    sigma = math.sqrt(var) if math.isfinite(heading) else math.inf
    if not sees_gravity(f_mean):  # the accelerometers do not see gravity
        sigma = math.inf
    roll, pitch = level(f_mean)
    rate = np.array([h[0], h[1], vertical_rate(h, f_mean, lat)])
    decided = n >= MIN_DECISION_BLOCKS
    nis_mean = nis / (2.0 * n)
    model_ok = bool(decided and nis_mean <= INDEXED_NIS_LIMIT)
    if decided and not model_ok:
        sigma = math.inf  # the turning-table model does not hold: no estimate
    aligned = bool(math.isfinite(heading) and sigma <= config.requirement and model_ok)
    acos = heading_acos(rate, float(roll), float(pitch), lat) if config.formula is Formula.ACOS else None
    dz = np.array([math.sin(pitch), -math.sin(roll) * math.cos(pitch)]) / (math.cos(roll) * math.cos(pitch))
    rate_sigma = np.sqrt(np.array([max(p[0, 0], 0.0), max(p[1, 1], 0.0), max(float(dz @ p @ dz), 0.0)]))
    note = (f"the measurements fit the turning-table model: mean normalised innovation squared {nis_mean:.3g} "
            f"(limit {INDEXED_NIS_LIMIT:g})" if model_ok else
            f"the measurements do not fit the turning-table model (a moving vehicle?): mean normalised innovation "
            f"squared {nis_mean:.3g}, limit {INDEXED_NIS_LIMIT:g}; not aligned" if decided else
            f"too few samples to test the model ({int(n)}, {MIN_DECISION_BLOCKS} needed): not aligned")
    return Alignment(float(heading), float(sigma), float(roll), float(pitch), aligned, "indexed",
                     config.formula.value, n / sample_rate_hz, rate, rate_sigma, model_ok, config.requirement, acos,
                     (note,), decided)
