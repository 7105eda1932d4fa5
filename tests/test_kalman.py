"""Tests for fogcompass.model.kalman (OKF, SWAKF, Sage-Husa; the paper's eqs. 4-8).

Tiers: closed-form cases (the phi = 0 filter as a recursive mean, a textbook
numpy Kalman filter with a naive eq. 8 window, a hand-computed window),
reference data (filterpy's KalmanFilter with the same matrices), front-end
equivalence (batch == streaming == per-channel == plain-Python kernel, bit for
bit) and seeded statistical checks with stated tolerances.
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from fogcompass.model import kalman
from fogcompass.model.identify import ar_inf_coefficients
from fogcompass.model.kalman import (
    FilterConfig,
    FilterKind,
    FilterResult,
    KalmanStream,
    ProcessNoise,
    QScaling,
    Residual,
    default_measurement_variance,
    kalman_filter,
    process_noise_matrix,
    process_noise_variance,
    transition_matrix,
)
from fogcompass.model.units import DEG_PER_H, DEG_PER_SQRT_H

PHI5 = tuple(ar_inf_coefficients(0.0576, 5).phi)  # Table 2
FIELDS = FilterResult._fields


# ---------------------------------------------------------------------------
# reference implementations (written independently of the module)
# ---------------------------------------------------------------------------


def textbook_filter(z, cfg):
    """Direct numpy Kalman filter with an explicit eq. 8 window (or Sage-Husa).

    Follows the textbook equations literally: P = F P F^T + Q;
    K = P H^T / (H P H^T + R); x = x + K (z - H x - r); P = (I - K H) P.
    Returns a dict of 1-D arrays named like FilterResult.
    """
    z = np.asarray(z, dtype=float)
    p = len(cfg.phi)
    n = p + 1
    F = np.zeros((n, n))
    F[0, :p] = cfg.phi
    F[0, p] = 1.0
    for i in range(1, p):
        F[i, i - 1] = 1.0
    F[p, p] = 1.0
    if cfg.process_noise is ProcessNoise.PAPER:
        Q = np.diag([cfg.q] * p + [0.0])
    else:
        Q = np.diag([cfg.q] + [0.0] * p)
    H = np.zeros((1, n))
    H[0, 0] = 1.0
    floor = cfg.r * 1e-6 if cfg.r_floor is None else cfg.r_floor
    residuals = []
    out = {name: np.zeros(z.size) for name in FIELDS}
    r_sh, R_sh, j_sh = 0.0, cfg.r, 0
    for k, zk in enumerate(z):
        if k == 0:
            x = np.array([zk] * p + [zk * (1.0 - sum(cfg.phi))]).reshape(n, 1)
            P = cfg.p0_scale * cfg.r * np.eye(n)
        else:
            x = F @ x
            P = F @ P @ F.T + Q
        x_prior0 = float(x[0, 0])
        if cfg.method is FilterKind.SWAKF and k >= cfg.n_start and k >= cfg.n_window:
            N = cfg.n_window
            window = [residuals[k - j] for j in range(1, N + 1)]  # e_{k-1} .. e_{k-N}
            r_hat = 0.0
            for e in window:
                r_hat += e
            r_hat /= N
            R_hat = 0.0
            for e in window:
                R_hat += (e - r_hat) * (e - r_hat)
            R_hat /= N
            R_hat = max(R_hat, floor)
        elif cfg.method is FilterKind.SAGE_HUSA and k >= cfg.n_start:
            b = cfg.forgetting
            d = (1.0 - b) / (1.0 - b ** (j_sh + 1))
            j_sh += 1
            r_hat = r_sh
            eps = zk - x_prior0 - r_sh
            R_hat = max((1.0 - d) * R_sh + d * (eps * eps - float((H @ P @ H.T)[0, 0])), floor)
            r_sh = (1.0 - d) * r_sh + d * (zk - x_prior0)
            R_sh = R_hat
        else:
            r_hat, R_hat = 0.0, cfg.r
        S = float((H @ P @ H.T)[0, 0]) + R_hat
        K = P @ H.T / S
        x = x + K * (zk - float((H @ x)[0, 0]) - r_hat)
        P = (np.eye(n) - K @ H) @ P
        if cfg.residual is Residual.POSTERIOR:
            residuals.append(zk - float(x[0, 0]))
        else:
            residuals.append(zk - x_prior0)
        out["filtered"][k] = x[0, 0]
        out["r_hat"][k] = r_hat
        out["R_hat"][k] = R_hat
        out["gain"][k] = K[0, 0]
        out["c_hat"][k] = x[p, 0]
    return out


def ma1_noise(n, seed, arw=0.01 * DEG_PER_SQRT_H, fs=100.0, theta=0.0576, mean=0.0):
    """Seeded ``mean + sigma_e (e_k + theta e_{k-1})`` with Allan ARW ``arw`` (noise.py's model)."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal(n + 1)
    sigma_e = arw * math.sqrt(fs) / (1.0 + theta)
    return mean + sigma_e * (e[1:] + theta * e[:-1])


def unit_config(**kw):
    base = dict(phi=PHI5, r=1.0, q=0.05, method="swakf", n_start=20, n_window=8)
    base.update(kw)
    return FilterConfig(**base)


def assert_close(actual, expected, rtol=1e-12):
    """Relative agreement, with an absolute floor of rtol times the array's scale."""
    actual = np.asarray(actual)
    expected = np.asarray(expected)
    scale = max(np.max(np.abs(expected)), 1e-300)
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)


