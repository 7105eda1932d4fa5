"""The turning-table gyrocompass (model/rotation.py): the dense GLS reference, the recursive filter, the stream."""

import dataclasses
import math

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from fogcompass.model import site, units
from fogcompass.model.covariance import NoiseCovariance
from fogcompass.model.earth import EARTH_RATE, ideal_imu
from fogcompass.model.gyrocompass import GyrocompassConfig
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.platform import PlatformConfig, platform_motion
from fogcompass.model.rotation import (DEFAULT_BIAS_SIGMA, DEFAULT_COUPLING_SIGMA, MAX_SAMPLES, IndexedGyrocompass,
                                       TableFilter, block_ticks, noise_matrix, table_design, table_gls)
from fogcompass.model.table import TableKind, TableSchedule

FS = 10.0
LAT = site.latitude()


@pytest.fixture(autouse=True)
def _one_blas_thread():
    """The dense n x n solves of table_gls are small: threaded BLAS on a busy machine made the 400-run
    calibration take 24 s instead of 1 s here (oversubscribed cores)."""
    with threadpool_limits(1):
        yield


def _table(n, rate_deg_s=6.0):
    return np.radians(rate_deg_s) * np.arange(n) / FS


def test_noise_free_turning_table_gives_the_vehicle_heading_and_the_bias():
    """ideal_imu on a level body turning at 6 deg/s from vehicle heading 37 deg, plus a constant bias: the
    heading and the bias come back exactly (the model is the earth module's, not a copy of the equations)."""
    n = 600
    theta = _table(n)
    psi = math.radians(37.0)
    gyro = ideal_imu(LAT, 0.0 * theta, 0.0 * theta, psi + theta, body_rate=(0.0, 0.0, math.radians(6.0))).gyro
    bias = np.array([0.3, -0.2]) * units.DEG_PER_H
    cov = NoiseCovariance(FS, 1e-3 * units.DEG_PER_H)
    est = table_gls(gyro[:, :2] + bias, theta, cov)
    assert est.heading == pytest.approx(psi, abs=1e-9)
    assert est.bias == pytest.approx(bias, abs=1e-12)
    assert math.hypot(*est.earth_rate) == pytest.approx(7.292115e-5 * math.cos(LAT), rel=1e-9)


def test_one_position_is_refused_with_a_message():
    with pytest.raises(ValueError, match="does not turn enough"):
        table_gls(np.zeros((100, 2)), np.zeros(100), NoiseCovariance(FS, 1e-6))
    with pytest.raises(ValueError, match=f"4..{MAX_SAMPLES} samples"):
        table_gls(np.zeros((MAX_SAMPLES + 1, 2)), np.zeros(MAX_SAMPLES + 1), NoiseCovariance(FS, 1e-6))
    with pytest.raises(ValueError, match=r"shape \(n, 2\)"):
        table_gls(np.zeros((10, 3)), np.zeros(10), NoiseCovariance(FS, 1e-6))


def test_reported_sigma_is_calibrated_on_the_imu500_noise():
    """400 seeded runs of 60 s (one turn) at 10 Hz on a 6 deg/s table with the imu500 noise (white MA(1), flicker as
    Gauss-Markov terms, RRW, drawn from its own covariance) and a random run-to-run bias: the normalised
    heading error (error / reported sigma) has RMS 1 within 10 % and its mean within 0.15."""
    rng = np.random.default_rng(20251)
    cov = NoiseCovariance.from_gyro_noise(get_profile("imu500").gyro[0], FS)
    n = 600
    theta = _table(n)
    factor = np.linalg.cholesky(noise_matrix(cov, n, turn_on=False))
    psi = math.radians(210.0)
    truth = ideal_imu(LAT, 0.0 * theta, 0.0 * theta, psi + theta, body_rate=(0.0, 0.0, math.radians(6.0))).gyro[:, :2]
    normalised = []
    for _ in range(400):
        noise = factor @ rng.standard_normal((n, 2))
        bias = rng.normal(0.0, 0.05 * units.DEG_PER_H, 2)
        est = table_gls(truth + bias + noise, theta, cov)
        normalised.append(((est.heading - psi + math.pi) % (2 * math.pi) - math.pi) / est.heading_sigma)
    normalised = np.array(normalised)
    assert math.sqrt(np.mean(normalised**2)) == pytest.approx(1.0, abs=0.1)
    assert abs(normalised.mean()) < 0.15


