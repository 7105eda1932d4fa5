"""Tests of the FOG/IMU noise model (fogcompass.model.noise)."""

import dataclasses
import math

import numpy as np
import pytest

from fogcompass.model import earth, noise, site, units
from fogcompass.model.noise import AccelNoise, GyroNoise, ImuModel, ImuProfile

LAT = site.latitude()


def _static_truth(n, heading=0.3):
    t = earth.ideal_imu(LAT, 0.0, 0.0, heading)
    return np.tile(t.gyro, (n, 1)), np.tile(t.accel, (n, 1))


def test_ideal_profile_reads_exact_earth_rate_and_gravity():
    """A noise-free IMU at a known attitude reads the exact Earth rate and gravity."""
    rec = noise.simulate_static(noise.get_profile("ideal"), 10.0, 100.0, LAT, heading=math.radians(40.0),
                                pitch=math.radians(2.0), roll=math.radians(-1.0), rng=1)
    truth = earth.ideal_imu(LAT, math.radians(-1.0), math.radians(2.0), math.radians(40.0))
    assert rec.gyro.shape == (1000, 3)
    assert np.array_equal(rec.gyro, np.tile(truth.gyro, (1000, 1)))
    assert np.array_equal(rec.accel, np.tile(truth.accel, (1000, 1)))
    assert rec.time_s[1] - rec.time_s[0] == pytest.approx(0.01)


def test_profiles_exist_and_imu500_uses_the_stated_arw_reading():
    assert {"imu500", "ideal", "kvh1750", "imu500-white"} <= set(noise.profile_names())
    p = noise.get_profile("imu500")
    assert p.gyro[0].arw_deg_sqrt_h == pytest.approx(0.8523 / 60.0)
    assert p.gyro[0].ma1_theta == 0.0576
    assert p.gyro[0].bias_instability_deg_h == 0.0576


def test_imu500_allan_curve_reads_the_papers_bias_instability_with_the_minimum_at_20_min():
    """Closed form (white + Gauss-Markov flicker + RRW): the minimum of the imu500 Allan curve over 0.664 is the
    paper's raw 0.0781 deg/h (Table 3) and lies at 20 min; the coefficient 0.0781 itself would read 0.0944."""
    g = noise.get_profile("imu500").gyro[0]
    taus = np.geomspace(1.0, 2e4, 4000)
    adev = np.sqrt(noise.allan_variance_of(g, taus))
    k = int(np.argmin(adev))
    assert adev[k] / 0.6643 / units.DEG_PER_H == pytest.approx(0.0781, rel=0.005)
    assert taus[k] == pytest.approx(1200.0, rel=0.05)
    literal = np.sqrt(noise.allan_variance_of(dataclasses.replace(g, bias_instability_deg_h=0.0781), taus))
    assert literal.min() / 0.6643 / units.DEG_PER_H == pytest.approx(0.0944, rel=0.005)
    with pytest.raises(ValueError, match="profile must be one of .*'nope'"):
        noise.get_profile("nope")


def test_same_seed_same_output_and_block_split_invariance():
    """Blocks of any size concatenate to the one-block realisation for the same seed."""
    prof = noise.get_profile("imu500").with_gyro(turn_on_bias_sigma_deg_h=0.1, warmup_drift_deg_h=0.5,
                                                 rate_ramp_deg_h_h=0.01)
    g, a = _static_truth(5000)
    whole = ImuModel(prof, 100.0, np.random.default_rng(7)).generate(g, a)
    model = ImuModel(prof, 100.0, np.random.default_rng(7))
    parts = [model.generate(g[i:j], a[i:j]) for i, j in [(0, 1), (1, 1000), (1000, 1001), (1001, 5000)]]
    assert np.allclose(np.concatenate([p.gyro for p in parts]), whole.gyro, rtol=0, atol=1e-18)
    assert np.array_equal(np.concatenate([p.accel for p in parts]), whole.accel)
    assert np.array_equal(np.concatenate([p.time_s for p in parts]), whole.time_s)
    other = ImuModel(prof, 100.0, np.random.default_rng(8)).generate(g, a)
    assert not np.allclose(other.gyro, whole.gyro)


def test_state_export_restore_repeats_bit_for_bit():
    prof = noise.get_profile("imu500").with_gyro(quantization_arcsec=0.05)
    g, a = _static_truth(3000)
    model = ImuModel(prof, 100.0, 11)
    model.generate(g[:1000], a[:1000])
    state = model.get_state()
    first = model.generate(g[1000:], a[1000:])
    model.set_state(state)
    again = model.generate(g[1000:], a[1000:])
    assert np.array_equal(first.gyro, again.gyro)
    assert np.array_equal(first.accel, again.accel)
    assert model.samples_generated == 3000


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_white_ma1_level_and_acf1(seed):
    """sigma_e = N sqrt(fs)/(1+theta); ACF(1) = theta/(1+theta^2) (eq. 3); within 4 standard errors."""
    prof = noise.get_profile("imu500-white")
    n = 200_000
    g, a = _static_truth(n)
    rec = ImuModel(prof, 100.0, np.random.default_rng(seed)).generate(g, a)
    x = rec.gyro[:, 0] - g[0, 0]
    theta = 0.0576
    sigma_e = 0.8523 / 60 * units.DEG_PER_SQRT_H * 10.0 / (1 + theta)
    expected_std = sigma_e * math.sqrt(1 + theta**2)
    assert x.std() == pytest.approx(expected_std, rel=4 * math.sqrt(0.5 / n) * 1.1)
    r1 = np.dot(x[1:] - x.mean(), x[:-1] - x.mean()) / np.dot(x - x.mean(), x - x.mean())
    assert r1 == pytest.approx(theta / (1 + theta**2), abs=4 / math.sqrt(n))


