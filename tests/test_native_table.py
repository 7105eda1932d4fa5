"""The turning table in the native FMUs: the Python build's numbers, errors and state (issue 14).

Platform ``table_mode`` positions | continuous (level, tilted, swaying and turntable vehicles), the
FogImu's pass-through of the encoder (``table_encoder_deg`` in, ``table_angle_deg`` out with the samples)
and the Gyrocompass's ``table_angle_deg`` input with method ``indexed`` (and the other methods' fixed
mount angle), both builds fed the same inputs and compared at every communication point.  Measured
here: the Gyrocompass outputs equal bit for bit (also on a 2 deg / 1 deg tilted vehicle, where the
vertical rate from the known vertical Earth rate matters), the FogImu's encoder output is its input
exactly, the Platform's attitude within a few ulp (numpy's matrix product of C_v^n Rz(theta)); held
to 1e-12 deg (Platform) and 1e-10 deg (Gyrocompass heading and sigma), the booleans, counts and
alignment time exactly.  In a Jacobi master (libcosim, fmpy's container) the chain with the encoder
through the FogImu gives our master's heading to a few thousandths of a degree.
"""

import importlib.util
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fogcompass.fmu.container import build_chain_container
from fogcompass.fmu.cosim import chain_spec, run_system
from fogcompass.model import site, units
from fogcompass.model.angles import wrap_deg
from fogcompass.model.earth import ideal_imu
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.platform import PlatformConfig, platform_motion
from fogcompass.model.table import TableSchedule
from fmu_slave import Slave

PLATFORM_OUT = ("roll_deg", "pitch_deg", "heading_deg", "rate_x_deg_s", "rate_y_deg_s", "rate_z_deg_s",
                "table_angle_deg")
COMPASS_OUT = ("heading_deg", "heading_sigma_deg", "pitch_deg", "roll_deg", "alignment_time_s")
HEADING = 57.0  # the vehicle's true heading [deg]
FS = 100.0  # imu500's rate [Hz]
CONTINUOUS = TableSchedule("continuous", rate=math.radians(6.0))
FOUR = TableSchedule("positions", positions=4, dwell_s=5.0, slew_rate=math.radians(30.0))


# --- Platform -----------------------------------------------------------------------------------------------
def _platform(fmu_dir, tmp, params, times):
    s = Slave(fmu_dir, "Platform", tmp).start(**params)
    out = [s.real(*PLATFORM_OUT)]
    for t0, t1 in zip(times[:-1], times[1:]):
        s.fmu.doStep(t0, t1 - t0)
        out.append(s.real(*PLATFORM_OUT))
    s.free()
    return np.array(out)


@pytest.mark.parametrize("params", [
    dict(table_mode="positions", table_positions=4, table_dwell_s=5.0, table_slew_rate_deg_s=30.0, heading_deg=57.0),
    dict(table_mode="continuous", table_rate_deg_s=-7.5, heading_deg=123.0, pitch_deg=3.0, roll_deg=-2.0),
    dict(table_mode="positions", table_positions=3, table_dwell_s=4.0, table_slew_rate_deg_s=20.0, mode="sway",
         heading_deg=300.0, pitch_deg=-4.0, roll_deg=5.0),
    dict(table_mode="continuous", table_rate_deg_s=6.0, mode="turntable", heading_deg=10.0, pitch_deg=1.0),
], ids=["4-positions-level", "continuous-tilted", "3-positions-sway", "continuous-turntable"])
def test_native_platform_table_equals_the_python_build(nat, py, tmp_path, params):
    """Irregular steps over ~80 s: every output, the IMU's attitude and rates and the encoder, at every point."""
    times = np.concatenate([[0.0], np.cumsum(np.random.default_rng(3).uniform(0.05, 1.3, 120))])
    a = _platform(nat, tmp_path, params, times)
    b = _platform(py, tmp_path, params, times)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    angle = a[:, PLATFORM_OUT.index("table_angle_deg")]
    assert np.all((angle >= 0.0) & (angle < 360.0)) and np.ptp(angle) > 100.0  # the table turns
    if params.get("pitch_deg"):  # the tilted IMU's own roll and pitch change as the table turns
        assert np.ptp(a[:, PLATFORM_OUT.index("pitch_deg")]) > 1.0


