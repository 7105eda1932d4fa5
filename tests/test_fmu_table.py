"""The table in the Python FMUs (fmu/platform_fmu.py, fmu/gyrocompass_fmu.py): Platform table modes, the indexed
Gyrocompass, the chain with the table angle connected.  The Python build only (the native FMUs get the table in
their own change)."""

import math

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fmu_slave import Slave
from fogcompass.fmu.cosim import chain_spec, run_system
from fogcompass.model import site, units
from fogcompass.model.earth import ideal_imu
from fogcompass.model.gyrocompass import GyrocompassConfig
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.platform import PlatformConfig, platform_motion
from fogcompass.model.rotation import IndexedGyrocompass
from fogcompass.model.signals import IMU_NAMES
from fogcompass.model.table import TableKind, TableSchedule

LAT = site.latitude()
FS = 100.0
RAD = math.radians
PLATFORM_OUT = ("roll_deg", "pitch_deg", "heading_deg", "rate_x_deg_s", "rate_y_deg_s", "rate_z_deg_s",
                "table_angle_deg")
TABLES = {
    "positions": ({"table_mode": "positions", "table_positions": 4, "table_dwell_s": 12.0,
                   "table_slew_rate_deg_s": 15.0},
                  TableSchedule(TableKind.POSITIONS, positions=4, dwell_s=12.0, slew_rate=RAD(15.0))),
    "continuous": ({"table_mode": "continuous", "table_rate_deg_s": -4.5},
                   TableSchedule(TableKind.CONTINUOUS, rate=RAD(-4.5))),
}


@pytest.mark.parametrize("name", ["Platform", "Gyrocompass"])
def test_the_table_fmus_validate_and_declare_the_table_variables(py, name):
    path = str(py / f"{name}.fmu")
    assert validate_fmu(path) == []
    v = {x.name: x for x in read_model_description(path).modelVariables}
    angle = v["table_angle_deg"]
    assert angle.unit == "deg" and angle.causality == ("output" if name == "Platform" else "input")
    if name == "Platform":
        assert v["table_mode"].start == "static" and v["table_rate_deg_s"].unit == "deg/s"
        assert float(angle.min) == 0.0 and float(angle.max) == 360.0
    else:
        assert "indexed" in v["method"].description and v["bias_prior_deg_h"].unit == "deg/h"


@pytest.mark.parametrize("mode", ["static", "positions", "continuous"])
def test_platform_table_modes_equal_platform_motion(py, tmp_path, mode):
    """A tilted, swaying platform with each table mode: every output at every 0.5 s step is platform_motion's
    (degrees; the table angle modulo 360) to 1e-12 deg."""
    settings, schedule = TABLES.get(mode, ({"table_mode": "static"}, None))
    vehicle = dict(mode="sway", heading=RAD(40.0), roll=RAD(2.0), pitch=RAD(-1.0))
    s = Slave(py, "Platform", tmp_path).start(mode="sway", heading_deg=40.0, roll_deg=2.0, pitch_deg=-1.0,
                                              **settings)
    got = [s.real(*PLATFORM_OUT)]
    for k in range(120):
        s.fmu.doStep(0.5 * k, 0.5)
        got.append(s.real(*PLATFORM_OUT))
    s.free()
    t = 0.5 * np.arange(121)
    m = platform_motion(PlatformConfig(**vehicle, table=schedule), t)
    want = np.column_stack([np.degrees(m.roll), np.degrees(m.pitch), np.degrees(m.heading), np.degrees(m.body_rate),
                            np.degrees(m.table_angle) % 360.0])
    assert np.max(np.abs(np.array(got) - want)) < 1e-12
    assert (np.ptp(want[:, 6]) > 90.0) == (schedule is not None)


def test_platform_refuses_a_zero_continuous_rate(py, tmp_path):
    s = Slave(py, "Platform", tmp_path)
    with pytest.raises(FMICallException, match=r"status 3"):
        s.start(table_mode="continuous", table_rate_deg_s=0.0)
    assert any("table_rate_deg_s = 0 is not a rotation" in m for _, m in s.messages), s.messages
    s.free()