def results_equal(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a, b))


# ---------------------------------------------------------------------------
# closed-form cases
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("process_noise", ["paper", "gqg"])
def test_phi_zero_okf_is_a_recursive_mean(process_noise):
    """phi = 0: c is a random constant seen through z = c + eps + v, so
    ``c_hat_k = (lam z_0 + sum_{j=1..k} z_j) / (lam + k)`` with
    ``lam = (q + R) / P0`` (z_0 only measures y_0, which is independent of c at
    k = 0), and ``y_hat_k = c_hat_{k-1} + (Pc_{k-1} + q) / (Pc_{k-1} + q + R) (z_k - c_hat_{k-1})``
    with ``Pc_k = 1 / (1/P0 + k/(q + R))``.  Q's lagged entries cannot matter
    when phi = 0, so both process_noise readings agree."""
    rng = np.random.default_rng(1)
    z = 0.7 + rng.standard_normal(300)
    q, r, p0 = 0.2, 1.5, 2.0
    cfg = FilterConfig(phi=(0.0,) * 5, r=r, q=q, method="okf", p0_scale=p0 / r,
                       process_noise=process_noise)
    res = kalman_filter(z, cfg)
    k = np.arange(z.size)
    lam = (q + r) / p0
    csum = np.cumsum(z) - z[0]  # sum_{j=1..k} z_j
    c_hat = (lam * z[0] + csum) / (lam + k)
    pc = 1.0 / (1.0 / p0 + k / (q + r))
    gain = (pc[:-1] + q) / (pc[:-1] + q + r)
    y_hat = c_hat[:-1] + gain * (z[1:] - c_hat[:-1])
    assert_close(res.c_hat, c_hat)
    assert_close(res.filtered[1:], y_hat)
    assert_close(res.gain[1:], gain)
    assert res.filtered[0] == z[0]
    assert res.gain[0] == pytest.approx(p0 / (p0 + r), rel=1e-15)


@pytest.mark.parametrize("method", ["okf", "swakf", "sage-husa"])
@pytest.mark.parametrize("residual", ["posterior", "prior"])
@pytest.mark.parametrize("process_noise", ["paper", "gqg"])
@pytest.mark.parametrize("phi", [(0.0,) * 5, PHI5, (0.4, -0.2, 0.1)])
def test_matches_textbook_filter(method, residual, process_noise, phi):
    """The structured kernel equals the literal textbook KF (and the naive
    eq. 8 window / Sage-Husa recursion) to 1e-12 relative, for phi = 0 (the
    closed-form case), Table 2's phi and a general AR(3)."""
    rng = np.random.default_rng(7)
    z = 0.3 + np.cumsum(0.05 * rng.standard_normal(400)) + rng.standard_normal(400)
    cfg = unit_config(phi=phi, method=method, residual=residual, process_noise=process_noise,
                      forgetting=0.95)
    res = kalman_filter(z, cfg)
    ref = textbook_filter(z, cfg)
    for name in FIELDS:
        assert_close(getattr(res, name), ref[name])
    if method != "okf":
        assert np.count_nonzero(res.r_hat) >= 370  # the adaptation is really exercised