# --- the recursive GLS: TableFilter and IndexedGyrocompass -------------------------------------------------
FS_IMU = 100.0
#: the 0.05 deg/h run-to-run gyro bias of the issue on top of imu500
RUN_TO_RUN_DEG_H = 0.05
SCHEDULES = {
    "continuous": TableSchedule(TableKind.CONTINUOUS, rate=math.radians(6.0)),
    "4-position": TableSchedule(TableKind.POSITIONS, positions=4, dwell_s=25.0, slew_rate=math.radians(10.0)),
    "2-position": TableSchedule(TableKind.POSITIONS, positions=2, dwell_s=50.0, slew_rate=math.radians(10.0)),
}


def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _heading_and_sigma(h, p):
    """Vehicle heading atan2(-h_y, h_x) of h (..., 2) and its 1-sigma from the 2 x 2 covariance p."""
    heading = np.arctan2(-h[..., 1], h[..., 0])
    jac = np.stack([h[..., 1], -h[..., 0]], axis=-1) / np.sum(h * h, axis=-1)[..., None]
    return heading, np.sqrt(np.einsum("...i,ij,...j->...", jac, p, jac))


def _indexed_config(profile="imu500", **kw):
    return GyrocompassConfig(latitude=LAT, method="indexed", noise=get_profile(profile).gyro[0], on_motion="ignore",
                             **kw)


def _truth(schedule, n, fs, *, heading=math.radians(30.0), roll=0.0, pitch=0.0):
    """The composed motion at the samples' mid-times and its ideal IMU readings."""
    t = (np.arange(n) + 0.5) / fs
    m = platform_motion(PlatformConfig(heading=heading, roll=roll, pitch=pitch, table=schedule), t)
    return m, ideal_imu(LAT, m.roll, m.pitch, m.heading, m.body_rate)


@pytest.mark.parametrize("name", SCHEDULES)
def test_table_filter_equals_the_dense_gls(name):
    """150 s at 10 Hz of seeded imu500 noise (drawn from its own covariance) plus a bias, on each schedule: the
    Kalman filter (predictor form, correlated MA(1) noise) equals table_gls.  With near-diffuse priors (h: 100 U,
    b: 1000 deg/h) estimate and covariance agree to 1e-6 of the sigmas (measured <= 3e-8); the default h prior
    (RATE_PRIOR_SCALE U) shrinks h by ~4e-5 sigma (asserted < 1e-4), the default 1 deg/h bias prior lowers b's
    variance by ~1 % and moves h by < 1e-2 sigma."""
    n = 1500
    schedule = SCHEDULES[name]
    t = np.arange(n) / FS
    theta, rate = schedule.angle(t), schedule.rate_at(t)
    cov = NoiseCovariance.from_gyro_noise(get_profile("imu500").gyro[0], FS)
    factor = np.linalg.cholesky(noise_matrix(cov, n, turn_on=False))
    psi = math.radians(123.0)
    truth = ideal_imu(LAT, 0 * t, 0 * t, psi + theta, np.stack([0 * t, 0 * t, rate], axis=1)).gyro[:, :2]
    z = truth + factor @ np.random.default_rng(7).standard_normal((n, 2)) + np.array([0.03, -0.02]) * units.DEG_PER_H
    ref = table_gls(z, theta, cov)
    ref_x = np.concatenate([ref.earth_rate, ref.bias])
    sd = np.sqrt(np.diag(ref.covariance))

    def run(**kw):
        f = TableFilter(table_design(cov, coupling_sigma=0.0, **kw))
        h, p = f.process(z, theta, rate)
        assert np.array_equal(h[0, -1], f.state[0, :2]) and np.array_equal(p[-1], f.covariance[:2, :2])
        return np.abs(f.state[0, :4] - ref_x) / sd, np.abs(f.covariance[:4, :4] - ref.covariance) / np.outer(sd, sd)

    dx, dp = run(bias_sigma=1e3 * units.DEG_PER_H, scale=100.0 * EARTH_RATE)
    assert dx.max() < 1e-6 and dp.max() < 1e-6
    dx, dp = run(bias_sigma=1e3 * units.DEG_PER_H)
    assert dx[:2].max() < 1e-4 and dp.max() < 1e-6
    dx, dp = run(bias_sigma=DEFAULT_BIAS_SIGMA)
    assert dx[:2].max() < 1e-2 and dp[:2, :2].max() < 1e-3 and dp[2:, 2:].max() < 0.02


