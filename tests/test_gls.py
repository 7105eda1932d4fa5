"""The GLS ('best') estimator against the closed-form GLS solution."""


import numpy as np
import pytest

from fogcompass.model import noise
from fogcompass.model.covariance import NoiseCovariance, quadratic_form
from fogcompass.model.gls import GlsEstimator


def _dense_white(cov, n):
    """Covariance with the MA(1) white part replaced by white noise of the same low-frequency density."""
    i = np.arange(n)
    lag = np.abs(i[:, None] - i[None, :])
    c = cov.white_sigma**2 * (1 + cov.theta) ** 2 * np.eye(n)
    for s, a in zip(cov.gm_sigma, cov.gm_coefficients()):
        c = c + s * s * a**lag
    c = c + cov.rrw_step**2 * (np.minimum(i[:, None], i[None, :]) + 1)
    return c


def test_kalman_gls_equals_closed_form_gls():
    """mu_hat = 1'C^-1 z / 1'C^-1 1 and var = 1/(1'C^-1 1) (+ run-to-run bias), for every n.

    Tolerance 1e-5: the filter's prior on mu is diffuse but finite (1e6 x the per-sample
    variance, gls.DIFFUSE_PRIOR_RATIO), which shifts the estimate by about 1e-6 relative.
    """
    g = noise.GyroNoise(arw_deg_sqrt_h=0.05, ma1_theta=0.2, bias_instability_deg_h=0.3, flicker_tau_min_s=1.0,
                        flicker_tau_max_s=50.0, rrw_deg_h_sqrt_h=0.8, turn_on_bias_sigma_deg_h=0.1)
    cov = NoiseCovariance.from_gyro_noise(g, 10.0)
    n = 300
    est = GlsEstimator(cov, n)
    z = np.random.default_rng(2).standard_normal(n) * 1e-5 + 7e-5
    res = est.estimate(z)
    for m in (5, 60, 300):
        c = _dense_white(cov, m)
        ci1 = np.linalg.solve(c, np.ones(m))
        assert res.mean[m - 1] == pytest.approx(float(ci1 @ z[:m] / ci1.sum()), rel=1e-5)
        assert res.variance[m - 1] == pytest.approx(1.0 / ci1.sum() + cov.turn_on_sigma**2, rel=1e-5)
        w = est.weights(m)
        assert w @ z[:m] == pytest.approx(res.mean[m - 1], rel=1e-12)
        assert w.sum() == pytest.approx(1.0, abs=1e-5)


def test_white_only_model_gives_the_mean():
    cov = NoiseCovariance(50.0, 1e-5, 0.0)
    z = np.random.default_rng(3).standard_normal((2000, 3))
    res = GlsEstimator(cov, 2000).estimate(z)
    assert res.mean[-1] == pytest.approx(z.mean(axis=0), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("profile", ["imu500", "imu500-white"])
def test_gls_variance_is_the_exact_error_variance_of_its_weights(profile):
    """With MA(1) noise modelled by its low-frequency density, P_mu is w'C w of the true noise to 0.5 %."""
    cov = NoiseCovariance.from_gyro_noise(noise.get_profile(profile).gyro[0], 100.0)
    est = GlsEstimator(cov, 18000)
    for n in (6000, 18000):
        assert quadratic_form(est.weights(n), cov) == pytest.approx(est.variance(n), rel=5e-3)


def test_bad_input():
    est = GlsEstimator(NoiseCovariance(10.0, 1.0), 10)
    with pytest.raises(ValueError, match="z has 11 samples, more than n_max = 10"):
        est.estimate(np.zeros(11))
    with pytest.raises(ValueError, match="sample 3 of channel 0"):
        est.estimate(np.array([0, 0, 0, np.nan]))
    with pytest.raises(ValueError, match="n_max must be an integer >= 1"):
        GlsEstimator(NoiseCovariance(10.0, 1.0), 0)