def test_native_platform_table_is_the_models_motion(nat, tmp_path):
    """The encoder and the IMU's heading against platform_motion with the TableSchedule itself."""
    times = np.arange(0.0, 40.0, 0.7)
    a = _platform(nat, tmp_path, dict(table_mode="positions", table_positions=4, table_dwell_s=5.0,
                                      table_slew_rate_deg_s=30.0, heading_deg=HEADING), times)
    m = platform_motion(PlatformConfig(heading=math.radians(HEADING), table=FOUR), times)
    np.testing.assert_allclose(a[:, 6], np.degrees(m.table_angle) % 360.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a[:, 2], np.degrees(m.heading), rtol=0, atol=1e-12)
    np.testing.assert_allclose(a[:, 5], np.degrees(m.body_rate[:, 2]), rtol=0, atol=1e-12)


# --- Gyrocompass --------------------------------------------------------------------------------------------
def _imu_blocks(table, seconds, block, seed=7, pitch_deg=1.0, roll_deg=-0.5):
    """imu500 samples of an IMU on ``table`` on a tilted vehicle heading HEADING: the means of ``block``
    samples [deg/h, m/s^2] and the encoder reading at each block's end [deg, 0..360)."""
    n = int(round(seconds * FS))
    t = (np.arange(n) + 0.5) / FS
    m = platform_motion(PlatformConfig(heading=math.radians(HEADING), pitch=math.radians(pitch_deg),
                                       roll=math.radians(roll_deg), table=table), t)
    truth = ideal_imu(site.latitude(), m.roll, m.pitch, m.heading, m.body_rate)
    rec = ImuModel(get_profile("imu500"), FS, seed).generate(truth.gyro, truth.accel)
    starts = np.arange(0, n, block)
    gyro = np.add.reduceat(rec.gyro, starts, axis=0) / block / units.DEG_PER_H
    accel = np.add.reduceat(rec.accel, starts, axis=0) / block
    return gyro, accel, np.degrees(m.table_angle[starts + block - 1]) % 360.0


def _compass(slave, gyro, accel, angle, block, k0=0, k1=None):
    """Feed steps k0..k1 (one block each); the Real outputs and [aligned, static, samples] after each."""
    h = block / FS
    reals, flags = [], []
    for k in range(k0, len(angle) if k1 is None else k1):
        slave.set(**{f"gyro_{a}_deg_h": gyro[k, i] for i, a in enumerate("xyz")},
                  **{f"accel_{a}_m_s2": accel[k, i] for i, a in enumerate("xyz")},
                  samples_in_step=block, table_angle_deg=angle[k])
        slave.fmu.doStep(k * h, h)
        reals.append(slave.real(*COMPASS_OUT))
        flags.append(slave.fmu.getBoolean([slave.vr["aligned"], slave.vr["static"]]) + slave.integer("samples"))
    return np.array(reals), np.array(flags)


def _assert_same_compass(a, b):
    (ra, fa), (rb, fb) = a, b
    np.testing.assert_allclose(wrap_deg(ra[:, 0] - rb[:, 0]), 0.0, rtol=0, atol=1e-10)
    np.testing.assert_allclose(ra[:, 1:4], rb[:, 1:4], rtol=1e-12, atol=1e-10)
    assert np.array_equal(ra[:, 4], rb[:, 4]) and np.array_equal(fa, fb)  # alignment time, flags, samples


@pytest.mark.parametrize("table", [CONTINUOUS, FOUR], ids=["continuous", "4-positions"])
@pytest.mark.parametrize("block,seconds,requirement", [(1, 25.0, 3.0), (100, 120.0, 0.6)],
                         ids=["imu-rate-steps", "1s-blocks"])
def test_native_indexed_gyrocompass_equals_the_python_build(nat, py, tmp_path, table, block, seconds, requirement):
    """The same step inputs (a turning imu500 IMU, the encoder mod 360): heading, sigma, levelling,
    aligned, its time and the sample count equal at every step; the estimate is the vehicle's heading."""
    gyro, accel, angle = _imu_blocks(table, seconds, block)
    params = dict(method="indexed", noise_profile="imu500", sample_rate_hz=FS, required_accuracy_deg=requirement,
                  bias_prior_deg_h=0.5)
    runs = []
    for fmu_dir in (nat, py):
        s = Slave(fmu_dir, "Gyrocompass", tmp_path).start(**params)
        runs.append(_compass(s, gyro, accel, angle, block))
        s.free()
    _assert_same_compass(*runs)
    reals, flags = runs[0]
    assert 0.0 < reals[-1, 4] < seconds and flags[-1, 0] == 1  # aligned during the run, not from the start
    assert flags[-1, 2] == int(round(seconds * FS))
    assert abs(wrap_deg(reals[-1, 0] - HEADING)) < 4.0 * reals[-1, 1]


