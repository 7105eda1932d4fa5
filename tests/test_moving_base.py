"""The swaying gyrocompass (fogcompass.model.moving_base) and the increments it integrates (model.strapdown).

The increments of any block size compose to the sample-by-sample strapdown integration; the filter gives the
same heading whatever block size feeds it; on the IMO dynamic test motion (5 deg / 6 s roll, heave, surge, a
2.3 m lever arm) it finds north with a sigma its errors respect; a base that gets under way breaks its model
(sigma infinite, not valid); bad input is refused without changing the state; the state round-trips.
"""

import math

import numpy as np
import pytest

from fogcompass.model import moving_base as mb
from fogcompass.model.earth import EARTH_RATE
from fogcompass.model.noise import get_profile
from fogcompass.model.strapdown import CARRY_SIZE, Increments, compose, increments
from fogcompass.model.swaying import inertial_gravity_velocity, strapdown_integrals
from scenarios.imo_dynamic import LAT_DEG, record

LAT = math.radians(LAT_DEG)
FS = 100.0
PROFILE = get_profile("imu500")


def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _swaying_imu(n, rng):
    t = (np.arange(n) + 0.5) / FS
    gyro = np.stack([0.09 * np.sin(2 * math.pi * t / 6), 0.05 * np.cos(2 * math.pi * t / 7.5),
                     0.01 * np.sin(2 * math.pi * t / 20)], axis=1) + rng.normal(0, 1e-4, (n, 3))
    accel = np.stack([0.2 * np.cos(t), 0.1 * np.sin(2 * t), -9.78 + 0.1 * np.sin(t)], axis=1)
    return gyro, accel


def _blocks(gyro, accel, m):
    c = np.zeros(CARRY_SIZE)
    return np.array([increments(gyro[i:i + m], accel[i:i + m], FS, c) for i in range(0, gyro.shape[0], m)])


@pytest.mark.parametrize("m", [1, 7, 100])
def test_increments_of_any_block_compose_to_the_strapdown_integration(m):
    gyro, accel = _swaying_imu(1400, np.random.default_rng(5))
    ref = strapdown_integrals(gyro, accel, FS)
    q, v = compose(_blocks(gyro, accel, m))
    k = gyro.shape[0] // m * m if gyro.shape[0] % m == 0 else gyro.shape[0]
    assert np.abs(q - ref.quaternion[k]).max() < 1e-13
    assert np.abs(v - ref.velocity[k]).max() < 1e-11  # of |v| ~ 137 m/s


def test_increments_accumulate_across_calls_as_one_block():
    gyro, accel = _swaying_imu(300, np.random.default_rng(6))
    inc = Increments(FS)
    inc.begin()
    inc.add(gyro[:120], accel[:120])
    two = inc.add(gyro[120:], accel[120:])
    one = increments(gyro, accel, FS)
    assert np.abs(two - one).max() < 1e-14
    # the carry restores: the next step's corrections continue from the last sample
    saved = inc.state()
    other = Increments(FS)
    other.restore(saved)
    other.begin()
    inc.begin()
    assert np.array_equal(inc.add(gyro[:10], accel[:10]), other.add(gyro[:10], accel[:10]))
    with pytest.raises(ValueError, match="carry"):
        other.restore([1.0, math.nan, 0, 0, 0, 0, 0])


def test_gravity_position_is_the_integral_of_the_gravity_velocity():
    t = np.linspace(0.0, 900.0, 900001)
    v = inertial_gravity_velocity(LAT, t, 9.78)
    p = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)])
    for k in (1000, 100000, 600000, 900000):
        pg = mb.gravity_position(LAT, float(t[k]), 9.78)
        assert np.allclose(pg, p[k], rtol=1e-7, atol=1e-9), (t[k], pg, p[k])
    # the east component carries the heading: g U cos(lat) t^3 / 6 to first order
    assert mb.gravity_position(LAT, 100.0, 9.78)[1] == pytest.approx(9.78 * EARTH_RATE * math.cos(LAT) * 1e6 / 6,
                                                                      rel=1e-5)


