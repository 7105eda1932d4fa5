"""Gyrocompass: closed-form cases, uncertainty calibration, bad input."""

import math
import warnings

import numpy as np
import pytest

from fogcompass.model import estimators, noise, site, units
from fogcompass.model.angles import wrap_deg
from fogcompass.model.covariance import NoiseCovariance, quadratic_form
from fogcompass.model.earth import EARTH_RATE, ideal_imu
from fogcompass.model.gls import GlsEstimator
from fogcompass.model.gyrocompass import (
    GyrocompassConfig,
    MotionWarning,
    align,
    alignment_curve,
    heading_acos,
    heading_atan2,
    level,
    required_accuracy,
)

LAT = site.latitude()
METHODS = list(estimators.names())


def _err_deg(a, b):
    return wrap_deg(math.degrees(a - b))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("tilt", [(0.0, 0.0), (3.0, -2.0)])
def test_noise_free_turntable_36_positions(method, tilt):
    """Noise-free data give the true heading at all 36 positions (atan2), and by acos where defined."""
    pitch, roll = (math.radians(v) for v in tilt)
    prof = noise.get_profile("ideal")
    for h in range(0, 360, 10):
        psi = math.radians(h)
        rec = noise.simulate_static(prof, 300.0, 10.0, LAT, heading=psi, pitch=pitch, roll=roll, rng=1)
        a = align(rec.gyro, rec.accel, 10.0, GyrocompassConfig(latitude=LAT, method=method))
        assert abs(_err_deg(a.heading, psi)) < 1e-8
        assert a.pitch == pytest.approx(pitch, abs=1e-12) and a.roll == pytest.approx(roll, abs=1e-12)
        if abs(math.sin(psi)) > 0.17:  # acos loses accuracy near 0 and 180 deg (1/|sin psi|)
            b = align(rec.gyro, rec.accel, 10.0, GyrocompassConfig(latitude=LAT, method=method, formula="acos"))
            assert abs(_err_deg(b.heading, psi)) < 1e-6


def test_levelling_and_formulas_closed_form():
    truth = ideal_imu(LAT, math.radians(1.0), math.radians(-4.0), math.radians(200.0))
    roll, pitch = level(truth.accel)
    assert (roll, pitch) == pytest.approx((math.radians(1.0), math.radians(-4.0)), abs=1e-14)
    assert heading_atan2(truth.gyro, roll, pitch) == pytest.approx(math.radians(200.0), abs=1e-12)
    ac = heading_acos(truth.gyro, roll, pitch, LAT)
    assert ac.heading == pytest.approx(math.radians(200.0), abs=1e-9)
    assert ac.candidates[0] == pytest.approx(math.radians(160.0), abs=1e-9)  # the other branch
    assert ac.gain == pytest.approx(1.0 / abs(math.sin(math.radians(200.0))), rel=1e-9)


def test_acos_amplifies_errors_by_one_over_sin():
    """The same x-gyro error moves eq. 9 about 1/|sin psi| times more than at 90 deg."""
    shift = 0.01 * EARTH_RATE
    out = []
    for h in (90.0, 20.0):
        truth = ideal_imu(LAT, 0.0, 0.0, math.radians(h))
        g = truth.gyro + np.array([shift, 0.0, 0.0])
        out.append(abs(heading_acos(g, 0.0, 0.0, LAT).heading - math.radians(h)))
    assert out[1] / out[0] == pytest.approx(1.0 / math.sin(math.radians(20.0)), rel=0.05)


def test_required_accuracy_is_the_sins500k_figure():
    """0.3 deg * sec(21.0278 deg) = 19.29 arcmin (the paper's manufacturer figure)."""
    assert required_accuracy(LAT) / units.ARCMIN == pytest.approx(19.29, abs=0.01)


@pytest.mark.parametrize("lat_deg", [80.5, -85.0, 90.0])
def test_latitude_outside_the_usable_range_is_refused(lat_deg):
    with pytest.raises(ValueError, match=r"outside the usable range \|lat\| <= 80 deg: the horizontal Earth rate"):
        GyrocompassConfig(latitude=math.radians(lat_deg))


