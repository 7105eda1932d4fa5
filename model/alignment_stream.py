"""The gyrocompass of :func:`~fogcompass.model.gyrocompass.align`, updated sample by sample.

:class:`GyrocompassStream` is what the Gyrocompass FMU runs (in Python, and the native
FMU runs the same operations in C, ``fmu/native/src/fc_gyrocompass.c``).  It takes
*blocks*: the mean of ``m`` consecutive sensor samples (an FMU receives the mean of the
samples of one communication step and their number).  A block is processed as ``m``
sample ticks at the sensor rate holding the block mean; with one sample per block
(a communication step no longer than the sample period) every estimator sees the
sensor's samples and the result equals :func:`~fogcompass.model.gyrocompass.align` on them (to rounding; the tests
hold them to 1e-9).

Work and memory
---------------
Every method is O(1) in memory and in time per sample (independent of the record length),
uses every sample and has no duration limit.

* ``raw``: running sums; the variance of the mean in the low-frequency noise, ``w^T C w``
  for uniform weights, by a recursion per Gauss-Markov component and the closed form of
  the rate random walk.
* ``best``: the GLS Kalman filter of :mod:`fogcompass.model.gls` run forward; its
  weights' sums ``a = sum w^2``, ``b = sum w_k w_{k-1}`` and ``sum w`` follow from
  recursions on the filter's transition ``F_k = (I - K_k 1^T) A`` --
  ``M_k = F_k M_{k-1} F_k^T + K_k K_k^T`` (``a = M[0, 0]``),
  ``N_k = F_k N_{k-1} F_k^T + sym(K_k (F_k K_{k-1})^T)`` (``b = N[0, 0]``) -- and the
  low-frequency part of ``w^T C w`` from the filter's own covariance:
  ``c = P[0, 0] - r a - (1 - sum w)^2 p0 + s_b^2 (sum w)^2`` (the design model is the
  prior's Gauss-Markov sum and rate random walk, white noise of variance r, and the
  prior p0 on the constant).  The rank-one form of F makes each recursion O(d^2).
* ``okf`` and ``swakf``: the estimate, the mean of the filtered signal over samples
  ``start .. n-1`` (``start = settle_n`` once ``n > 2 settle_n``, else ``n // 2``), comes
  from running sums.  For given measurement variances (the OKF's constant R, the SWAKF's
  realised ``R_hat``, giving the gains ``K_k``) the filter is a linear time-varying
  system in z: state ``x_hat`` (p + 1 numbers) and, for the SWAKF, the Sage window's
  last ``W = n_window`` residuals, whose mean ``r_hat`` is removed in the update (the
  residuals, posterior or prior, are linear in z as well; step 0 sets ``x_hat_0 = z_0
  [1, .., 1, 1 - sum phi]``).  Its estimate's error variance for a noise input is
  propagated forward with the covariance of an augmented state, as the error covariance
  of a filter with given gains is [1]: the input's own state xi, ``x_hat``, the
  accumulator ``S = sum_{k >= settle_n} x_hat_k[0]``, the window sum ``R`` and, for the
  SWAKF, the window's residuals -- their W x W covariance and their covariance with the
  rest, kept in a ring indexed by ``k mod W`` (nothing shifts).  Each sample applies
  the filter step to the covariance's columns and then to its rows (``V <- L V L^T``
  with the sparse step map L); a residual leaving the window takes its covariances
  with it.  Three inputs give the three terms of sigma: unit white noise gives
  ``Var(S) / (n - start)^2 = a = sum w^2``; ``z_k = v_k + v_{k-1}`` (MA(1) with theta
  = 1, v unit white, ``v_{-1}`` included) gives ``2 a + 2 b``; the low-frequency model
  gives ``c = w^T C_low w`` (each Gauss-Markov component an AR(1) stationary from
  power-on, the rate random walk ``q^2`` at sample 0 and a step of variance ``q^2``
  per sample, the run-to-run bias a constant: the covariances of
  :mod:`fogcompass.model.covariance`).  These are the numbers the adjoint weights w of
  :func:`~fogcompass.model.kalman_weights.filtered_mean_weights` give (to rounding; the
  tests hold them to 1e-9).  The OKF's gains are the same on every axis, so one
  propagation serves the three; the SWAKF's are per axis.  Per sample the OKF costs
  O(s^2) for the s = dim xi + p + 3 numbers of the small state, the SWAKF O(s W); the
  SWAKF keeps ``3 axes x 3 inputs`` W x W matrices (72 MiB for a 10 s window at
  100 Hz), checked against :data:`MEMORY_BUDGET_BYTES` when the stream is created.
  While ``n <= 2 settle_n`` the averaging start moves with n, so sigma comes from the
  adjoint weights over the gains of the first ``2 settle_n + 1`` samples, which are
  kept for that (bounded by ``settling_s``, not by the record).

Blocks of several samples
-------------------------
Only what FMI 2.0's scalar interface carries is available then: the mean.  ``raw``
stays exact (the mean of the held ticks is the mean of the samples).  The filters and
the GLS run at the sensor rate on the held mean, and the sigma is computed from their
per-tick weights as if the ticks were samples: for weights that vary little within a
block (the GLS, the mean of a filter output over minutes) this is the variance of the
effective weights to O(m / n), slightly conservative.  The white level comes from the
block means with the variance of an MA(1) block mean, ``s_e^2 ((1 + theta)^2 m - 2
theta) / m^2``, and the lag-one covariance of neighbouring blocks, ``s_e^2 theta /
(m_b m_{b+1})``; with blocks of one sample these are the sample estimator of
:func:`~fogcompass.model.identify.white_from_moments`.  The motion test's noise level
comes from differences of neighbouring block means, normalised by
``sqrt(1 / m_b + 1 / m_{b-1})``.  Motion within the blocks (a sway slower than a long step, which
the segment means of held blocks cannot see) inflates that level; with a noise prior the test also
calls a gyro level above :data:`~fogcompass.model.gyrocompass.MOTION_NOISE_EXCESS` times the
prior's white level motion, so it works at any communication step (at a 1 s step the 2/1/0.5 deg
sway of the moored_ship chain gives thousands of times the prior's level).

References
----------
.. [1] B. D. O. Anderson, J. B. Moore, "Optimal Filtering", Prentice-Hall (1979),
   sec. 3.3 (error covariance of a filter with given gains).
.. [2] T. Kailath, A. H. Sayed, B. Hassibi, "Linear Estimation", Prentice Hall
   (2000), sec. 9.7 (Kalman filter as recursive GLS with a diffuse prior).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from fogcompass.model import estimators
from fogcompass.model.covariance import NoiseCovariance
from fogcompass.model.estimators import Method, WeightTerms, weight_terms
from fogcompass.model.gls import gls_design
from fogcompass.model.gyrocompass import (
    Alignment,
    Formula,
    GyrocompassConfig,
    MotionPolicy,
    MotionWarning,
    _GYRO_MOTION_FLOOR,
    _ACCEL_MOTION_FLOOR,
    MIN_DECISION_BLOCKS,
    MOTION_NOISE_EXCESS,
    MOTION_SEGMENTS,
    MOTION_THRESHOLD,
    heading_from_means,
    _heading_sigma,
    estimator_design,
    heading_acos,
    level,
)
from fogcompass.model.identify import white_from_moments
from fogcompass.model.kalman import FilterKind, KalmanStream, Residual, process_noise_matrix, transition_matrix
from fogcompass.model.kalman_weights import _gain_step_kernel, filtered_mean_weights

from fogcompass.model._numba import jit

__all__ = ["GyrocompassStream", "MEMORY_BUDGET_BYTES", "check_block", "check_samples", "checked_arrays"]

#: most memory the okf/swakf accumulators may take (bytes); more is refused when the stream is made
MEMORY_BUDGET_BYTES = 2 * 1024**3
#: below this a weight-sum term is flushed to zero (subnormal floats are ~100x slower to compute with; the native
#: build's FC_GC_FLUSH)
FLUSH = 1e-290
#: slots of the motion test's doubling segments (K = n // L lies in 16 .. 31)
_SEG_SLOTS = 2 * MOTION_SEGMENTS



def check_block(gyro_mean, accel_mean, count, received: int) -> tuple:
    """The block inputs of a stream's ``push_block`` as arrays (3,), (3,) and an int, checked.

    Raises
    ------
    ValueError
        A wrong shape, a count that is not an integer >= 1, or a non-finite value (named with the sample
        number ``received`` it would have been).
    """
    z = np.asarray(gyro_mean, dtype=float).reshape(-1)
    f = np.asarray(accel_mean, dtype=float).reshape(-1)
    if z.shape != (3,) or f.shape != (3,):
        raise ValueError(f"gyro_mean and accel_mean must have shape (3,), got {z.shape} and {f.shape}")
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    for name, arr in (("gyro", z), ("accel", f)):
        if not np.all(np.isfinite(arr)):
            j = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise ValueError(f"{name}_{'xyz'[j]} input is {float(arr[j])} at sample {received}; "
                             "all inputs must be finite")
    return z, f, int(count)


def checked_arrays(source: dict, shapes: dict, where: str = "state") -> dict:
    """``{key: float array}`` of ``source[key]`` for every key of ``shapes``, each checked to be an array of
    that shape holding finite values (a state being restored).

    Raises
    ------
    ValueError
        ``<where>['key'] must be an array of shape (..), got ..`` or ``<where>['key'] holds non-finite values``.
    """
    out = {}
    for key, shape in shapes.items():
        arr = source.get(key)
        if not isinstance(arr, np.ndarray) or arr.shape != shape:
            raise ValueError(f"{where}[{key!r}] must be an array of shape {shape}, got "
                             f"{getattr(arr, 'shape', type(arr).__name__)}")
        arr = arr.astype(float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{where}[{key!r}] holds non-finite values")
        out[key] = arr
    return out


def check_samples(gyro, accel, received: int) -> tuple:
    """The sample inputs of a stream's ``push`` as arrays (m, 3), checked (a non-finite value named with its
    sample number counted from ``received``).

    Raises
    ------
    ValueError
        A wrong shape or a non-finite value.
    """
    g = np.atleast_2d(np.asarray(gyro, dtype=float))
    a = np.atleast_2d(np.asarray(accel, dtype=float))
    if g.ndim != 2 or g.shape[1] != 3 or a.shape != g.shape:
        raise ValueError(f"gyro and accel must both have shape (3,) or (m, 3), got {g.shape} and {a.shape}")
    for name, arr in (("gyro", g), ("accel", a)):
        if not np.all(np.isfinite(arr)):
            i, j = np.argwhere(~np.isfinite(arr))[0]
            raise ValueError(f"{name}_{'xyz'[int(j)]} input is {float(arr[i, j])} at sample "
                             f"{received + int(i)}; all inputs must be finite")
    return g, a


@jit
def _block_kernel(z, f, m, best, low_a, gls_a, gls_q, gls_p0, gls_r,
                  ic, gy, sh, acc, mo, seg, part, qf, P, M, N, y, kprev, x, tmp):  # pragma: no cover - compiled
    """Add one block (means z (3,), f (3,) of m samples) to every accumulator; see GyrocompassStream.

    ic: int64 [n, received, blocks, seg_L, seg_K, seg_fill, diffs]
    gy: (8, 3) gyro [ref, A1 = sum m x, A2 = sum m^2 x^2, A3 = sum m^2 x, C1, C2, x_prev, raw sum]
    sh: (3,) [A4 = sum m^2, C3 = sum m_b m_{b+1}, m_prev]
    acc: (4, 3) accelerometer [ref, F1 = sum m y, F2 = sum m y^2, sum]
    mo: (3, 6) motion [previous block means, sum u, sum u^2] (gyro x y z, accel x y z)
    seg: (6, 32) segment sums; part: (6,) the open segment
    qf: (2, Mlow) raw estimator's [u_j, S_j]
    P, M, N: (d, d); y, kprev: (d,); x: (3, d); tmp: (4, d) scratch [ph/K, row sums, g, -]
    """
    fm = float(m)
    blocks = ic[2] + 1
    ic[2] = blocks
    if blocks == 1:
        for ax in range(3):
            gy[0, ax] = z[ax]
            acc[0, ax] = f[ax]
    m2 = fm * fm
    for ax in range(3):
        xv = z[ax] - gy[0, ax]
        gy[1, ax] += fm * xv
        gy[2, ax] += m2 * xv * xv
        gy[3, ax] += m2 * xv
        if blocks > 1:
            mm = sh[2] * fm
            gy[4, ax] += mm * gy[6, ax] * xv
            gy[5, ax] += mm * (gy[6, ax] + xv)
        gy[6, ax] = xv
        gy[7, ax] += fm * z[ax]
        yv = f[ax] - acc[0, ax]
        acc[1, ax] += fm * yv
        acc[2, ax] += fm * yv * yv
        acc[3, ax] += fm * f[ax]
    sh[0] += m2
    if blocks > 1:
        sh[1] += sh[2] * fm
        norm = math.sqrt(1.0 / fm + 1.0 / sh[2])
        for c in range(6):
            v = z[c] if c < 3 else f[c - 3]
            u = (v - mo[0, c]) / norm
            mo[1, c] += u
            mo[2, c] += u * u
        ic[6] += 1
    for c in range(6):
        mo[0, c] = z[c] if c < 3 else f[c - 3]
    sh[2] = fm
    d = gls_a.shape[0]
    nlow = low_a.shape[0]
    for _tick in range(m):
        # motion test: doubling segments
        for c in range(6):
            part[c] += z[c] if c < 3 else f[c - 3]
        ic[5] += 1
        if ic[5] == ic[3]:
            k = ic[4]
            for c in range(6):
                seg[c, k] = part[c]
                part[c] = 0.0
            ic[4] = k + 1
            ic[5] = 0
            if ic[4] == seg.shape[1]:
                half = seg.shape[1] // 2
                for c in range(6):
                    for i in range(half):
                        seg[c, i] = seg[c, 2 * i] + seg[c, 2 * i + 1]
                ic[4] = half
                ic[3] = 2 * ic[3]
        # raw estimator: S_j(n + 1) = S_j(n) + 1 + 2 a_j u_j(n), u_j(n + 1) = a_j u_j(n) + 1
        for j in range(nlow):
            qf[1, j] += 1.0 + 2.0 * low_a[j] * qf[0, j]
            qf[0, j] = low_a[j] * qf[0, j] + 1.0
        if best:
            n = ic[0]
            # gains: the operations of fogcompass.model.gls._gain_kernel
            for i in range(d):
                for jj in range(d):
                    P[i, jj] *= gls_a[i] * gls_a[jj]
                P[i, i] += gls_q[i]
            s = gls_r
            for i in range(d):
                acc_r = 0.0
                for jj in range(d):
                    acc_r += P[i, jj]
                tmp[0, i] = acc_r
                s += acc_r
            inv = 1.0 / s
            for i in range(d):
                for jj in range(i, d):
                    v = P[i, jj] - tmp[0, i] * tmp[0, jj] * inv
                    P[i, jj] = v
                    P[jj, i] = v
            for i in range(d):
                tmp[0, i] = tmp[0, i] * inv  # K
            # the state of each axis: the operations of fogcompass.model.gls._apply_kernel
            for ax in range(3):
                pred = 0.0
                for i in range(d):
                    x[ax, i] *= gls_a[i]
                    pred += x[ax, i]
                innov = z[ax] - pred
                for i in range(d):
                    x[ax, i] += tmp[0, i] * innov
            # sum of weights: y = F y + K
            tot = 0.0
            for i in range(d):
                y[i] *= gls_a[i]
                tot += y[i]
            for i in range(d):
                y[i] += tmp[0, i] * (1.0 - tot)
                if abs(y[i]) < FLUSH:  # the sums of fast Gauss-Markov states decay into subnormals, which
                    y[i] = 0.0          # make every later tick slow (+30 % after a day); far below any effect
            # g = F K_prev (for N), before kprev is replaced
            tot = 0.0
            for i in range(d):
                tmp[2, i] = gls_a[i] * kprev[i]
                tot += tmp[2, i]
            for i in range(d):
                tmp[2, i] -= tmp[0, i] * tot
            # M = F M F^T + K K^T and N = F N F^T + sym(K g^T), F = (I - K 1^T) A
            for mat in range(2):
                X = M if mat == 0 else N
                stot = 0.0
                for i in range(d):
                    rs = 0.0
                    for jj in range(d):
                        X[i, jj] *= gls_a[i] * gls_a[jj]
                        rs += X[i, jj]
                    tmp[1, i] = rs
                    stot += rs
                for i in range(d):
                    ki = tmp[0, i]
                    ci = tmp[1, i]
                    for jj in range(i, d):
                        kj = tmp[0, jj]
                        v = X[i, jj] - ki * tmp[1, jj] - ci * kj + stot * ki * kj
                        if mat == 0:
                            v += ki * kj
                        elif n > 0:
                            v += 0.5 * (ki * tmp[2, jj] + tmp[2, i] * kj)
                        X[i, jj] = v
                        X[jj, i] = v
            for i in range(d):
                kprev[i] = tmp[0, i]
        ic[0] += 1


@jit
def _cov_apply(y, yold, k, kg, phi, oms, posterior, won, ring_on, g, inv_w, nq, hv, ix):  # pragma: no cover
    """One filter step applied to a covariance vector: y (m,) = Cov(small state, u) -> Cov(new small state, u).

    ``yold`` is Cov(e_old, u) (the residual leaving the window); returns Cov(e_new, u), the new residual's
    covariance with u.  Layout of the small state: [xi (qm), x_hat (p + 1), S, R] with x_hat at ``ix``.
    The operations are those of the filter (fogcompass.model.kalman) on a state, with z = h . xi.
    """
    p = phi.shape[0]
    isx = ix + p + 1
    hz = 0.0
    for i in range(nq):
        hz += hv[i] * y[i]
    if k == 0:
        # x_0 = z_0 [1 .. 1, 1 - sum(phi)]: no prediction, zero innovation and residual (reading 5)
        for i in range(p):
            y[ix + i] = hz
        y[ix + p] = hz * oms
        e = 0.0
    else:
        fx = y[ix + p]
        for i in range(p):
            fx += phi[i] * y[ix + i]
        inn = hz - fx
        if won:
            inn -= inv_w * y[isx + 1]
        y[ix + p] += kg[p] * inn
        for i in range(p - 1, 0, -1):
            y[ix + i] = y[ix + i - 1] + kg[i] * inn
        y[ix] = fx + kg[0] * inn
        e = hz - y[ix] if posterior else hz - fx
    y[isx] += g * y[ix]
    if ring_on:
        y[isx + 1] += e - yold
    return e


@jit
def _cov_step(k, kg, phi, oms, posterior, won, ring_on, g, slot, inv_w, nq, al, ga, be, v0, hv,
              V, C, E, T, y, te, ce, co, vec):  # pragma: no cover - compiled
    """Advance the covariance of one noise input by one sample (the module docstring, "Work and memory").

    V (m, m): covariance of the small state [xi, x_hat, S, R]; C (m, W): its covariance with the residual
    ring (column = ring slot); E (W, W): E[s, j] = Cov(e in slot s, e_j) for every e_j newer than the one
    in slot s (written by columns, read by rows).  T (m, m + 1), y, te, ce, co (m + 1,), vec (4, W): scratch.
    """
    m = V.shape[0]
    qm = al.shape[0]
    ix = qm
    p = phi.shape[0]
    isx = ix + p + 1
    ir = isx + 1
    nw = E.shape[0]
    if k == 0:
        for i in range(nq):
            V[i, i] = v0[i]
    else:
        # the noise state: xi_k = A xi_{k-1} + eta_k, A = diag(al) + subdiagonal ga
        for c in range(m):
            for i in range(nq - 1, 0, -1):
                V[i, c] = al[i] * V[i, c] + ga[i] * V[i - 1, c]
            V[0, c] = al[0] * V[0, c]
        for r in range(m):
            for i in range(nq - 1, 0, -1):
                V[r, i] = al[i] * V[r, i] + ga[i] * V[r, i - 1]
            V[r, 0] = al[0] * V[r, 0]
        for i in range(nq):
            V[i, i] += be[i]
    # co: Cov(small, e_old) with xi advanced (the ring's other slots are advanced below)
    for r in range(m):
        co[r] = C[r, slot] if ring_on else 0.0
    if ring_on and k > 0:
        for i in range(nq - 1, 0, -1):
            co[i] = al[i] * co[i] + ga[i] * co[i - 1]
        co[0] = al[0] * co[0]
    # small block: V' = L_aug V_aug L_aug^T, V_aug the covariance of [small, e_old]
    eoo = E[slot, slot] if ring_on else 0.0
    for i in range(m):
        for r in range(m):
            y[r] = V[r, i]
        te[i] = _cov_apply(y, co[i], k, kg, phi, oms, posterior, won, ring_on, g, inv_w, nq, hv, ix)
        for r in range(m):
            T[r, i] = y[r]
    for r in range(m):
        y[r] = co[r]
    _cov_apply(y, eoo, k, kg, phi, oms, posterior, won, ring_on, g, inv_w, nq, hv, ix)
    for r in range(m):
        T[r, m] = y[r]
    for r in range(m):
        for i in range(m):
            y[i] = T[r, i]
        ce[r] = _cov_apply(y, T[r, m], k, kg, phi, oms, posterior, won, ring_on, g, inv_w, nq, hv, ix)
        for i in range(m):
            V[r, i] = y[i]
    for r in range(m):
        for i in range(r + 1, m):
            v = 0.5 * (V[r, i] + V[i, r])
            V[r, i] = v
            V[i, r] = v
    if not ring_on:
        return
    var_e = _cov_apply(te, 0.0, k, kg, phi, oms, posterior, won, ring_on, g, inv_w, nq, hv, ix)
    # the ring: every column through the same map (vectorised over the slots), the leaving residual's
    # covariances from row `slot` of E, the new residual's written into column `slot` (column `slot` itself
    # is overwritten at the end)
    fx = vec[0]
    hz = vec[1]
    inn = vec[2]
    ee = vec[3]
    if k > 0:
        for i in range(nq - 1, 0, -1):
            ai = al[i]
            gi = ga[i]
            for j in range(nw):
                C[i, j] = ai * C[i, j] + gi * C[i - 1, j]
        a0 = al[0]
        for j in range(nw):
            C[0, j] = a0 * C[0, j]
    for j in range(nw):
        fx[j] = C[ix + p, j]
    for i in range(p):
        ph = phi[i]
        for j in range(nw):
            fx[j] += ph * C[ix + i, j]
    for j in range(nw):
        hz[j] = 0.0
    for i in range(nq):
        hi = hv[i]
        for j in range(nw):
            hz[j] += hi * C[i, j]
    if k == 0:
        for i in range(p):
            for j in range(nw):
                C[ix + i, j] = hz[j]
        for j in range(nw):
            C[ix + p, j] = hz[j] * oms
            ee[j] = 0.0
    else:
        for j in range(nw):
            inn[j] = hz[j] - fx[j]
        if won:
            for j in range(nw):
                inn[j] -= inv_w * C[ir, j]
        kp = kg[p]
        for j in range(nw):
            C[ix + p, j] += kp * inn[j]
        for i in range(p - 1, 0, -1):
            ki = kg[i]
            for j in range(nw):
                C[ix + i, j] = C[ix + i - 1, j] + ki * inn[j]
        k0 = kg[0]
        for j in range(nw):
            C[ix, j] = fx[j] + k0 * inn[j]
        if posterior:
            for j in range(nw):
                ee[j] = hz[j] - C[ix, j]
        else:
            for j in range(nw):
                ee[j] = hz[j] - fx[j]
    for j in range(nw):
        C[isx, j] += g * C[ix, j]
    for j in range(nw):
        C[ir, j] += ee[j] - E[slot, j]
    for j in range(nw):
        E[j, slot] = ee[j]
    E[slot, slot] = var_e
    for r in range(m):
        C[r, slot] = ce[r]


@jit
def _blocks_kernel(zs, fs, counts, best, low_a, gls_a, gls_q, gls_p0, gls_r,
                   ic, gy, sh, acc, mo, seg, part, qf, P, M, N, y, kprev, x, tmp):  # pragma: no cover - compiled
    """:func:`_block_kernel` for each row of zs (k, 3), fs (k, 3) with counts (k,): the same operations."""
    for b in range(zs.shape[0]):
        ic[1] += counts[b]
        _block_kernel(zs[b], fs[b], counts[b], best, low_a, gls_a, gls_q, gls_p0, gls_r,
                      ic, gy, sh, acc, mo, seg, part, qf, P, M, N, y, kprev, x, tmp)


@jit
def _forward_kernel(n0, r_used, f, qd, p0, gains, pg, gtmp, gout, phi, oms, posterior, settle_n, n_start, n_window,
                    swakf, ring_from, nq, al, ga, be, v0, hv, V, C, E, T, y, te, ce, co, vec):  # pragma: no cover
    """Gains and forward covariances of m ticks: r_used (H, m) the measurement variance of each history.

    gains (H, cap, p + 1) keeps the gain vectors of the first cap steps (for the early-phase adjoint);
    pg (H, p + 1, p + 1) the gain recursion's covariances; V, C, E (H, NP, ...) see _cov_step.
    """
    nh = r_used.shape[0]
    m = r_used.shape[1]
    npr = V.shape[1]
    cap = gains.shape[1]
    d = f.shape[0]
    inv_w = 1.0 / n_window
    for t in range(m):
        k = n0 + t
        won = swakf and k >= n_start and k >= n_window
        ring_on = swakf and k >= ring_from
        g = 1.0 if k >= settle_n else 0.0
        slot = k % n_window
        for h in range(nh):
            _gain_step_kernel(f, qd, r_used[h, t:t + 1], p0, k, pg[h], gtmp, gout)
            kg = gout[0]
            if k < cap:
                for i in range(d):
                    gains[h, k, i] = kg[i]
            for pi in range(npr):
                _cov_step(k, kg, phi, oms, posterior, won, ring_on, g, slot, inv_w, nq[pi], al[pi], ga[pi],
                          be[pi], v0[pi], hv[pi], V[h, pi], C[h, pi], E[h, pi], T, y, te, ce, co, vec)


class GyrocompassStream:
    """Gyrocompass fed block by block (or sample by sample), in bounded memory, for the FMU.

    :meth:`result` gives what :func:`~fogcompass.model.gyrocompass.align` gives for the
    samples received so far (the module docstring says how blocks of several samples are
    used).  The noise prior of ``config`` designs the filters and the GLS (its ARW and
    theta at ``sample_rate_hz``) and supplies the low-frequency terms of sigma; the
    white level of sigma comes from the data.

    Parameters
    ----------
    config : GyrocompassConfig
        ``white_from_data`` must be False; ``okf`` and ``swakf`` need a noise prior.
    sample_rate_hz : float
        The sensor's sample rate [Hz].

    Raises
    ------
    ValueError
        On a bad argument, or okf/swakf accumulators larger than :data:`MEMORY_BUDGET_BYTES` (the
        SWAKF's grow with the square of its window, ``swakf_window_s * sample_rate_hz`` samples).
    """

    def __init__(self, config: GyrocompassConfig, sample_rate_hz: float):
        if not isinstance(config, GyrocompassConfig):
            raise ValueError(f"config must be a GyrocompassConfig, got {config!r}")
        if not (isinstance(sample_rate_hz, (int, float)) and math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
            raise ValueError(f"sample_rate_hz must be a finite number > 0, got {sample_rate_hz!r}")
        if config.white_from_data:
            raise ValueError("white_from_data=True needs the whole record (the filters are set from its first "
                             "settling_s); GyrocompassStream takes the white level for them from the noise prior")
        method = config.method
        self._info = info = estimators.get(method)
        if info.table:
            raise ValueError(f"method {info.name} needs the table angle: use "
                             "fogcompass.model.rotation.IndexedGyrocompass")
        prior = config.noise
        if info.filtered and prior is None:
            raise ValueError(f"method {method.value} needs a noise prior (config.noise) to set up its filter "
                             "from power-on; use align() on a whole record to identify it from the data")
        self.config = config
        self.sample_rate_hz = fs = float(sample_rate_hz)
        self.settle_n = int(round(config.settling_s * fs))
        design = estimator_design(config, fs) if prior is not None else None
        cov = design.noise if design is not None else None
        self._cov_low = design.noise_low if design is not None else NoiseCovariance(fs, 0.0, 0.0)
        low = self._cov_low
        self._low_a = np.array([math.exp(-1.0 / (fs * t)) for t in low.gm_correlation_times_s])
        self._low_s2 = np.array([s * s for s in low.gm_sigma])
        #: the prior's white level of a block difference [rad/s] (0: no prior), for the motion test's noise excess
        self._white_ref = cov.white_sigma * (1.0 + abs(cov.theta)) if cov is not None else 0.0
        self._best = method is Method.BEST
        self._gls_a, self._gls_q, self._gls_p0, self._gls_r = gls_design(cov, fs) if self._best else (
            np.ones(1), np.zeros(1), np.ones(1), 1.0)
        d = self._gls_a.size
        self._has_low = bool(low.gm_sigma) or low.rrw_step > 0 or low.turn_on_sigma > 0
        self._filter = None
        if info.filtered:
            fcfg = design.filter_config(info.estimator.kind)
            self._fcfg = fcfg
            self._setup_forward(fcfg, method)
            self._filter = KalmanStream(fcfg, channels=3)
            self._prefix = np.zeros((self.settle_n + 1, 3))  # sum of filtered[:k] for k <= settle_n
            self._ftotal = np.zeros(3)
        self._s = {
            "ic": np.array([0, 0, 0, 1, 0, 0, 0], dtype=np.int64),
            "gy": np.zeros((8, 3)), "sh": np.zeros(3), "acc": np.zeros((4, 3)), "mo": np.zeros((3, 6)),
            "seg": np.zeros((6, _SEG_SLOTS)), "part": np.zeros(6), "qf": np.zeros((2, self._low_a.size)),
            "P": np.diag(self._gls_p0).astype(float), "M": np.zeros((d, d)), "N": np.zeros((d, d)),
            "y": np.zeros(d), "kprev": np.zeros(d), "x": np.zeros((3, d)),
        }
        self._tmp = np.zeros((4, d))
        self._cached = None  # (samples, result): no new sample used since, the same result

    def _setup_forward(self, fcfg, method):
        """Allocate the okf/swakf accumulators (the module docstring, "Work and memory"), budget checked."""
        fs = self.sample_rate_hz
        low = self._cov_low
        dim = fcfg.order + 1
        swakf = method is Method.SWAKF
        histories = 3 if swakf else 1
        # noise inputs: unit white; MA(1) with theta = 1 (z_k = v_k + v_{k-1}); the low-frequency terms
        comps = [(a, s2 * (1.0 - a * a), s2) for a, s2 in zip(self._low_a, self._low_s2)]
        if low.rrw_step > 0:
            comps.append((1.0, low.rrw_step**2, low.rrw_step**2))
        if low.turn_on_sigma > 0:
            comps.append((1.0, 0.0, low.turn_on_sigma**2))
        inputs = [[(0.0, 0.0, 1.0, 1.0)], [(0.0, 0.0, 1.0, 1.0), (0.0, 1.0, 0.0, 1.0)]]
        if comps:
            inputs.append([(a, 0.0, b, v) for a, b, v in comps])
        qm = max(len(c) for c in inputs)
        npr = len(inputs)
        self._fw_nq = np.array([len(c) for c in inputs], dtype=np.int64)
        par = np.zeros((5, npr, qm))  # alpha, gamma, beta, v0, h
        for pi, c in enumerate(inputs):
            for i, (al, ga, be, v0) in enumerate(c):
                par[:, pi, i] = (al, ga, be, v0, 1.0)
        self._fw_par = par
        nw = fcfg.n_window if swakf else 0
        m = qm + dim + 2  # small state [xi, x_hat, S, R]
        self._fw_ix = qm
        self._fw_ring_from = max(fcfg.n_start, fcfg.n_window) - fcfg.n_window
        cap = 2 * self.settle_n + 1  # gains for the early phase (n <= 2 settle_n): the adjoint
        ring_bytes = 8.0 * histories * npr * nw * nw
        if ring_bytes > MEMORY_BUDGET_BYTES:
            raise ValueError(f"swakf_window_s = {self.config.swakf_window_s:g} s at sample_rate_hz = {fs:g} Hz is a "
                             f"window of {nw} samples; the swakf sigma needs {ring_bytes / 2**20:.0f} MiB for the "
                             f"window's residual covariances ({histories * npr} x {nw}^2 x 8 bytes), more than the "
                             f"{MEMORY_BUDGET_BYTES / 2**20:.0f} MiB budget; shorten swakf_window_s")
        need = ring_bytes + 8.0 * (histories * npr * m * (m + nw) + histories * cap * dim + 3 * (self.settle_n + 1))
        if need > MEMORY_BUDGET_BYTES:
            raise ValueError(f"settling_s = {self.config.settling_s:g} s at sample_rate_hz = {fs:g} Hz needs "
                             f"{need / 2**20:.0f} MiB for the {method.value} accumulators (the gains of the first "
                             f"2 x settling_s), more than the {MEMORY_BUDGET_BYTES / 2**20:.0f} MiB budget; "
                             "shorten settling_s")
        self._fw_f = transition_matrix(fcfg.phi)
        self._fw_qd = np.diag(process_noise_matrix(fcfg)).copy()
        self._fw_phi = np.array(fcfg.phi, dtype=float)
        self._fw_oms = 1.0 - float(np.sum(fcfg.phi))
        self._fw = {
            "gains": np.zeros((histories, cap, dim)), "pg": np.zeros((histories, dim, dim)),
            "V": np.zeros((histories, npr, m, m)), "C": np.zeros((histories, npr, m, nw)),
            "E": np.zeros((histories, npr, nw, nw)),
        }
        self._fw_scratch = (np.zeros((dim, dim)), np.zeros((1, dim)), np.zeros((m, m + 1)), np.zeros(m + 1),
                            np.zeros(m + 1), np.zeros(m + 1), np.zeros(m + 1), np.zeros((4, nw)))

    # --- input -------------------------------------------------------------------------
    @property
    def samples(self) -> int:
        """Samples used (sample ticks of the blocks so far; every estimator uses every sample)."""
        return int(self._s["ic"][0])

    @property
    def received(self) -> int:
        """Samples received."""
        return int(self._s["ic"][1])

    def push_block(self, gyro_mean, accel_mean, count: int) -> None:
        """Add the mean of ``count`` consecutive samples.

        Parameters
        ----------
        gyro_mean : array_like, shape (3,)
            Mean angular rate of the block, body FRD [rad/s].
        accel_mean : array_like, shape (3,)
            Mean specific force [m/s^2].
        count : int
            Samples in the block, ``>= 1``.

        Raises
        ------
        ValueError
            On a non-finite value or a bad count (nothing is added then).
        """
        z, f, m = check_block(gyro_mean, accel_mean, count, self.received)
        ic = self._s["ic"]
        ic[1] += m
        if self._filter is not None:
            self._filter_block(z, m)
        s = self._s
        _block_kernel(np.ascontiguousarray(z), np.ascontiguousarray(f), m, self._best, self._low_a, self._gls_a,
                      self._gls_q, self._gls_p0, self._gls_r, s["ic"], s["gy"], s["sh"], s["acc"], s["mo"], s["seg"],
                      s["part"], s["qf"], s["P"], s["M"], s["N"], s["y"], s["kprev"], s["x"], self._tmp)

    def push_blocks(self, gyro_means, accel_means, counts) -> None:
        """:meth:`push_block` for each row: means (k, 3) [rad/s], [m/s^2] of counts (k,) samples each -- the same
        numbers, with the loop compiled (a Monte Carlo of many short steps).

        Raises
        ------
        ValueError
            On a wrong shape, a count below 1 or a non-finite value (nothing of the call is added then).
        """
        z = np.ascontiguousarray(np.asarray(gyro_means, dtype=float))
        f = np.ascontiguousarray(np.asarray(accel_means, dtype=float))
        m = np.asarray(counts)
        if z.ndim != 2 or z.shape[1] != 3 or f.shape != z.shape or m.shape != (z.shape[0],):
            raise ValueError(f"gyro_means and accel_means must have shape (k, 3) and counts (k,), got {z.shape}, "
                             f"{f.shape} and {m.shape}")
        if m.size and (m.dtype.kind not in "iu" or int(m.min()) < 1):
            raise ValueError("counts must be integers >= 1")
        check_samples(z, f, self.received)
        if self._filter is not None:  # the filters run per block in Python
            for i in range(z.shape[0]):
                self.push_block(z[i], f[i], int(m[i]))
            return
        s = self._s
        _blocks_kernel(z, f, m.astype(np.int64), self._best, self._low_a, self._gls_a, self._gls_q, self._gls_p0,
                       self._gls_r, s["ic"], s["gy"], s["sh"], s["acc"], s["mo"], s["seg"], s["part"], s["qf"],
                       s["P"], s["M"], s["N"], s["y"], s["kprev"], s["x"], self._tmp)

    def push(self, gyro, accel) -> None:
        """Add samples one by one; shape (3,) or (m, 3) each [rad/s], [m/s^2].

        Raises
        ------
        ValueError
            On a non-finite value (nothing of the call is added then) or a wrong shape.
        """
        g, a = check_samples(gyro, accel, self.received)
        for i in range(g.shape[0]):
            self.push_block(g[i], a[i], 1)

    def _filter_block(self, z, m):
        n0 = int(self._s["ic"][0])
        res = self._filter.process(np.tile(z, (m, 1)))
        settle = self.settle_n
        for t in range(m):
            k = n0 + t
            if k <= settle:
                self._prefix[k] = self._ftotal
            self._ftotal = self._ftotal + res.filtered[t]
        fcfg = self._fcfg
        if fcfg.method is FilterKind.OKF:
            r_used = np.full((1, m), fcfg.r)
        else:
            r_used = np.ascontiguousarray(res.R_hat.T)
        fw = self._fw
        gtmp, gout, T, y, te, ce, co, vec = self._fw_scratch
        par = self._fw_par
        _forward_kernel(n0, r_used, self._fw_f, self._fw_qd, fcfg.p0_scale * fcfg.r, fw["gains"], fw["pg"], gtmp,
                        gout, self._fw_phi, self._fw_oms, fcfg.residual is Residual.POSTERIOR, settle,
                        fcfg.n_start, fcfg.n_window, fcfg.method is FilterKind.SWAKF, self._fw_ring_from,
                        self._fw_nq, par[0], par[1], par[2], par[3], par[4], fw["V"], fw["C"], fw["E"], T, y, te, ce,
                        co, vec)

    # --- output ------------------------------------------------------------------------
    def _white(self, ax):
        s = self._s
        n = int(s["ic"][0])
        blocks = int(s["ic"][2])
        gy, sh = s["gy"], s["sh"]
        mean = gy[1, ax] / n
        s2 = gy[2, ax] - 2.0 * mean * gy[3, ax] + mean * mean * sh[0]
        s11 = gy[4, ax] - mean * gy[5, ax] + mean * mean * sh[1]
        return white_from_moments(s2, s11, n, blocks)

    def _rate(self, ax, n):
        """Estimate, and the :class:`~fogcompass.model.estimators.WeightTerms` (a, b, c) of its variance."""
        s = self._s
        method = self.config.method
        low = self._cov_low
        if method is Method.RAW:
            rate = s["gy"][7, ax] / n
            c = 0.0
            if self._has_low:
                c = float(np.dot(self._low_s2, s["qf"][1])) / (n * n)
                c += low.rrw_step**2 * (n + 1.0) * (2.0 * n + 1.0) / (6.0 * n)
                c += low.turn_on_sigma**2
            return rate, WeightTerms(1.0 / n, (n - 1) / n**2, c)
        if method is Method.BEST:
            rate = s["x"][ax, 0]
            a = s["M"][0, 0]
            b = s["N"][0, 0]
            c = 0.0
            if self._has_low:
                w_sum = s["y"][0]
                c = s["P"][0, 0] - self._gls_r * a - (1.0 - w_sum) ** 2 * self._gls_p0[0]
                c += low.turn_on_sigma**2 * w_sum * w_sum
            return rate, WeightTerms(a, b, c)
        start = estimators.filtered_start(n, self.settle_n)
        before = self._prefix[start, ax] if start > 0 else 0.0
        rate = (self._ftotal[ax] - before) / (n - start)
        h = 0 if method is Method.OKF else ax
        if n <= 2 * self.settle_n:  # the averaging start moves with n: exact weights by the adjoint
            gains = self._fw["gains"][h, :n]
            return rate, weight_terms(filtered_mean_weights(self._fcfg, gains, start, n), low)
        # the forward accumulators: Var(S) of S = sum_{k >= settle_n} x_hat_k[0] for each noise input
        isx = self._fw_ix + self._fcfg.order + 1
        var = self._fw["V"][h, :, isx, isx]
        length = float(n - start)
        length2 = length * length
        a = var[0] / length2
        b = (0.5 * var[1] - var[0]) / length2
        c = var[2] / length2 if var.shape[0] > 2 else 0.0
        return rate, WeightTerms(a, b, c)

    def _static(self, n):
        """The motion test of :func:`~fogcompass.model.gyrocompass.detect_motion` on the accumulators:
        (static, decided, gyro ratio, accel ratio, noise excess); undecided (not static) before
        :data:`~fogcompass.model.gyrocompass.MIN_DECISION_BLOCKS` samples and block means."""
        s = self._s
        seg_l = int(s["ic"][3])
        diffs = int(s["ic"][6])
        if n < 2 * MOTION_SEGMENTS or diffs + 1 < MIN_DECISION_BLOCKS:
            return False, False, 0.0, 0.0, 0.0  # too short to decide: no noise level from block differences yet
        if self._white_ref <= 0.0 and diffs + 1 < n:
            # blocks of several samples and no prior white level to hold their differences against: motion within
            # the blocks (a sway slower than the step) would pass unseen, so the test cannot decide
            return False, False, 0.0, 0.0, 0.0
        k = int(s["ic"][4])
        low = self._cov_low
        allowance = 0.0
        if low.gm_sigma or low.rrw_step:
            allowance = math.sqrt(sum(x * x for x in low.gm_sigma) + low.rrw_step**2 * n)
        ratios = [0.0, 0.0]
        excess = 0.0
        for c in range(6):
            means = s["seg"][c, :k] / seg_l
            scatter = float(np.std(means))
            mu = s["mo"][1, c] / diffs
            noise2 = max(s["mo"][2, c] / diffs - mu * mu, 0.0)
            gyro = c < 3
            floor = _GYRO_MOTION_FLOOR if gyro else _ACCEL_MOTION_FLOOR
            predicted = math.sqrt(noise2 / seg_l + (allowance**2 if gyro else 0.0) + floor**2)
            ratios[0 if gyro else 1] = max(ratios[0 if gyro else 1], scatter / predicted)
            if gyro and self._white_ref > 0.0:  # motion within the blocks inflates their differences
                excess = max(excess, math.sqrt(noise2) / self._white_ref)
        static = max(ratios) <= MOTION_THRESHOLD and excess <= MOTION_NOISE_EXCESS
        return static, True, ratios[0], ratios[1], excess

    def result(self) -> Alignment | None:
        """Alignment from the samples so far (None before 4 samples).

        Without a new sample since the last call the last result is returned again (it would be
        computed the same).
        """
        s = self._s
        n = int(s["ic"][0])
        if n < 4:
            return None
        if self._cached is not None and self._cached[0] == n:
            return self._cached[1]
        res = self._compute(n)
        self._cached = (n, res)
        return res

    def _compute(self, n):
        s = self._s
        cfg = self.config
        blocks = int(s["ic"][2])
        acc = s["acc"]
        f_mean = acc[3] / n
        f_var = np.maximum(acc[2] - acc[1] * acc[1] / n, 0.0) / blocks / n + cfg.accel_bias_sigma**2
        rate = np.empty(3)
        rate_var = np.empty(3)
        for ax in range(3):
            s_e, th = self._white(ax)
            rate[ax], terms = self._rate(ax, n)
            rate_var[ax] = terms.variance(s_e, th)
        roll, pitch = level(f_mean)
        heading = heading_from_means(cfg.formula, rate, f_mean, cfg.latitude)
        sigma = _heading_sigma(cfg.formula, rate, f_mean, cfg.latitude, rate_var, f_var)
        if blocks < MIN_DECISION_BLOCKS:  # too few block means to estimate the white level: no sigma
            sigma = math.inf
        static, decided, g_ratio, a_ratio, excess = self._static(n)
        notes = ()
        if not decided:
            notes = ((f"too few samples and block means for the motion test ({n} and {blocks}, "
                      f"{MIN_DECISION_BLOCKS} each needed): undecided, not aligned",)
                     if n < MIN_DECISION_BLOCKS or blocks < MIN_DECISION_BLOCKS else
                     ("no noise prior: motion within steps of more than one sample cannot be tested (set a noise "
                      "prior, or step at the sample rate): undecided, not aligned",))
        elif not static:
            sigma = math.inf  # the method's model does not hold: no estimate
            msg = (f"the IMU is not static: segment-mean scatter {g_ratio:.1f}x (gyro) and {a_ratio:.1f}x (accel) "
                   f"the noise prediction, threshold {MOTION_THRESHOLD:g}x; gyro noise from block differences "
                   f"{excess:.1f}x the prior's white level, threshold {MOTION_NOISE_EXCESS:g}x")
            if cfg.on_motion is MotionPolicy.ERROR:
                raise ValueError(msg)
            if cfg.on_motion is MotionPolicy.WARN:
                warnings.warn(msg, MotionWarning, stacklevel=2)
            notes = (msg,)
        settled = n > 2 * self.settle_n if self._info.filtered else True
        aligned = bool(sigma <= cfg.requirement and settled and static and math.isfinite(heading))
        acos = None
        if cfg.formula is Formula.ACOS:
            acos = heading_acos(rate, float(roll), float(pitch), cfg.latitude)
        return Alignment(float(heading), float(sigma), float(roll), float(pitch), aligned, cfg.method.value,
                         cfg.formula.value, n / self.sample_rate_hz, rate, np.sqrt(rate_var), static,
                         cfg.requirement, acos, notes, decided)

    # --- state -------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything needed to continue exactly: plain numbers and arrays (copies), no objects."""
        state = {k: v.copy() for k, v in self._s.items()}
        if self._filter is not None:
            fs = self._filter.get_state()
            state["filter"] = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in fs.items()
                               if k not in ("config", "channels")}
            state["forward"] = {k: v.copy() for k, v in self._fw.items()}
            state["prefix"] = self._prefix.copy()
            state["ftotal"] = self._ftotal.copy()
        return state

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` of a stream with the same configuration.

        Everything is checked (keys, shapes, finiteness, counters) before anything changes; a state that does
        not fit raises ValueError and leaves the stream as it was.
        """
        if not isinstance(state, dict):
            raise ValueError("state must be a dict from get_state()")
        arrays = {}
        for k, v in self._s.items():
            if k not in state or not isinstance(state[k], np.ndarray):
                raise ValueError(f"state lacks the array {k!r}")
            arr = np.asarray(state[k]).astype(v.dtype)
            if arr.shape != v.shape:
                raise ValueError(f"state[{k!r}] has shape {arr.shape}, this stream {v.shape}")
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise ValueError(f"state[{k!r}] holds non-finite values")
            arrays[k] = arr
        ic = arrays["ic"]
        if ic[0] < 0 or ic[1] < ic[0] or ic[2] < 0:
            raise ValueError(f"state counters {ic.tolist()} are impossible")
        if self._filter is not None:
            for key in ("filter", "forward", "prefix", "ftotal"):
                if key not in state:
                    raise ValueError(f"state lacks {key!r}")
            probe = KalmanStream(self._filter.config, channels=3)
            fstate = dict(state["filter"]) if isinstance(state["filter"], dict) else None
            if fstate is None:
                raise ValueError("state['filter'] is not a dict")
            fstate.update(config=self._filter.config, channels=3)
            probe.set_state(fstate)  # checks the filter state
            if probe.step != ic[0]:
                raise ValueError(f"state['filter'] has step {probe.step}, the stream {int(ic[0])} samples")
            forward = state["forward"]
            if not isinstance(forward, dict) or set(forward) != set(self._fw):
                raise ValueError(f"state['forward'] must be a dict with the arrays {sorted(self._fw)}")
            fw = checked_arrays(forward, {k: v.shape for k, v in self._fw.items()}, "state['forward']")
            prefix = np.asarray(state["prefix"], dtype=float)
            ftotal = np.asarray(state["ftotal"], dtype=float)
            if prefix.shape != self._prefix.shape or ftotal.shape != (3,):
                raise ValueError("state['prefix'] or state['ftotal'] has the wrong shape")
        # everything fits: change the stream
        self._cached = None
        for k, v in self._s.items():
            v[...] = arrays[k]
        if self._filter is not None:
            self._filter = probe
            for k, v in self._fw.items():
                v[...] = fw[k]
            self._prefix[...] = prefix
            self._ftotal = ftotal.copy()