def _run(inc, counts, stop_blocks, table=None):
    s = mb.SwayingGyrocompass(LAT, PROFILE, FS)
    s.push_blocks(inc[:stop_blocks, :3], inc[:stop_blocks, 3:], counts[:stop_blocks])
    return s


@pytest.fixture(scope="module")
def sway_runs():
    """Eight seeded 400 s runs of the IMO 6 s / 5 deg motion: (per-second increments, vehicle heading at each
    second's end)."""
    runs = []
    for seed in range(8):
        rng = np.random.default_rng(4000 + seed)
        gyro, accel, table, heading = record("imo_6s_5deg", float(rng.uniform(0, 360)), False, 400.0, rng)
        runs.append((_blocks(gyro, accel, 100), heading[99::100]))
    return runs


def test_the_swaying_base_heading_lies_within_its_sigma(sway_runs):
    z = []
    for inc, heading in sway_runs:
        s = mb.SwayingGyrocompass(LAT, PROFILE, FS)
        for t_end in (100, 250, 400):
            s.push_blocks(inc[s.epochs:t_end, :3], inc[s.epochs:t_end, 3:], np.full(t_end - s.epochs, 100))
            r = s.result()
            assert r.valid and r.decided and 0.0 < r.nis < mb.NIS_LIMIT
            z.append(_wrap(r.heading - heading[t_end - 1]) / r.heading_sigma)
        assert math.degrees(r.heading_sigma) * 60 < 21.0  # arcmin at 400 s, on the swaying base
    z = np.array(z)
    assert np.all(np.abs(z) < 3.0), z
    assert 0.4 < np.sqrt(np.mean(z**2)) < 1.5, z


def test_block_size_does_not_change_the_estimate():
    rng = np.random.default_rng(77)
    gyro, accel, _, heading = record("imo_10s_3deg", 100.0, False, 200.0, rng)
    out = []
    for m in (1, 10, 100):
        inc = _blocks(gyro, accel, m)
        s = mb.SwayingGyrocompass(LAT, PROFILE, FS)
        s.push_blocks(inc[:, :3], inc[:, 3:], np.full(inc.shape[0], m))
        out.append(s.result())
    for r in out[1:]:
        assert abs(_wrap(r.heading - out[0].heading)) < 0.01 * out[0].heading_sigma
        assert r.heading_sigma == pytest.approx(out[0].heading_sigma, rel=1e-4)


def test_a_base_that_gets_under_way_breaks_the_model(sway_runs):
    inc = sway_runs[0][0].copy()
    inc[150, 3] += 2.0  # 2 m/s along body x at t = 150 s: the base leaves its mooring
    s = mb.SwayingGyrocompass(LAT, PROFILE, FS)
    s.push_blocks(inc[:149, :3], inc[:149, 3:], np.full(149, 100))
    assert s.result().valid
    s.push_blocks(inc[149:300, :3], inc[149:300, 3:], np.full(151, 100))
    r = s.result()
    assert r.nis > mb.NIS_LIMIT and not r.valid and not r.aligned and math.isinf(r.heading_sigma)


def test_unconnected_increments_give_no_estimate():
    s = mb.SwayingGyrocompass(LAT, PROFILE, FS)
    s.push_blocks(np.zeros((60, 3)), np.zeros((60, 3)), np.full(60, 100))
    r = s.result()
    assert not r.valid and math.isinf(r.heading_sigma) and not r.aligned


def test_too_few_epochs_is_undecided(sway_runs):
    inc = sway_runs[0][0]
    s = mb.SwayingGyrocompass(LAT, PROFILE, FS)
    assert s.result() is None
    s.push_blocks(inc[:10, :3], inc[:10, 3:], np.full(10, 100))
    r = s.result()
    assert r.epochs == 10 and not r.decided and not r.valid and math.isinf(r.heading_sigma)


