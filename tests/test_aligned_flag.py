"""An ``aligned`` flag a system can act on: never on a record too short to check, never on a moving base seen
by the motion test, never with a white level no data stand behind; sigma 180 deg means no estimate.

Model tier: :func:`fogcompass.model.gyrocompass.align` and :class:`~fogcompass.model.alignment_stream.GyrocompassStream`
(blocks of one and of 100 samples).  FMU tier: the Gyrocompass of both builds alone (zero inputs) and in the
Platform -> FogImu -> Gyrocompass chain (static and moored-ship chains at 0.1 s and 1 s steps).
"""

import math

import numpy as np
import pytest

from fogcompass.fmu.chains import standard_chain
from fogcompass.fmu.cosim import chain_spec, run_system
from fogcompass.fmu.gyrocompass_fmu import stretch_start
from fogcompass.model import units
from fogcompass.model.alignment_stream import GyrocompassStream
from fogcompass.model.earth import EARTH_RATE
from fogcompass.model.gyrocompass import (
    MIN_DECISION_BLOCKS,
    MOTION_NOISE_EXCESS,
    GyrocompassConfig,
    align,
    detect_motion,
)
from fogcompass.model.noise import get_profile
from fmu_slave import Slave

LAT = math.radians(21.0278)
FS = 100.0
BUILDS = ("native", "shim")


def _static_record(n, heading_deg=30.0, white_rad_s=0.0, rng=None):
    """Gyro (n, 3) [rad/s] and accel (n, 3) [m/s^2] of a level IMU at rest, with white gyro noise."""
    psi = math.radians(heading_deg)
    w = EARTH_RATE * np.array([math.cos(LAT) * math.cos(psi), -math.cos(LAT) * math.sin(psi), -math.sin(LAT)])
    gyro = np.tile(w, (n, 1))
    if white_rad_s:
        gyro = gyro + white_rad_s * rng.standard_normal((n, 3))
    accel = np.tile([0.0, 0.0, -9.78], (n, 1))
    return gyro, accel


def _config(**kw):
    return GyrocompassConfig(latitude=LAT, method=kw.pop("method", "best"), noise=kw.pop("noise", None),
                             on_motion="ignore", **kw)


# --- model --------------------------------------------------------------------------------------------------------
def test_a_record_too_short_for_the_motion_test_is_undecided_not_static():
    gyro, accel = _static_record(MIN_DECISION_BLOCKS - 1)
    check = detect_motion(gyro, accel, FS)
    assert not check.decided and not check.static
    assert "too short for the motion test (31 samples, 32 needed)" in check.message
    res = align(gyro, accel, FS, _config(required_accuracy=math.radians(180.0)))
    assert not res.aligned and not res.static and not res.motion_decided
    assert math.isinf(res.heading_sigma)  # no white level from 31 samples
    assert res.heading == pytest.approx(math.radians(30.0), abs=1e-12)  # the noise-free heading is exact


def test_noise_free_static_input_gives_the_exact_heading_and_aligns_once_the_test_can_decide():
    gyro, accel = _static_record(MIN_DECISION_BLOCKS)
    res = align(gyro, accel, FS, _config())
    assert res.motion_decided and res.static and res.aligned
    assert res.heading_sigma == 0.0
    assert abs(math.degrees(res.heading) - 30.0) <= 1e-9


@pytest.mark.parametrize("block", [1, 100])
def test_the_stream_keeps_sigma_infinite_and_aligned_false_until_32_block_means(block):
    """Held step means of ``block`` samples: the first 31 blocks give no sigma and no decision, the 32nd does."""
    rng = np.random.default_rng(22)
    prior = get_profile("imu500").gyro[0]
    cfg = _config(noise=prior, required_accuracy=math.radians(180.0))
    stream = GyrocompassStream(cfg, FS)
    white = prior.arw_deg_sqrt_h * units.DEG_PER_SQRT_H * math.sqrt(FS)
    gyro, accel = _static_record(block * MIN_DECISION_BLOCKS, white_rad_s=white, rng=rng)
    for b in range(MIN_DECISION_BLOCKS):
        sl = slice(b * block, (b + 1) * block)
        stream.push_block(gyro[sl].mean(axis=0), accel[sl].mean(axis=0), block)
        res = stream.result()
        if res is None:
            continue
        if b + 1 < MIN_DECISION_BLOCKS:
            assert math.isinf(res.heading_sigma) and not res.aligned and not res.motion_decided, b
    assert res.motion_decided and res.static and math.isfinite(res.heading_sigma) and res.aligned


