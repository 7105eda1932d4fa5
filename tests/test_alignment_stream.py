"""GyrocompassStream: the recursive gyrocompass against align()/alignment_curve on the same samples."""

import dataclasses
import math
import tracemalloc

import numpy as np
import pytest

from fogcompass.model import site
from fogcompass.model.alignment_stream import GyrocompassStream
from fogcompass.model.covariance import NoiseCovariance
from fogcompass.model.estimators import weight_terms
from fogcompass.model.gyrocompass import GyrocompassConfig, align, alignment_curve, white_from_moments
from fogcompass.model.kalman import kalman_filter
from fogcompass.model.kalman_weights import filtered_mean_weights, gain_history
from fogcompass.model.noise import get_profile, simulate_static

LAT = site.latitude()
FS = 20.0


@pytest.fixture(scope="module")
def record():
    return simulate_static(get_profile("imu500"), 300.0, FS, LAT, heading=math.radians(40.0), pitch=0.01,
                           roll=-0.02, rng=3)


def _cfg(method, formula="atan2", profile="imu500", **kw):
    prior = get_profile(profile).gyro[0] if profile else None
    kw = {"settling_s": 20.0, "swakf_window_s": 2.0, **kw}
    return GyrocompassConfig(latitude=LAT, method=method, formula=formula, noise=prior, on_motion="ignore", **kw)


@pytest.mark.parametrize("method", ["raw", "best", "okf", "swakf"])
@pytest.mark.parametrize("formula", ["atan2", "acos"])
@pytest.mark.parametrize("profile", ["imu500", "imu500-white"])
def test_stream_equals_alignment_curve_sample_by_sample(record, method, formula, profile):
    """Times before, inside and after the filters' 2 x settling; every output to 1e-9 relative."""
    times = [1.0, 7.3, 30.0, 55.0, 120.0, 299.0]
    cfg = _cfg(method, formula, profile)
    curve = alignment_curve(record.gyro, record.accel, FS, cfg, times)
    stream = GyrocompassStream(cfg, FS)
    k = 0
    for i, t in enumerate(times):
        n = int(round(t * FS))
        stream.push(record.gyro[k:n], record.accel[k:n])
        k = n
        res = stream.result()
        for got, want in ((res.heading, curve.heading[i]), (res.heading_sigma, curve.heading_sigma[i]),
                          (res.roll, curve.roll[i]), (res.pitch, curve.pitch[i])):
            assert got == pytest.approx(want, rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(res.rate, curve.rate[i], rtol=1e-9)
        np.testing.assert_allclose(res.rate_sigma, curve.rate_sigma[i], rtol=1e-9)
        single = align(record.gyro[:n], record.accel[:n], FS, cfg)
        assert res.aligned == single.aligned and res.static == single.static
        assert res.duration_s == pytest.approx(t)


def test_stream_without_a_prior_equals_align_for_raw_and_best(record):
    for method in ("raw", "best"):
        cfg = _cfg(method, profile=None)
        stream = GyrocompassStream(cfg, FS)
        stream.push(record.gyro[:2000], record.accel[:2000])
        ref = align(record.gyro[:2000], record.accel[:2000], FS, cfg)
        assert stream.result().heading == pytest.approx(ref.heading, rel=1e-12)
        assert stream.result().heading_sigma == pytest.approx(ref.heading_sigma, rel=1e-9)


def test_any_split_into_calls_gives_the_same_bits(record):
    cfg = _cfg("best")
    a = GyrocompassStream(cfg, FS)
    b = GyrocompassStream(cfg, FS)
    a.push(record.gyro[:1000], record.accel[:1000])
    for lo, hi in ((0, 1), (1, 333), (333, 999), (999, 1000)):
        b.push(record.gyro[lo:hi], record.accel[lo:hi])
    ra, rb = a.result(), b.result()
    assert (ra.heading, ra.heading_sigma) == (rb.heading, rb.heading_sigma)


def test_blocks_of_several_samples_keep_raw_exact_and_sigma_close(record):
    """Means of 20 samples (a 1 s communication step at 20 Hz): the raw heading is the same number;
    the white level from the block means scatters around the sample estimate (300 blocks: ~8 % in
    variance) and best stays within a small fraction of sigma of its sample-level value."""
    m = 20
    g = record.gyro.reshape(-1, m, 3).mean(axis=1)
    a = record.accel.reshape(-1, m, 3).mean(axis=1)
    for method in ("raw", "best"):
        cfg = _cfg(method)
        stream = GyrocompassStream(cfg, FS)
        for i in range(g.shape[0]):
            stream.push_block(g[i], a[i], m)
        res = stream.result()
        ref = align(record.gyro, record.accel, FS, cfg)
        assert stream.samples == record.gyro.shape[0] and res.duration_s == pytest.approx(300.0)
        if method == "raw":
            assert res.heading == pytest.approx(ref.heading, rel=1e-13)
        else:
            assert abs(res.heading - ref.heading) < 0.05 * ref.heading_sigma
        assert res.heading_sigma == pytest.approx(ref.heading_sigma, rel=0.15)
        assert res.static


@pytest.mark.parametrize("theta", [-0.4, 0.0, 0.0576, 0.3])
def test_white_level_from_block_means_is_unbiased_for_ma1_noise(theta):
    """Seeded: MA(1) noise s_e (e_k + theta e_{k-1}) in blocks of 1..7 samples; the moment estimator
    recovers s_e within 2 % and theta within 0.05 (blocks of one) / identifies the density
    s_e (1 + theta) within 3 % (longer blocks, where theta itself is weakly determined)."""
    rng = np.random.default_rng(11)
    e = rng.standard_normal(400_001)
    z = 2.0 * (e[1:] + theta * e[:-1])
    for m in (1, 3, 7):
        n_blocks = z.size // m
        zb = z[: n_blocks * m].reshape(n_blocks, m).mean(axis=1)
        w = np.full(n_blocks, float(m))
        mean = np.sum(w * zb) / np.sum(w)
        s2 = float(np.sum(w * w * (zb - mean) ** 2))
        s11 = float(np.sum(w[:-1] * w[1:] * (zb[:-1] - mean) * (zb[1:] - mean)))
        s_e, th = white_from_moments(s2, s11, n_blocks * m, n_blocks)
        if m == 1:
            assert s_e == pytest.approx(2.0, rel=0.02) and th == pytest.approx(theta, abs=0.05)
        assert s_e * (1.0 + th) == pytest.approx(2.0 * (1.0 + theta), rel=0.03)


def test_state_restore_continues_bit_for_bit(record):
    for method in ("best", "swakf"):
        stream = GyrocompassStream(_cfg(method), FS)
        stream.push(record.gyro[:800], record.accel[:800])
        state = stream.get_state()
        stream.push(record.gyro[800:1600], record.accel[800:1600])
        first = stream.result()
        stream.set_state(state)
        stream.push(record.gyro[800:1600], record.accel[800:1600])
        again = stream.result()
        assert (first.heading, first.heading_sigma) == (again.heading, again.heading_sigma)


def test_raw_and_best_memory_does_not_grow_with_the_record(record):
    """O(1) memory: a further 200 000 samples (10 000 s at 20 Hz) allocate nothing that stays."""
    stream = GyrocompassStream(_cfg("best"), FS)
    stream.push(record.gyro[:100], record.accel[:100])
    stream.result()
    z, f = record.gyro[0], record.accel[0]
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for _ in range(200):
        stream.push_block(z, f, 1000)
    res = stream.result()
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in after.compare_to(before, "filename"))
    assert grown < 64 * 1024
    assert stream.samples == 100 + 200_000 and math.isfinite(res.heading)