def test_okf_matches_filterpy():
    """OKF == filterpy.kalman.KalmanFilter (Joseph-form update) with the same
    F, H, Q, R, x0, P0, to 1e-10 relative (reference implementation: filterpy 1.4.5)."""
    z = ma1_noise(3000, seed=3, mean=10.0 * DEG_PER_H)
    cfg = FilterConfig.from_noise(0.01 * DEG_PER_SQRT_H, 100.0, 0.0576, "okf")
    res = kalman_filter(z, cfg)
    kf = KalmanFilter(dim_x=6, dim_z=1)
    kf.F = transition_matrix(cfg.phi)
    kf.H = np.array([[1.0, 0, 0, 0, 0, 0]])
    kf.Q = process_noise_matrix(cfg)
    kf.R = np.array([[cfg.r]])
    kf.x = np.array([[z[0]] * 5 + [z[0] * (1.0 - sum(cfg.phi))]]).T
    kf.P = cfg.p0_scale * cfg.r * np.eye(6)
    ref = np.empty(z.size)
    ref_c = np.empty(z.size)
    ref_k = np.empty(z.size)
    for k, zk in enumerate(z):
        if k:
            kf.predict()
        kf.update(zk)
        ref[k] = kf.x[0, 0]
        ref_c[k] = kf.x[5, 0]
        ref_k[k] = kf.K[0, 0]
    assert_close(res.filtered, ref, rtol=1e-10)
    assert_close(res.c_hat, ref_c, rtol=1e-10)
    assert_close(res.gain, ref_k, rtol=1e-10)


def test_window_arithmetic_by_hand():
    """n_window = 3, n_start = 4, K ~ 1e-20 (P0 tiny, q = 0, phi = 0): x_hat stays
    at z_0 = 0, so the residuals are e_k = z_k = 0, 1, 2, 4, 8, 16.  Eq. 8 at
    step k uses e_{k-3..k-1}:
    k = 3 window full but k < n_start -> r_hat = 0, R = R0;
    k = 4: e = 1, 2, 4 -> r_hat = 7/3, R_hat = (16 + 1 + 25)/27 = 14/9;
    k = 5: e = 2, 4, 8 -> r_hat = 14/3, R_hat = (64 + 4 + 100)/27 = 56/9."""
    z = np.array([0.0, 1.0, 2.0, 4.0, 8.0, 16.0])
    cfg = FilterConfig(phi=(0.0,) * 5, r=1.0, q=0.0, method="swakf", n_start=4,
                       n_window=3, p0_scale=1e-20)
    res = kalman_filter(z, cfg)
    np.testing.assert_array_equal(res.r_hat[:4], 0.0)
    np.testing.assert_array_equal(res.R_hat[:4], 1.0)
    assert res.r_hat[4] == pytest.approx(7.0 / 3.0, rel=1e-14)
    assert res.R_hat[4] == pytest.approx(14.0 / 9.0, rel=1e-14)
    assert res.r_hat[5] == pytest.approx(14.0 / 3.0, rel=1e-14)
    assert res.R_hat[5] == pytest.approx(56.0 / 9.0, rel=1e-14)
    # the window never includes step k itself: changing z_5 leaves step 5's estimates
    z2 = z.copy()
    z2[5] = -100.0
    res2 = kalman_filter(z2, cfg)
    assert res2.r_hat[5] == res.r_hat[5] and res2.R_hat[5] == res.R_hat[5]