def test_table_filter_snapshots_and_blocks_continue_the_same_recursion():
    """Ticks fed in two calls give the same state as one call; snapshots report the h of those ticks."""
    cov = NoiseCovariance.from_gyro_noise(get_profile("imu500").gyro[0], FS)
    design = table_design(cov, bias_sigma=DEFAULT_BIAS_SIGMA, coupling_sigma=DEFAULT_COUPLING_SIGMA)
    sched = SCHEDULES["4-position"]
    t = np.arange(800) / FS
    z = np.random.default_rng(3).standard_normal((2, 800, 2)) * 1e-5
    one, two = TableFilter(design, runs=2), TableFilter(design, runs=2)
    h, p = one.process(z, sched.angle(t), sched.rate_at(t), snapshots=[99, 499, 799])
    two.process(z[:, :500], sched.angle(t[:500]), sched.rate_at(t[:500]))
    h2, p2 = two.process(z[:, 500:], sched.angle(t[500:]), sched.rate_at(t[500:]))
    assert np.array_equal(one.state, two.state) and np.array_equal(one.covariance, two.covariance)
    assert np.array_equal(h[:, 2], h2[:, 0]) and np.array_equal(p[2], p2[0]) and two.ticks == 800
    assert h.shape == (2, 3, 2) and p.shape == (3, 2, 2) and np.all(p[0, [0, 1], [0, 1]] > p[1, [0, 1], [0, 1]])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["continuous", "4-position"])
def test_heading_sigma_of_the_filter_is_calibrated_on_imu500_with_run_to_run_bias(name):
    """320 seeded runs of 150 s at 100 Hz: ImuModel(imu500 + 0.05 deg/h run-to-run) on the ideal_imu truth of the
    composed motion (vehicle heading 30 deg, level), one TableFilter of 320 runs (default priors): the normalised
    heading error has RMS 1 within 0.12 (3 x its MC sd 1/sqrt(2 x 320)), mean within 0.15, and 68 +- 5 % of the
    runs lie within 1 sigma.  Measured: RMS 1.000 / 0.972, coverage 67.3 / 68.3 %, sigma 17.6' / 18.4'."""
    runs, n = 320, int(150 * FS_IMU)
    schedule = dataclasses.replace(SCHEDULES[name], dwell_s=30.0)
    profile = get_profile("imu500").with_gyro(turn_on_bias_sigma_deg_h=RUN_TO_RUN_DEG_H)
    motion, truth = _truth(schedule, n, FS_IMU)
    z = np.stack([ImuModel(profile, FS_IMU, 1000 + r).generate(truth.gyro, truth.accel).gyro[:, :2]
                  for r in range(runs)])
    cov = NoiseCovariance.from_gyro_noise(profile.gyro[0], FS_IMU)
    f = TableFilter(table_design(cov, bias_sigma=DEFAULT_BIAS_SIGMA, coupling_sigma=DEFAULT_COUPLING_SIGMA), runs)
    theta = motion.table_angle
    h, p = f.process(z, theta, np.concatenate([[0.0], np.diff(theta) * FS_IMU]))
    heading, sigma = _heading_and_sigma(h[:, -1], p[-1])
    normalised = _wrap(heading - math.radians(30.0)) / sigma
    assert math.sqrt(np.mean(normalised**2)) == pytest.approx(1.0, abs=0.12)
    assert abs(normalised.mean()) < 0.15
    assert np.mean(np.abs(normalised) < 1.0) == pytest.approx(0.68, abs=0.05)
    assert np.degrees(sigma.mean()) * 60 == pytest.approx(17.6 if name == "continuous" else 18.4, abs=0.3)


