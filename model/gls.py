"""The `best` estimator: generalised least squares of a constant rate in FOG noise.

The Earth-rate component seen by one gyro axis is a constant mu; the noise
around it is the model of :mod:`fogcompass.model.covariance` (coloured white
noise, Gauss-Markov sum for bias instability, rate random walk from power-on).
A Kalman filter on the state ``[mu, g_1 .. g_M, r]`` with a diffuse prior on
mu gives, at every sample k, the best linear unbiased (GLS) estimate of mu
from the samples 0..k and its variance ``P_mu,k`` -- the GLS bound of
DESIGN.md for that noise.  Its gains do not depend on the data, so they are
computed once (:class:`GlsEstimator`) and applied to any number of channels.

Modelling choice: the MA(1)-coloured white noise enters as white noise of the
same low-frequency density, ``R = s_e^2 (1 + theta)^2`` per sample.  The weights
of a constant are smooth over many samples, where only the density at zero
frequency matters; the exact error variance of the estimate (MA(1) included)
is :func:`~fogcompass.model.covariance.quadratic_form` of its weights.

A run-to-run bias is indistinguishable from mu in one position; it adds its
variance to the error variance (``variance`` includes it).

References
----------
.. [1] R. E. Kalman, "A new approach to linear filtering and prediction
   problems", J. Basic Eng. 82 (1960) 35-45.
.. [2] T. Kailath, A. H. Sayed, B. Hassibi, "Linear Estimation", Prentice
   Hall (2000), sec. 9.7 (Kalman filter as recursive GLS with a diffuse prior).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fogcompass.model.covariance import NoiseCovariance

from fogcompass.model._numba import HAVE_NUMBA, jit

__all__ = ["GlsEstimator", "GlsResult", "HAVE_NUMBA", "gls_design"]


#: prior variance of mu, relative to the per-sample white variance (diffuse prior)
DIFFUSE_PRIOR_RATIO = 1.0e6
#: smallest per-sample measurement variance used [rad^2/s^2] (keeps a noise-free model regular)
MIN_MEASUREMENT_VARIANCE = 1.0e-30



@jit
def _gain_kernel(a, q, p0, r, n, gains, p_mu):  # pragma: no cover - compiled; tested via results
    d = a.shape[0]
    p = np.zeros((d, d))
    for i in range(d):
        p[i, i] = p0[i]
    ph = np.zeros(d)
    for k in range(n):
        for i in range(d):
            for j in range(d):
                p[i, j] *= a[i] * a[j]
            p[i, i] += q[i]
        s = r
        for i in range(d):
            acc = 0.0
            for j in range(d):
                acc += p[i, j]
            ph[i] = acc
            s += acc
        inv = 1.0 / s
        for i in range(d):
            gains[k, i] = ph[i] * inv
        for i in range(d):
            for j in range(i, d):
                v = p[i, j] - ph[i] * ph[j] * inv
                p[i, j] = v
                p[j, i] = v
        p_mu[k] = p[0, 0]


@jit
def _apply_kernel(a, gains, z, x, out):  # pragma: no cover - compiled; tested via results
    n, ch = z.shape
    d = a.shape[0]
    for c in range(ch):
        for k in range(n):
            pred = 0.0
            for i in range(d):
                x[c, i] *= a[i]
                pred += x[c, i]
            innov = z[k, c] - pred
            for i in range(d):
                x[c, i] += gains[k, i] * innov
            out[k, c] = x[c, 0]


@jit
def _weights_kernel(a, gains, n, w):  # pragma: no cover - compiled; tested via results
    d = a.shape[0]
    lam = np.zeros(d)
    lam[0] = 1.0
    for k in range(n - 1, -1, -1):
        gl = 0.0
        for i in range(d):
            gl += gains[k, i] * lam[i]
        w[k] = gl
        for i in range(d):
            lam[i] = a[i] * (lam[i] - gl)


def gls_design(cov: NoiseCovariance | None, sample_rate_hz: float = 1.0):
    """The filter of the GLS estimator: per-state decay a, process noise q, prior variance p0, and r.

    State ``[mu, g_1 .. g_M, r]``: the constant (a = 1, q = 0, diffuse prior
    ``DIFFUSE_PRIOR_RATIO * max(r, sum s_j^2)``), the Gauss-Markov components
    (``a_j = exp(-1 / (fs T_j))``, ``q_j = s_j^2 (1 - a_j^2)``, stationary prior ``s_j^2``) and the
    rate random walk (a = 1, ``q = rrw_step^2``, prior 0); r the white variance ``s_e^2 (1 + theta)^2``
    (floored at :data:`MIN_MEASUREMENT_VARIANCE`).  Without a noise model (``cov=None``, rate
    ``sample_rate_hz``) the state is mu alone (its gains do not depend on r).  Scalar libm
    arithmetic: the native Gyrocompass evaluates the same expressions.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray, numpy.ndarray, float)
    """
    if cov is None:
        cov = NoiseCovariance(sample_rate_hz, 1.0, 0.0)
    a = [1.0]
    q = [0.0]
    r = max(cov.white_sigma**2 * (1.0 + cov.theta) ** 2, MIN_MEASUREMENT_VARIANCE)
    p0 = [DIFFUSE_PRIOR_RATIO * max(r, sum(s * s for s in cov.gm_sigma))]
    for s, t in zip(cov.gm_sigma, cov.gm_correlation_times_s):
        aj = math.exp(-1.0 / (cov.sample_rate_hz * t))
        a.append(aj)
        q.append(s * s * (1.0 - aj * aj))
        p0.append(s * s)
    if cov.rrw_step > 0:
        a.append(1.0)
        q.append(cov.rrw_step**2)
        p0.append(0.0)
    return np.array(a), np.array(q), np.array(p0), float(r)


class GlsResult(NamedTuple):
    """Running GLS estimate.

    mean : (n,) or (n, channels) estimate of mu from samples 0..k [rate unit]
    variance : (n,) its error variance, run-to-run bias included [rate unit^2]
    """

    mean: np.ndarray
    variance: np.ndarray


class GlsEstimator:
    """Best linear unbiased estimator of a constant in the modelled noise.

    Parameters
    ----------
    cov : NoiseCovariance
        Noise model of the axis (its sample rate is the data's).
    n_max : int
        Longest record to be processed [samples]; gains are computed once for it.
    """

    def __init__(self, cov: NoiseCovariance, n_max: int):
        if not isinstance(n_max, (int, np.integer)) or n_max < 1:
            raise ValueError(f"n_max must be an integer >= 1, got {n_max!r}")
        self.cov = cov
        self.n_max = int(n_max)
        self._a, self._q, self._p0, self._r = gls_design(cov)
        a = self._a
        self._gains = np.empty((self.n_max, len(a)))
        self._p_mu = np.empty(self.n_max)
        _gain_kernel(self._a, self._q, self._p0, self._r, self.n_max, self._gains, self._p_mu)

    @property
    def state_size(self) -> int:
        """Number of filter states (mu, the Gauss-Markov components, RRW)."""
        return len(self._a)

    def variance(self, n: int) -> float:
        """Error variance of the estimate from the first ``n`` samples (run-to-run bias included)."""
        if not 1 <= n <= self.n_max:
            raise ValueError(f"n must be in 1..{self.n_max}, got {n!r}")
        return float(self._p_mu[n - 1]) + self.cov.turn_on_sigma**2

    def estimate(self, z) -> GlsResult:
        """Running estimate of the constant from power-on.

        Parameters
        ----------
        z : array_like, shape (n,) or (n, channels)
            Samples from power-on [rate unit], n <= n_max.

        Returns
        -------
        GlsResult
        """
        z = np.asarray(z, dtype=float)
        single = z.ndim == 1
        z2 = z[:, None] if single else z
        if z2.ndim != 2:
            raise ValueError(f"z must have shape (n,) or (n, channels), got {z.shape}")
        n = z2.shape[0]
        if n > self.n_max:
            raise ValueError(f"z has {n} samples, more than n_max = {self.n_max}")
        if not np.all(np.isfinite(z2)):
            bad = np.argwhere(~np.isfinite(z2))[0]
            raise ValueError(f"z must be finite; sample {int(bad[0])} of channel {int(bad[1])} is {float(z2[tuple(bad)])}")
        x = np.zeros((z2.shape[1], self.state_size))
        out = np.empty_like(z2)
        _apply_kernel(self._a, self._gains[:n], np.ascontiguousarray(z2), x, out)
        var = self._p_mu[:n] + self.cov.turn_on_sigma**2
        return GlsResult(out[:, 0] if single else out, var)

    def weights(self, n: int) -> np.ndarray:
        """Weights ``w`` with ``estimate(z)[n-1] = w @ z[:n]`` (by linearity), shape (n,)."""
        if not 1 <= n <= self.n_max:
            raise ValueError(f"n must be in 1..{self.n_max}, got {n!r}")
        # backward (adjoint) pass of x_k = (I - K_k 1^T) A x_{k-1} + K_k z_k with output x_{n-1}[0]:
        # w_k = K_k . lam_k,  lam_{k-1} = A (lam_k - 1 (K_k . lam_k))
        w = np.empty(n)
        _weights_kernel(self._a, self._gains, int(n), w)
        return w
