"""Two-position (indexed) gyrocompassing: closed-form cases, exact variance, seeded statistics, errors."""

import math

import numpy as np
import pytest

from fogcompass.model import site, units
from fogcompass.model.angles import wrap
from fogcompass.model.covariance import NoiseCovariance, quadratic_form
from fogcompass.model.earth import EARTH_RATE, ideal_imu
from fogcompass.model.indexing import index_weights, two_position_heading, two_position_sigma
from fogcompass.model.noise import GyroNoise, ImuModel, get_profile

LAT = site.latitude()


@pytest.mark.parametrize("heading_deg", [0.0, 30.0, 90.0, 179.0, 250.0, 359.0])
@pytest.mark.parametrize("index_deg", [180.0, 90.0, -120.0])
@pytest.mark.parametrize("tilt_deg", [(0.0, 0.0), (2.0, -3.0)])
def test_noise_free_recovers_heading_and_bias_exactly(heading_deg, index_deg, tilt_deg):
    """Closed form: true readings plus a constant bias give the true heading and the bias to rounding."""
    roll, pitch = (math.radians(v) for v in tilt_deg)
    psi, delta = math.radians(heading_deg), math.radians(index_deg)
    bias = np.array([0.3, -0.2, 0.1]) * units.DEG_PER_H
    a = ideal_imu(LAT, roll, pitch, psi)
    b = ideal_imu(LAT, roll, pitch, psi + delta)
    res = two_position_heading(a.gyro + bias, b.gyro + bias, a.accel, b.accel, LAT, delta)
    assert abs(wrap(res.heading - psi)) < 1e-12
    assert abs(wrap(res.heading_b - psi - delta)) < 1e-12
    np.testing.assert_allclose(res.bias, bias, atol=1e-18)
    assert np.max(np.abs(res.residual)) < 1e-18
    assert res.roll_a == pytest.approx(roll, abs=1e-12) and res.pitch_b == pytest.approx(pitch, abs=1e-12)


def test_level_180_is_the_average_and_difference():
    psi = math.radians(40.0)
    a = ideal_imu(LAT, 0.0, 0.0, psi)
    b = ideal_imu(LAT, 0.0, 0.0, psi + math.pi)
    bias = np.array([1.0, 2.0, 0.0]) * units.DEG_PER_H
    res = two_position_heading(a.gyro + bias, b.gyro + bias, a.accel, b.accel, LAT)
    half_diff = 0.5 * ((a.gyro + bias) - (b.gyro + bias))
    assert res.heading == pytest.approx(math.atan2(-half_diff[1], half_diff[0]) % (2 * math.pi), abs=1e-12)
    np.testing.assert_allclose(res.bias[:2], 0.5 * ((a.gyro + b.gyro) + 2 * bias)[:2], atol=1e-18)


def test_index_weights_shapes_and_sums():
    w = index_weights(3, 2, 5)
    assert w.shape == (10,) and w.sum() == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_allclose(w[:3], 1 / 6) and np.testing.assert_allclose(w[5:], -0.1)
    assert np.all(w[3:5] == 0.0)
    s = index_weights(3, 2, 5, "sum")
    assert s.sum() == pytest.approx(1.0)


def test_sigma_white_noise_equals_single_position_bound_and_bias_cancels():
    """White noise: (m_A - m_B)/2 over T/2 + T/2 has the variance N^2/T of one mean over T; turn-on bias cancels."""
    fs, n = 10.0, 3000
    arw = 0.0142 * units.DEG_PER_SQRT_H
    cov = NoiseCovariance(fs, arw * math.sqrt(fs), 0.0, turn_on_sigma=0.05 * units.DEG_PER_H)
    sigma = two_position_sigma(cov, n, 50, n, LAT)
    white = arw / (EARTH_RATE * math.cos(LAT) * math.sqrt(2 * n / fs))
    assert sigma == pytest.approx(white, rel=1e-12)