def test_coupling_states_absorb_a_z_gyro_misalignment_during_slews():
    """imu500 + 0.05 deg/h run-to-run with the z gyro misaligned towards x and y by 0.5 mrad (x, y see
    5e-4 theta': 18 deg/h at the 10 deg/s slew peak), 4-position indexing, 40 seeded runs of 150 s at 100 Hz.
    With the default coupling prior the estimated m is 0.5 mrad (within 0.03) and every heading error stays
    within 3 sigma (measured max 2.3); with coupling_sigma = 0 the slews bias the heading by ~160' (8 sigma)."""
    runs, n = 40, int(150 * FS_IMU)
    base = get_profile("imu500").with_gyro(turn_on_bias_sigma_deg_h=RUN_TO_RUN_DEG_H)
    profile = dataclasses.replace(base, gyro_misalignment_mrad=((0, 0, 0.5), (0, 0, 0.5), (0, 0, 0)))
    schedule = dataclasses.replace(SCHEDULES["4-position"], dwell_s=30.0)
    motion, truth = _truth(schedule, n, FS_IMU)
    z = np.stack([ImuModel(profile, FS_IMU, 1000 + r).generate(truth.gyro, truth.accel).gyro[:, :2]
                  for r in range(runs)])
    cov = NoiseCovariance.from_gyro_noise(base.gyro[0], FS_IMU)
    theta = motion.table_angle
    rate = np.concatenate([[0.0], np.diff(theta) * FS_IMU])
    out = {}
    for coupling in (DEFAULT_COUPLING_SIGMA, 0.0):
        f = TableFilter(table_design(cov, bias_sigma=DEFAULT_BIAS_SIGMA, coupling_sigma=coupling), runs)
        h, p = f.process(z, theta, rate)
        heading, sigma = _heading_and_sigma(h[:, -1], p[-1])
        err = _wrap(heading - math.radians(30.0))
        out[coupling] = (err / sigma, np.degrees(err) * 60, f.state[:, 4:6] / 1e-3)
    normalised, _, m_mrad = out[DEFAULT_COUPLING_SIGMA]
    assert np.max(np.abs(normalised)) < 3.0
    assert m_mrad.mean(axis=0) == pytest.approx([0.5, 0.5], abs=0.03)
    normalised, err_arcmin, m_mrad = out[0.0]
    assert abs(normalised.mean()) > 5.0 and 100.0 < abs(err_arcmin.mean()) < 220.0
    assert np.array_equal(m_mrad, np.zeros_like(m_mrad))


