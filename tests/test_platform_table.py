"""A table on the platform (model/platform.py with a model/table.py schedule): the IMU's attitude and rate."""

import math

import numpy as np
import pytest

from fogcompass.model import site
from fogcompass.model.earth import ideal_imu
from fogcompass.model.platform import PlatformConfig, PlatformMode, platform_motion
from fogcompass.model.table import TableKind, TableSchedule

LAT = site.latitude()
DEG = math.radians
SCHEDULES = {
    "4-position": TableSchedule(TableKind.POSITIONS, positions=4, dwell_s=10.0, slew_rate=DEG(10.0)),
    "continuous": TableSchedule(TableKind.CONTINUOUS, rate=DEG(-7.5)),
    "user": TableSchedule(TableKind.USER, points=((0.0, 0.0), (8.0, DEG(200.0)), (20.0, DEG(-45.0)))),
}


def _rz(theta):
    c, s = np.cos(theta), np.sin(theta)
    r = np.zeros(theta.shape + (3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1], r[..., 2, 2] = c, -s, s, c, 1.0
    return r


@pytest.mark.parametrize("name", SCHEDULES)
def test_on_a_level_vehicle_the_imu_heading_is_the_vehicle_heading_plus_the_table_angle(name):
    """theta clockwise seen from above adds to the heading; roll and pitch stay 0; the outputs carry theta
    (unwrapped) and the vehicle heading."""
    sched = SCHEDULES[name]
    t = np.linspace(0.0, 60.0, 601)
    m = platform_motion(PlatformConfig(heading=DEG(300.0), table=sched), t)
    theta = sched.angle(t)
    assert np.array_equal(m.table_angle, theta)
    assert np.array_equal(m.vehicle_heading, np.full(t.size, DEG(300.0)))
    diff = (m.heading - DEG(300.0) - theta + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(diff)) < 1e-12
    assert np.all((m.heading >= 0) & (m.heading < 2 * math.pi))
    assert np.max(np.abs(m.roll)) < 1e-12 and np.max(np.abs(m.pitch)) < 1e-12
    assert np.max(np.abs(m.body_rate[:, :2])) < 1e-15
    assert np.array_equal(m.body_rate[:, 2], sched.rate_at(t))


@pytest.mark.parametrize("mode", [PlatformMode.STATIC, PlatformMode.SWAY])
@pytest.mark.parametrize("name", SCHEDULES)
def test_ideal_imu_of_the_composed_motion_is_the_vehicle_reading_turned_by_the_table(name, mode):
    """On a tilted (and, for sway, moving) vehicle, ideal_imu of the IMU's attitude and body rate equals
    ``Rz(theta)^T`` times the vehicle's own ideal reading plus ``[0, 0, theta']`` (gyro) and ``Rz(theta)^T`` times
    the vehicle's specific force (accel) -- to 1e-15 rad/s and 1e-12 m/s^2 (rounding of the Euler round trip)."""
    sched = SCHEDULES[name]
    t = np.linspace(0.0, 40.0, 401)
    base = dict(mode=mode, heading=DEG(40.0), roll=DEG(3.0), pitch=DEG(-2.0))
    vehicle = platform_motion(PlatformConfig(**base), t)
    imu = platform_motion(PlatformConfig(**base, table=sched), t)
    v = ideal_imu(LAT, vehicle.roll, vehicle.pitch, vehicle.heading, vehicle.body_rate)
    b = ideal_imu(LAT, imu.roll, imu.pitch, imu.heading, imu.body_rate)
    rz_t = np.swapaxes(_rz(sched.angle(t)), -1, -2)
    want_gyro = np.einsum("nij,nj->ni", rz_t, v.gyro)
    want_gyro[:, 2] += sched.rate_at(t)
    assert np.max(np.abs(b.gyro - want_gyro)) < 1e-15
    assert np.max(np.abs(b.accel - np.einsum("nij,nj->ni", rz_t, v.accel))) < 1e-12
    assert np.array_equal(imu.vehicle_heading, vehicle.heading)
    # the IMU's own roll and pitch change as it turns on the tilted vehicle (it is not the vehicle's)
    if sched.turns:
        assert np.ptp(imu.roll) > DEG(1.0)


@pytest.mark.parametrize("mode", list(PlatformMode))
def test_no_table_and_a_static_table_give_the_old_output_bit_for_bit(mode):
    """table None and TableSchedule() (static) give the same arrays, bit for bit, with a zero table angle and the
    vehicle heading equal to the heading."""
    t = np.linspace(0.0, 400.0, 4001)
    cfg = dict(mode=mode, heading=0.7, roll=0.02, pitch=-0.01, dwell_s=20.0)
    a = platform_motion(PlatformConfig(**cfg), t)
    b = platform_motion(PlatformConfig(**cfg, table=TableSchedule()), t)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    assert np.array_equal(a.table_angle, np.zeros(t.size)) and np.array_equal(a.vehicle_heading, a.heading)


@pytest.mark.parametrize("mode,t,want", [
    (PlatformMode.TURNTABLE, [0.0, 21.3, 123.4],
     ([0.02] * 3, [-0.01] * 3, [0.7, 0.8620441129477054, 1.5726646259971648],
      [[0.0, 0.0, 0.0], [0.0008997046284311198, 0.0017992293219345043, 0.0899494709147038], [0.0, 0.0, 0.0]])),
    (PlatformMode.SWAY, [0.0, 1.7, 123.4],
     ([0.02, 0.053942113316589255, 0.03584725798645919], [-0.01, 0.007071896203287813, -0.0170988936101815],
      [0.7, 0.7057021704699986, 0.7086330297045449],
      [[0.027452121261946384, 0.018346489551843096, 0.0032889787127880097],
       [0.006380468527149051, -0.0036452956163279433, 0.0029679138760610444],
       [-0.024418319508639173, -0.016667049480954196, 0.0011319824683893812]])),
])
def test_motion_without_a_table_equals_the_pre_table_reference(mode, t, want):
    """Reference: ``platform_motion`` of the commit before the table existed (934e86a, model/platform.py), run on
    heading 0.7, roll 0.02, pitch -0.01 rad, dwell 20 s; its printed floats, compared exactly."""
    m = platform_motion(PlatformConfig(mode=mode, heading=0.7, roll=0.02, pitch=-0.01, dwell_s=20.0), np.array(t))
    roll, pitch, heading, rate = want
    assert m.roll.tolist() == roll and m.pitch.tolist() == pitch and m.heading.tolist() == heading
    assert m.body_rate.tolist() == rate


def test_table_must_be_a_schedule():
    with pytest.raises(ValueError, match=r"table must be a TableSchedule or None, got 'positions'"):
        PlatformConfig(table="positions")