def test_a_sway_slower_than_the_step_is_motion_at_a_1_s_step():
    """100-sample blocks of a 2 deg roll sway of 8 s: the segment means of held blocks hardly see it, the noise
    level of the block differences does (against the prior's white level)."""
    prior = get_profile("imu500").gyro[0]
    stream = GyrocompassStream(_config(noise=prior), FS)
    n = 100 * 60
    t = np.arange(n) / FS
    gyro, accel = _static_record(n)
    roll = math.radians(2.0) * np.sin(2 * math.pi * t / 8.0)
    gyro[:, 0] += np.gradient(roll, 1 / FS)
    accel[:, 1] = 9.78 * np.sin(roll)
    accel[:, 2] = -9.78 * np.cos(roll)
    for b in range(60):
        sl = slice(b * 100, (b + 1) * 100)
        stream.push_block(gyro[sl].mean(axis=0), accel[sl].mean(axis=0), 100)
    res = stream.result()
    assert res.motion_decided and not res.static and not res.aligned
    assert f"threshold {MOTION_NOISE_EXCESS:g}x" in res.warnings[0]


def test_a_noise_level_far_above_the_prior_is_motion_and_the_prior_level_is_not():
    rng = np.random.default_rng(7)
    prior = get_profile("imu500").gyro[0]
    white = prior.arw_deg_sqrt_h * units.DEG_PER_SQRT_H * math.sqrt(FS)
    for scale, static in ((1.0, True), (2 * MOTION_NOISE_EXCESS, False)):
        gyro, accel = _static_record(6000, white_rad_s=scale * white, rng=rng)
        res = align(gyro, accel, FS, _config(noise=prior))
        stream = GyrocompassStream(_config(noise=prior), FS)
        stream.push(gyro, accel)
        assert res.static is static and stream.result().static is static, scale


def test_accelerometers_that_do_not_see_gravity_give_no_estimate():
    gyro, accel = _static_record(200)
    for f in (np.zeros((200, 3)), np.tile([0.0, 0.0, -30.0], (200, 1))):
        res = align(gyro, f, FS, _config())
        assert math.isinf(res.heading_sigma) and not res.aligned


def test_alignment_time_is_the_start_of_the_current_aligned_stretch():
    t = -1.0
    seen = []
    for now, flag in ((1, False), (2, True), (3, True), (4, False), (5, True), (6, True)):
        t = stretch_start(flag, seen[-1][1] if seen else False, t, now)
        seen.append((t, flag))
    assert [s[0] for s in seen] == [-1.0, 2, 2, -1.0, 5, 5]


# --- FMUs -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("build", BUILDS)
def test_a_gyrocompass_with_unconnected_inputs_has_no_estimate_and_no_ok_status(fmu_builds, tmp_path, build):
    s = Slave(fmu_builds(build), "Gyrocompass", tmp_path).start(
        accel_x_m_s2=0.0, accel_y_m_s2=0.0, accel_z_m_s2=0.0)
    flags = s.fmu.getBoolean([s.vr["status_ok"], s.vr["aligned"], s.vr["static"]])
    assert flags == [False, False, False]  # nothing checked before the first step
    for k in range(100):
        s.fmu.doStep(k * 0.01, 0.01)
    (sigma,) = s.real("heading_sigma_deg")
    assert sigma == 180.0
    assert s.fmu.getBoolean([s.vr["status_ok"], s.vr["aligned"]]) == [False, False]
    warnings = [m for status, m in s.messages if "is not gravity" in m]
    assert len(warnings) == 1 and "specific force (0, 0, 0) m/s^2 at t = 0 s" in warnings[0], s.messages
    s.free()