def test_bad_input_is_refused_and_changes_nothing(sway_runs):
    inc = sway_runs[0][0]
    s = mb.SwayingGyrocompass(LAT, PROFILE, FS)
    s.push_blocks(inc[:40, :3], inc[:40, 3:], np.full(40, 100))
    before = s.get_state()
    with pytest.raises(ValueError, match="not finite"):
        s.push_block([0.0, math.nan, 0.0], inc[40, 3:], 100)
    with pytest.raises(ValueError, match="count"):
        s.push_block(inc[40, :3], inc[40, 3:], 0)
    with pytest.raises(ValueError, match="shape"):
        s.push_block(inc[40, :2], inc[40, 3:], 100)
    after = s.get_state()
    assert all(np.array_equal(before[k], after[k]) for k in before)
    with pytest.raises(ValueError, match="swaying state"):
        s.set_state({**before, "P": before["P"][:3]})


def test_state_round_trip_continues_the_same_run(sway_runs):
    inc = sway_runs[1][0]
    whole = mb.SwayingGyrocompass(LAT, PROFILE, FS)
    whole.push_blocks(inc[:200, :3], inc[:200, 3:], np.full(200, 100))
    part = mb.SwayingGyrocompass(LAT, PROFILE, FS)
    part.push_blocks(inc[:77, :3], inc[:77, 3:], np.full(77, 100))
    resumed = mb.SwayingGyrocompass(LAT, PROFILE, FS)
    resumed.set_state(part.get_state())
    resumed.push_blocks(inc[77:200, :3], inc[77:200, 3:], np.full(123, 100))
    a, b = whole.result(), resumed.result()
    assert a.heading == b.heading and a.heading_sigma == b.heading_sigma


def test_the_table_angle_gives_the_vehicle_heading_exactly_on_a_tilted_base():
    # one epoch's filter state with the true M: the heading of C_v^n = C_b^n R_z(angle)^T
    rng = np.random.default_rng(3)
    gyro, accel, table, heading = record("imo_6s_5deg", 50.0, True, 300.0, rng)
    inc = _blocks(gyro, accel, 100)
    s = mb.SwayingGyrocompass(LAT, PROFILE, FS)
    s.push_blocks(inc[:, :3], inc[:, 3:], np.full(inc.shape[0], 100))
    r = s.result(float(table[-1]))
    naive = _wrap(s.result(0.0).heading - table[-1] - heading[-1])
    assert abs(_wrap(r.heading - heading[-1])) < 3 * r.heading_sigma
    assert abs(_wrap(r.heading - heading[-1])) < abs(naive) + 3 * r.heading_sigma


def _static_then_sway(seed, static_s, sway_s):
    """A static base that starts to roll and pitch (the IMO 6 s / 5 deg attitude motion) at ``static_s``: the IMU at
    the roll centre, so the onset is physical (a step in the rates, not in the velocity: a heave or lever arm
    started at full amplitude would be a velocity step -- a base that moves off, which the model test flags)."""
    import dataclasses

    from fogcompass.model.earth import ideal_imu_sequential
    from fogcompass.model.noise import ImuModel
    from fogcompass.model.platform import platform_motion
    from scenarios.imo_dynamic import platform

    rng = np.random.default_rng(seed)
    heading = float(rng.uniform(0, 360))
    sway = dataclasses.replace(platform("imo_6s_5deg", heading, False), heave_amplitude_m=0.0, surge_amplitude_m=0.0,
                               lever_arm_m=(0.0, 0.0, 0.0))
    parts = [(platform("static", heading, False), int(static_s * FS)), (sway, int(sway_s * FS))]
    att, end = [], []
    for cfg, n in parts:
        m = platform_motion(cfg, (np.arange(n) + 0.5) / FS)
        att.append(np.column_stack([np.degrees(m.roll), np.degrees(m.pitch), np.degrees(m.heading),
                                    np.degrees(m.body_rate), m.accel]))
        end.append(platform_motion(cfg, (np.arange(n) + 1.0) / FS).vehicle_heading)
    truth = ideal_imu_sequential(LAT, np.vstack(att))
    rec = ImuModel(PROFILE, FS, rng).generate(truth.gyro, truth.accel)
    return rec.gyro, rec.accel, np.concatenate(end)