def test_noise_free_indexed_gyrocompass_on_a_tilted_vehicle_is_exact():
    """ideal_imu of a 4-position table on a vehicle at roll 4, pitch -3, heading 250 deg, plus a constant x/y bias:
    heading, roll and pitch of the vehicle come back to 1e-6 rad with a wide bias prior (100 deg/h); the vertical
    rate is the Earth's (from the latitude).  (The default 1 deg/h prior shrinks b by ~1 %, (sigma_b / 1 deg/h)^2:
    0.07' here.)  A coupled table rate (m = 0.4, -0.2 mrad on the true rate) is estimated to 1e-4 mrad and moves
    the heading by < 0.5' (measured 0.2'): push's rate, the backward difference of the mid-time angles, lags the
    sample's by half a sample, m theta'' dt / 2."""
    n = int(120 * FS_IMU)
    roll, pitch, psi = math.radians(4.0), math.radians(-3.0), math.radians(250.0)
    motion, truth = _truth(SCHEDULES["4-position"], n, FS_IMU, heading=psi, roll=roll, pitch=pitch)
    gyro = truth.gyro.copy()
    gyro[:, :2] += np.array([0.2, -0.1]) * units.DEG_PER_H
    coupled = gyro.copy()
    coupled[:, :2] += np.outer(motion.body_rate[:, 2], [0.4e-3, -0.2e-3])
    results = []
    for g_in in (gyro, coupled):
        g = IndexedGyrocompass(_indexed_config("imu500-white"), FS_IMU, bias_sigma=100 * units.DEG_PER_H)
        g.push(g_in, truth.accel, motion.table_angle)
        results.append((g.result(), g))
    res, g = results[0]
    assert _wrap(res.heading - psi) == pytest.approx(0.0, abs=1e-6)
    assert res.roll == pytest.approx(roll, abs=1e-9) and res.pitch == pytest.approx(pitch, abs=1e-9)
    vehicle = ideal_imu(LAT, roll, pitch, psi).gyro
    assert res.rate == pytest.approx(vehicle, abs=1e-6 * EARTH_RATE)  # the 10 U prior on h: ~3e-7 U
    assert res.method == "indexed" and g.samples == g.received == n
    res, g = results[1]
    assert abs(_wrap(res.heading - psi)) < math.radians(0.5 / 60)
    assert g.get_state()["state"][0, 4:6] == pytest.approx([0.4e-3, -0.2e-3], abs=1e-7)


def test_eq_9_heading_of_the_indexed_estimate():
    """formula acos (the paper's eq. 9) on the same noise-free record (heading 250 deg: the branch is picked by the
    levelled y rate): the same heading to 1e-6 rad; its sigma is larger by eq. 9's 1/|sin psi| gain."""
    n = int(120 * FS_IMU)
    psi = math.radians(250.0)
    motion, truth = _truth(SCHEDULES["continuous"], n, FS_IMU, heading=psi, roll=math.radians(1.0))
    out = {}
    for formula in ("atan2", "acos"):
        g = IndexedGyrocompass(_indexed_config("imu500-white", formula=formula), FS_IMU)
        g.push(truth.gyro, truth.accel, motion.table_angle)
        out[formula] = g.result()
    assert _wrap(out["acos"].heading - psi) == pytest.approx(0.0, abs=1e-6)
    assert out["acos"].acos is not None and out["atan2"].acos is None
    ratio = out["acos"].heading_sigma / out["atan2"].heading_sigma
    assert ratio == pytest.approx(1.0 / abs(math.sin(psi)), rel=0.02), ratio


def test_push_equals_push_block_of_one_sample_each():
    """One sample per push_block call with the table angle at the sample's end gives push's numbers (angles at the
    mid-times) on a continuous rotation: to 1e-12 rad in heading, 1e-9 relative in the covariance."""
    n = 3000
    sched = SCHEDULES["continuous"]
    motion, truth = _truth(sched, n, FS_IMU, heading=0.5, roll=0.01)
    rec = ImuModel(get_profile("imu500"), FS_IMU, 5).generate(truth.gyro, truth.accel)
    a = IndexedGyrocompass(_indexed_config(), FS_IMU)
    a.push(rec.gyro, rec.accel, motion.table_angle)
    b = IndexedGyrocompass(_indexed_config(), FS_IMU)
    ends = sched.angle((np.arange(n) + 1.0) / FS_IMU)
    for k in range(n):
        b.push_block(rec.gyro[k], rec.accel[k], 1, float(ends[k]))
    ra, rb = a.result(), b.result()
    assert ra.heading == pytest.approx(rb.heading, abs=1e-12)
    assert ra.heading_sigma == pytest.approx(rb.heading_sigma, rel=1e-9)
    sa, sb = a.get_state(), b.get_state()
    assert sa["covariance"] == pytest.approx(sb["covariance"], rel=1e-9, abs=1e-9 * np.abs(sa["covariance"]).max())
    assert b.table_angle == pytest.approx(float(ends[-1]), abs=1e-9)