@pytest.mark.parametrize("build", BUILDS)
@pytest.mark.parametrize("step", [0.1, 1.0])
def test_the_static_chain_never_aligns_before_32_step_means_and_sigma_stays_within_180(fmu_builds, build, step):
    spec = chain_spec(fmu_builds(build), heading_deg=134.0, seed=1, step=step, stop=40.0 * step + 1.0,
                      compass={"required_accuracy_deg": 180.0},
                      records=[("compass", "heading_sigma_deg"), ("compass", "aligned"), ("compass", "static"),
                               ("compass", "alignment_time_s"), ("compass", "status_ok")])
    res = run_system(spec)
    t = res.time
    aligned = res["compass.aligned"] > 0
    early = t < MIN_DECISION_BLOCKS * step - 1e-9
    assert not aligned[early].any() and not (res["compass.static"][early] > 0).any()
    assert (res["compass.heading_sigma_deg"][early] == 180.0).all()
    assert aligned[-1] and res["compass.alignment_time_s"][-1] >= MIN_DECISION_BLOCKS * step - 1e-9
    assert (res["compass.heading_sigma_deg"] <= 180.0).all()
    assert res["compass.status_ok"][0] == 0 and (res["compass.status_ok"][1:] > 0).all()


@pytest.mark.slow
@pytest.mark.parametrize("step", [1.0, 0.1])
def test_the_moored_ship_is_never_static_nor_aligned_once_the_test_decides(fmu_builds, step):
    """The issue's case: at a 1 s step the motion test called the 2/1/0.5 deg sway static at 599 of 600 points and
    ``aligned`` came up at t = 1 s with the heading 60 deg off."""
    spec = standard_chain("moored_ship", fmu_builds("native"))
    spec.parameters += [("compass", "method", "best")]
    spec.step, spec.stop = step, 120.0
    spec.records = [("compass", "aligned"), ("compass", "static"), ("compass", "heading_sigma_deg")]
    res = run_system(spec)
    assert not (res["compass.aligned"] > 0).any()
    assert not (res["compass.static"] > 0).any()
    assert (res["compass.heading_sigma_deg"] <= 180.0).all()
    # the chain's own method, auto, takes the swaying method there: its model holds, sigma is finite
    spec = standard_chain("moored_ship", fmu_builds("native"))
    spec.step, spec.stop = step, 120.0
    spec.records = [("compass", "aligned"), ("compass", "static"), ("compass", "heading_sigma_deg"),
                    ("compass", "heading_deg"), ("platform", "heading_deg")]
    res = run_system(spec)
    assert not (res["compass.aligned"][res.time < MIN_DECISION_BLOCKS] > 0).any()
    assert res["compass.static"][-1] == 1 and res["compass.heading_sigma_deg"][-1] < 2.0
    err = (res["compass.heading_deg"][-1] - res["platform.heading_deg"][-1] + 180.0) % 360.0 - 180.0
    assert abs(err) < 3.0 * res["compass.heading_sigma_deg"][-1]


# --- the indexed method: its own model test ------------------------------------------------------------------
def _table_record(mode, seed, n=30000):
    from fogcompass.model.earth import ideal_imu_sequential
    from fogcompass.model.noise import ImuModel
    from fogcompass.model.platform import PlatformConfig, platform_motion
    from fogcompass.model.table import TableKind, TableSchedule

    cfg = PlatformConfig(mode=mode, heading=math.radians(30.0),
                         table=TableSchedule(TableKind.CONTINUOUS, rate=math.radians(6.0)))
    m = platform_motion(cfg, (np.arange(n) + 0.5) / FS)
    att = np.column_stack([np.degrees(m.roll), np.degrees(m.pitch), np.degrees(m.heading), np.degrees(m.body_rate),
                           m.accel])
    truth = ideal_imu_sequential(LAT, att)
    rec = ImuModel(get_profile("imu500"), FS, seed).generate(truth.gyro, truth.accel)
    end_angle = m.table_angle + 0.5 / FS * math.radians(6.0)  # the angle at each sample's end
    return rec, end_angle