def test_r_hat_floor():
    """A constant input gives zero residuals; R_hat is then the floor (1e-6 R by default)."""
    z = np.full(60, 2.5)
    res = kalman_filter(z, unit_config(r=4.0))
    assert np.all(res.R_hat[20:] == 4e-6)
    res = kalman_filter(z, unit_config(r=4.0, r_floor=0.5))
    assert np.all(res.R_hat[20:] == 0.5)
    assert unit_config(r=4.0).measurement_floor == 4e-6


def test_noise_helpers():
    """default_measurement_variance = N^2 fs (1 + th^2)/(1 + th)^2, the variance of
    noise.py's sigma_e (e_k + th e_{k-1}), sigma_e = N sqrt(fs)/(1 + th); Q from ARW."""
    arw, fs, th = 0.02 * DEG_PER_SQRT_H, 200.0, 0.0576
    assert default_measurement_variance(arw, fs, 0.0) == pytest.approx(arw**2 * fs, rel=1e-15)
    sigma_e = arw * math.sqrt(fs) / (1.0 + th)
    assert default_measurement_variance(arw, fs, th) == pytest.approx(
        sigma_e**2 * (1.0 + th**2), rel=1e-14)
    # seeded check against a long generated record: 4 standard errors of a variance
    n = 400_000
    z = ma1_noise(n, seed=5, arw=arw, fs=fs, theta=th)
    var = default_measurement_variance(arw, fs, th)
    assert abs(z.var() / var - 1.0) < 4.0 * math.sqrt(2.0 / n) * 1.2
    assert process_noise_variance(arw, fs) == pytest.approx(arw**2, rel=1e-15)
    assert process_noise_variance(arw, fs, "per_sample") == pytest.approx(arw**2 * fs, rel=1e-15)
    assert process_noise_variance(arw, fs, QScaling.PER_SAMPLE) == process_noise_variance(
        arw, fs, "per_sample")


def test_from_noise_builds_the_paper_config():
    arw, fs, th = 0.01 * DEG_PER_SQRT_H, 100.0, 0.0576
    cfg = FilterConfig.from_noise(arw, fs, th)
    assert cfg.method is FilterKind.SWAKF
    assert cfg.phi == PHI5
    assert cfg.r == default_measurement_variance(arw, fs, th)
    assert cfg.q == pytest.approx(arw**2, rel=1e-15)
    assert (cfg.n_start, cfg.n_window) == (12000, 1000)
    assert cfg.residual is Residual.POSTERIOR and cfg.process_noise is ProcessNoise.PAPER
    per = FilterConfig.from_noise(arw, fs, th, "okf", q_scaling="per_sample", start_s=60,
                                  window_s=2.5, order=3, residual="prior", process_noise="gqg")
    assert per.method is FilterKind.OKF and per.order == 3
    assert per.q == pytest.approx(arw**2 * fs, rel=1e-15)
    assert (per.n_start, per.n_window) == (6000, 250)
    assert per.residual is Residual.PRIOR and per.process_noise is ProcessNoise.GQG
    assert FilterConfig.from_noise(arw, fs, th, q=3.0, r=4.0).q == 3.0
    # allan_1s: Q/R = 1/(fs * 1 s) for white noise (theta = 0)
    white = FilterConfig.from_noise(arw, fs, 0.0)
    assert white.q / white.r == pytest.approx(1.0 / fs, rel=1e-14)


def test_matrices():
    f = transition_matrix(PHI5)
    assert f.shape == (6, 6)
    np.testing.assert_array_equal(f[0], list(PHI5) + [1.0])
    np.testing.assert_array_equal(f[1:5, :5], np.eye(4, 5))
    np.testing.assert_array_equal(f[5], [0, 0, 0, 0, 0, 1.0])
    cfg = unit_config(q=2.0)
    np.testing.assert_array_equal(process_noise_matrix(cfg), np.diag([2.0] * 5 + [0.0]))
    cfg = unit_config(q=2.0, process_noise="gqg")
    np.testing.assert_array_equal(process_noise_matrix(cfg), np.diag([2.0] + [0.0] * 5))