@pytest.mark.slow
def test_auto_switches_from_best_to_swaying_without_a_jump_larger_than_sigma():
    """A base static for 240 s that then starts to sway (the IMO 6 s / 5 deg motion): auto (best until the motion
    test decides, then swaying, as the FMU switches) jumps by less than the swaying method's sigma at the switch, and
    the swaying method goes on within 3 sigma."""
    from scenarios.imo_dynamic import auto_of, stream_run, sway_run

    for seed in range(6):
        gyro, accel, heading = _static_then_sway(seed, 240.0, 60.0)
        table = np.zeros(heading.size)
        best = stream_run("best", gyro, accel, table, heading, 0.1)
        sway = sway_run(gyro, accel, table, heading, 0.1, False)
        t, e, s, _ = auto_of(best, sway)
        first_moved = int(np.flatnonzero(best[4])[0])
        i = int(np.flatnonzero(t == best[0][first_moved])[0])
        assert 240.0 < t[i] <= 243.0  # the motion test decides within 3 s of the sway's start
        assert abs(e[i] - e[i - 1]) < s[i], (seed, e[i - 1], e[i], s[i])
        assert np.all(np.abs(e[i:]) < 3.0 * s[i:])


def test_the_moving_base_bound_is_set_by_the_position_and_accelerometer_noise_and_tends_to_the_static_bound():
    """The information budget of the swaying method (docs/swaying.md) on the static base with the 6 deg/s table at
    150 s: the filter's own sigma (sway 0.5 m) > the bound with the position known to 1 cm > the bound with it known
    to 0.1 mm (accelerometer noise alone) > the same with perfect accelerometers, which equals the static GLS
    sigma of method indexed (which reads the Earth rate from the gyros of a base it knows is still) within 3 %."""
    from fogcompass.model.gyrocompass import GyrocompassConfig
    from fogcompass.model.rotation import IndexedGyrocompass
    from fogcompass.model.strapdown import block_increments
    from scenarios.imo_dynamic import TABLE_RATE_DEG_S, profile

    prof = profile(True)
    gyro, accel, table, _ = record("static", 0.0, True, 150.0, None, noise=False, translation=False)
    inc = block_increments(gyro, accel, FS, 1)
    ones = np.ones(inc.shape[0], dtype=np.int64)

    def bound(p, pos, meas):
        return mb.heading_bound(inc[:, :3], inc[:, 3:], ones, LAT, p, FS, [150.0], table,
                                position_sigma_m=pos, measurement_sigma_m=meas)[0]

    own = bound(prof, mb.DEFAULT_POSITION_SIGMA_M, mb.MEASUREMENT_SIGMA_M)
    cm = bound(prof, 1e-2, 1e-2)
    exact = bound(prof, 1e-4, 1e-4)
    ideal_accel = bound(prof.with_accel(vrw_m_s_sqrt_h=1e-9), 1e-4, 1e-4)
    cfg = GyrocompassConfig(latitude=LAT, method="indexed", noise=prof.gyro[0], on_motion="ignore")
    stream = IndexedGyrocompass(cfg, FS, bias_sigma=math.radians(0.05) / 3600.0)
    stream.push(gyro, accel, table - 0.5 / FS * math.radians(TABLE_RATE_DEG_S))
    static = stream.result().heading_sigma
    assert own > 1.1 * cm > 1.1 * exact
    assert exact > 1.05 * ideal_accel
    assert ideal_accel == pytest.approx(static, rel=0.03)