@pytest.mark.parametrize("table", [CONTINUOUS, FOUR], ids=["continuous", "4-positions"])
def test_native_indexed_on_a_tilted_vehicle_is_the_python_build_bit_for_bit(nat, py, tmp_path, table):
    """Roll 2 deg, pitch 1 deg, 150 s in 1 s blocks: the vertical rate comes from the known vertical Earth
    rate (vertical_rate) in the heading and in every central difference of its sigma; both builds equal
    at every step to the last bits, and the heading is the vehicle's within 4 sigma.

    Bit for bit on a CPU without AVX-512; with it numpy's SIMD arctan2/arcsin/hypot differ from the C
    library's (the native build's) by an ulp in up to 8 % of arguments, and the levelling carries that
    into the heading: measured 2.9e-13 relative on an AMD EPYC with AVX512_ICL."""
    gyro, accel, angle = _imu_blocks(table, 150.0, 100, seed=11, pitch_deg=1.0, roll_deg=2.0)
    params = dict(method="indexed", noise_profile="imu500", sample_rate_hz=FS, required_accuracy_deg=0.5)
    runs = []
    for fmu_dir in (nat, py):
        s = Slave(fmu_dir, "Gyrocompass", tmp_path).start(**params)
        runs.append(_compass(s, gyro, accel, angle, 100))
        s.free()
    _assert_same_compass(*runs)
    (ra, fa), (rb, fb) = runs
    assert abs(ra[-1, 3] - 2.0) < 0.1 and abs(ra[-1, 2] - 1.0) < 0.1  # the levelling sees the tilt
    assert abs(wrap_deg(ra[-1, 0] - HEADING)) < 4.0 * ra[-1, 1] < 2.0


@pytest.mark.parametrize("method", ["best", "raw"])
def test_native_static_methods_give_the_vehicle_heading_from_a_mount_angle(nat, py, tmp_path, method):
    """A fixed table angle of 30 deg: heading_deg = IMU heading - 30 deg, in both builds alike."""
    n = int(60 * FS)
    truth = ideal_imu(site.latitude(), 0.0, 0.0, math.radians(HEADING + 30.0))
    rec = ImuModel(get_profile("imu500"), FS, 3).generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))
    gyro = rec.gyro.reshape(60, 100, 3).mean(axis=1) / units.DEG_PER_H
    accel = rec.accel.reshape(60, 100, 3).mean(axis=1)
    angle = np.full(60, 30.0)
    runs = []
    for fmu_dir in (nat, py):
        s = Slave(fmu_dir, "Gyrocompass", tmp_path).start(method=method, sample_rate_hz=FS)
        runs.append(_compass(s, gyro, accel, angle, 100))
        s.free()
    _assert_same_compass(*runs)
    reals = runs[0][0]
    assert abs(wrap_deg(reals[-1, 0] - HEADING)) < 4.0 * reals[-1, 1] < 20.0


def test_native_chain_with_a_turning_table_equals_the_python_build(nat, py):
    """Platform (continuous table) -> FogImu -> Gyrocompass (indexed), table_angle_deg connected (CHAIN_CONNECTIONS)."""
    records = [("platform", "table_angle_deg"), ("compass", "heading_deg"), ("compass", "heading_sigma_deg"),
               ("compass", "aligned"), ("compass", "samples")]
    kw = dict(heading_deg=HEADING, pitch_deg=1.0, roll_deg=-0.5, seed=21, step=1.0, stop=90.0, method="indexed",
              platform={"table_mode": "continuous", "table_rate_deg_s": 6.0}, records=records)
    a = run_system(chain_spec(nat, **kw))
    b = run_system(chain_spec(py, **kw))
    for name in a.values:
        np.testing.assert_allclose(np.asarray(a[name], float), np.asarray(b[name], float), rtol=1e-12, atol=1e-10,
                                   err_msg=name)
    assert np.ptp(a["platform.table_angle_deg"]) > 300.0
    assert abs(wrap_deg(a["compass.heading_deg"][-1] - HEADING)) < 4.0 * a["compass.heading_sigma_deg"][-1] < 2.0