# ---------------------------------------------------------------------------
# front ends: batch == streaming == per channel == plain-Python kernel
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["okf", "swakf", "sage-husa"])
def test_batch_equals_streaming_random_splits(method):
    rng = np.random.default_rng(11)
    z = 0.2 + rng.standard_normal((700, 3))
    cfg = unit_config(method=method, n_start=50, n_window=16)
    batch = kalman_filter(z, cfg)
    for trial in range(3):
        stream = KalmanStream(cfg, channels=3)
        parts = []
        i = 0
        while i < z.shape[0]:
            m = int(rng.choice([0, 1, 1, 2, 5, 16, 17, 100]))
            if m == 1 and rng.random() < 0.5:
                parts.append(stream.process(z[i]))  # one sample, shape (channels,)
                parts[-1] = FilterResult(*(f[None, :] for f in parts[-1]))
            else:
                parts.append(stream.process(z[i:i + m]))
            i += m
        joined = FilterResult(*(np.concatenate([getattr(p, f) for p in parts]) for f in FIELDS))
        assert results_equal(joined, batch)
        assert stream.step == z.shape[0]


def test_get_state_set_state_repeats_bit_for_bit():
    rng = np.random.default_rng(12)
    z = rng.standard_normal((500, 2))
    cfg = unit_config(method="sage-husa", n_start=30)
    stream = KalmanStream(cfg, channels=2)
    stream.process(z[:237])
    state = stream.get_state()
    first = stream.process(z[237:])
    stream.set_state(state)
    again = stream.process(z[237:])
    assert results_equal(first, again)
    other = KalmanStream(cfg, channels=2)
    other.set_state(state)
    assert results_equal(other.process(z[237:]), first)
    # the state is a deep copy: changing it does not touch the stream
    state2 = stream.get_state()
    state2["x"][:] = 1e9
    state2["window"][:] = 1e9
    assert np.all(stream.get_state()["x"] < 1e9)
    assert set(state) >= {"x", "P", "window", "window_sums", "step", "sage_husa"}


def test_multichannel_equals_each_channel_alone():
    rng = np.random.default_rng(13)
    z = rng.standard_normal((400, 4)) + np.arange(4)
    cfg = unit_config(n_start=40, n_window=12)
    multi = kalman_filter(z, cfg)
    for ch in range(4):
        single = kalman_filter(z[:, ch], cfg)
        assert results_equal(single, FilterResult(*(f[:, ch] for f in multi)))


def test_shapes_of_outputs():
    cfg = unit_config(method="okf")
    res = kalman_filter(np.ones(7), cfg)
    assert all(f.shape == (7,) for f in res)
    stream = KalmanStream(cfg)
    one = stream.process(1.0)
    assert all(f.shape == () for f in one)
    assert all(f.shape == (1,) for f in stream.process(np.array([1.0])))
    empty = stream.process(np.zeros((0, 1)))
    assert all(f.shape == (0, 1) for f in empty) and stream.step == 2
    assert kalman_filter(np.zeros(0), cfg).filtered.shape == (0,)


@pytest.mark.parametrize("method", [0, 1, 2])
def test_compiled_kernel_equals_plain_python(method):
    """The numba kernel and its ``.py_func`` give identical numbers (the
    fallback when numba is missing runs exactly that function)."""
    assert kalman.HAVE_NUMBA
    rng = np.random.default_rng(14)
    z = np.ascontiguousarray(rng.standard_normal((150, 2)))
    outputs = []
    for fn in (kalman._advance, kalman._advance.py_func):
        cfg = unit_config(n_start=30, n_window=8)
        s = KalmanStream(cfg, channels=2)
        out = np.empty((5,) + z.shape)
        step = fn(z, out, s._x, s._P, s._g, s._buf, s._sums, s._sh, s._aux, 0,
                  s._phi, s._qd, cfg.r, cfg.measurement_floor, cfg.p0_scale, method,
                  cfg.n_start, cfg.n_window, False, 0.97)
        assert step == 150
        outputs.append((out, s._P.copy(), s._sums.copy()))
    for a, b in zip(*outputs):
        assert np.array_equal(a, b)