def _chain_records():
    return ([("platform", "table_angle_deg"), ("compass", "heading_deg"), ("compass", "heading_sigma_deg"),
             ("compass", "pitch_deg"), ("compass", "roll_deg"), ("compass", "aligned"), ("imu", "samples_in_step")]
            + [("imu", n) for n in IMU_NAMES])


@pytest.mark.parametrize("mode", ["positions", "continuous"])
def test_python_chain_indexed_equals_the_model_fed_the_same_samples(py, mode):
    """Platform (table) -> FogImu (imu500) -> Gyrocompass (indexed), 150 s in 1 s steps: the compass's heading and
    sigma at every step are IndexedGyrocompass.push_block's on the recorded step means, samples and table angles,
    bit for bit; the heading lies within 3 sigma of the vehicle's 30 deg."""
    settings, _ = TABLES[mode]
    res = run_system(chain_spec(py, heading_deg=30.0, seed=3, step=1.0, stop=150.0, method="indexed",
                                platform=settings, records=_chain_records()))
    cfg = GyrocompassConfig(latitude=LAT, method="indexed", noise=get_profile("imu500").gyro[0], on_motion="ignore")
    model = IndexedGyrocompass(cfg, FS, initial_angle=RAD(res["platform.table_angle_deg"][0]))
    heading, sigma = [], []
    for k in range(1, res.time.size):
        gyro = np.array([res[f"imu.{n}"][k] for n in IMU_NAMES[:3]]) * units.DEG_PER_H
        accel = np.array([res[f"imu.{n}"][k] for n in IMU_NAMES[3:]])
        model.push_block(gyro, accel, int(res["imu.samples_in_step"][k]), RAD(res["platform.table_angle_deg"][k]))
        r = model.result()
        heading.append(math.degrees(r.heading) if r else 0.0)
        sigma.append(math.degrees(r.heading_sigma) if r else 180.0)
    assert np.array_equal(res["compass.heading_deg"][1:], np.array(heading))
    assert np.array_equal(res["compass.heading_sigma_deg"][1:], np.array(sigma))
    err = (res["compass.heading_deg"][-1] - 30.0 + 180.0) % 360.0 - 180.0
    assert abs(err) < 3.0 * res["compass.heading_sigma_deg"][-1]
    assert 0.25 < res["compass.heading_sigma_deg"][-1] < 0.35  # 18.4' / 17.6' at 150 s (docs/rotation.md)
    assert res["compass.aligned"][-1] == 1.0


def test_noise_free_chain_on_a_tilted_vehicle_gives_the_vehicle_attitude(py):
    """Ideal FogImu, roll 2, pitch 1, heading 30 deg, 4-position table: the indexed compass (imu500 prior) ends
    within 0.05' of the heading (the vertical rate from the latitude; taken as z gyro minus the encoder's rate, as
    at d6cf3d9, it was 84' off) and 0.5' of roll and pitch (measured 0.26', 0.13'; 0.003' at 0.1 s steps): the
    FogImu interpolates the IMU's attitude linearly over a step, the compass turns each step's mean accel back by
    the ticks' angles, so a step turning by delta [rad] shrinks the levelled tilt by a fraction of order
    delta^2 / 6 (up to 15 deg per step in these slews)."""
    settings, _ = TABLES["positions"]
    res = run_system(chain_spec(py, heading_deg=30.0, roll_deg=2.0, pitch_deg=1.0, noise_profile="ideal", step=1.0,
                                stop=100.0, method="indexed", platform=settings, compass={"noise_profile": "imu500"},
                                records=_chain_records()))
    assert abs(res["compass.heading_deg"][-1] - 30.0) * 60 < 0.05
    assert abs(res["compass.roll_deg"][-1] - 2.0) * 60 < 0.5 and abs(res["compass.pitch_deg"][-1] - 1.0) * 60 < 0.5


