"""GyrocompassStream: the recursive gyrocompass against align()/alignment_curve on the same samples."""

import math
import tracemalloc

import numpy as np
import pytest

from fogcompass.model.alignment_stream import GyrocompassStream
from fogcompass.model.gyrocompass import GyrocompassConfig, align, alignment_curve, white_from_moments
from fogcompass.model.noise import get_profile, simulate_static

LAT = math.radians(21.0278)
FS = 20.0


@pytest.fixture(scope="module")
def record():
    return simulate_static(get_profile("imu500"), 300.0, FS, LAT, heading=math.radians(40.0), pitch=0.01,
                           roll=-0.02, rng=3)


def _cfg(method, formula="atan2", profile="imu500", **kw):
    prior = get_profile(profile).gyro[0] if profile else None
    return GyrocompassConfig(latitude=LAT, method=method, formula=formula, noise=prior, settling_s=20.0,
                             swakf_window_s=2.0, on_motion="ignore", **kw)


@pytest.mark.parametrize("method", ["raw", "best", "okf", "swakf"])
@pytest.mark.parametrize("formula", ["atan2", "acos"])
@pytest.mark.parametrize("profile", ["imu500", "imu500-white"])
def test_stream_equals_alignment_curve_sample_by_sample(record, method, formula, profile):
    """Times before, inside and after the filters' 2 x settling; every output to 1e-9 relative."""
    times = [1.0, 7.3, 30.0, 55.0, 120.0, 299.0]
    cfg = _cfg(method, formula, profile)
    curve = alignment_curve(record.gyro, record.accel, FS, cfg, times)
    stream = GyrocompassStream(cfg, FS, 400.0)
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
        stream = GyrocompassStream(_cfg(method), FS, 400.0)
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


def test_okf_and_swakf_stop_at_max_duration_and_budget_is_checked(record):
    stream = GyrocompassStream(_cfg("okf"), FS, 50.0)
    stream.push(record.gyro[:2000], record.accel[:2000])
    assert stream.samples == 1000 and stream.received == 2000
    assert stream.result().duration_s == pytest.approx(50.0)
    with pytest.raises(ValueError, match=r"max_duration_s = 1e\+08 s at 20 Hz needs .* MiB for the swakf history"):
        GyrocompassStream(_cfg("swakf"), FS, 1e8)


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