@pytest.mark.parametrize("block", [1, 100])
def test_the_indexed_method_aligns_on_a_static_vehicle_and_never_on_a_swaying_one(block):
    """Its innovations are its motion test: on a static vehicle with a turning table their mean normalised square
    is about 1 per component at any step; a 2/1/0.5 deg sway makes it thousands, so ``static`` and ``aligned`` are
    false (before, it aligned with the heading 116 deg off)."""
    from fogcompass.model.rotation import INDEXED_NIS_LIMIT, IndexedGyrocompass

    cfg = GyrocompassConfig(latitude=LAT, method="indexed", noise=get_profile("imu500").gyro[0])
    for mode, fits in (("static", True), ("sway", False)):
        rec, angle = _table_record(mode, seed=4)
        stream = IndexedGyrocompass(cfg, FS, initial_angle=0.0)
        for b in range(0, rec.gyro.shape[0], block):
            stream.push_block(rec.gyro[b:b + block].mean(0), rec.accel[b:b + block].mean(0), block,
                              float(angle[b + block - 1]))
        res = stream.result()
        nis = float(res.warnings[0].split("squared ")[1].split(" ")[0].rstrip(","))
        assert res.static is fits and res.aligned is fits, (mode, res.warnings)
        assert (0.7 < nis < 1.5) if fits else nis > 100 * INDEXED_NIS_LIMIT, nis


@pytest.mark.parametrize("build", BUILDS)
def test_the_indexed_fmu_never_aligns_on_the_moored_ship_with_a_turning_table(fmu_builds, build):
    spec = standard_chain("moored_ship", fmu_builds(build))
    spec.parameters += [("platform", "table_mode", "continuous"), ("compass", "method", "indexed")]
    spec.stop = 150.0
    spec.records = [("compass", "aligned"), ("compass", "static"), ("compass", "heading_sigma_deg")]
    res = run_system(spec)
    assert not (res["compass.aligned"] > 0).any() and not (res["compass.static"] > 0).any()
    ok = standard_chain("rotating", fmu_builds(build))
    ok.stop, ok.records = 150.0, [("compass", "aligned"), ("compass", "static")]
    res = run_system(ok)
    assert res["compass.aligned"][-1] > 0 and (res["compass.static"][32:] > 0).all()


@pytest.mark.parametrize("build", BUILDS)
@pytest.mark.parametrize("step", [0.01, 1.0])
def test_noise_free_input_gives_the_exact_heading_from_the_first_complete_step(fmu_builds, build, step):
    """The ideal IMU: the heading is exact (1e-6 deg) from the first step with 4 samples behind it; sigma is 180 (no
    estimate) until 32 step means stand behind the white level, then 0 -- the one case where sigma 0 is right.
    Without a noise prior (the chain sets none for the ideal IMU) motion inside steps of several samples cannot be
    tested: at 1 s steps the flag stays down (undecided), at one sample per step it rises."""
    spec = chain_spec(fmu_builds(build), heading_deg=134.0, noise_profile="ideal", step=step,
                      stop=max(40.0 * step, 1.0), compass={"update_interval_s": 0.0},
                      records=[("compass", "heading_deg"), ("compass", "heading_sigma_deg"), ("compass", "aligned")])
    res = run_system(spec)
    first = int(math.ceil(4 / (FS * step) - 1e-9))  # the first communication point with 4 samples
    np.testing.assert_allclose(res["compass.heading_deg"][first:], 134.0, atol=1e-6)
    blocks = np.arange(len(res.time))  # step k ends with k step means behind it
    sigma = res["compass.heading_sigma_deg"]
    assert (sigma[blocks < MIN_DECISION_BLOCKS] == 180.0).all()
    assert (sigma[blocks >= MIN_DECISION_BLOCKS] == 0.0).all()
    if step * FS <= 1.0:
        assert (res["compass.aligned"][blocks >= MIN_DECISION_BLOCKS] > 0).all()
    else:
        assert not (res["compass.aligned"] > 0).any()


@pytest.mark.parametrize("build", BUILDS)
def test_without_a_prior_a_sway_inside_long_steps_is_undecided_not_static(fmu_builds, build):
    """The issue's blind case: no noise prior, 1 s steps, the 2/1/0.5 deg sway -- the segment test of held step
    means called it static at 569 of 601 points; now the test is undecided."""
    spec = standard_chain("moored_ship", fmu_builds(build))
    spec.parameters += [("compass", "noise_profile", "none"), ("compass", "method", "raw")]
    spec.stop, spec.records = 100.0, [("compass", "static"), ("compass", "aligned")]
    res = run_system(spec)
    assert not (res["compass.static"] > 0).any() and not (res["compass.aligned"] > 0).any()