def test_without_numba_same_numbers():
    """Importing the module with numba blocked sets HAVE_NUMBA False and gives
    the same numbers (run in a subprocess so this process keeps numba)."""
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import json\n"
        "import numpy as np\n"
        "from fogcompass.model import kalman\n"
        "assert not kalman.HAVE_NUMBA\n"
        "z = np.random.default_rng(15).standard_normal(120)\n"
        "cfg = kalman.FilterConfig(phi=(0.3, -0.1), r=1.0, q=0.05, n_start=10, n_window=6)\n"
        "sys.stdout.write(json.dumps(kalman.kalman_filter(z, cfg).filtered.tolist()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=dict(os.environ), timeout=60)
    z = np.random.default_rng(15).standard_normal(120)
    cfg = FilterConfig(phi=(0.3, -0.1), r=1.0, q=0.05, n_start=10, n_window=6)
    assert np.array_equal(np.array(json.loads(out.stdout)), kalman_filter(z, cfg).filtered)


def test_window_sums_refresh_is_split_invariant_over_long_runs():
    """The exact recomputation every n_window steps is scheduled by the absolute
    step, so a long run split at an arbitrary point repeats bit for bit, and the
    running sums stay equal to the buffer's exact sums to rounding."""
    z = ma1_noise(50_000, seed=16, mean=5.0 * DEG_PER_H)
    cfg = FilterConfig.from_noise(0.01 * DEG_PER_SQRT_H, 100.0, 0.0576, start_s=20, window_s=3.33)
    batch = kalman_filter(z, cfg)
    s = KalmanStream(cfg)
    a = s.process(z[:31_337, None])
    b = s.process(z[31_337:, None])
    assert np.array_equal(np.concatenate([a.R_hat[:, 0], b.R_hat[:, 0]]), batch.R_hat)
    st = s.get_state()
    buf = st["window"][:, 0]
    assert st["window_sums"][0, 0] == pytest.approx(buf.sum(), rel=1e-9, abs=1e-12 * cfg.r ** 0.5)
    assert st["window_sums"][0, 1] == pytest.approx((buf**2).sum(), rel=1e-12)


# ---------------------------------------------------------------------------
# seeded statistical sanity
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_okf_mean_and_noise_reduction(seed):
    """White + MA(1) noise (theta 0.0576, ARW 0.01 deg/sqrt(h), 100 Hz, 2000 s)
    on a constant 10 deg/h.  With the allan_1s Q the OKF's c is a growing-memory
    mean and its gain on the raw sample settles at K_0 = 0.0111 ~ 1/(1 + fs), so
    (i) the output's mean over the second half equals the data mean within
    2 standard errors of the data mean, N / sqrt(T) (observed |d| < 0.5 SE over
    10 seeds), and (ii) its std is 0.0111 of the input's (observed 0.0111-0.0112;
    asserted < 0.02)."""
    n, fs = 200_000, 100.0
    arw = 0.01 * DEG_PER_SQRT_H
    z = ma1_noise(n, seed, arw=arw, fs=fs, mean=10.0 * DEG_PER_H)
    res = kalman_filter(z, FilterConfig.from_noise(arw, fs, 0.0576, "okf"))
    se = arw / math.sqrt(n / fs)
    half = n // 2
    assert abs(res.filtered[half:].mean() - z.mean()) < 2.0 * se
    ratio = res.filtered[half:].std() / z.std()
    assert ratio < 0.02
    assert res.gain[-1] == pytest.approx(0.0111, abs=0.0002)


