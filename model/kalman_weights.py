"""The OKF and SWAKF as linear estimators: gains and sample weights of a filtered mean.

Given the measurement variance used at every step (constant for the OKF, the
realised ``R_hat`` for the SWAKF), the filters of :mod:`fogcompass.model.kalman`
are linear in the samples: the Sage window's ``r_hat`` (eq. 8) is a mean of
residuals, which are linear in z too.  So the mean of the filtered output over
samples ``start .. stop-1`` -- the gyrocompass estimate of an Earth-rate
component (the paper's procedure: the mean of the filtered signal after the
settling time) -- is ``w @ z[:stop]`` for a weight vector w.
:func:`filtered_mean_weights` computes w exactly by one backward (adjoint) pass
through the filter equations, so the error variance of the estimate is
``quadratic_form(w, cov)`` of :mod:`fogcompass.model.covariance`.

For the SWAKF, w is conditional on the realised ``R_hat`` sequence (which
depends on the data only through second moments); for the OKF the weights do
not depend on the data at all.  Sage-Husa's recursive bias estimate is not
covered.

References
----------
.. [1] N. T. Yen, N. S. Long, V. D. Ket, J. Mil. Sci. Technol. 105 (2025)
   52-59, eqs. 4-8 (the filters whose weights these are).
.. [2] A. Griewank, A. Walther, "Evaluating Derivatives", 2nd ed., SIAM (2008),
   ch. 3 (reverse mode: the backward pass used here).
"""

from __future__ import annotations

import numpy as np

from fogcompass.model.kalman import FilterConfig, FilterKind, Residual, process_noise_matrix, transition_matrix

from fogcompass.model._numba import jit

__all__ = ["gain_history", "filtered_mean_weights", "GainHistory"]



@jit
def _gain_step_kernel(f, qd, r_used, p0, k_start, p, tmp, gains):  # pragma: no cover - compiled
    """Gain vectors of steps k_start .. k_start + m - 1, continuing the covariance ``p`` (P_0 = p0 I at step 0)."""
    n = f.shape[0]
    m = r_used.shape[0]
    if k_start == 0:
        for i in range(n):
            for j in range(n):
                p[i, j] = 0.0
            p[i, i] = p0
    for t in range(m):
        k = k_start + t
        if k > 0:
            for i in range(n):
                for j in range(n):
                    acc = 0.0
                    for l in range(n):
                        acc += f[i, l] * p[l, j]
                    tmp[i, j] = acc
            for i in range(n):
                for j in range(n):
                    acc = 0.0
                    for l in range(n):
                        acc += tmp[i, l] * f[j, l]
                    p[i, j] = acc
                p[i, i] += qd[i]
        s = p[0, 0] + r_used[t]
        for i in range(n):
            gains[t, i] = p[i, 0] / s
        for i in range(n):
            for j in range(n):
                tmp[i, j] = p[i, j] - gains[t, i] * p[0, j]
        for i in range(n):
            for j in range(n):
                p[i, j] = 0.5 * (tmp[i, j] + tmp[j, i])


