"""Inertial-frame alignment on a swaying base: closed-form pieces, noise-free sway, static accuracy class, errors."""

import math

import numpy as np
import pytest

from fogcompass.model import site, units
from fogcompass.model.angles import wrap
from fogcompass.model.earth import EARTH_RATE, dcm_body_to_nav, ideal_imu, normal_gravity
from fogcompass.model.evaluation import heading_bound
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.platform import PlatformConfig, platform_motion
from fogcompass.model.swaying import (
    WHITE_NOISE_FACTOR,
    WHITE_NOISE_FACTOR_NO_OFFSET,
    inertial_alignment,
    inertial_alignment_curve,
    inertial_gravity_velocity,
    nav_to_inertial,
    solve_wahba,
    strapdown_integrals,
)

LAT = site.latitude()
FS = 100.0
LIGHT = ((2.0, 1.0, 0.5), (8.0, 6.0, 15.0))
MODERATE = ((5.0, 2.0, 1.0), (10.0, 7.0, 20.0))


def _sway_record(heading_deg, sea, duration_s, profile="ideal", seed=0, phase=(0.3, 1.1, 2.0), surge=None):
    amp, per = sea
    cfg = PlatformConfig(mode="sway", heading=math.radians(heading_deg),
                         sway_amplitude=tuple(math.radians(a) for a in amp), sway_period_s=per, sway_phase=phase)
    n = int(round(duration_s * FS))
    t = (np.arange(n) + 0.5) / FS  # mid-sample: the sample is the mean over its interval
    m = platform_motion(cfg, t)
    truth = ideal_imu(LAT, m.roll, m.pitch, m.heading, m.body_rate)
    accel = truth.accel
    if surge is not None:  # horizontal oscillation of amplitude A [m], period P [s], along north, phase 1 rad
        a_amp, period = surge
        w = 2 * math.pi / period
        a_n = np.zeros((n, 3))
        a_n[:, 0] = -a_amp * w * w * np.sin(w * t + 1.0)
        c_nb = np.swapaxes(dcm_body_to_nav(m.roll, m.pitch, m.heading), -1, -2)
        accel = accel + np.einsum("nij,nj->ni", c_nb, a_n)
    rec = ImuModel(get_profile(profile), FS, np.random.default_rng(seed)).generate(truth.gyro, accel)
    return rec, cfg


def test_nav_to_inertial_matches_the_earth_rate():
    """d/dt C_n^i0 = C_n^i0 [omega_ie^n x] at t = 0, and the Earth axis is fixed."""
    h = 1.0
    c = nav_to_inertial(LAT, h)
    w = EARTH_RATE * np.array([math.cos(LAT), 0.0, -math.sin(LAT)])
    skew = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    np.testing.assert_allclose((c - np.eye(3)) / h, skew, atol=1e-8)  # second order (U h)^2 / 2 = 2.7e-9
    np.testing.assert_allclose(c @ w, w, atol=1e-20)
    np.testing.assert_allclose(nav_to_inertial(LAT, [0.0, 3600.0])[0], np.eye(3), atol=0)


def test_inertial_gravity_velocity_is_the_integral_of_the_rotating_gravity():
    t = np.linspace(0.0, 900.0, 9001)
    g = normal_gravity(LAT)
    f = nav_to_inertial(LAT, t) @ np.array([0.0, 0.0, -g])
    trapz = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t)[:, None], axis=0)])
    np.testing.assert_allclose(inertial_gravity_velocity(LAT, t, g), trapz, atol=1e-6)
    # east-going drift g U cos(lat) t^2 / 2 to first order
    v = inertial_gravity_velocity(LAT, [600.0], g)[0]
    assert v[1] == pytest.approx(g * EARTH_RATE * math.cos(LAT) * 600.0**2 / 2, rel=1e-3)


def test_solve_wahba_recovers_a_rotation():
    rng = np.random.default_rng(1)
    c_true = dcm_body_to_nav(0.1, -0.2, 2.0)
    body = rng.normal(size=(10, 3))
    c = solve_wahba(body @ c_true.T, body)
    np.testing.assert_allclose(c, c_true, atol=1e-12)
    assert np.linalg.det(c) == pytest.approx(1.0)