@pytest.mark.parametrize("method, tol", [("swakf", 0.10), ("sage-husa", 0.10)])
def test_adaptive_R_converges_to_per_sample_variance(method, tol):
    """With a 200 s window the SWAKF's R_hat (posterior residuals, expected
    (1 - K_0) R ~ 0.989 R) and Sage-Husa's R (b = 0.999) average, over the last
    500 s, within 10 % of the true per-sample variance sigma_e^2 (1 + theta^2)
    (observed 0.97-0.985 and 0.987-0.997 over 10 seeds)."""
    n, fs, th = 200_000, 100.0, 0.0576
    arw = 0.01 * DEG_PER_SQRT_H
    z = ma1_noise(n, 31, arw=arw, fs=fs, theta=th, mean=10.0 * DEG_PER_H)
    cfg = FilterConfig.from_noise(arw, fs, th, method, start_s=200, window_s=200,
                                  forgetting=0.999)
    res = kalman_filter(z, cfg)
    true_var = (arw * math.sqrt(fs) / (1.0 + th)) ** 2 * (1.0 + th**2)
    assert abs(res.R_hat[-50_000:].mean() / true_var - 1.0) < tol


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------


def test_nan_names_first_index_and_channel():
    cfg = unit_config()
    z = np.ones((50, 3))
    z[30, 0] = np.inf
    z[18, 0] = np.nan
    z[17, 2] = np.nan  # first in time order (then channel)
    with pytest.raises(ValueError, match=r"z\[17, 2\]=nan at index 17, channel 2"):
        kalman_filter(z, cfg)
    with pytest.raises(ValueError, match=r"z\[5\]=inf at index 5, channel 0"):
        kalman_filter(np.r_[np.ones(5), np.inf, np.nan], cfg)


def test_streaming_error_keeps_state():
    rng = np.random.default_rng(41)
    z = rng.standard_normal((300, 2))
    cfg = unit_config(n_start=10, n_window=5)
    ref = kalman_filter(z, cfg)
    s = KalmanStream(cfg, channels=2)
    a = s.process(z[:100])
    before = s.get_state()
    bad = z[100:200].copy()
    bad[42, 1] = np.nan
    with pytest.raises(ValueError, match=r"sample index 42 \(absolute step 142\), channel 1"):
        s.process(bad)
    after = s.get_state()
    assert after["step"] == before["step"] == 100
    for key in ("x", "P", "window", "window_sums", "sage_husa"):
        assert np.array_equal(after[key], before[key])
    b = s.process(z[100:])
    assert results_equal(FilterResult(*(np.concatenate([x, y]) for x, y in zip(a, b))), ref)


def test_wrong_shapes():
    cfg = unit_config()
    msg = r"z must have shape \(n,\) or \(n, channels\).*\(2, 3, 4\)"
    with pytest.raises(ValueError, match=msg):
        kalman_filter(np.zeros((2, 3, 4)), cfg)
    with pytest.raises(ValueError, match=r"channels >= 1, got shape \(5, 0\)"):
        kalman_filter(np.zeros((5, 0)), cfg)
    with pytest.raises(ValueError, match="z must be real"):
        kalman_filter(np.zeros(3, dtype=complex), cfg)
    with pytest.raises(ValueError, match="z must be a numeric array"):
        kalman_filter(["a", "b"], cfg)
    s = KalmanStream(cfg, channels=2)
    msg = r"one sample of shape \(2,\) or a block of shape \(m, 2\), got shape \(3,\)"
    with pytest.raises(ValueError, match=msg):
        s.process(np.zeros(3))
    with pytest.raises(ValueError, match=r"got shape \(\)"):
        s.process(1.0)
    with pytest.raises(ValueError, match=r"got shape \(4, 3\)"):
        s.process(np.zeros((4, 3)))
    s1 = KalmanStream(cfg)
    msg = r"shape \(1,\) or a scalar or a block of shape \(m, 1\), got shape \(5,\)"
    with pytest.raises(ValueError, match=msg):
        s1.process(np.zeros(5))
    assert s.step == 0 and s1.step == 0