def test_block_ticks_interpolate_at_mid_times_the_shorter_way():
    angle, rate, end = block_ticks(math.radians(350.0), math.radians(10.0), 4, 100.0)
    assert np.degrees(angle) == pytest.approx([352.5, 357.5, 362.5, 367.5])
    assert rate == pytest.approx(np.full(4, math.radians(20.0) * 25.0))
    assert math.degrees(end) == pytest.approx(370.0)


def _stream_with_data(n=6000, seed=11):
    motion, truth = _truth(SCHEDULES["continuous"], n, FS_IMU)
    rec = ImuModel(get_profile("imu500"), FS_IMU, seed).generate(truth.gyro, truth.accel)
    return rec, motion.table_angle


def test_state_round_trip_continues_identically_and_a_bad_state_is_refused_naming_the_field():
    rec, theta = _stream_with_data()
    a = IndexedGyrocompass(_indexed_config(), FS_IMU)
    a.push(rec.gyro[:2500], rec.accel[:2500], theta[:2500])
    state = a.get_state()
    a.push(rec.gyro[2500:], rec.accel[2500:], theta[2500:])
    b = IndexedGyrocompass(_indexed_config(), FS_IMU)
    b.set_state(state)
    assert b.received == b.samples == 2500
    assert b.table_angle == pytest.approx(theta[2499], abs=1e-12)
    b.push(rec.gyro[2500:], rec.accel[2500:], theta[2500:])
    ra, rb = a.result(), b.result()
    assert (ra.heading, ra.heading_sigma, ra.roll, ra.pitch) == (rb.heading, rb.heading_sigma, rb.roll, rb.pitch)
    for k, v in a.get_state().items():
        assert np.array_equal(v, b.get_state()[k]), k
    before = b.get_state()
    d = b.design.size
    bad = [
        ("not a dict", r"state must be a dict from get_state\(\)"),
        ({**state, "covariance": None}, rf"state\['covariance'\] must be an array of shape \({d}, {d}\), got NoneType"),
        ({**state, "sums": np.zeros(8)}, r"state\['sums'\] must be an array of shape \(9,\), got \(8,\)"),
        ({k: v for k, v in state.items() if k != "p"}, r"state\['p'\] must be an array of shape \(2, 2\), got NoneType"),
        ({**state, "h": np.array([np.nan, 0.0])}, r"state\['h'\] holds non-finite values"),
        ({**state, "scalars": state["scalars"] + np.array([0.0, 1.0, 0.0])},
         r"state counters \(received 2501, ticks 2500, samples 2500\) are impossible"),
    ]
    for value, pattern in bad:
        with pytest.raises(ValueError, match=pattern):
            b.set_state(value)
    for k, v in b.get_state().items():  # nothing changed by the refused states
        assert np.array_equal(v, before[k]), k