def test_motion_is_detected_and_policy_applies():
    """A swaying unit (1 deg roll at 0.1 Hz) warns, or raises with on_motion='error'; a static one does not."""
    fs, n = 20.0, 2400
    t = np.arange(n) / fs
    roll = math.radians(1.0) * np.sin(2 * math.pi * 0.1 * t)
    rate = np.zeros((n, 3))
    rate[:, 0] = np.gradient(roll, t)
    rec = noise.simulate_imu(noise.get_profile("imu500"), fs, LAT, roll, 0.0, 0.5, body_rate=rate, rng=4)
    cfg = GyrocompassConfig(latitude=LAT, method="raw", noise=noise.get_profile("imu500").gyro[0])
    with pytest.warns(MotionWarning, match="the IMU is not static"):
        a = align(rec.gyro, rec.accel, fs, cfg)
    assert not a.static and not a.aligned
    with pytest.raises(ValueError, match="the IMU is not static"):
        align(rec.gyro, rec.accel, fs, GyrocompassConfig(latitude=LAT, method="raw", on_motion="error"))
    still = noise.simulate_static(noise.get_profile("imu500"), 120.0, fs, LAT, heading=0.5, rng=4)
    with warnings.catch_warnings():
        warnings.simplefilter("error", MotionWarning)
        assert align(still.gyro, still.accel, fs, cfg).static


def test_nan_sample_and_bad_shapes_are_named():
    rec = noise.simulate_static(noise.get_profile("imu500"), 60.0, 10.0, LAT, heading=0.5, rng=1)
    g = rec.gyro.copy()
    g[17, 1] = np.nan
    with pytest.raises(ValueError, match=r"gyro sample 17 \(axis y\) is nan"):
        align(g, rec.accel, 10.0, GyrocompassConfig(latitude=LAT))
    with pytest.raises(ValueError, match="accel must have the shape of gyro"):
        align(rec.gyro, rec.accel[:, :2], 10.0, GyrocompassConfig(latitude=LAT))
    with pytest.raises(ValueError, match="method must be one of raw, okf, swakf, best, indexed, swaying, auto, got 'mean'"):
        GyrocompassConfig(latitude=LAT, method="mean")
    with pytest.raises(ValueError, match=r"times_s must lie in"):
        alignment_curve(rec.gyro, rec.accel, 10.0, GyrocompassConfig(latitude=LAT), [100.0])


@pytest.mark.parametrize("profile", ["imu500-white", "imu500"])
def test_best_is_within_10_percent_of_the_gls_bound_exactly(profile):
    """Efficiency bound/w'Cw of the `best` weights under the true noise (no Monte Carlo noise) >= 0.9.

    The bound is 1/(1'C^-1 1) of the true covariance (MA(1) included), computed densely
    on a 10 Hz record so that C can be inverted; `best` uses its low-frequency-density model.
    """
    gyro = noise.get_profile(profile).gyro[0]
    cov = NoiseCovariance.from_gyro_noise(gyro, 10.0)
    est = GlsEstimator(cov, 3000)
    i = np.arange(3000)
    lag = np.abs(i[:, None] - i[None, :])
    c = cov.white_sigma**2 * ((1 + cov.theta**2) * (lag == 0) + cov.theta * (lag == 1))
    for s, a in zip(cov.gm_sigma, cov.gm_coefficients()):
        c = c + s * s * a**lag
    c = c + cov.rrw_step**2 * (np.minimum(i[:, None], i[None, :]) + 1)
    for n in (600, 1200, 1800, 3000):
        bound = 1.0 / np.linalg.solve(c[:n, :n], np.ones(n)).sum()
        achieved = quadratic_form(est.weights(n), cov)
        assert bound / achieved >= 0.9
        assert bound / achieved <= 1.0 + 1e-9