def _compass_inputs(n_steps, seed=4):
    """Step means of ImuModel(imu500) samples on a 4-position table, 1 s steps: (gyro deg/h, accel, angle deg)."""
    _, schedule = TABLES["positions"]
    n = int(n_steps * FS)
    t = (np.arange(n) + 0.5) / FS
    m = platform_motion(PlatformConfig(heading=RAD(75.0), table=schedule), t)
    truth = ideal_imu(LAT, m.roll, m.pitch, m.heading, m.body_rate)
    rec = ImuModel(get_profile("imu500"), FS, seed).generate(truth.gyro, truth.accel)
    gyro = rec.gyro.reshape(n_steps, int(FS), 3).mean(axis=1) / units.DEG_PER_H
    accel = rec.accel.reshape(n_steps, int(FS), 3).mean(axis=1)
    angle = np.degrees(schedule.angle(np.arange(1, n_steps + 1.0))) % 360.0
    return gyro, accel, angle


def _compass(py, tmp_path, **settings):
    return Slave(py, "Gyrocompass", tmp_path).start(method="indexed", **settings)


def _feed(s, gyro, accel, angle, k0, k1):
    out = []
    for k in range(k0, k1):
        s.set(**{n: float(v) for n, v in zip(IMU_NAMES, np.concatenate([gyro[k], accel[k]]))},
              table_angle_deg=float(angle[k]), samples_in_step=int(FS))
        s.fmu.doStep(float(k), 1.0)
        out.append(s.real("heading_deg", "heading_sigma_deg", "pitch_deg", "roll_deg"))
    return np.array(out)


@pytest.mark.parametrize("serialize", [False, True])
def test_indexed_gyrocompass_state_restore_repeats_the_outputs_bit_for_bit(py, tmp_path, serialize):
    gyro, accel, angle = _compass_inputs(60)
    s = _compass(py, tmp_path)
    _feed(s, gyro, accel, angle, 0, 25)
    state = s.fmu.getFMUstate()
    if serialize:
        blob = s.fmu.serializeFMUstate(state)
        s.fmu.freeFMUstate(state)
        state = s.fmu.deSerializeFMUstate(blob)
    first = _feed(s, gyro, accel, angle, 25, 60)
    s.fmu.setFMUstate(state)
    again = _feed(s, gyro, accel, angle, 25, 60)
    assert np.array_equal(first, again)
    # the FMU is the model: push_block on the same means and end angles
    model = IndexedGyrocompass(GyrocompassConfig(latitude=LAT, method="indexed", noise=get_profile("imu500").gyro[0]),
                               FS)
    for k in range(60):
        model.push_block(gyro[k] * units.DEG_PER_H, accel[k], int(FS), RAD(angle[k]))
    assert again[-1, 0] == math.degrees(model.result().heading)
    s.fmu.freeFMUstate(state)
    s.free()


def test_nan_table_angle_is_an_error_naming_the_input(py, tmp_path):
    gyro, accel, angle = _compass_inputs(3)
    s = _compass(py, tmp_path)
    _feed(s, gyro, accel, angle, 0, 2)
    angle[2] = math.nan
    with pytest.raises(FMICallException, match=r"status 3"):
        _feed(s, gyro, accel, angle, 2, 3)
    assert any("input table_angle_deg = nan at t = 2 s is not finite; aligned = false" in m for _, m in s.messages)
    s.free()
    s = Slave(py, "Gyrocompass", tmp_path, instance="init")
    with pytest.raises(FMICallException, match=r"status 3"):
        s.start(method="indexed", table_angle_deg=math.nan)
    assert any("input table_angle_deg = nan at initialisation is not finite" in m for _, m in s.messages), s.messages
    s.free()


def test_indexed_without_a_noise_prior_is_refused(py, tmp_path):
    s = Slave(py, "Gyrocompass", tmp_path)
    with pytest.raises(FMICallException, match=r"status 3"):
        s.start(method="indexed", noise_profile="none")
    assert any("method = 'indexed' needs a noise prior" in m for _, m in s.messages), s.messages
    s.free()