@pytest.mark.parametrize("seed", [4, 5, 6, 7])
def test_low_frequency_level_is_the_arw_that_was_set(seed):
    """The mean of m samples has std N/sqrt(T): the ARW set is the Allan (low-frequency) level."""
    prof = noise.get_profile("imu500-white")
    n, m = 400_000, 400  # blocks of 4 s at 100 Hz
    g, a = _static_truth(n)
    rec = ImuModel(prof, 100.0, np.random.default_rng(seed)).generate(g, a)
    means = (rec.gyro[:, 1] - g[0, 1]).reshape(-1, m).mean(axis=1)
    expected = 0.8523 / 60 * units.DEG_PER_SQRT_H / math.sqrt(m / 100.0)
    k = n // m
    assert means.std() == pytest.approx(expected, rel=4 * math.sqrt(0.5 / k))


@pytest.mark.parametrize("tau_min,tau_max", [(10.0, 1e4), (10.0, 2000.0), (100.0, 3000.0), (1.0, 1e5), (3.0, 9.0)])
def test_flicker_components_give_the_flat_allan_floor_over_the_range(tau_min, tau_max):
    """Closed form: the Allan variance of the Gauss-Markov sum (El-Sheimy et al. 2008) is 0.664 B within
    2.5 % for every tau in the range; equal variances on the same grid sag to < 0.8 at the ends."""
    b = 1e-6
    comps = noise.flicker_components(b, tau_min, tau_max)
    assert comps.correlation_times_s[0] == pytest.approx(tau_min / 1.89)
    assert comps.correlation_times_s[-1] == pytest.approx(tau_max / 1.89)
    assert np.all(comps.sigma > 0)
    taus = np.geomspace(tau_min, tau_max, 400)
    adev = np.sqrt(sum(noise.gm_allan_variance(s * s, t, taus)
                       for s, t in zip(comps.sigma, comps.correlation_times_s)))
    floor = math.sqrt(2.0 * math.log(2.0) / math.pi) * b
    assert np.all(np.abs(adev / floor - 1.0) < 0.025)
    if tau_max / tau_min > 100:
        grid = np.geomspace(tau_min / 1.89, tau_max / 1.89, int(math.ceil(math.log10(tau_max / tau_min) * 3)) + 1)
        equal = b * math.sqrt(math.log(grid[1] / grid[0]) / math.pi)
        sag = np.sqrt(sum(noise.gm_allan_variance(equal**2, t, taus[[0, -1]]) for t in grid)) / floor
        assert np.all(sag < 0.8)


def test_gm_allan_variance_peaks_at_1_89_t():
    taus = np.geomspace(0.1, 100.0, 20001)
    av = noise.gm_allan_variance(1.0, 1.0, taus)
    assert taus[np.argmax(av)] == pytest.approx(1.89, rel=0.01)
    assert math.sqrt(av.max()) == pytest.approx(0.618, abs=1e-3)  # the peak quoted in IEEE Std 952-era literature


def test_deterministic_terms_turn_on_warmup_ramp_scale_misalignment():
    prof = ImuProfile(
        name="t", description="deterministic terms",
        gyro=(GyroNoise(bias_deg_h=1.0, warmup_drift_deg_h=2.0, warmup_time_constant_s=10.0,
                        rate_ramp_deg_h_h=3600.0, scale_factor_ppm=1000.0),) * 3,
        accel=(AccelNoise(bias_m_s2=0.01, scale_factor_ppm=-500.0),) * 3,
        gyro_misalignment_mrad=((0, 1.0, 0), (0, 0, 0), (0, 0, 0)),
    )
    n = 1000
    g = np.tile([1e-3, 2e-3, 0.0], (n, 1))
    a = np.tile([0.0, 0.0, -9.8], (n, 1))
    rec = ImuModel(prof, 10.0, 0).generate(g, a)
    t = np.arange(n) / 10.0
    dh = units.DEG_PER_H
    expected_x = 1.001 * 1e-3 + 1e-3 * 2e-3 + 1.0 * dh + 2.0 * dh * np.exp(-t / 10.0) + 1.0 * dh * t
    assert rec.gyro[:, 0] == pytest.approx(expected_x, rel=1e-12)
    assert rec.accel[:, 2] == pytest.approx(-9.8 * (1 - 5e-4) + 0.01, rel=1e-14)