# --- FogImu: the encoder passes through with the samples ----------------------------------------------------
IMU_OUT = ("gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2",
           "time_since_power_on_s", "table_angle_deg")


def _fog_imu(fmu_dir, tmp, times, encoder, **params):
    """FogImu (imu500, seed 4) with table_encoder_deg = encoder[k] set before step k (encoder[0] in
    initialisation): the Real outputs [IMU_OUT] and [sensor_ok, samples_in_step] after initialisation and
    after every step."""
    s = Slave(fmu_dir, "FogImu", tmp).start(noise_profile="imu500", seed=4, table_encoder_deg=encoder[0],
                                             **params)
    reals, flags = [s.real(*IMU_OUT)], [s.fmu.getBoolean([s.vr["sensor_ok"]]) + s.integer("samples_in_step")]
    for k, (t0, t1) in enumerate(zip(times[:-1], times[1:]), start=1):
        s.set(table_encoder_deg=encoder[k])
        s.fmu.doStep(t0, t1 - t0)
        reals.append(s.real(*IMU_OUT))
        flags.append(s.fmu.getBoolean([s.vr["sensor_ok"]]) + s.integer("samples_in_step"))
    s.free()
    return np.array(reals), np.array(flags)


def test_native_fog_imu_passes_the_encoder_on_as_the_python_build(nat, py, tmp_path):
    """Irregular steps (some shorter than a sample), an encoder wrapping through 360 and negative values:
    table_angle_deg is each step's encoder input exactly (and the initial one after initialisation) in
    both builds, the samples do not depend on it, and the builds agree on every output."""
    steps = np.random.default_rng(8).uniform(0.004, 0.7, 60)
    steps[::5] = 0.004  # shorter than the 0.01 s sample: some steps have no sample (outputs held)
    times = np.concatenate([[0.0], np.cumsum(steps)])
    encoder = np.concatenate([[12.5], np.random.default_rng(9).uniform(-30.0, 400.0, 60)])
    nat_run, py_run = (_fog_imu(d, tmp_path, times, encoder) for d in (nat, py))
    for reals, flags in (nat_run, py_run):
        assert np.array_equal(reals[:, -1], encoder)
        assert np.all(flags[:, 0] == 1) and np.any(flags[1:, 1] == 0) and np.any(flags[1:, 1] > 1)
    np.testing.assert_allclose(nat_run[0], py_run[0], rtol=1e-12, atol=1e-12)
    assert np.array_equal(nat_run[1], py_run[1])
    zero = _fog_imu(nat, tmp_path, times, np.zeros_like(encoder))
    assert np.array_equal(zero[0][:, :-1], nat_run[0][:, :-1]) and np.array_equal(zero[1], nat_run[1])


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_a_non_finite_encoder_is_a_fog_imu_error_worded_as_the_python_build(nat, py, tmp_path, bad):
    """At a step: fmi2Error before any sample, the message names the input, its value and the time, outputs
    held, sensor_ok false.  In initialisation: the same with "at initialisation"."""
    text = "nan" if math.isnan(bad) else "inf"
    for fmu_dir in (nat, py):
        s = Slave(fmu_dir, "FogImu", tmp_path).start(noise_profile="imu500", table_encoder_deg=30.0)
        s.fmu.doStep(0.0, 0.5)
        held = s.real(*IMU_OUT)
        s.set(table_encoder_deg=bad)
        with pytest.raises(FMICallException, match="status 3"):
            s.fmu.doStep(0.5, 0.5)
        want = f"input table_encoder_deg = {text} at t = 0.5 s is not finite; outputs held, sensor_ok = false"
        assert any(st == 3 and want in m for st, m in s.messages), (fmu_dir.name, s.messages)
        assert s.fmu.getBoolean([s.vr["sensor_ok"]]) == [False]
        assert s.real(*IMU_OUT) == held and held[-1] == 30.0
        s.free()
        s = Slave(fmu_dir, "FogImu", tmp_path)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(table_encoder_deg=bad)
        with pytest.raises(FMICallException, match="status 3"):
            s.fmu.exitInitializationMode()
        want = f"input table_encoder_deg = {text} at initialisation is not finite; outputs held, sensor_ok = false"
        assert any(st == 3 and want in m for st, m in s.messages), (fmu_dir.name, s.messages)
        s.free()