@pytest.mark.parametrize("kwargs, message", [
    ({"n_window": 1}, r"n_window must be an integer >= 2, got 1"),
    ({"n_window": 2.0}, r"n_window must be an integer >= 2, got 2.0"),
    ({"n_start": -1}, r"n_start must be an integer >= 0, got -1"),
    ({"n_start": True}, r"n_start must be an integer >= 0, got True"),
    ({"r": 0.0}, r"r must be a finite real number > 0, got r=0.0"),
    ({"r": float("nan")}, r"r must be a finite real number > 0, got r=nan"),
    ({"q": -1.0}, r"q must be a finite real number >= 0, got q=-1.0"),
    ({"method": "kf"}, r"method must be one of 'okf', 'swakf', 'sage-husa', got method='kf'"),
    ({"residual": "smoothed"},
     r"residual must be one of 'posterior', 'prior', got residual='smoothed'"),
    ({"process_noise": "gq"},
     r"process_noise must be one of 'paper', 'gqg', got process_noise='gq'"),
    ({"phi": ()}, r"phi must be a 1-D sequence of p >= 1 AR coefficients, got phi=\(\)"),
    ({"phi": "abc"}, r"phi must be a 1-D sequence"),
    ({"phi": ((0.1, 0.2),)}, r"phi must be a 1-D sequence"),
    ({"phi": (0.1, float("nan"))}, r"phi must be finite, got phi\[1\]=nan"),
    ({"r_floor": 0.0}, r"r_floor must be a finite real number > 0, got r_floor=0.0"),
    ({"p0_scale": -2.0}, r"p0_scale must be a finite real number > 0, got p0_scale=-2.0"),
    ({"forgetting": 1.0},
     r"forgetting must be a finite real number > 0 and < 1, got forgetting=1.0"),
])
def test_invalid_config(kwargs, message):
    with pytest.raises(ValueError, match=message):
        unit_config(**kwargs)


def test_enums_and_strings_accepted():
    cfg = unit_config(method=FilterKind.OKF, residual="prior", process_noise=ProcessNoise.GQG)
    assert cfg.method is FilterKind.OKF and cfg.residual is Residual.PRIOR
    assert cfg == unit_config(method="okf", residual=Residual.PRIOR, process_noise="gqg")
    assert isinstance(cfg.phi, tuple) and cfg.order == 5
    with pytest.raises(Exception):
        cfg.r = 2.0  # frozen


def test_invalid_helpers_and_stream_arguments():
    arw = 0.01 * DEG_PER_SQRT_H
    msg = r"q_scaling must be one of 'allan_1s', 'per_sample', got q_scaling='x'"
    with pytest.raises(ValueError, match=msg):
        process_noise_variance(arw, 100.0, "x")
    msg = r"sample_rate_hz must be a finite real number > 0, got sample_rate_hz=0"
    with pytest.raises(ValueError, match=msg):
        default_measurement_variance(arw, 0, 0.1)
    msg = r"theta must be a finite real number > -1 and < 1, got theta=1.0"
    with pytest.raises(ValueError, match=msg):
        default_measurement_variance(arw, 100.0, 1.0)
    msg = r"n_window >= 2 samples, got window_s=0.01 at sample_rate_hz=100.0"
    with pytest.raises(ValueError, match=msg):
        FilterConfig.from_noise(arw, 100.0, 0.05, window_s=0.01)
    with pytest.raises(ValueError, match=r"\|theta\| must be < 1"):
        FilterConfig.from_noise(arw, 100.0, 1.5)
    with pytest.raises(ValueError, match=r"channels must be an integer >= 1, got 0"):
        KalmanStream(unit_config(), channels=0)
    with pytest.raises(ValueError, match="config must be a FilterConfig, got dict"):
        KalmanStream({"r": 1.0})


def test_set_state_rejects_foreign_states():
    cfg = unit_config()
    s = KalmanStream(cfg, channels=2)
    s.process(np.ones((30, 2)))
    state = s.get_state()
    with pytest.raises(ValueError, match="different config"):
        KalmanStream(unit_config(r=2.0), channels=2).set_state(state)
    with pytest.raises(ValueError, match=r"state has channels=2, expected channels=3"):
        KalmanStream(cfg, channels=3).set_state(state)
    broken = dict(state, x=np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"state\['x'\] must have shape \(2, 6\), got \(2, 4\)"):
        s.set_state(broken)
    with pytest.raises(ValueError, match=r"state is missing key\(s\) \['P'\]"):
        s.set_state({k: v for k, v in state.items() if k != "P"})
    assert s.get_state()["step"] == 30