def test_indexed_errors_name_the_problem():
    with pytest.raises(ValueError, match=r"method indexed needs a noise prior \(config.noise\)"):
        IndexedGyrocompass(GyrocompassConfig(latitude=LAT, method="indexed"), FS_IMU)
    with pytest.raises(ValueError, match=r"sample_rate_hz must be a finite number > 0, got 0"):
        IndexedGyrocompass(_indexed_config(), 0)
    with pytest.raises(ValueError, match=r"initial_angle must be finite, got nan"):
        IndexedGyrocompass(_indexed_config(), FS_IMU, initial_angle=math.nan)
    with pytest.raises(ValueError, match=r"config must be a GyrocompassConfig"):
        IndexedGyrocompass("imu500", FS_IMU)
    g = IndexedGyrocompass(_indexed_config(), FS_IMU)
    rec, theta = _stream_with_data(40)
    bad_theta = theta.copy()
    bad_theta[10] = np.nan
    with pytest.raises(ValueError, match=r"table_angle input is nan at sample 10; it must be finite"):
        g.push(rec.gyro, rec.accel, bad_theta)
    bad_gyro = rec.gyro.copy()
    bad_gyro[7, 1] = np.inf
    with pytest.raises(ValueError, match=r"gyro_y input is inf at sample 7; all inputs must be finite"):
        g.push(bad_gyro, rec.accel, theta)
    with pytest.raises(ValueError, match=r"table_angle must have shape \(40,\), one angle per sample, got \(39,\)"):
        g.push(rec.gyro, rec.accel, theta[:39])
    with pytest.raises(ValueError, match=r"table_angle input is nan at sample 0; it must be finite"):
        g.push_block(rec.gyro[0], rec.accel[0], 100, math.nan)
    with pytest.raises(ValueError, match=r"count must be an integer >= 1, got 0"):
        g.push_block(rec.gyro[0], rec.accel[0], 0, 0.0)
    with pytest.raises(ValueError, match=r"gyro_mean and accel_mean must have shape \(3,\), got \(2,\) and \(3,\)"):
        g.push_block(rec.gyro[0, :2], rec.accel[0], 1, 0.0)
    assert g.received == 0 and g.result() is None  # nothing of a refused call was added
    with pytest.raises(ValueError, match=r"runs must be an integer >= 1, got 0"):
        TableFilter(g.design, runs=0)
    with pytest.raises(ValueError, match=r"bias_sigma must be a finite number >= 0, got -1"):
        table_design(g.cov, bias_sigma=-1)
    f = TableFilter(g.design)
    with pytest.raises(ValueError, match=r"z must have shape \(1, 5, 2\) and rate \(5,\), got \(1, 4, 2\) and \(5,\)"):
        f.process(np.zeros((4, 2)), np.zeros(5), np.zeros(5))
    with pytest.raises(ValueError, match=r"z, angle and rate must be finite"):
        f.process(np.zeros((5, 2)), np.full(5, np.nan), np.zeros(5))
    with pytest.raises(ValueError, match=r"snapshots must be increasing tick indices 0..4"):
        f.process(np.zeros((5, 2)), np.zeros(5), np.zeros(5), snapshots=[3, 1])
    assert f.ticks == 0


def test_static_table_with_the_indexed_method_is_honest():
    """150 s of imu500 (+0.05 deg/h run-to-run) in one position: h and b cannot separate, so the sigma is the bias
    prior's, 1 deg/h / (U cos lat) = 4.08 deg (within 5 %), never aligned, and the error lies inside it."""
    n = int(150 * FS_IMU)
    profile = get_profile("imu500").with_gyro(turn_on_bias_sigma_deg_h=RUN_TO_RUN_DEG_H)
    motion, truth = _truth(TableSchedule(), n, FS_IMU)
    rec = ImuModel(profile, FS_IMU, 21).generate(truth.gyro, truth.accel)
    g = IndexedGyrocompass(_indexed_config(), FS_IMU)
    g.push(rec.gyro, rec.accel, motion.table_angle)
    res = g.result()
    expected = DEFAULT_BIAS_SIGMA / (EARTH_RATE * math.cos(LAT))
    assert math.degrees(expected) == pytest.approx(4.08, abs=0.01)
    assert res.heading_sigma == pytest.approx(expected, rel=0.05)
    assert not res.aligned and abs(_wrap(res.heading - math.radians(30.0))) < res.heading_sigma
