"""The dense GLS reference of the turning-table gyrocompass (model/rotation.py)."""

import math

import numpy as np
import pytest

from fogcompass.model import site, units
from fogcompass.model.covariance import NoiseCovariance
from fogcompass.model.earth import ideal_imu
from fogcompass.model.noise import get_profile
from fogcompass.model.rotation import MAX_SAMPLES, noise_matrix, table_gls

FS = 10.0
LAT = site.latitude()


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