def test_sigma_adjacent_windows_is_allan_over_sqrt2():
    """No gap: var((m_A - m_B)/2) = sigma_Allan^2(T/2) / 2, by the definition of the Allan variance."""
    fs, m = 1.0, 200
    g = GyroNoise(arw_deg_sqrt_h=0.0142, bias_instability_deg_h=0.0781, flicker_tau_max_s=2000.0)
    cov = NoiseCovariance.from_gyro_noise(g, fs)
    w = np.concatenate([np.full(m, 1.0 / m), np.full(m, -1.0 / m)])  # m_A - m_B
    allan_var = 0.5 * quadratic_form(w, cov)
    sigma = two_position_sigma(cov, m, 0, m, LAT)
    assert sigma == pytest.approx(math.sqrt(allan_var / 2.0) / (EARTH_RATE * math.cos(LAT)), rel=1e-12)


def test_seeded_statistics_match_the_exact_sigma():
    """Seeded: 300 two-position runs with a 0.5 deg/h run-to-run bias; RMS error within 12 % of the exact sigma."""
    fs, dwell, gap = 10.0, 1200, 100
    prof = get_profile("imu500").with_gyro(turn_on_bias_sigma_deg_h=0.5)
    cov = NoiseCovariance.from_gyro_noise(prof.gyro[0], fs)
    sigma = two_position_sigma(cov, dwell, gap, dwell, LAT)
    errs, bias_err = [], []
    for seed in range(300):
        psi = math.radians(37.0 * seed % 360.0)
        a = ideal_imu(LAT, 0.0, 0.0, psi)
        b = ideal_imu(LAT, 0.0, 0.0, psi + math.pi)
        model = ImuModel(prof, fs, np.random.default_rng(seed))
        truth_g = np.vstack([np.tile(a.gyro, (dwell + gap, 1)), np.tile(b.gyro, (dwell, 1))])
        truth_f = np.vstack([np.tile(a.accel, (dwell + gap, 1)), np.tile(b.accel, (dwell, 1))])
        turn_on = model.get_state()["turn_on"]
        rec = model.generate(truth_g, truth_f)
        ga, gb = rec.gyro[:dwell].mean(0), rec.gyro[dwell + gap:].mean(0)
        fa, fb = rec.accel[:dwell].mean(0), rec.accel[dwell + gap:].mean(0)
        res = two_position_heading(ga, gb, fa, fb, LAT)
        errs.append(wrap(res.heading - psi))
        bias_err.append(res.bias[:2] - turn_on[:2])
    rms = math.sqrt(np.mean(np.square(errs)))
    assert rms == pytest.approx(sigma, rel=0.12)
    floor = 0.5 * units.DEG_PER_H / (EARTH_RATE * math.cos(LAT))
    assert rms < 0.2 * floor  # the single-position floor is gone
    sum_sigma = math.sqrt(quadratic_form(index_weights(dwell, gap, dwell, "sum"), cov.without_turn_on()))
    assert np.sqrt(np.mean(np.square(bias_err))) == pytest.approx(sum_sigma, rel=0.12)


@pytest.mark.parametrize("kwargs, message", [
    (dict(gyro_a=[1.0, 2.0]), "gyro_a must be 3 finite numbers"),
    (dict(accel_b=[0.0, float("nan"), -9.8]), "accel_b must be 3 finite numbers"),
    (dict(index_angle=0.0), "index_angle = 0 deg does not turn the IMU"),
    (dict(index_angle=float("inf")), "index_angle must be a finite number"),
    (dict(latitude=math.radians(85.0)), "latitude_deg = 85"),
])
def test_bad_input_is_named(kwargs, message):
    args = dict(gyro_a=[1e-5, 0.0, 0.0], gyro_b=[-1e-5, 0.0, 0.0], accel_a=[0.0, 0.0, -9.8],
                accel_b=[0.0, 0.0, -9.8], latitude=LAT)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        two_position_heading(**args)


def test_bad_weights_arguments():
    with pytest.raises(ValueError, match="n_a must be an integer >= 1"):
        index_weights(0, 1, 1)
    with pytest.raises(ValueError, match="n_gap must be an integer >= 0"):
        index_weights(1, -1, 1)
    with pytest.raises(ValueError, match="kind must be 'difference' or 'sum'"):
        index_weights(1, 0, 1, "mean")
