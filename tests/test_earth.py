"""Closed-form checks of fogcompass.model.earth."""

import math

import numpy as np
import pytest

from fogcompass.model import earth, site, units


def test_earth_rate_constant_and_ned_components():
    """U = 7.292115e-5 rad/s = 15.04107 deg/h (WGS-84); omega_ie^n = U [cos, 0, -sin]."""
    assert earth.EARTH_RATE / units.DEG_PER_H == pytest.approx(15.04107, abs=5e-6)
    lat = site.latitude()
    w = earth.earth_rate_ned(lat)
    assert w == pytest.approx([earth.EARTH_RATE * math.cos(lat), 0.0, -earth.EARTH_RATE * math.sin(lat)], rel=1e-15)
    assert earth.earth_rate_ned([0.0, 0.5]).shape == (2, 3)


def test_normal_gravity_wgs84_equator_and_pole():
    """NIMA TR8350.2 Table 3.4: gamma_e = 9.7803253359, gamma_p = 9.8321849378 m/s^2."""
    assert earth.normal_gravity(0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert earth.normal_gravity(math.pi / 2) == pytest.approx(9.8321849378, abs=1e-9)
    # free-air gradient about -3.086e-6 s^-2 near the surface
    dg = earth.normal_gravity(0.7, 100.0) - earth.normal_gravity(0.7, 0.0)
    assert dg == pytest.approx(-3.086e-4, rel=0.01)


def test_normal_gravity_rejects_nan():
    with pytest.raises(ValueError, match="latitude must be finite"):
        earth.normal_gravity(float("nan"))


@pytest.mark.parametrize("roll,pitch,heading", [(0, 0, 0), (0.1, -0.2, 2.5), (-0.4, 0.3, 5.9)])
def test_dcm_orthonormal_and_euler_round_trip(roll, pitch, heading):
    c = earth.dcm_body_to_nav(roll, pitch, heading)
    assert c @ c.T == pytest.approx(np.eye(3), abs=1e-15)
    assert np.linalg.det(c) == pytest.approx(1.0, abs=1e-15)
    e = earth.euler_from_dcm(c)
    assert (e.roll, e.pitch, e.heading) == pytest.approx((roll, pitch, heading), abs=1e-14)


def test_dcm_axes_follow_the_sign_conventions():
    """Heading 90 deg: body x points east; pitch up: x points up (-down); roll: y points down."""
    assert earth.dcm_body_to_nav(0, 0, math.pi / 2)[:, 0] == pytest.approx([0, 1, 0], abs=1e-15)
    assert earth.dcm_body_to_nav(0, 0.3, 0)[2, 0] == pytest.approx(-math.sin(0.3))
    assert earth.dcm_body_to_nav(0.3, 0, 0)[2, 1] == pytest.approx(math.sin(0.3))


@pytest.mark.parametrize("heading_deg", range(0, 360, 30))
@pytest.mark.parametrize("pitch_deg", [0.0, 5.0, -12.0])
def test_ideal_imu_x_gyro_matches_eq9(heading_deg, pitch_deg):
    """x gyro = U cos(theta) cos(lat) cos(psi) + U sin(theta) sin(lat) (DESIGN.md, the paper's eq. 9)."""
    lat = site.latitude()
    psi, theta = math.radians(heading_deg), math.radians(pitch_deg)
    imu = earth.ideal_imu(lat, 0.0, theta, psi)
    u = earth.EARTH_RATE
    expected = u * math.cos(theta) * math.cos(lat) * math.cos(psi) + u * math.sin(theta) * math.sin(lat)
    assert imu.gyro[0] == pytest.approx(expected, rel=1e-12, abs=1e-20)
    assert np.linalg.norm(imu.gyro) == pytest.approx(u, rel=1e-14)
    assert np.linalg.norm(imu.accel) == pytest.approx(earth.normal_gravity(lat), rel=1e-14)


def test_ideal_imu_level_reads_minus_g_on_z_and_adds_body_rate():
    lat = math.radians(45.0)
    imu = earth.ideal_imu(lat, 0.0, 0.0, 0.0, body_rate=[0.0, 0.0, 0.01])
    assert imu.accel == pytest.approx([0.0, 0.0, -earth.normal_gravity(lat)], abs=1e-15)
    assert imu.gyro == pytest.approx([earth.EARTH_RATE * math.cos(lat), 0.0, 0.01 - earth.EARTH_RATE * math.sin(lat)])
    # nose-up pitch: accelerometer x reads +g sin(theta)
    tilted = earth.ideal_imu(lat, 0.0, 0.1, 1.0)
    assert tilted.accel[0] == pytest.approx(earth.normal_gravity(lat) * math.sin(0.1), rel=1e-14)