# --- a Jacobi master: the encoder travels with the samples --------------------------------------------------
JACOBI = dict(heading_deg=HEADING, seed=21, step=1.0, stop=180.0, method="indexed",
              platform={"table_mode": "continuous", "table_rate_deg_s": 6.0})


def test_jacobi_masters_give_our_masters_heading_with_a_turning_table(nat, tmp_path):
    """Continuous table at 6 deg/s, imu500, indexed, 1 s steps, 180 s: libcosim and fmpy's container FMU
    (both Jacobi: every connection one step late) against our Gauss-Seidel master, same seed.

    With the encoder through the FogImu the Gyrocompass gets each block's angle with its samples in every
    master; what remains is the Jacobi delay of the whole data path (the IMU sees the platform one step
    late, the Gyrocompass one block fewer at the end).  Measured (seed 21): heading error -0.1168 deg in
    libcosim and the container alike (sigma 0.268), -0.1205 deg in our master (sigma 0.267): 0.0037 deg
    apart; over seeds 0..9 at most 0.099 deg apart (0.37 sigma).  Held to 0.1 deg here.  (With the
    encoder connected straight to the Gyrocompass, libcosim's error was -6.10 deg.)
    """
    from fmpy import simulate_fmu

    ours = run_system(chain_spec(nat, **JACOBI))
    container = build_chain_container(nat, tmp_path / "jacobi" / "Chain.fmu", **JACOBI)
    res = simulate_fmu(str(container), stop_time=JACOBI["stop"], output_interval=JACOBI["step"])
    runs = {"container": (res["heading_deg"][-1], res["heading_sigma_deg"][-1])}
    if importlib.util.find_spec("libcosimpy") is not None:  # optional (fogcompass[cosim]); else the container
        from fogcompass.fmu.libcosim_runner import run_system_libcosim

        lc = run_system_libcosim(chain_spec(nat, **JACOBI), isolate=False)
        runs["libcosim"] = (lc["compass.heading_deg"][-1], lc["compass.heading_sigma_deg"][-1])
    gs_error = wrap_deg(ours["compass.heading_deg"][-1] - HEADING)
    for name, (heading, sigma) in runs.items():
        error = wrap_deg(heading - HEADING)
        assert abs(error) < 4.0 * sigma < 1.2, name
        assert abs(error - gs_error) < 0.1, (name, error, gs_error)
        assert error != gs_error  # really a different master
    assert len({r[0] for r in runs.values()}) == 1  # libcosim = container, bit for bit


@pytest.mark.parametrize("serialize", [False, True])
def test_native_indexed_state_continues_bit_for_bit(nat, tmp_path, serialize):
    """State after 40 of 80 one-second blocks, restored in the same instance and in a fresh one."""
    gyro, accel, angle = _imu_blocks(FOUR, 80.0, 100, seed=5)
    params = dict(method="indexed", noise_profile="imu500", sample_rate_hz=FS, required_accuracy_deg=1.0)
    s = Slave(nat, "Gyrocompass", tmp_path).start(**params)
    _compass(s, gyro, accel, angle, 100, 0, 40)
    state = s.fmu.getFMUstate()
    blob = s.fmu.serializeFMUstate(state)
    if serialize:
        s.fmu.freeFMUstate(state)
        state = s.fmu.deSerializeFMUstate(blob)
    first = _compass(s, gyro, accel, angle, 100, 40, 80)
    s.fmu.setFMUstate(state)
    again = _compass(s, gyro, accel, angle, 100, 40, 80)
    fresh = Slave(nat, "Gyrocompass", tmp_path, instance="fresh").start(**params)
    restored = fresh.fmu.deSerializeFMUstate(blob)
    fresh.fmu.setFMUstate(restored)
    other = _compass(fresh, gyro, accel, angle, 100, 40, 80)
    for run in (again, other):
        assert np.array_equal(first[0], run[0]) and np.array_equal(first[1], run[1])
    assert first[1][-1, 2] == 8000 and np.ptp(first[0][:, 1]) > 0  # the continuation went on estimating
    s.fmu.freeFMUstate(state)
    fresh.fmu.freeFMUstate(restored)
    s.free()
    fresh.free()