def test_strapdown_constant_rate_is_exact():
    """A constant rate about a fixed axis: the quaternion is exact, whatever the step count."""
    rate = np.array([0.01, -0.02, 0.03])
    rec = strapdown_integrals(np.tile(rate, (1000, 1)), np.zeros((1000, 3)), 100.0)
    angle = rate * 10.0
    th = np.linalg.norm(angle)
    expected = np.concatenate([[math.cos(th / 2)], math.sin(th / 2) * angle / th])
    np.testing.assert_allclose(rec.quaternion[-1], expected, atol=1e-13)


@pytest.mark.parametrize("heading_deg", [0.0, 30.0, 135.0, 250.0])
@pytest.mark.parametrize("sea", [LIGHT, MODERATE], ids=["light", "moderate"])
def test_noise_free_sway_gives_the_true_heading(heading_deg, sea):
    """Noise-free IMU on a swaying base: heading at the end of the window to 0.1 arcsec, attitude too."""
    rec, cfg = _sway_record(heading_deg, sea, 600.0)
    curve = inertial_alignment_curve(rec.gyro, rec.accel, FS, LAT, [120.0, 300.0, 600.0])
    truth = platform_motion(cfg, curve.times_s)
    assert np.max(np.abs(wrap(curve.heading - truth.heading))) < 0.1 * units.ARCSEC
    assert np.max(np.abs(curve.roll - truth.roll)) < 0.1 * units.ARCSEC
    assert np.max(np.abs(curve.pitch - truth.pitch)) < 0.1 * units.ARCSEC
    start = platform_motion(cfg, [0.0])
    assert np.max(np.abs(wrap(curve.initial_heading - start.heading[0]))) < 0.1 * units.ARCSEC
    one = inertial_alignment(rec.gyro, rec.accel, FS, LAT, 300.0)
    assert one.heading == pytest.approx(curve.heading[1], abs=1e-15)
    np.testing.assert_allclose(one.dcm_body_to_nav,
                               dcm_body_to_nav(truth.roll[1], truth.pitch[1], truth.heading[1]), atol=1e-6)


def test_uncompensated_integration_is_worse_but_close():
    rec, cfg = _sway_record(30.0, MODERATE, 300.0)
    exact = inertial_alignment(rec.gyro, rec.accel, FS, LAT)
    plain = inertial_alignment(rec.gyro, rec.accel, FS, LAT, compensate=False)
    truth = platform_motion(cfg, [300.0]).heading[0]
    assert abs(wrap(exact.heading - truth)) < abs(wrap(plain.heading - truth)) + 1e-9
    assert abs(wrap(exact.heading - truth)) < 0.1 * units.ARCSEC
    assert abs(wrap(plain.heading - truth)) < 2 * units.ARCMIN


def test_static_base_is_in_the_static_accuracy_class():
    """Seeded: 120 static imu500-white runs of 5 min; RMS within [1.0, 1.4] x the static GLS bound
    (the linearised white-noise factor is sqrt(10/7) = 1.195; 120 runs give the RMS to about 7 %)."""
    prof = get_profile("imu500-white")
    errs = []
    for seed in range(120):
        psi = math.radians(45.0 * (seed % 8))
        truth = ideal_imu(LAT, 0.0, 0.0, psi)
        rec = ImuModel(prof, FS, np.random.default_rng(seed)).generate(np.tile(truth.gyro, (30000, 1)),
                                                                        np.tile(truth.accel, (30000, 1)))
        errs.append(wrap(inertial_alignment(rec.gyro, rec.accel, FS, LAT).heading - psi))
    rms = math.sqrt(np.mean(np.square(errs)))
    bound = heading_bound(prof, LAT, 0.5, 0.0, 0.0, FS, [300.0])[0]
    assert 1.0 < rms / bound < 1.4
    assert WHITE_NOISE_FACTOR == pytest.approx(1.195, abs=1e-3)
    assert WHITE_NOISE_FACTOR_NO_OFFSET == pytest.approx(1.158, abs=1e-3)