@pytest.mark.parametrize("method", ["okf", "swakf"])
@pytest.mark.parametrize("profile", ["imu500", "kvh1750", "imu500+turn-on"])
@pytest.mark.parametrize("residual", ["posterior", "prior"])
@pytest.mark.parametrize("settling_s,window_s", [(20.0, 2.0), (1.0, 2.0)])
def test_forward_sigma_terms_equal_the_adjoint_weights(method, profile, residual, settling_s, window_s):
    """(a, b, c) of the forward accumulators against the adjoint weights over the whole gain history
    (filtered_mean_weights, the reference of align()) on a seeded record: just above 2 x settling and
    thousands of samples later, 1e-9 relative.  imu500 has Gauss-Markov terms and a rate random walk,
    kvh1750 Gauss-Markov terms only; the third prior adds a 0.5 deg/h run-to-run bias.  The second
    setting opens the Sage window (n_window = 40) after n_start = 20, so the residual ring is tracked
    from sample 0."""
    prior = get_profile(profile.split("+")[0]).gyro[0]
    if profile.endswith("+turn-on"):
        prior = dataclasses.replace(prior, turn_on_bias_sigma_deg_h=0.5)
    cfg = GyrocompassConfig(latitude=LAT, method=method, noise=prior, on_motion="ignore", settling_s=settling_s,
                            swakf_window_s=window_s, filter_options=(("residual", residual),))
    stream = GyrocompassStream(cfg, FS)
    fcfg = stream._fcfg
    settle = stream.settle_n
    rng = np.random.default_rng(2024)
    n_max = 2 * settle + 6001
    gyro = np.array([6.0e-5, -3.0e-5, -2.6e-5]) + 1e-4 * rng.standard_normal((n_max, 3))
    accel = np.array([0.0, 0.0, -9.78]) + 1e-4 * rng.standard_normal((n_max, 3))
    r_hat = kalman_filter(gyro, fcfg).R_hat
    cov_low = NoiseCovariance.from_gyro_noise(prior, FS).with_white(0.0, 0.0)
    done = 0
    for n in (2 * settle + 1, 2 * settle + 2, 2 * settle + 57, 2 * settle + 2500, n_max):
        stream.push(gyro[done:n], accel[done:n])
        done = n
        for ax in range(3):
            r_used = np.full(n, fcfg.r) if method == "okf" else r_hat[:n, ax]
            w = filtered_mean_weights(fcfg, gain_history(fcfg, r_used), settle, n)
            want = weight_terms(w, cov_low)
            got = stream._rate(ax, n)[1]
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=0.0, err_msg=f"n = {n}, axis {ax}")