# --- errors and validity ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["indexed", "best"])
def test_a_nan_table_angle_is_an_error_naming_it(nat, py, tmp_path, method):
    for fmu_dir in (nat, py):
        s = Slave(fmu_dir, "Gyrocompass", tmp_path).start(method=method)
        s.set(samples_in_step=100, table_angle_deg=float("nan"))
        with pytest.raises(FMICallException, match="status 3"):
            s.fmu.doStep(1.0, 1.0)
        assert any(st == 3 and "input table_angle_deg = nan at t = 1 s is not finite; aligned = false" in m
                   for st, m in s.messages), (fmu_dir.name, s.messages)
        assert s.fmu.getBoolean([s.vr["status_ok"], s.vr["aligned"]]) == [False, False]
        s.free()
        s = Slave(fmu_dir, "Gyrocompass", tmp_path)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(method=method, table_angle_deg=float("nan"))
        with pytest.raises(FMICallException, match="status 3"):
            s.fmu.exitInitializationMode()
        assert any(st == 3 and "input table_angle_deg = nan at initialisation is not finite" in m
                   for st, m in s.messages), (fmu_dir.name, s.messages)
        s.free()


@pytest.mark.parametrize("name,setting,pattern", [
    ("Platform", {"table_mode": "continuous", "table_rate_deg_s": 0.0},
     "table_rate_deg_s = 0 is not a rotation: table_mode = 'continuous' needs a non-zero rate"),
    ("Platform", {"table_mode": "positions", "table_positions": 1}, "table_positions = 1 is outside 2..360"),
    ("Platform", {"table_mode": "spin"}, "table_mode = 'spin' is not one of static, positions, continuous"),
    ("Gyrocompass", {"method": "indexed", "noise_profile": "none"},
     "method = 'indexed' needs a noise prior to design its filter: noise_profile = 'none'"),
    ("Gyrocompass", {"bias_prior_deg_h": 0.0}, "bias_prior_deg_h = 0 is outside 1e-06..10000"),
])
def test_bad_table_parameters_are_errors_worded_as_the_python_build(nat, py, tmp_path, name, setting, pattern):
    for fmu_dir in (nat, py):
        s = Slave(fmu_dir, name, tmp_path)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(**setting)
        with pytest.raises(FMICallException, match="status 3"):
            s.fmu.exitInitializationMode()
        assert any(st == 3 and pattern in m for st, m in s.messages), (fmu_dir.name, s.messages)
        s.free()


@pytest.mark.parametrize("name", ["Platform", "FogImu", "Gyrocompass"])
def test_rebuilt_native_fmus_validate(nat, name):
    assert validate_fmu(str(nat / f"{name}.fmu")) == []


def test_native_fmu_state_freed_by_value_or_foreign_is_handled(nat, tmp_path):
    """fmusim 0.0.39 passes the state itself to fmi2FreeFMUstate (not a pointer to it): freed, no crash; a
    pointer to something that is not a state is an error, and the instance goes on."""
    import ctypes

    from fmpy.fmi2 import fmi2FMUstate

    s = Slave(nat, "Gyrocompass", tmp_path).start(method="indexed")
    state = s.fmu.getFMUstate()
    assert s.fmu.fmi2FreeFMUstate(s.fmu.component, ctypes.cast(state, ctypes.POINTER(fmi2FMUstate))) == 0
    junk = ctypes.c_uint64(0x1234)  # *FMUstate is a pointer to memory that is not a state
    with pytest.raises(FMICallException, match="status 3"):
        s.fmu.freeFMUstate(ctypes.cast(ctypes.pointer(junk), fmi2FMUstate))
    assert "fmi2FreeFMUstate: *FMUstate is not a state of this FMU" in s.messages[-1][1]
    state = s.fmu.getFMUstate()
    s.fmu.doStep(0.0, 1.0)
    s.fmu.setFMUstate(state)
    s.fmu.freeFMUstate(state)
    s.free()