def test_velocity_offset_removes_the_initial_surge_velocity():
    """Noise-free sway plus a 0.5 m / 12 s surge: with the offset the heading is right to 0.5 arcmin at 5 min;
    the published form (no offset) is off by the initial velocity's 1/T^2 effect (tens of arcmin)."""
    rec, cfg = _sway_record(30.0, MODERATE, 300.0, surge=(0.5, 12.0))
    truth = platform_motion(cfg, [300.0]).heading[0]
    with_offset = inertial_alignment(rec.gyro, rec.accel, FS, LAT)
    without = inertial_alignment(rec.gyro, rec.accel, FS, LAT, velocity_offset=False)
    assert abs(wrap(with_offset.heading - truth)) < 0.5 * units.ARCMIN
    assert abs(wrap(without.heading - truth)) > 5 * units.ARCMIN
    assert with_offset.residual_rms < without.residual_rms


def test_sway_does_not_change_the_noise_error():
    """Seeded: same noise with and without moderate sway: heading errors agree to 6 % + 2 arcmin per run
    (the sway changes how body-axis noise projects onto north/east: over 20 seeds the difference has an
    RMS of 0.52 arcmin against errors of 26 arcmin RMS; 2 arcmin is about 4 of its sigma)."""
    for seed in range(5):
        a, cfg = _sway_record(60.0, MODERATE, 300.0, profile="imu500", seed=seed)
        b, cfg0 = _sway_record(60.0, ((0.0, 0.0, 0.0), MODERATE[1]), 300.0, profile="imu500", seed=seed)
        ea = wrap(inertial_alignment(a.gyro, a.accel, FS, LAT).heading - platform_motion(cfg, [300.0]).heading[0])
        eb = wrap(inertial_alignment(b.gyro, b.accel, FS, LAT).heading - platform_motion(cfg0, [300.0]).heading[0])
        assert abs(ea - eb) < 0.06 * abs(eb) + 2.0 * units.ARCMIN


@pytest.mark.parametrize("call, message", [
    (lambda g, a: inertial_alignment(g[:, :2], a, FS, LAT), r"gyro must have shape \(n, 3\)"),
    (lambda g, a: inertial_alignment(g, a[:-1], FS, LAT), "accel must have the shape of gyro"),
    (lambda g, a: inertial_alignment(np.where(np.arange(len(g))[:, None] == 7, np.nan, g), a, FS, LAT),
     r"gyro sample 7 \(axis x\) is nan"),
    (lambda g, a: inertial_alignment(g, a, 0.0, LAT), "sample_rate_hz must be a finite number > 0"),
    (lambda g, a: inertial_alignment(g, a, FS, math.radians(85.0)), "latitude_deg = 85"),
    (lambda g, a: inertial_alignment_curve(g, a, FS, LAT, [100.0]), r"times_s must lie in \[3, 10\] s"),
    (lambda g, a: inertial_alignment_curve(g, a, FS, LAT, [1.0]), r"times_s must lie in"),
    (lambda g, a: inertial_alignment_curve(g, a, FS, LAT, [5.0], vector_interval_s=0.0),
     "vector_interval_s must be a finite number > 0"),
    (lambda g, a: inertial_alignment_curve(g, a, FS, LAT, [5.0], vector_interval_s=0.001),
     "shorter than one sample"),
])
def test_bad_input_is_named(call, message):
    rec, _ = _sway_record(10.0, LIGHT, 10.0)
    with pytest.raises(ValueError, match=message):
        call(rec.gyro, rec.accel)


def test_solve_wahba_with_offset_recovers_rotation_and_ignores_a_translation():
    rng = np.random.default_rng(2)
    c_true = dcm_body_to_nav(-0.3, 0.1, 4.0)
    body = rng.normal(size=(8, 3))
    c = solve_wahba(body @ c_true.T + np.array([5.0, -2.0, 1.0]), body, offset=True)
    np.testing.assert_allclose(c, c_true, atol=1e-12)


def test_wahba_errors():
    with pytest.raises(ValueError, match="at least 2 vector pairs"):
        solve_wahba([[1.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="nearly\\) parallel"):
        solve_wahba([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="must both have shape"):
        solve_wahba(np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="weights must be 2 finite non-negative"):
        solve_wahba(np.eye(3)[:2], np.eye(3)[:2], weights=[1.0, -1.0])
    with pytest.raises(ValueError, match="with an offset needs at least 3 vector pairs"):
        solve_wahba(np.eye(3)[:2], np.eye(3)[:2], offset=True)