def test_turn_on_bias_is_random_per_power_on_and_seeded():
    prof = noise.get_profile("ideal").with_gyro(turn_on_bias_sigma_deg_h=1.0)
    g, a = _static_truth(10)
    biases = np.array([ImuModel(prof, 10.0, np.random.default_rng(s)).generate(g, a).gyro[0] - g[0]
                       for s in range(400)]) / units.DEG_PER_H
    assert biases.std() == pytest.approx(1.0, rel=0.15)
    again = ImuModel(prof, 10.0, np.random.default_rng(3)).generate(g, a).gyro[0] - g[0]
    assert again / units.DEG_PER_H == pytest.approx(biases[3], rel=1e-12)


def test_quantization_conserves_angle():
    """Quantised output integrates to the true angle within half a step (step = sqrt(12) Q) at every sample."""
    q_arcsec = 2.0
    prof = noise.get_profile("ideal").with_gyro(quantization_arcsec=q_arcsec)
    n, fs = 5000, 100.0
    g = np.tile([3e-5, -1e-5, 7e-6], (n, 1))
    rec = ImuModel(prof, fs, 0).generate(g, np.zeros((n, 3)))
    q = q_arcsec * units.ARCSEC * math.sqrt(12.0)
    out_angle = np.cumsum(rec.gyro, axis=0) / fs
    true_angle = np.cumsum(g, axis=0) / fs
    assert np.all(np.abs(out_angle - true_angle) <= q / 2 + 1e-15)
    steps = rec.gyro / fs / q
    assert np.allclose(steps, np.round(steps), atol=1e-6)


def test_bad_parameters_name_the_field():
    with pytest.raises(ValueError, match=r"GyroNoise.ma1_theta must satisfy \|theta\| < 1.*1.2"):
        GyroNoise(ma1_theta=1.2)
    with pytest.raises(ValueError, match="GyroNoise.arw_deg_sqrt_h must be >= 0, got -1"):
        GyroNoise(arw_deg_sqrt_h=-1.0)
    with pytest.raises(ValueError, match="GyroNoise.bias_deg_h must be a finite number, got nan"):
        GyroNoise(bias_deg_h=float("nan"))
    with pytest.raises(ValueError, match="sample_rate_hz must be a finite number > 0, got 0"):
        ImuModel(noise.get_profile("ideal"), 0, 1)
    with pytest.raises(ValueError, match=r"rng must be an integer seed 0 .. 2\*\*64-1, a numpy.random.Generator or a CounterRng"):
        ImuModel(noise.get_profile("ideal"), 10.0, "x")
    with pytest.raises(ValueError, match="zero diagonal"):
        dataclasses.replace(noise.get_profile("ideal"), gyro_misalignment_mrad=((1, 0, 0), (0, 0, 0), (0, 0, 0)))
    model = ImuModel(noise.get_profile("ideal"), 10.0, 1)
    bad = np.zeros((5, 3))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"true_gyro must be finite; row 2"):
        model.generate(bad, np.zeros((5, 3)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_white_flicker_rrw_read_back_from_allan(seed):
    """White + flicker + RRW through the Allan read-offs give the terms that were set.

    Terms are placed a decade or more apart (1 Hz, 2e6 s): ARW dominates tau < 30 s,
    the flicker floor 0.664 B is flat for 100..3000 s, RRW dominates tau > 1e4 s.
    Tolerances (from six seeds of the same set-up: ARW +2 %, B -3..+1 %, K -8..+14 %):
    ARW 5 % (the flicker floor lifts the white line slightly), B 10 % (min/0.664 of a
    noisy floor reads low), RRW 25 % (few independent averages at tau > 1e4 s).
    """
    from fogcompass.model.allan import overlapping_adev, read_noise_terms

    arw, b, k = 1.0 / 60.0, 0.2, 0.178
    prof = ImuProfile(name="t", description="white + flicker + RRW",
                      gyro=(GyroNoise(arw_deg_sqrt_h=arw, bias_instability_deg_h=b, flicker_tau_min_s=100.0,
                                      flicker_tau_max_s=3000.0, rrw_deg_h_sqrt_h=k),) * 3)
    errors = ImuModel(prof, 1.0, np.random.default_rng(seed)).gyro_errors(2_000_000)
    terms = read_noise_terms(overlapping_adev(errors[:, 0], 1.0, taus="octave"))
    assert terms.arw.value / units.DEG_PER_SQRT_H == pytest.approx(arw, rel=0.05)
    assert terms.bias_instability.value / units.DEG_PER_H == pytest.approx(b, rel=0.10)
    assert terms.rrw.value / units.DEG_PER_H_PER_SQRT_H == pytest.approx(k, rel=0.25)
    assert terms.bias_instability.tau_min_s >= 30 and terms.bias_instability.tau_max_s <= 10_000