class GainHistory:
    """:func:`gain_history` built step by step (the same numbers for any split of ``r_used``).

    Parameters
    ----------
    config : FilterConfig
    capacity : int
        Most steps kept [samples]; :meth:`extend` beyond it raises.
    """

    def __init__(self, config: FilterConfig, capacity: int):
        if not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"capacity must be an integer >= 1, got {capacity!r}")
        self.config = config
        self._f = transition_matrix(config.phi)
        self._qd = np.diag(process_noise_matrix(config)).copy()
        n = config.order + 1
        self._gains = np.empty((int(capacity), n))
        self._p = np.zeros((n, n))
        self._tmp = np.zeros((n, n))
        self._k = 0

    @property
    def steps(self) -> int:
        """Steps computed so far."""
        return self._k

    @property
    def gains(self) -> np.ndarray:
        """(steps, p + 1) gain vectors so far (a view)."""
        return self._gains[:self._k]

    def extend(self, r_used) -> None:
        """Append the gains of the next steps, given their measurement variances [rad^2/s^2]."""
        r_used = np.ascontiguousarray(r_used, dtype=float).reshape(-1)
        m = r_used.size
        if self._k + m > self._gains.shape[0]:
            raise ValueError(f"GainHistory holds {self._gains.shape[0]} steps; {self._k} + {m} requested")
        if m:
            _gain_step_kernel(self._f, self._qd, r_used, self.config.p0_scale * self.config.r, self._k, self._p,
                              self._tmp, self._gains[self._k:self._k + m])
            self._k += m

    def get_state(self) -> dict:
        """Copies of the gains so far and the covariance."""
        return {"k": self._k, "gains": self.gains.copy(), "p": self._p.copy()}

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`."""
        k = int(state["k"])
        if not 0 <= k <= self._gains.shape[0]:
            raise ValueError(f"state holds {k} steps, more than the capacity {self._gains.shape[0]}")
        self._gains[:k] = state["gains"]
        self._p[...] = state["p"]
        self._k = k


def gain_history(config: FilterConfig, r_used) -> np.ndarray:
    """Kalman gain vectors of every step for a given measurement-variance sequence.

    Parameters
    ----------
    config : FilterConfig
        Filter (phi, q, process-noise reading, p0_scale).
    r_used : array_like, shape (n,)
        Measurement variance used at each step [rad^2/s^2]: ``config.r`` for
        the OKF, ``FilterResult.R_hat`` of a run for the SWAKF.

    Returns
    -------
    numpy.ndarray, shape (n, p + 1)
        ``K_k``; column 0 equals ``FilterResult.gain``.
    """
    r_used = np.ascontiguousarray(r_used, dtype=float)
    if r_used.ndim != 1 or not np.all(np.isfinite(r_used)) or np.any(r_used <= 0):
        raise ValueError("r_used must be a 1-D array of finite variances > 0")
    history = GainHistory(config, max(1, r_used.size))
    history.extend(r_used)
    return history.gains.copy()


@jit
def _adjoint_kernel(f, gains, start, stop, posterior, window_on, n_window, one_minus_sum_phi, w):  # pragma: no cover
    n = f.shape[0]
    p = n - 1
    xbar = np.zeros(n)
    xbar_prior = np.zeros(n)
    diff = np.zeros(stop + 1)  # difference array of the residual adjoints
    inv_len = 1.0 / (stop - start)
    inv_w = 1.0 / n_window
    ebar_run = 0.0
    for k in range(stop - 1, -1, -1):
        if k >= start:
            xbar[0] += inv_len
        ebar_run += diff[k]
        ebar = ebar_run
        zbar = ebar
        if posterior:
            xbar[0] -= ebar
        kx = 0.0
        for i in range(n):
            kx += gains[k, i] * xbar[i]
        zbar += kx
        for i in range(n):
            xbar_prior[i] = xbar[i]
        xbar_prior[0] -= kx
        if not posterior:
            xbar_prior[0] -= ebar
        if window_on[k]:
            rbar = -kx * inv_w  # r_hat_k = mean(e_{k-N} .. e_{k-1})
            diff[k - 1] += rbar
            if k - n_window - 1 >= 0:
                diff[k - n_window - 1] -= rbar
        if k >= 1:
            for j in range(n):
                acc = 0.0
                for i in range(n):
                    acc += f[i, j] * xbar_prior[i]
                xbar[j] = acc
            w[k] = zbar
        else:
            acc = 0.0
            for i in range(p):
                acc += xbar_prior[i]
            acc += xbar_prior[p] * one_minus_sum_phi
            w[0] = zbar + acc


def filtered_mean_weights(config: FilterConfig, gains, start: int, stop: int) -> np.ndarray:
    """Weights w with ``mean(filtered[start:stop]) == w @ z[:stop]``.

    Parameters
    ----------
    config : FilterConfig
        The filter that produced the output (OKF or SWAKF).
    gains : array_like, shape (n,  p + 1)
        :func:`gain_history` of the run, n >= stop.
    start, stop : int
        Averaging range of the filtered output, ``0 <= start < stop <= n``.

    Returns
    -------
    numpy.ndarray, shape (stop,)
        Sample weights (they sum to 1 up to the settling of ``c``).
    """
    if config.method not in (FilterKind.OKF, FilterKind.SWAKF):
        raise ValueError(f"filtered_mean_weights supports method okf or swakf, got {config.method.value!r}")
    gains = np.ascontiguousarray(gains, dtype=float)
    if not (isinstance(start, (int, np.integer)) and isinstance(stop, (int, np.integer))
            and 0 <= start < stop <= gains.shape[0]):
        raise ValueError(f"need integers 0 <= start < stop <= {gains.shape[0]}, got start={start!r}, stop={stop!r}")
    k = np.arange(stop)
    if config.method is FilterKind.SWAKF:
        window_on = (k >= config.n_start) & (k >= config.n_window)
    else:
        window_on = np.zeros(stop, dtype=bool)
    w = np.empty(stop)
    _adjoint_kernel(transition_matrix(config.phi), gains, int(start), int(stop),
                    config.residual is Residual.POSTERIOR, window_on, int(config.n_window),
                    1.0 - float(np.sum(config.phi)), w)
    return w