def _state_nbytes(tree):
    if isinstance(tree, np.ndarray):
        return tree.nbytes
    if isinstance(tree, dict):
        return sum(_state_nbytes(v) for v in tree.values())
    if isinstance(tree, (list, tuple)):
        return sum(_state_nbytes(v) for v in tree)
    return 0


@pytest.mark.parametrize("method", ["okf", "swakf"])
def test_okf_and_swakf_use_every_sample_in_constant_memory(method):
    """No duration cap: the state's arrays take the same bytes after 10 s and after 10 000 s (20 Hz,
    200 000 samples), every sample is used and the heading still moves after 3600 s."""
    stream = GyrocompassStream(_cfg(method), FS)
    rng = np.random.default_rng(7)
    earth = np.array([6.0e-5, -3.0e-5, -2.6e-5])
    accel = np.array([0.0, 0.0, -9.78])

    def feed(seconds, block=100):
        for _ in range(int(round(seconds * FS)) // block):
            stream.push_block(earth + 2e-6 * rng.standard_normal(3), accel, block)

    feed(10.0, block=10)
    early = _state_nbytes(stream.get_state())
    feed(3590.0)
    at_3600 = stream.result()
    feed(6400.0)
    late = stream.result()
    assert _state_nbytes(stream.get_state()) == early
    assert stream.samples == stream.received == int(10_000 * FS)
    assert late.duration_s == pytest.approx(10_000.0) and at_3600.duration_s == pytest.approx(3600.0)
    assert late.heading != at_3600.heading and late.heading_sigma != at_3600.heading_sigma
    assert math.isfinite(late.heading_sigma)


def test_swakf_window_and_settling_memory_are_checked_when_the_stream_is_made():
    with pytest.raises(ValueError, match=r"swakf_window_s = 300 s at sample_rate_hz = 20 Hz is a window of 6000 "
                                         r"samples; the swakf sigma needs .* MiB"):
        GyrocompassStream(_cfg("swakf", swakf_window_s=300.0), FS)
    with pytest.raises(ValueError, match=r"settling_s = 1e\+07 s at sample_rate_hz = 20 Hz needs .* MiB for the okf"):
        GyrocompassStream(_cfg("okf", settling_s=1e7), FS)
    GyrocompassStream(_cfg("okf", swakf_window_s=300.0), FS)  # the OKF keeps no window


def test_set_state_refuses_a_bad_forward_state_and_changes_nothing(record):
    stream = GyrocompassStream(_cfg("swakf"), FS)
    stream.push(record.gyro[:1000], record.accel[:1000])
    before = stream.result()
    state = stream.get_state()
    bad = dict(state, forward=dict(state["forward"], E=state["forward"]["E"][..., :-1]))
    with pytest.raises(ValueError, match=r"state\['forward'\]\['E'\] must be an array of shape"):
        stream.set_state(bad)
    nan = dict(state, forward=dict(state["forward"], V=np.full_like(state["forward"]["V"], np.nan)))
    with pytest.raises(ValueError, match=r"state\['forward'\]\['V'\] holds non-finite values"):
        stream.set_state(nan)
    kept = stream.get_state()
    for key, arr in state["forward"].items():
        np.testing.assert_array_equal(kept["forward"][key], arr, err_msg=key)
    stream.push(record.gyro[1000:1001], record.accel[1000:1001])
    stream.set_state(state)
    again = stream.result()
    assert (again.heading, again.heading_sigma) == (before.heading, before.heading_sigma)


def test_bad_input_is_refused_and_nothing_is_added(record):
    stream = GyrocompassStream(_cfg("raw"), FS)
    stream.push(record.gyro[:10], record.accel[:10])
    with pytest.raises(ValueError, match=r"gyro_y input is nan at sample 10"):
        stream.push_block([0.0, float("nan"), 0.0], record.accel[0], 1)
    with pytest.raises(ValueError, match="count must be an integer >= 1, got 0"):
        stream.push_block(record.gyro[0], record.accel[0], 0)
    assert stream.samples == 10 and stream.received == 10
    with pytest.raises(ValueError, match="white_from_data=True needs the whole record"):
        GyrocompassStream(_cfg("best", white_from_data=True), FS)
    with pytest.raises(ValueError, match="method okf needs a noise prior"):
        GyrocompassStream(_cfg("okf", profile=None), FS)
    assert GyrocompassStream(_cfg("raw"), FS).result() is None