def test_sigma_is_calibrated_and_rms_error_meets_the_bound():
    """Seeded statistics, 2 headings x 150 runs, imu500-white at 20 Hz, T = 60 and 180 s.

    Coverage of +-sigma must be 68.3 % +- 8 % (binomial s.e. 2.7 % for 300 runs: 3 s.e.);
    the RMS error of `best` and `raw` must be within 15 % of the GLS bound (s.e. of an RMS over
    300 Gaussian errors 4 %).
    """
    from fogcompass.model.evaluation import MonteCarloSpec, run_monte_carlo

    spec = MonteCarloSpec(profile="imu500-white", latitude=LAT, headings=(math.radians(40.0), math.radians(250.0)),
                          runs=150, durations_s=(60.0, 180.0), sample_rate_hz=20.0, methods=("raw", "best", "okf"),
                          seed=7)
    res = run_monte_carlo(spec, workers=1)
    bound_rms = np.sqrt(np.mean(res.bound**2, axis=0))
    assert bound_rms == pytest.approx(res.white_bound, rel=0.01)  # white noise: GLS bound = N/(U cos(lat) sqrt(T))
    for m in ("raw", "best", "okf"):
        s = res.stats_for(m)
        assert np.all(np.abs(s.within_sigma - 0.683) <= 0.08), (m, s.within_sigma)
    for m in ("raw", "best"):
        assert res.stats_for(m).rms == pytest.approx(bound_rms, rel=0.15)


def test_alignment_time_and_aligned_flag():
    """imu500 at 21 deg N: best reaches 0.3 deg sec(lat) (19.28 arcmin) between 5 and 10 min in one position:
    its GLS bound is 19.9 arcmin at 300 s and 16.9 arcmin at 600 s (it crosses the requirement at 340 s)."""
    prof = noise.get_profile("imu500")
    rec = noise.simulate_static(prof, 600.0, 20.0, LAT, heading=1.0, rng=3)
    cfg = GyrocompassConfig(latitude=LAT, method="best", noise=prof.gyro[0])
    curve = alignment_curve(rec.gyro, rec.accel, 20.0, cfg, [60.0 * k for k in range(1, 11)])
    assert np.all(np.diff(curve.heading_sigma) < 0)
    assert not curve.aligned[3] and curve.aligned[-1]
    assert 300.0 < curve.alignment_time_s <= 600.0
    assert curve.heading_sigma[4] / units.ARCMIN == pytest.approx(19.9, rel=0.05)
    assert curve.heading_sigma[-1] / units.ARCMIN == pytest.approx(16.9, rel=0.05)


def test_white_from_moments_is_the_ma1_root_of_identify():
    """Blocks of one sample: theta is identify's MA(1) root of the clipped lag-one ACF (to rounding), same limit."""
    from fogcompass.model.gyrocompass import THETA_LIMIT, white_from_moments
    from fogcompass.model.identify import ma1_theta_from_r1

    assert THETA_LIMIT == ma1_theta_from_r1(0.49)
    rng = np.random.default_rng(7)
    for rho in np.concatenate([rng.uniform(-0.6, 0.6, 500), rng.normal(0.0, 0.05, 500), [0.0]]):
        n = int(rng.integers(3, 10**6))
        s_e, theta = white_from_moments(2.5, float(rho) * 2.5, n, n)
        assert theta == pytest.approx(ma1_theta_from_r1(max(-0.49, min(0.49, float(rho)))), rel=1e-14, abs=0.0)
        assert s_e**2 * ((1.0 + theta) ** 2 * n - 2.0 * theta * n) == pytest.approx(2.5, rel=1e-12)


# --- the table angle (issue 14) ---------------------------------------------------------------------------
def test_indexed_needs_the_table_angle_and_the_static_interfaces_refuse_it():
    from fogcompass.model.alignment_stream import GyrocompassStream

    prof = noise.get_profile("imu500")
    rec = noise.simulate_static(prof, 30.0, 20.0, LAT, heading=1.0, rng=3)
    cfg = GyrocompassConfig(latitude=LAT, method="indexed", noise=prof.gyro[0])
    with pytest.raises(ValueError, match=r"method indexed needs the table angle of each sample \(table_angle; the CSV "
                                         r"column table_angle_deg\)"):
        align(rec.gyro, rec.accel, 20.0, cfg)
    with pytest.raises(ValueError, match=r"method indexed needs the table angle: use align\(\.\.\., table_angle=\.\.\.\)"):
        alignment_curve(rec.gyro, rec.accel, 20.0, cfg, [10.0])
    with pytest.raises(ValueError, match=r"method indexed needs the table angle: use "
                                         r"fogcompass.model.rotation.IndexedGyrocompass"):
        GyrocompassStream(cfg, 20.0)
    n = rec.gyro.shape[0]
    with pytest.raises(ValueError, match=rf"table_angle must have one angle per sample \({n}\), got shape \({n - 1},\)"):
        align(rec.gyro, rec.accel, 20.0, cfg, table_angle=np.zeros(n - 1))
    bad = np.zeros(n)
    bad[5] = np.nan
    with pytest.raises(ValueError, match=r"table_angle is nan at sample 5; it must be finite"):
        align(rec.gyro, rec.accel, 20.0, cfg, table_angle=bad)
    with pytest.raises(ValueError, match=r"duration_s must lie in \[0.2, 30\] s for this record, got 31"):
        align(rec.gyro, rec.accel, 20.0, cfg, duration_s=31, table_angle=np.zeros(n))


@pytest.mark.parametrize("method", METHODS)
def test_a_constant_table_angle_gives_the_vehicle_heading_with_a_static_method(method):
    """The IMU at 100 deg on a table at 70 deg (vehicle heading 30 deg), noise-free: every static method returns
    the vehicle's heading, the IMU's minus the table angle -- the same as without the angle, 70 deg less."""
    rec = noise.simulate_static(noise.get_profile("ideal"), 300.0, 10.0, LAT, heading=math.radians(100.0), rng=0)
    cfg = GyrocompassConfig(latitude=LAT, method=method, noise=noise.get_profile("imu500").gyro[0])
    theta = np.full(rec.gyro.shape[0], math.radians(70.0 + 360.0))  # unwrapped angles are fine
    plain = align(rec.gyro, rec.accel, 10.0, cfg)
    mounted = align(rec.gyro, rec.accel, 10.0, cfg, table_angle=theta)
    assert _err_deg(plain.heading, math.radians(100.0)) == pytest.approx(0.0, abs=1e-9)
    assert _err_deg(mounted.heading, math.radians(30.0)) == pytest.approx(0.0, abs=1e-9)
    assert 0.0 <= mounted.heading < 2 * math.pi
    assert mounted.heading_sigma == plain.heading_sigma and mounted.roll == plain.roll


def test_a_turning_table_is_refused_by_a_static_method():
    rec = noise.simulate_static(noise.get_profile("ideal"), 30.0, 10.0, LAT, heading=1.0, rng=0)
    cfg = GyrocompassConfig(latitude=LAT, method="best", noise=noise.get_profile("imu500").gyro[0])
    theta = np.zeros(rec.gyro.shape[0])
    theta[-1] = math.radians(2.5)
    with pytest.raises(ValueError, match=r"the table turns \(2.5 deg from its first angle\): method best needs one "
                                         r"position; use method indexed"):
        align(rec.gyro, rec.accel, 10.0, cfg, table_angle=theta)


def test_align_indexed_is_the_indexed_stream_over_the_duration():
    """align(..., method indexed, table_angle) equals IndexedGyrocompass.push of the first duration_s seconds."""
    from fogcompass.model.platform import PlatformConfig, platform_motion
    from fogcompass.model.rotation import IndexedGyrocompass
    from fogcompass.model.table import TableSchedule

    fs = 50.0
    t = (np.arange(int(120 * fs)) + 0.5) / fs
    m = platform_motion(PlatformConfig(heading=0.4, table=TableSchedule("continuous", rate=math.radians(6.0))), t)
    truth = ideal_imu(LAT, m.roll, m.pitch, m.heading, m.body_rate)
    prof = noise.get_profile("imu500")
    rec = noise.ImuModel(prof, fs, 8).generate(truth.gyro, truth.accel)
    cfg = GyrocompassConfig(latitude=LAT, method="indexed", noise=prof.gyro[0])
    res = align(rec.gyro, rec.accel, fs, cfg, duration_s=90.0, table_angle=m.table_angle)
    stream = IndexedGyrocompass(cfg, fs)
    stream.push(rec.gyro[:4500], rec.accel[:4500], m.table_angle[:4500])
    ref = stream.result()
    assert (res.heading, res.heading_sigma, res.duration_s) == (ref.heading, ref.heading_sigma, 90.0)
    assert abs(_err_deg(res.heading, 0.4)) < 3 * math.degrees(res.heading_sigma)
